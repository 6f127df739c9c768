"""``stewart-dock lower-sim`` on the command line: bad arguments exit 2 with a clear message
before anything is built; SIGTERM ends it cleanly with its one-line summary."""

import sys
from pathlib import Path

import pytest

from app.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parent))
from lowersim_harness import LowerSimChild, free_port


def _exit_code(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--listen", "127.0.0.1:0", "--peer", "127.0.0.1:5000"], "port must be in 1..65535"),
        (["--listen", "127.0.0.1:5001", "--peer", "127.0.0.1"], "HOST:PORT"),
        (["--listen", "10.1.2.3:5001", "--peer", "127.0.0.1:5000"], "not loopback"),
        (["--listen", "127.0.0.1:5001", "--peer", "127.0.0.1:5000", "--scenario", "x"], "x"),
        (["--listen", "127.0.0.1:5001", "--peer", "127.0.0.1:5000", "--rt-priority", "200"], "200"),
        (["--listen", "127.0.0.1:5001"], "--peer"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(argv, message, capsys):
    assert _exit_code(["lower-sim", *argv]) == 2  # by argparse, or by the config's check
    assert message in capsys.readouterr().err


def test_a_bad_misalignment_exits_2_before_serving(capsys):
    port = free_port()
    code = main(["lower-sim", "--listen", f"127.0.0.1:{port}", "--peer", "127.0.0.1:5000",
                 "--misalignment=9,0,0,0,0"])  # fmt: skip
    assert code == 2 and "lateral misalignment" in capsys.readouterr().err


@pytest.mark.slow
def test_sigterm_ends_it_with_a_one_line_summary():
    child = LowerSimChild(free_port(), free_port(), scenario="hold")
    out = child.stop()
    assert child.returncode == 0, child.stderr
    lines = [x for x in out.splitlines() if x.startswith("lower-sim: session")]
    assert len(lines) == 1 and "applied 0" in lines[0] and "final state INIT" in lines[0]
