"""The loop's health and the guard's refusals in the console, under the status line.

- While the runtime's supervisor (app/upper/supervisor.py) reports the loop down, a loud red line
  says so and why, and the "Restart loop" button appears; pressing it (the lease holder, or
  whoever takes the free lease) starts a clean loop on a worker thread, never on viser's
  event loop (a new process takes a few seconds to load).
- An E-STOP that no loop can receive is announced to every authorised browser in a red
  notification that stays until closed (:meth:`LoopView.estop_undelivered`).
- One line counts what the guard refused, by kind (app/console/access.py).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from app.upper.supervisor import LoopDown, LoopHealth

DOWN_BANNER = "**LOOP DOWN**: {reason}. Commands are refused, E-STOP cannot reach the robot."


class LoopView:
    """The console's loop-health line, "Restart loop" button and guard line.

    Args:
        gui: the server's GUI API.
        runtime: the runtime (``health()`` and ``restart()``; without them nothing shows).
        may_restart: ``may_restart(client_id)``: None when it may, else why not.
        notify: ``notify(client_id, title, body, color)`` to one browser.
        notify_all: ``notify_all(title, body)``: a red, lasting notice to every authorised one.
    """

    def __init__(
        self,
        gui,
        runtime,
        may_restart: Callable[[int | None], str | None],
        notify: Callable[[int, str, str, str], None],
        notify_all: Callable[[str, str], None],
    ) -> None:
        self.runtime = runtime
        self._may_restart, self._notify, self._notify_all = may_restart, notify, notify_all
        self.banner = gui.add_markdown("")
        self.button = gui.add_button(
            "Restart loop", color="red", visible=False, hint="start a clean loop (paused, home)"
        )
        self.guard_line = gui.add_markdown("")
        self._restarting = threading.Lock()
        self.restarts = 0

        async def on_click(event) -> None:
            self.press(event.client_id)

        self.button.on_click(on_click)

    def health(self) -> LoopHealth | None:
        health = getattr(self.runtime, "health", None)
        return health() if callable(health) else None

    def update(self, guard_summary: str) -> None:
        """Show the current health and the guard's line (only what changed is sent)."""
        health = self.health()
        down = health is not None and health.down
        text = DOWN_BANNER.format(reason=f"{health.state}, {health.reason}") if down else ""
        if health is not None and health.state == "starting":
            text = "**LOOP RESTARTING** ..."
        if self.banner.content != text:
            self.banner.content = text
        if self.button.visible != down:
            self.button.visible = down
        if self.guard_line.content != guard_summary:
            self.guard_line.content = guard_summary

    def press(self, client_id: int | None) -> bool:
        """ "Restart loop" from ``client_id``: True when a restart was started."""
        if client_id is None:
            return False
        why = self._may_restart(client_id)
        health = self.health()
        if why is None and (health is None or not health.down or health.state == "starting"):
            why = "the loop is running: nothing to restart"
        if why is not None:
            self._notify(client_id, "Refused", why, "red")
            return False
        if not self._restarting.acquire(blocking=False):
            self._notify(client_id, "Refused", "a restart is already under way", "red")
            return False

        def work() -> None:
            try:
                self.runtime.restart()
                self.restarts += 1
                self._notify(client_id, "Loop restarted", "a clean loop runs (paused)", "green")
            except (LoopDown, RuntimeError, OSError) as exc:
                self._notify(client_id, "Restart failed", str(exc), "red")
            finally:
                self._restarting.release()

        threading.Thread(target=work, name="loop-restart", daemon=True).start()
        return True

    def estop_undelivered(self, reason: str) -> None:
        self._notify_all("E-STOP NOT DELIVERED", f"no loop received it ({reason})")
