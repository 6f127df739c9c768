"""The browser operator console (viser): 3D scene, live plots, status line and controls.

Public entry points: :func:`run_console` (blocking, for ``stewart-dock console``) and
:func:`build_console` (non-blocking, for tests). The console reads the runtime only through
:class:`RuntimeLike`: ``submit(Command)``, ``latest() -> Snapshot``, ``geometry``,
``fixed_face_pose()``, ``start()`` / ``stop()``.
"""

from app.console.server import Console, RuntimeLike, build_console, make_server, run_console

__all__ = ["Console", "RuntimeLike", "build_console", "make_server", "run_console"]
