"""``--robot sim|udp --lower --listen`` on the experiments: checked before anything runs
(exit code 2 with the reason), passed to the docking run, refused where the experiment cannot
run over the link."""

import socket

import pytest

from app.cli import main
from app.experiments import docking, response
from app.link.robot_options import RobotOptions


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["docking", "--robot", "udp"], "--robot udp needs --lower HOST:PORT and --listen"),
        (["docking", "--lower", "127.0.0.1:5000"], "apply only with --robot udp"),
        (["docking", "--robot", "udp", "--lower", "127.0.0.1:0", "--listen", "127.0.0.1:5"],
         "port must be in 1..65535"),
        (["docking", "--robot", "udp", "--lower", "10.0.0.2:5000", "--listen", "127.0.0.1:5001"],
         "not loopback"),
        (["docking", "--robot", "udp", "--lower", "127.0.0.1:5000", "--listen", "127.0.0.1:5000"],
         "different addresses"),
        (["response", "--robot", "udp", "--lower", "127.0.0.1:5000", "--listen",
          "127.0.0.1:5001"], "the response experiment injects test wrenches"),
        (["adaptation", "--robot", "udp", "--lower", "127.0.0.1:5000", "--listen",
          "127.0.0.1:5001"], "payload"),
        (["admittance-step", "--robot", "udp"], "--robot does not apply"),
    ],
)  # fmt: skip
def test_bad_robot_options_exit_2_before_anything_runs(
    argv, message, tmp_path, capsys, monkeypatch
):
    ran = []
    monkeypatch.setattr(docking, "run", lambda *a, **k: ran.append(k))
    monkeypatch.setattr(response, "run", lambda *a, **k: ran.append(k))
    with pytest.raises(SystemExit) as exc:
        main(["experiment", *argv, "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert ran == [] and not (tmp_path / "out").exists()


def test_docking_gets_the_robot_it_is_given(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(docking, "run", lambda *a, **k: calls.append(k) or {})
    assert main(["experiment", "docking", "--out", str(tmp_path)]) == 0
    assert calls[-1]["robot"] == RobotOptions()  # --robot sim, the default
    argv = ["--robot", "udp", "--lower", "127.0.0.1:47001", "--listen", "localhost:47002"]
    assert main(["experiment", "docking", "--out", str(tmp_path), *argv]) == 0
    assert calls[-1]["robot"] == RobotOptions("udp", ("127.0.0.1", 47001), ("127.0.0.1", 47002))


def test_a_docking_run_with_no_lower_computer_answering_is_refused_with_the_reason(
    tmp_path, capsys
):
    argv = ["--robot", "udp", "--lower", f"127.0.0.1:{_free_port()}",
            "--listen", f"127.0.0.1:{_free_port()}"]  # fmt: skip
    assert main(["experiment", "docking", "--out", str(tmp_path), *argv]) == 2
    assert "no State from the lower computer" in capsys.readouterr().err
