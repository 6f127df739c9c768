"""The command line: refusals that must happen before anything starts."""

import pytest

from app.cli import TOKEN_ENV, build_parser, main


def test_console_beyond_loopback_without_a_token_refuses_to_start(monkeypatch, capsys):
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    assert main(["console", "--host", "0.0.0.0", "--port", "0"]) == 2
    assert "without an access token" in capsys.readouterr().err


def test_unknown_benchmark_is_refused_with_the_list(capsys):
    assert main(["bench", "no-such-bench"]) == 2
    err = capsys.readouterr().err
    assert "plant" in err and "fault_suite" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["experiment", "docking"],  # --out is required
        ["experiment", "warp", "--out", "x"],
        ["console", "--scenario", "orbit"],
        ["experiment", "tracking", "--out", "x", "--controller", "pid"],
    ],
)
def test_bad_arguments_are_refused_by_the_parser(argv):
    parser, _ = build_parser()
    with pytest.raises(SystemExit):
        parser.parse_args(argv)
