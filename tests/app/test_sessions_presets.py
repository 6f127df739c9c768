"""Presets: TOML in the paper's units, checked by the console's ranges and the parameter
dataclasses, atomic writes, and loading into the loop through its commands."""

import os

import numpy as np
import pytest

from app.cli import main
from app.console.specs import params_view, same_value
from app.sessions import presets as P
from app.sessions.session import EXPERIMENT_KEEPS, apply_preset_at_start
from app.upper.loop import DockingLoop, LoopConfig
from app.upper.messages import Command
from app.upper.runtime import snapshot_of
from app.upper.tuning import GAIN_RAMP_TICKS


def _tuned() -> P.Preset:
    values = dict(P.paper_defaults().values)
    values.update(
        {
            "admittance.K_Pc": (4.0, 8.0, 4.0, 6.0, 6.0, 6.0),
            "admittance.beta": 1.35,
            "controllers.damping": "fixed",
            "arsmc.eta": 7.5,
            "filter.cutoff_hz": 15.0,
        }
    )
    return P.Preset("soft x/z", tuple(values.items()), note='say "hi"\nline 2', saved_by="me")


def test_a_preset_reads_back_exactly_from_its_file(tmp_path):
    preset = _tuned()
    path = P.save(tmp_path / "p.toml", preset)
    assert P.load(path) == preset
    assert [f.name for f in tmp_path.iterdir()] == ["p.toml"]  # no temporary left


def test_paper_defaults_are_what_a_fresh_loop_runs():
    # the docking scenario: the paper holds its docking axis Y stiff
    running = params_view(snapshot_of(DockingLoop(LoopConfig(scenario="docking"))))
    assert P.diff(running, P.paper_defaults()) == []


@pytest.mark.parametrize(
    ("edit", "names"),
    [
        (lambda t: t.replace("[filter]", "[filter]\nnotch_hz = 50.0"), ("filter.notch_hz",)),
        (lambda t: t.replace("eta = 7.5", 'eta = "5"'), ("arsmc.eta", "(0, 1000]")),
        (lambda t: t.replace("beta = 1.35", "beta = 2.0"), ("admittance.beta", "(1, 2)")),
        (
            lambda t: t.replace("K_Pc = [4.0, 8.0,", "K_Pc = [4.0, -1.0,"),
            ("admittance.K_Pc", "[0, 1000]"),
        ),
        (lambda t: t.replace("mask = [true,", "mask = [1,"), ("admittance.mask",)),
        (lambda t: t.replace("schema = 1", "schema = 2"), ("schema 2", "newer")),
        (lambda t: t[: t.index("K_Dc = [") + 12], ("TOML",)),  # cut inside an array
        (lambda t: t[: t.index("[filter]")], ("missing field", "filter.cutoff_hz")),
        (lambda t: t.replace("m_min = 1.0", "m_min = 20.0"), ("arsmc.m_min", "10")),
        (lambda t: t.replace('order = "fractional"', 'order = "half"'), ("fractional | integer",)),
    ],
)
def test_a_bad_file_is_refused_naming_the_field_and_changes_nothing(tmp_path, edit, names):
    good = P.save(tmp_path / "good.toml", _tuned())
    bad = tmp_path / "bad.toml"
    bad.write_text(edit(good.read_text()))
    with pytest.raises(P.PresetError) as info:
        P.load(bad)
    for name in names:
        assert name in str(info.value)
    assert main(["preset", "show", str(bad)]) == 2


def test_a_crash_mid_save_leaves_the_old_file_whole(tmp_path, monkeypatch):
    path = P.save(tmp_path / "p.toml", P.paper_defaults())
    before = path.read_bytes()

    def crash(src, dst):
        raise OSError("power cut")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        P.save(path, _tuned())
    assert path.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["p.toml"]


def test_diff_names_each_changed_field_with_old_and_new():
    running = dict(P.paper_defaults().values)
    changed = {k for k, _, _ in P.diff(running, _tuned())}
    assert changed == {
        "admittance.K_Pc",
        "admittance.beta",
        "controllers.damping",
        "arsmc.eta",
        "filter.cutoff_hz",
    }
    row = next(r for r in P.diff(running, _tuned()) if r[0] == "admittance.beta")
    assert row[1:] == (1.2, 1.35)


def test_loading_into_the_loop_goes_through_its_commands_and_ramps_in():
    loop = DockingLoop(LoopConfig(sensor_noise=False))
    preset = _tuned()
    running = params_view(snapshot_of(loop))
    loop.submit(Command.make("run"))
    for _ in range(60):  # past the 0.2 s tare at rest, when the law starts stepping
        loop.tick()
    for command in P.commands(preset, running, client="test"):
        loop.submit(command)
    k_p = []  # the X stiffness the law runs, tick by tick [N/mm]
    for _ in range(GAIN_RAMP_TICKS + 5):
        loop.tick()
        k_p.append(loop.admittance.params.K_Pc[0] / 1e3)
    steps = np.diff(k_p)
    # a ramp 8 -> 4 N/mm over GAIN_RAMP_TICKS ticks (app/upper/tuning.py), never a jump
    assert np.all(steps <= 1e-12)
    assert np.max(-steps) <= 4.0 / GAIN_RAMP_TICKS + 1e-9
    assert np.isclose(k_p[-1], 4.0)
    assert P.diff(params_view(snapshot_of(loop)), preset) == []


def test_a_headless_run_starts_on_the_preset_but_keeps_its_own_choices():
    loop = DockingLoop(LoopConfig(scenario="docking", damping="variable"))
    apply_preset_at_start(loop, _tuned())
    running = params_view(snapshot_of(loop))
    assert {k for k, _, _ in P.diff(running, _tuned())} == {"controllers.damping"}
    assert set(EXPERIMENT_KEEPS) >= {"controllers.damping"}
    law = loop.admittance.params.to_paper_units()  # the law runs it from t = 0, no ramp
    assert same_value(tuple(law["K_Pc"]), (4.0, 8.0, 4.0, 6.0, 6.0, 6.0))
    assert loop.admittance.pending is None


def test_an_experiment_refuses_a_bad_preset_before_it_runs(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = 1\nname = 'x'\n[admittance]\nbeta = 7\n")
    out = tmp_path / "out"
    assert main(["experiment", "docking", "--out", str(out), "--preset", str(bad)]) == 2
    assert "refused" in capsys.readouterr().err
    assert not out.exists()


def test_the_admittance_step_takes_the_preset_gains(tmp_path):
    import json

    text = P.dumps(P.paper_defaults()).replace("K_Pc = [8.0, 8.0, 8.0,", "K_Pc = [4.0, 4.0, 4.0,")
    (tmp_path / "soft.toml").write_text(text)
    argv = ["experiment", "admittance-step", "--out", str(tmp_path / "o"), "--duration", "0.1"]
    assert main([*argv, "--preset", str(tmp_path / "soft.toml")]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["final_value"] == pytest.approx(20.0 / 4.0e3)  # 20 N on 4 N/mm [m]
    with pytest.raises(SystemExit) as refused:  # it has no loop to record: not its option
        main([*argv, "--record", str(tmp_path / "x.mcap")])
    assert refused.value.code == 2
    assert not (tmp_path / "x.mcap").exists()
