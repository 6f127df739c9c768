"""What a browser may send the console: the whitelist applied to every message before viser
stores, broadcasts or dispatches anything (app/console/access.py calls it).

viser 1.1.1 applies a client's ``GuiUpdateMessage`` by setting *every* key it carries on the
widget's server-side record (``removed``, ``update_cb``, ``is_button``, ``props``, ...), casts
the value to the widget's type (``2.5`` -> 2 for an int, ``1e308`` -> a huge int that cannot be
encoded again) and re-broadcasts it before any callback runs. Every other client->server
message type is dispatched too (file uploads, form submits, node clicks, pointer events,
command-palette triggers, share URLs, ...). The console needs five of them:

- ``ViewerCameraMessage``: the browser's own camera (it makes a connection a full client);
  every number finite, the quaternion normable, sizes and clip planes sane.
- ``GuiUpdateMessage``: exactly one key, ``value``, for a widget the console knows, of the
  widget's own type and inside its range (see :func:`widget_value_refusal`); a button only in
  the form viser's client sends for a press (``{"value": True}``).
- ``TransformControlsDragStartMessage`` / ``...UpdateMessage`` / ``...DragEndMessage``: only
  for the console's drag handle in the shared scene, the pose finite, the quaternion normable
  (it is normalised here) and the position inside ``DRAG_BOUND``.

Everything else is refused with a *kind* (the ``REFUSED_*`` names) that the guard counts per
client. The functions here only judge; they never touch viser's state.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

# kinds of refusal, as counted by the guard and shown to the operator
REFUSED_RATE = "over the rate"
REFUSED_UNAUTHORISED = "without the token"
REFUSED_WATCHER = "watcher input"
REFUSED_TYPE = "message type"
REFUSED_FIELDS = "fields other than value"
REFUSED_WIDGET = "unknown widget"
REFUSED_VALUE = "bad value"
REFUSED_DRAG = "bad drag"
REFUSED_CAMERA = "bad camera"
REFUSED_SHARE = "share URL"
REFUSED_LOCKED = "token guess locked out"

MAX_TEXT = 256  # longest text a text box may send [characters]
DRAG_BOUND = 5.0  # largest |coordinate| of a dragged handle [m]
CAMERA_BOUND = 1.0e4  # largest |coordinate| of a camera position or look-at point [m]
MAX_IMAGE_SIDE = 16384  # largest camera image side [px]
MIN_QUAT_NORM = 1e-6  # a quaternion shorter than this has no rotation to normalise [-]


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def finite_numbers(values, size: int, bound: float = math.inf) -> tuple[float, ...] | None:
    """``values`` as ``size`` finite floats with ``|x| <= bound``, else None."""
    if not isinstance(values, list | tuple) or len(values) != size:
        return None
    if not all(_is_number(v) for v in values):
        return None
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) and abs(v) <= bound for v in out):
        return None
    return out


def unit_quaternion(wxyz) -> tuple[float, float, float, float] | None:
    """``wxyz`` normalised, or None when it is not 4 finite numbers of norm >= MIN_QUAT_NORM."""
    q = finite_numbers(wxyz, 4, 1e150)
    if q is None:
        return None
    norm = math.sqrt(sum(v * v for v in q))
    if not norm >= MIN_QUAT_NORM:
        return None
    return tuple(v / norm for v in q)


def _in_range(x: float, lo, hi) -> bool:
    return (lo is None or x >= lo) and (hi is None or x <= hi)


def widget_value_refusal(handle, value) -> str | None:
    """Why ``value`` is not a value widget ``handle`` could hold (None: it is).

    Buttons: ``True`` only. Checkboxes: a bool. Text: a str of at most MAX_TEXT characters.
    Dropdowns and button groups: one of the options. Numbers and sliders: an int for an
    int-valued widget (not ``2.5`` nor ``1e308``), else a finite number; inside the widget's
    own min/max where it has them. Vectors: that many finite numbers, each inside min/max.
    Other widget kinds (upload, RGB, multi-slider, ...) are not used by the console: refused.
    """
    from viser import _gui_handles as gh

    props = handle._impl.props
    if isinstance(handle, gh.GuiButtonHandle):
        return None if value is True else "a button press is the value true"
    if isinstance(handle, gh.GuiCheckboxHandle):
        return None if type(value) is bool else "a checkbox takes true or false"
    if isinstance(handle, gh.GuiTextHandle):
        if not isinstance(value, str) or len(value) > MAX_TEXT:
            return f"a text box takes a string of at most {MAX_TEXT} characters"
        return None
    if isinstance(handle, gh.GuiDropdownHandle | gh.GuiButtonGroupHandle):
        options = tuple(getattr(props, "options", ()))
        return None if isinstance(value, str) and value in options else "not one of the options"
    if isinstance(handle, gh.GuiNumberHandle | gh.GuiSliderHandle):
        if type(handle._impl.value) is int:
            if type(value) is not int:
                return "a whole number is expected"
        elif not _is_number(value) or not math.isfinite(float(value)):
            return "a finite number is expected"
        if not _in_range(float(value), props.min, props.max):
            return f"outside [{props.min}, {props.max}]"
        return None
    if isinstance(handle, gh.GuiVector2Handle | gh.GuiVector3Handle):
        size = len(handle._impl.value)
        xs = finite_numbers(value, size)
        if xs is None:
            return f"{size} finite numbers are expected"
        lo = props.min if props.min is not None else (None,) * size
        hi = props.max if props.max is not None else (None,) * size
        if not all(_in_range(x, a, b) for x, a, b in zip(xs, lo, hi, strict=True)):
            return "a component is outside the widget's range"
        return None
    return f"the console takes no input from a {type(handle).__name__}"


def gui_update_refusal(message, handle) -> tuple[str, str] | None:
    """(kind, why) for a ``GuiUpdateMessage`` to ``handle`` (None: let it through)."""
    updates = message.updates
    if not isinstance(updates, dict) or list(updates) != ["value"]:
        keys = sorted(map(str, updates)) if isinstance(updates, dict) else updates
        return REFUSED_FIELDS, f"only a value may be sent, got {keys!r}"
    if handle is None or handle._impl.removed:
        return REFUSED_WIDGET, f"no such widget {message.uuid!r}"
    why = widget_value_refusal(handle, updates["value"])
    return None if why is None else (REFUSED_VALUE, f"{handle.label}: {why}")


def camera_refusal(message) -> str | None:
    """Why a ``ViewerCameraMessage`` is refused (None: it is sane)."""
    if unit_quaternion(message.wxyz) is None:
        return "camera orientation is not a finite, non-zero quaternion"
    for name in ("position", "look_at", "up_direction"):
        if finite_numbers(getattr(message, name), 3, CAMERA_BOUND) is None:
            return f"camera {name} is not 3 finite coordinates"
    fov, near, far = message.fov, message.near, message.far
    if not all(_is_number(x) and math.isfinite(x) for x in (fov, near, far)):
        return "camera fov and clip planes must be finite numbers"
    if not (0.0 < fov < math.pi and 0.0 < near < far <= 1e9):
        return "camera fov or clip planes out of range"
    for side in (message.image_height, message.image_width):
        if type(side) is not int or not 0 <= side <= MAX_IMAGE_SIDE:
            return "camera image size out of range"
    return None


def transform_refusal(message, names: Iterable[str], owner: str) -> str | None:
    """Why a transform-controls message is refused (None: let it through). An update's
    quaternion is normalised in place, so viser stores and broadcasts a unit quaternion."""
    from viser import _messages

    if message.name not in names or message.owner != owner:
        return f"no drag handle {message.name!r}"
    if isinstance(message, _messages.TransformControlsUpdateMessage):
        q = unit_quaternion(message.wxyz)
        if q is None:
            return "drag rotation is not a finite, non-zero quaternion"
        p = finite_numbers(message.position, 3, DRAG_BOUND)
        if p is None:
            return f"drag position is not 3 finite coordinates within {DRAG_BOUND} m"
        message.wxyz, message.position = q, p
    return None
