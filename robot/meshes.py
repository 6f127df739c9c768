"""Visual meshes of the Stewart platform, made with trimesh and written as binary STL.

Meshes are built from fixed primitives with fixed tessellation, so the bytes are deterministic
and the checked-in assets can be compared with a fresh generation.
"""

from __future__ import annotations

import numpy as np
import trimesh

from robot.geometry import StewartGeometry

SECTIONS = 32


def _cylinder_z(radius: float, length: float, z0: float = 0.0) -> trimesh.Trimesh:
    """Cylinder along local z from z0 to z0 + length [m]."""
    mesh = trimesh.creation.cylinder(radius=radius, height=length, sections=SECTIONS)
    mesh.apply_translation([0.0, 0.0, z0 + 0.5 * length])
    return mesh


def base_plate(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Base plate disc just below the base joint plane."""
    return _cylinder_z(1.1 * geometry.base_radius, 0.04, z0=-0.04)


def leg_cylinder(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Lower leg body, from the universal joint up its local z axis."""
    return _cylinder_z(geometry.cylinder_radius, geometry.cylinder_length)


def leg_rod(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Piston rod, hanging down from the platform joint along local -z."""
    return _cylinder_z(geometry.rod_radius, geometry.rod_length, z0=-geometry.rod_length)


def joint_ball(radius: float) -> trimesh.Trimesh:
    """A joint marker sphere."""
    return trimesh.creation.icosphere(subdivisions=2, radius=radius)


def platform_plate(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Top plate of the platform, from the joint plane upward."""
    return _cylinder_z(geometry.plate_radius, geometry.plate_thickness)


def sensor_body(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Six-axis sensor puck between plate and flange (below the sensor frame)."""
    height = geometry.sensor_height - geometry.plate_thickness
    return _cylinder_z(0.06, height, z0=-height)


def cradle(geometry: StewartGeometry) -> trimesh.Trimesh:
    """Load-bearing tool: a block from the flange up to the segment, in the sensor frame."""
    top = geometry.payload_com_in_sensor[2] - 0.8 * geometry.segment_radius
    mesh = trimesh.creation.box(extents=[0.30, 0.40, top])
    mesh.apply_translation([0.0, 0.0, 0.5 * top])
    return mesh


def stl_bytes(mesh: trimesh.Trimesh) -> bytes:
    """Binary STL of ``mesh`` with vertices rounded to 1e-9 m (stable bytes)."""
    mesh = trimesh.Trimesh(np.round(mesh.vertices, 9), mesh.faces, process=False)
    return trimesh.exchange.stl.export_stl(mesh)


def robot_meshes(geometry: StewartGeometry) -> dict[str, trimesh.Trimesh]:
    """All robot meshes by file name."""
    return {
        "base_plate.stl": base_plate(geometry),
        "leg_cylinder.stl": leg_cylinder(geometry),
        "leg_rod.stl": leg_rod(geometry),
        "joint_ball.stl": joint_ball(0.035),
        "platform_plate.stl": platform_plate(geometry),
        "sensor.stl": sensor_body(geometry),
        "cradle.stl": cradle(geometry),
    }
