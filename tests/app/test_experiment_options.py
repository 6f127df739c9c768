"""``stewart-dock experiment NAME``: each experiment takes its own options and refuses others."""

from __future__ import annotations

import re

import pytest

from app.cli import build_parser, main
from app.experiments import adaptation, admittance_step, docking, response, tables, tracking
from app.experiments.commands import EXPERIMENTS

# every experiment that runs the loop: app/sessions' options and the lower computer's
SESSION = {"--preset", "--record", "--robot", "--lower", "--listen", "--allow-remote"}
OWN = {
    "admittance-step": {
        "--out", "--preset", "--axis", "--wrench", "--order", "--damping", "--duration",
        "--alpha-form",
    },
    "response": {"--out", "--seed", "--damping", "--alpha-form", *SESSION},
    "tracking": {"--out", "--controller", "--seed", *SESSION},
    "docking": {"--out", "--compliance", "--misalignment", "--controller", "--seed", *SESSION},
    "table2": {"--out", "--seed", "--repetitions", "--damping", "--alpha-form", *SESSION},
    "table3": {"--out", "--seed", "--repetitions", *SESSION},
    "adaptation": {"--out", "--seed", *SESSION},
}  # fmt: skip
# a value each option accepts, to try it where it does not belong
VALUES = {
    "--axis": "z", "--wrench": "20", "--order": "integer", "--damping": "fixed",
    "--duration": "4", "--alpha-form": "normalised", "--seed": "3", "--controller": "arsmc",
    "--compliance": "off", "--misalignment": "1,1,0,0,0", "--repetitions": "2",
    "--record": "x.mcap", "--robot": "sim",
}  # fmt: skip


def _help(name: str, capsys) -> set[str]:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", name, "--help"])
    assert exc.value.code == 0
    return set(re.findall(r"(--[a-z][a-z-]*)", capsys.readouterr().out)) - {"--help"}


def test_every_experiment_is_listed():
    assert {e.name for e in EXPERIMENTS} == set(OWN)


@pytest.mark.parametrize("name", sorted(OWN))
def test_help_lists_only_the_experiments_own_options(name, capsys):
    assert _help(name, capsys) == OWN[name]


@pytest.mark.parametrize(
    ("name", "option"),
    [(name, opt) for name in sorted(OWN) for opt in sorted(VALUES) if opt not in OWN[name]],
)
def test_an_option_that_does_not_apply_is_refused_and_nothing_runs(
    name, option, tmp_path, capsys, monkeypatch
):
    ran = []
    for module, fn in (
        (admittance_step, "run"), (response, "run"), (tracking, "run"), (docking, "run"),
        (tables, "table2"), (tables, "table3"), (adaptation, "run"),
    ):  # fmt: skip
        monkeypatch.setattr(module, fn, lambda *a, **k: ran.append((a, k)))
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        main(["experiment", name, "--out", str(out), option, VALUES[option]])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{option} does not apply to the {name} experiment" in err
    assert "--out" in err.split("its options:")[1]  # and it says what does apply
    assert ran == [] and not out.exists()


def test_an_unknown_option_in_equals_form_is_named(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "table3", "--out", "x", "--controller=inverse-dynamics"])
    assert exc.value.code == 2
    assert "--controller does not apply to the table3 experiment" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "target", "expected"),
    [
        (
            ["table2", "--seed", "3", "--repetitions", "2", "--damping", "fixed",
             "--alpha-form", "normalised"],
            (tables, "table2"),
            {"seeds": (3, 4), "damping": "fixed", "alpha_form": "normalised"},
        ),
        (["table3", "--repetitions", "3"], (tables, "table3"), {"seeds": (0, 1, 2)}),
        (
            ["response", "--alpha-form", "normalised", "--damping", "fixed", "--seed", "2"],
            (response, "run"),
            {"seed": 2, "damping": "fixed", "alpha_form": "normalised"},
        ),
        (
            ["tracking", "--controller", "inverse-dynamics", "--seed", "1"],
            (tracking, "run"),
            {"controller": "inverse-dynamics", "seed": 1},
        ),
        (
            ["docking", "--compliance", "off", "--misalignment", "3,3,0.5,0.5,0.5"],
            (docking, "run"),
            {"compliance": "off", "misalignment": "3,3,0.5,0.5,0.5", "motion": "arsmc"},
        ),
        (
            ["admittance-step", "--axis", "rz", "--wrench", "2", "--alpha-form", "normalised"],
            (admittance_step, "run"),
            {"axis": "rz", "wrench": 2.0, "alpha_form": "normalised", "order": "fractional"},
        ),
    ],
)  # fmt: skip
def test_each_experiment_gets_its_options(argv, target, expected, tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(*target, lambda *a, **k: calls.append(k) or {})
    assert main(["experiment", *argv, "--out", str(tmp_path)]) == 0
    assert len(calls) == 1
    assert {k: calls[0][k] for k in expected} == expected


def test_bad_values_of_own_options_are_refused_by_the_parser():
    parser, _ = build_parser()
    for argv in (
        ["experiment", "table2", "--out", "x", "--alpha-form", "sideways"],
        ["experiment", "docking", "--out", "x", "--compliance", "maybe"],
        ["experiment", "table3", "--out", "x", "--repetitions", "many"],
    ):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2
