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


@pytest.mark.parametrize(
    ("flags", "expected"),
    [([], "ProcessRuntime"), (["--isolate"], "ProcessRuntime"), (["--in-process"], "Runtime")],
)
def test_console_runs_the_loop_in_its_own_process_unless_in_process(flags, expected):
    from app.cli import runtime_class

    parser, _ = build_parser()
    assert runtime_class(parser.parse_args(["console", *flags])).__name__ == expected


def test_default_console_starts_the_loop_in_a_child_process():
    """`stewart-dock console` as the README starts it: a separate loop process appears."""
    import os
    import signal
    import subprocess
    import sys
    import tempfile
    import time
    from pathlib import Path

    err = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "console", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300.0  # a cold start compiles every kernel (~65 s idle)
        line = ""
        while "stewart-dock console: http" not in line:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                err.seek(0)
                pytest.fail(f"the console exited before serving: {err.read()[-2000:]}")
            assert time.monotonic() < deadline, "the console did not start"
        children = [
            int(pid)
            for task in Path(f"/proc/{proc.pid}/task").iterdir()
            for pid in (task / "children").read_text().split()
        ]
        cmdlines = [Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ") for c in children]
        assert any(b"multiprocessing" in c and b"spawn" in c for c in cmdlines), cmdlines
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
