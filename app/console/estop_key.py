"""The keyboard E-stop: the Escape key presses the page's E-STOP button, wherever focus is.

viser 1.1.1 has no keyboard event in its Python API; its client runs the source of a
``RunJavascriptMessage`` (the path viser itself uses to ship plotly.js). Queued once on the
server, the message sits in the shared (broadcast) state, so every browser that connects later
runs it too, and a browser the access guard has not unlocked receives none of it
(app/console/access.py). The listener clicks the E-STOP button of the page, so the press takes
the same route as a mouse click: a GuiUpdateMessage of that button, the guard's open list, the
panel's E-STOP callback.

Why Escape: a number box (or a text box, or a slider's box) accepts digits, signs, ``.``, ``e``,
Backspace, Enter and the arrows; typing a value never produces Escape, and the listener runs in
the capture phase on ``window``, so it fires with focus inside a box too. Escape also closes an
open dropdown: that press E-stops as well, a safe false alarm that the operator clears.
"""

from __future__ import annotations

import json

ESTOP_KEY = "Escape"
ESTOP_KEY_HELP = "key **Esc** = E-STOP, anywhere on the page; clear it on the Run tab"


def estop_key_script(button_label: str = "E-STOP", key: str = ESTOP_KEY) -> str:
    """The page script: on ``key`` (no auto-repeat), click the button labelled ``button_label``.

    Installed once per page (a reload runs it again on a fresh window). ``window.
    __stewartEstopKeyPresses`` counts the presses that found the button (tests read it)."""
    label, name = json.dumps(button_label), json.dumps(key)
    return f"""(() => {{
  if (window.__stewartEstopKey) return;
  window.__stewartEstopKey = true;
  window.__stewartEstopKeyPresses = 0;
  window.addEventListener("keydown", (event) => {{
    if (event.key !== {name} || event.repeat) return;
    const button = Array.from(document.querySelectorAll("button")).find(
      (b) => b.textContent.trim() === {label});
    if (button === undefined) return;
    button.click();
    window.__stewartEstopKeyPresses += 1;
  }}, true);
}})();"""


def install_estop_key(server, button_label: str = "E-STOP", key: str = ESTOP_KEY) -> None:
    """Send the keyboard E-stop script to every (authorised) browser, now and later."""
    from viser import _messages

    server._websock_server.queue_message(
        _messages.RunJavascriptMessage(source=estop_key_script(button_label, key))
    )
