"""``stewart-dock console --robot udp``: its options are checked before anything is served."""

import pytest

from app.cli import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "udp"], "--robot udp needs --lower HOST:PORT and --listen"),
        (["--listen", "127.0.0.1:5001"], "apply only with --robot udp"),
        (["--robot", "udp", "--lower", "127.0.0.1:5000", "--listen", "127.0.0.1:5001",
          "--speed", "2"], "--speed does not apply with --robot udp"),
    ],
)  # fmt: skip
def test_bad_robot_options_exit_2_before_the_console_serves(argv, message, capsys, monkeypatch):
    import app.console

    served = []
    monkeypatch.setattr(app.console, "run_console", lambda *a, **k: served.append(a))
    assert main(["console", "--port", "0", *argv]) == 2
    assert message in capsys.readouterr().err and served == []


def test_a_bad_address_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["console", "--robot", "udp", "--lower", "127.0.0.1:99999"])
    assert exc.value.code == 2 and "port must be an integer in 0..65535" in capsys.readouterr().err
