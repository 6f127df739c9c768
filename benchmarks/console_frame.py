"""Median cost of one console frame: the 3D scene update, the chart refresh, the widget sync.

Builds the real console on a viser server (loopback, free port, no browser) and replays a
sequence of snapshots moving the platform around its home pose. Run:

    python benchmarks/console_frame.py [--frames 400]

Target (DESIGN.md): <= 2 ms per scene update at 20-30 Hz (ViserUrdf.update_cfg: 7-18 ms).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from app.console.server import Console, make_server
from app.upper.messages import Snapshot
from robot.geometry import StewartGeometry
from robot.kinematics import inverse_kinematics, matrix_to_pose, pose_to_matrix


class _Replay:
    """Just enough of the runtime interface to build a console: snapshots come from the loop."""

    def __init__(self, geometry: StewartGeometry):
        self.geometry = geometry
        self.commands = []

    def submit(self, cmd) -> None:
        self.commands.append(cmd)

    def latest(self) -> Snapshot:
        return Snapshot()

    def fixed_face_pose(self):
        g = self.geometry
        return g.home_position + g.face_in_platform + [0.0, 0.05, 0.0], np.eye(3)

    def start(self) -> None: ...

    def stop(self) -> None: ...


def snapshots(geometry: StewartGeometry, n: int) -> list[Snapshot]:
    from app.console.scene import rotation_wxyz

    out = []
    for k in range(n):
        t = 0.04 * k
        pose = np.array(
            [
                0.01 * math.sin(t),
                0.02 * math.sin(0.5 * t),
                0.005 * math.cos(t),
                0.01 * math.sin(0.7 * t),
                0.0,
                0.02 * math.sin(0.3 * t),
            ]
        )
        p, R = pose_to_matrix(pose)
        p = p + geometry.home_position
        lengths = inverse_kinematics(geometry, p, R)
        usage = (lengths - geometry.home_leg_lengths) / (0.5 * geometry.stroke)
        face = matrix_to_pose(p + R @ geometry.face_in_platform, R)
        w = 20.0 * math.sin(t)
        out.append(
            Snapshot(
                tick=8 * k,
                t=t,
                run_state="running",
                platform_position=tuple(p),
                platform_quat_wxyz=tuple(rotation_wxyz(R)),
                face_pose=tuple(face),
                planned_face_pose=tuple(face),
                leg_lengths=tuple(lengths),
                stroke_usage=tuple(usage),
                wrench_face=(w, 0, 0, 0, 0, 0.5),
                wrench_injected=(w, 0, 0, 0, 0, 0),
                wrench_raw=(w, 1, 2, 0, 0, 0),
                wrench_filtered=(w, 1, 2, 0, 0, 0),
                alpha=(math.tanh(w * w),) * 6,
                damping=(5000.0,) * 6,
                x_e=(0.001 * math.sin(t),) * 6,
            )
        )
    return out


def _median_ms(samples) -> float:
    return 1000.0 * float(np.median(samples))


def main(frames: int = 400) -> None:
    geometry = StewartGeometry()
    server = make_server("127.0.0.1", 0)
    console = Console(server, _Replay(geometry), environment_map=False)
    snaps = snapshots(geometry, frames)
    scene_t, plot_t, sync_t, frame_t = [], [], [], []
    try:
        for snap in snaps:
            t0 = time.perf_counter()
            with server.atomic():
                console.scene.update(snap)
            t1 = time.perf_counter()
            console.plots.sample(snap)
            console.plots.refresh()
            console.scene.flush_paths()
            t2 = time.perf_counter()
            console.panel.sync(snap)
            console.status.update(snap)
            t3 = time.perf_counter()
            scene_t.append(t1 - t0)
            plot_t.append(t2 - t1)
            sync_t.append(t3 - t2)
        for snap in snaps:  # the console's own frame (plots every 3rd, sync every 5th)
            t0 = time.perf_counter()
            console.update(snap)
            frame_t.append(time.perf_counter() - t0)
    finally:
        server.stop()
    print(f"frames: {frames}")
    print(
        f"scene update (in server.atomic()): median {_median_ms(scene_t):.3f} ms, "
        f"p90 {1000 * np.percentile(scene_t, 90):.3f} ms"
    )
    print(
        f"charts refresh + paths ({len(console.plots.handles)} uplots): "
        f"median {_median_ms(plot_t):.3f} ms"
    )
    print(f"widget sync + status: median {_median_ms(sync_t):.3f} ms")
    print(
        f"console frame (25 Hz schedule): median {_median_ms(frame_t):.3f} ms, "
        f"mean {1000 * np.mean(frame_t):.3f} ms"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    main(parser.parse_args().frames)
