"""URDF of the Stewart platform generated from :class:`StewartGeometry`.

The URDF is an open tree: each leg is a chain from the base (universal joint as two revolute
joints ``leg{i}_u1`` about local x and ``leg{i}_u2`` about local y, then the prismatic actuator
``leg{i}_prismatic`` along local z), and the platform is a floating body (``platform_joint``).
The six loops are closed in the plant (robot/plant.py), not here. Each leg's local z axis points
along its home direction, and the prismatic joint value is ``l - l0`` [m], so the all-zero
configuration is the home pose. The ``leg{i}_rod`` frame sits at the platform joint centre.

Fixed frames: ``base_link`` (world), ``platform``, ``sensor`` (six-axis sensor flange),
``payload`` (centre of mass of the equivalent load), ``end_face`` (movable segment end face).

Regenerate with ``stewart-dock assets``; tests/robot/test_urdf.py fails if the checked-in files
differ from what this module generates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from robot.geometry import StewartGeometry, cylinder_inertia

ASSETS_DIR = Path(__file__).resolve().parent.parent / "assets"
URDF_NAME = "stewart.urdf"
MESH_DIR = "meshes"


def _f(x: float) -> str:
    """Deterministic float text (12 significant digits, no negative zero)."""
    x = float(x)
    if abs(x) < 1e-15:
        x = 0.0
    return f"{x:.12g}"


def _xyz(v) -> str:
    return " ".join(_f(c) for c in v)


def _origin(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>'


def _inertial(mass: float, com, inertia) -> str:
    ixx, iyy, izz = inertia
    return (
        f'<inertial>{_origin(com)}<mass value="{_f(mass)}"/>'
        f'<inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" izz="{_f(izz)}"/>'
        "</inertial>"
    )


def _visual(mesh: str, rgba: str, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    name = mesh.removesuffix(".stl")
    return (
        f"<visual>{_origin(xyz, rpy)}<geometry>"
        f'<mesh filename="{MESH_DIR}/{mesh}"/></geometry>'
        f'<material name="{name}"><color rgba="{rgba}"/></material></visual>'
    )


def _align_z(direction: np.ndarray) -> np.ndarray:
    """URDF rpy of the rotation taking +z to the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    s = np.linalg.norm(axis)
    angle = np.arctan2(s, float(z @ direction))
    rotvec = np.zeros(3) if s < 1e-15 else axis / s * angle
    return Rotation.from_rotvec(rotvec).as_euler("xyz")


def leg_frame_rotations(geometry: StewartGeometry) -> np.ndarray:
    """Rotation of each leg's base frame (local z along the home leg direction), (6, 3, 3)."""
    return np.array(
        [Rotation.from_euler("xyz", _align_z(d)).as_matrix() for d in geometry.home_leg_directions]
    )


def build_urdf(geometry: StewartGeometry) -> str:
    """The URDF text for ``geometry``."""
    g = geometry
    steel, dark, plate, gold = (
        "0.6 0.62 0.66 1",
        "0.2 0.2 0.22 1",
        "0.35 0.45 0.6 1",
        "0.8 0.7 0.3 1",
    )
    parts = ['<?xml version="1.0"?>', '<robot name="stewart_dock">']
    parts.append(
        f'<link name="base_link">{_inertial(200.0, (0, 0, -0.02), (10.0, 10.0, 20.0))}'
        f"{_visual('base_plate.stl', dark)}</link>"
    )
    cross_inertia = (1e-4, 1e-4, 1e-4)
    cyl_inertia = cylinder_inertia(g.cylinder_mass, g.cylinder_radius, g.cylinder_length)
    rod_inertia = cylinder_inertia(g.rod_mass, g.rod_radius, g.rod_length)
    for i, (a, d, l0) in enumerate(
        zip(g.base_points, g.home_leg_directions, g.home_leg_lengths, strict=True)
    ):
        rpy = _align_z(d)
        half = 0.5 * g.stroke
        parts += [
            f'<link name="leg{i}_cross">{_inertial(g.cross_mass, (0, 0, 0), cross_inertia)}'
            f"{_visual('joint_ball.stl', steel)}</link>",
            f'<link name="leg{i}_cylinder">'
            f"{_inertial(g.cylinder_mass, (0, 0, g.cylinder_com), cyl_inertia)}"
            f"{_visual('leg_cylinder.stl', steel)}</link>",
            f'<link name="leg{i}_rod">{_inertial(g.rod_mass, (0, 0, -g.rod_com), rod_inertia)}'
            f"{_visual('leg_rod.stl', gold)}{_visual('joint_ball.stl', steel)}</link>",
            f'<joint name="leg{i}_u1" type="revolute"><parent link="base_link"/>'
            f'<child link="leg{i}_cross"/>{_origin(a, rpy)}<axis xyz="1 0 0"/>'
            f'<limit lower="-1.57" upper="1.57" effort="0" velocity="10"/></joint>',
            f'<joint name="leg{i}_u2" type="revolute"><parent link="leg{i}_cross"/>'
            f'<child link="leg{i}_cylinder"/>{_origin()}<axis xyz="0 1 0"/>'
            f'<limit lower="-1.57" upper="1.57" effort="0" velocity="10"/></joint>',
            f'<joint name="leg{i}_prismatic" type="prismatic"><parent link="leg{i}_cylinder"/>'
            f'<child link="leg{i}_rod"/>{_origin((0, 0, l0))}<axis xyz="0 0 1"/>'
            f'<limit lower="{_f(-half)}" upper="{_f(half)}" effort="{_f(g.max_leg_force)}" '
            f'velocity="{_f(g.max_leg_speed)}"/></joint>',
        ]
    plate_inertia = cylinder_inertia(g.plate_mass, g.plate_radius, g.plate_thickness)
    com = np.asarray(g.payload_com_in_sensor)
    parts += [
        f'<link name="platform">'
        f"{_inertial(g.plate_mass, (0, 0, 0.5 * g.plate_thickness), plate_inertia)}"
        f"{_visual('platform_plate.stl', plate)}</link>",
        '<joint name="platform_joint" type="floating"><parent link="base_link"/>'
        f'<child link="platform"/>{_origin(g.home_position)}</joint>',
        f'<link name="sensor">{_visual("sensor.stl", dark)}{_visual("cradle.stl", plate)}</link>',
        '<joint name="sensor_joint" type="fixed"><parent link="platform"/>'
        f'<child link="sensor"/>{_origin(g.sensor_in_platform)}</joint>',
        f'<link name="payload">{_inertial(g.payload_mass, (0, 0, 0), g.payload_inertia)}'
        f"{_visual('movable_segment.stl', steel, xyz=-com + np.asarray(g.face_in_sensor))}"
        "</link>",
        '<joint name="payload_joint" type="fixed"><parent link="sensor"/>'
        f'<child link="payload"/>{_origin(com)}</joint>',
        '<link name="end_face"/>',
        '<joint name="end_face_joint" type="fixed"><parent link="payload"/>'
        f'<child link="end_face"/>{_origin(np.asarray(g.face_in_sensor) - com)}</joint>',
        "</robot>",
    ]
    return "\n".join(parts) + "\n"


def generated_files(geometry: StewartGeometry) -> dict[str, bytes]:
    """Every generated asset: relative path -> bytes (URDF, robot and segment meshes)."""
    # local imports keep URDF text generation free of trimesh
    from robot import meshes, segment_meshes

    files = {URDF_NAME: build_urdf(geometry).encode()}
    all_meshes = {**meshes.robot_meshes(geometry), **segment_meshes.segment_meshes()}
    for name, mesh in all_meshes.items():
        files[f"{MESH_DIR}/{name}"] = meshes.stl_bytes(mesh)
    return files


def write_assets(assets_dir: Path = ASSETS_DIR, geometry: StewartGeometry | None = None) -> list:
    """Write every generated asset under ``assets_dir``; returns the paths written."""
    files = generated_files(geometry or StewartGeometry())
    written = []
    for rel, data in files.items():
        path = Path(assets_dir) / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        written.append(path)
    return written


def urdf_path(assets_dir: Path = ASSETS_DIR) -> Path:
    """Path of the checked-in URDF."""
    return Path(assets_dir) / URDF_NAME
