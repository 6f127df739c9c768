"""The console's session controls: presets (save as, load with a diff first) and recording
(Record / Stop into a folder on the loop's machine, showing file, duration and size).

Presets live as TOML files in one folder on the console's machine (``preset_dir``); a browser
picks one by name from a dropdown and never sends a path. Loading is two steps: "Compare"
shows the fields that differ from the running set (field, running, preset), "Apply" then
submits the Commands that bring the loop there (app/sessions/presets.py: the same kinds and
checks as the Tune panel's, ramped in by the loop). "Save as" writes the running set (as the
newest snapshot reports it) under a name, atomically. Every control needs the control lease,
as the Tune panel's do; a refused action is reported to its client and changes nothing.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable
from pathlib import Path

from app.console.panels import client_name
from app.console.specs import PARAM_BY_KEY, params_view
from app.console.status import recording_text
from app.sessions import presets as P
from app.sessions.loop_tap import RECORD_START, RECORD_STOP
from app.upper.messages import Command, Snapshot

NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9 _.-]{0,63}")
NO_PREVIEW = "pick a preset and press Compare first"


class SessionRefusal(ValueError):
    """A session action is refused (bad name, bad file, no lease, nothing compared)."""


def preset_file_name(name: str) -> str:
    """The file a preset called ``name`` is saved to (letters, digits, ' _.-'; <= 64)."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name.strip()):
        raise SessionRefusal(
            f"a preset name is 1-64 letters, digits, spaces, '_', '.', '-', got {name!r}"
        )
    return re.sub(r"[ .]+", "_", name.strip()) + ".toml"


def diff_markdown(rows: list[tuple[str, object, object]], title: str) -> str:
    if not rows:
        return f"**{title}**: same as the running set, nothing to apply"
    lines = [f"**{title}**: {len(rows)} field(s) differ", "", "| field | running | preset |"]
    lines.append("|---|---|---|")
    for key, old, new in rows:
        spec = PARAM_BY_KEY[key]
        shown_old = "?" if old is None else P.format_value(spec, old)
        lines.append(f"| {key} | {shown_old} | {P.format_value(spec, new)} |")
    return "\n".join(lines)


class PresetPanel:
    """Save as / Compare / Apply of presets in ``preset_dir``.

    Args:
        server: the viser server.
        submit: ``runtime.submit``.
        latest: ``runtime.latest`` (the running set comes from its ``params``).
        steer_refusal: ``steer_refusal(client_id)``: None when the client may act, else why not.
        preset_dir: the folder of preset files (created on the first save).
    """

    def __init__(
        self,
        server,
        submit: Callable[[Command], None],
        latest: Callable[[], Snapshot],
        *,
        steer_refusal: Callable[[int | None], str | None],
        preset_dir: Path,
    ) -> None:
        self.server, self._submit, self._latest = server, submit, latest
        self._steer_refusal = steer_refusal
        self.preset_dir = Path(preset_dir)
        self._lock = threading.Lock()
        self.preview: P.Preset | None = None
        self.last_message = ""
        gui = server.gui
        with gui.add_folder("Presets"):
            self.choice = gui.add_dropdown("preset", self.choices())
            self.compare_button = gui.add_button("Compare with running")
            self.apply_button = gui.add_button("Apply compared preset", color="green")
            self.diff_view = gui.add_markdown(NO_PREVIEW)
            self.name_box = gui.add_text("save as name", "my preset")
            self.note_box = gui.add_text("note", "")
            self.save_button = gui.add_button("Save running set as")
        self._on(self.compare_button, lambda cid: self.compare(self.choice.value, cid))
        self._on(self.apply_button, self.apply)
        self._on(
            self.save_button,
            lambda cid: self.save_as(self.name_box.value, self.note_box.value, cid),
        )

    def _on(self, button, action: Callable[[int | None], object]) -> None:
        async def on_click(event) -> None:  # on viser's event loop, in arrival order
            try:
                action(event.client_id)
            except SessionRefusal as exc:
                self._tell(event.client_id, "Refused", str(exc), "red")

        button.on_click(on_click)

    def _tell(self, client_id, title: str, text: str, color: str | None = None) -> None:
        self.last_message = text
        client = self.server.get_clients().get(client_id) if client_id is not None else None
        if client is not None:
            client.add_notification(title, text, color=color, auto_close_seconds=5.0)

    def _check(self, client_id: int | None) -> None:
        why = self._steer_refusal(client_id)
        if why is not None:
            raise SessionRefusal(why)

    # -- the presets on disk -------------------------------------------------------------
    def choices(self) -> tuple[str, ...]:
        files = (
            sorted(p.stem for p in self.preset_dir.glob("*.toml"))
            if self.preset_dir.is_dir()
            else []
        )
        return (P.PAPER_DEFAULTS_NAME, *files)

    def _refresh(self, select: str | None = None) -> None:
        self.choice.options = self.choices()
        if select is not None:
            self.choice.value = select

    def read(self, choice: str) -> P.Preset:
        """The preset a dropdown entry names (a file stem in ``preset_dir``)."""
        if choice == P.PAPER_DEFAULTS_NAME:
            return P.paper_defaults()
        if not isinstance(choice, str) or choice not in self.choices():
            raise SessionRefusal(f"no preset {choice!r} in {self.preset_dir}")
        try:
            return P.load(self.preset_dir / f"{choice}.toml")
        except P.PresetError as exc:
            raise SessionRefusal(str(exc)) from None

    def running(self) -> dict[str, object]:
        return params_view(self._latest())

    # -- actions -------------------------------------------------------------------------
    def compare(self, choice: str, client_id: int | None) -> list:
        """Show how preset ``choice`` differs from the running set; keep it for Apply."""
        self._check(client_id)
        preset = self.read(choice)
        rows = P.diff(self.running(), preset)
        with self._lock:
            self.preview = preset
        self.diff_view.content = diff_markdown(rows, preset.name)
        return rows

    def apply(self, client_id: int | None) -> list[Command]:
        """Submit the Commands that load the compared preset (what differs now)."""
        self._check(client_id)
        with self._lock:
            preset, self.preview = self.preview, None
        if preset is None:
            raise SessionRefusal(NO_PREVIEW)
        sent = P.commands(preset, self.running(), client=client_name(client_id))
        for command in sent:
            self._submit(command)
        self.diff_view.content = f"**{preset.name}** applied ({len(sent)} command(s))"
        self._tell(client_id, "Preset", f"{preset.name} applied")
        return sent

    def save_as(self, name: str, note: str, client_id: int | None) -> Path:
        """Write the running set as preset ``name`` (atomically) into ``preset_dir``."""
        self._check(client_id)
        file_name = preset_file_name(name)
        if not isinstance(note, str) or len(note) > P.MAX_TEXT:
            raise SessionRefusal(f"a note is text of at most {P.MAX_TEXT} characters")
        try:
            preset = P.from_running(self.running(), name.strip(), note, client_name(client_id))
            self.preset_dir.mkdir(parents=True, exist_ok=True)
            path = P.save(self.preset_dir / file_name, preset)
        except (P.PresetError, OSError) as exc:
            raise SessionRefusal(f"not saved: {exc}") from None
        self._refresh(select=path.stem)
        self._tell(client_id, "Preset", f"saved {path}")
        return path


def recording_file_name(name: str) -> str:
    """The file a recording called ``name`` goes to (a plain name; ``.mcap`` added)."""
    if isinstance(name, str) and name.strip().endswith(".mcap"):
        name = name.strip()[: -len(".mcap")]
    return preset_file_name(name).replace(".toml", ".mcap")


class RecordPanel:
    """Record / Stop: the loop owner records (app/sessions/loop_tap.py); this panel only sends
    the commands and shows the status the snapshots report.

    Args:
        server: the viser server.
        submit: ``runtime.submit``.
        steer_refusal: as for :class:`PresetPanel`.
        record_dir: the folder recordings go to (created when the first one starts).
    """

    def __init__(
        self,
        server,
        submit: Callable[[Command], None],
        *,
        steer_refusal: Callable[[int | None], str | None],
        record_dir: Path,
    ) -> None:
        self.server, self._submit = server, submit
        self._steer_refusal = steer_refusal
        self.record_dir = Path(record_dir).resolve()
        gui = server.gui
        with gui.add_folder("Recording"):
            self.name_box = gui.add_text("file name", "session")
            self.record_button = gui.add_button("Record", color="red")
            self.stop_button = gui.add_button("Stop recording")
            self.view = gui.add_markdown("recording: off")
        for button, action in (
            (self.record_button, lambda cid: self.record(self.name_box.value, cid)),
            (self.stop_button, self.stop),
        ):
            self._on(button, action)

    def _on(self, button, action) -> None:
        async def on_click(event) -> None:
            try:
                action(event.client_id)
            except SessionRefusal as exc:
                client = self.server.get_clients().get(event.client_id)
                if client is not None:
                    client.add_notification("Refused", str(exc), color="red")

        button.on_click(on_click)

    def _check(self, client_id) -> None:
        why = self._steer_refusal(client_id)
        if why is not None:
            raise SessionRefusal(why)

    def record(self, name: str, client_id: int | None) -> Command:
        """Ask the loop owner to record into ``record_dir/<name>.mcap`` (a new file)."""
        self._check(client_id)
        path = self.record_dir / recording_file_name(name)
        if path.exists():
            raise SessionRefusal(f"{path.name} exists: choose another name")
        try:
            self.record_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SessionRefusal(f"cannot create {self.record_dir}: {exc}") from None
        command = Command.make(RECORD_START, client=client_name(client_id), path=str(path))
        self._submit(command)
        return command

    def stop(self, client_id: int | None) -> Command:
        self._check(client_id)
        command = Command.make(RECORD_STOP, client=client_name(client_id))
        self._submit(command)
        return command

    def show(self, snap: Snapshot) -> None:
        text = recording_text(snap.recording)
        if self.view.content != text:
            self.view.content = text
