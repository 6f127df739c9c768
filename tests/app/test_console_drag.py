"""The hand-drag handle: a virtual spring sent as `drag` commands, released on end/disconnect."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest

from app.console.server import Console, RuntimeLike, TokenGate
from app.upper.messages import Snapshot
from robot.geometry import StewartGeometry
from robot.kinematics import matrix_to_pose


class Recorder:
    """Test double of the runtime interface: records commands, serves one snapshot."""

    def __init__(self):
        self.geometry = StewartGeometry()
        self.commands = []
        g = self.geometry
        face = g.home_position + g.face_in_platform
        self.snap = Snapshot(
            tick=5,
            t=0.025,
            face_pose=tuple(matrix_to_pose(face, np.eye(3))),
            platform_position=tuple(g.home_position),
        )

    def submit(self, cmd):
        self.commands.append(cmd)

    def latest(self):
        return self.snap

    def fixed_face_pose(self):
        return self.geometry.home_position + self.geometry.face_in_platform + [0, 0.05, 0], np.eye(
            3
        )

    def start(self): ...

    def stop(self): ...


@pytest.fixture(scope="module")
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def _event(console, client_id, phase):
    return SimpleNamespace(client_id=client_id, phase=phase, target=console.scene.drag_handle)


def test_drag_pulls_like_a_spring_and_releases_on_end(server):
    runtime = Recorder()
    assert isinstance(runtime, RuntimeLike)
    console = Console(server, runtime, environment_map=False)
    console.update()  # the handle sits on the end face
    face = np.asarray(runtime.snap.face_pose[:3])
    np.testing.assert_allclose(console.scene.drag_handle.position, face)
    asyncio.run(console._on_drag(_event(console, 4, "start")))
    console.scene.drag_handle.position = face + np.array([0.0, 0.0, 0.004])  # 4 mm up
    runtime.snap = Snapshot(**{**runtime.snap.__dict__, "tick": 6, "t": 0.03})
    console.update()
    drags = [c for c in runtime.commands if c.kind == "drag"]
    assert drags and drags[-1].get("active") is True and drags[-1].client == "viser-4"
    np.testing.assert_allclose(drags[-1].get("wrench"), [0, 0, 8.0, 0, 0, 0], atol=1e-6)
    asyncio.run(console._on_drag(_event(console, 5, "end")))  # not the dragging client
    assert runtime.commands[-1].get("active") is True
    asyncio.run(console._on_drag(_event(console, 4, "end")))
    assert runtime.commands[-1].kind == "drag" and runtime.commands[-1].get("active") is False
    assert not console.scene.dragging


def test_disconnect_of_the_dragging_client_releases(server):
    runtime = Recorder()
    console = Console(server, runtime, environment_map=False)
    asyncio.run(console._on_drag(_event(console, 2, "start")))
    console._on_disconnect(SimpleNamespace(client_id=2))
    assert runtime.commands[-1].get("active") is False and runtime.commands[-1].client == "viser-2"


def test_token_gate_unlocks_only_with_the_token(server):
    with pytest.raises(ValueError):
        TokenGate(server, "short")
    gate = TokenGate(server, "correct-horse")
    assert not gate.authorised(1)
    assert not gate.unlock(1, "wrong-horse") and not gate.authorised(1)
    assert gate.unlock(1, "correct-horse") and gate.authorised(1)
    assert not gate.authorised(2)
    assert TokenGate(server, None).authorised(99)
