"""lower-sim in a subprocess (the real command line), the impairment proxy in another, and the
upper computer's loop over the link in the test's own thread: the pieces of the link's
acceptance tests. Both link ends run at SCHED_FIFO where the OS allows it (app/link/realtime.py:
at normal priority this shared machine stalls a thread past the 15 ms watchdog every few
tenths of a second)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import zlib
from pathlib import Path

from app.link.protocol import decode_command
from app.link.remote_lower import RemoteLower

RT = 10  # SCHED_FIFO priority of both ends
ROOT = Path(__file__).resolve().parents[3]
# a short docking run that reaches contact and docks (the full one is 23 s of sim time): 0.2 s
# still, 1 s approach, 8 s insertion (the full run's takes 15 s), 0.3 s held; docked at ~7.5 s,
# peak contact ~61 N. Not shorter: the link's transport delay (the command answering State k
# drives period k from the substep after its arrival; a late one from the next boundary, one
# period late) destabilises a faster insertion's force loop: with a 4 s insertion the
# embedded run docks at 61 N, the same run one period late collides rigidly at ~250 N
# (docs/lower_sim.md, "Latency"; stewart-dock bench link_latency_docking)
SHORT_DOCKING = (("wait", 0.2), ("approach_time", 1.0), ("insert_time", 8.0), ("tail", 0.3))
SHORT_DOCKING_S = 9.5
MISALIGNMENT = "2,-1,0.3,0,0.2"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env():
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Child:
    """A stewart-dock subcommand in its own process; ``ready`` the line it prints when up."""

    def __init__(self, argv, ready: str, timeout: float = 180.0, prefix=()):
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "app.cli", *argv],
            cwd=ROOT,
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + timeout
        self.first = ""
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line and self.proc.poll() is not None:
                raise RuntimeError(f"{argv[0]} ended: {self.proc.stderr.read()}")
            if ready in line:
                self.first = line
                return
        self.proc.kill()
        raise RuntimeError(f"{argv[0]} did not start within {timeout} s")

    def stop(self, timeout: float = 20.0) -> str:
        """SIGTERM, and the rest of its stdout (its summary line)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        self.returncode = self.proc.returncode
        self.stderr = err
        return out

    def pause(self) -> None:
        self.proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        self.proc.send_signal(signal.SIGCONT)


class LowerSimChild(Child):
    """``stewart-dock lower-sim`` on ``port``, accepting only ``peer_port``."""

    def __init__(
        self, port, peer_port, audit: Path | None = None, scenario="docking", apply_at="arrival"
    ):
        argv = [
            "lower-sim", "--listen", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{peer_port}",
            "--scenario", scenario, f"--misalignment={MISALIGNMENT}", "--rt-priority", str(RT),
            "--apply-at", apply_at,
        ]  # fmt: skip
        if audit is not None:
            argv += ["--audit", str(audit)]
        self.audit = audit
        super().__init__(argv, "lower-sim: listening on")

    def finish(self) -> dict:
        """Stop it; its summary's counts and, with an audit, the applied commands."""
        out = self.stop()
        line = next(x for x in out.splitlines() if x.startswith("lower-sim: session"))
        counts = {k: int(v) for v, k in re.findall(r"(\d+) (periods|applied|missed)", line)}
        for key in ("received", "accepted", "applied", "missed", "late", "timeouts", "holds"):
            counts[key] = int(re.search(rf"{key} (\d+)", line).group(1))
        counts["peer_restarts"] = int(re.search(r"peer restarts (\d+)", line).group(1))
        dropped = re.search(r"dropped (\d+) \(([^)]*)\)", line)
        counts["dropped"] = {
            r: int(n) for r, n in re.findall(r"(\w+) (\d+)", dropped.group(2)) if r != "none"
        }
        counts["peak_contact_n"] = float(re.search(r"peak contact force ([\d.]+) N", line)[1])
        counts["phase"] = re.search(r"phase (\w+)", line)[1]
        counts["state"] = re.search(r"final state (\w+)", line)[1]
        counts["line"] = line
        if self.audit is not None:
            counts["applied_log"] = [
                json.loads(x) for x in self.audit.read_text().splitlines() if x.strip()
            ]
        return counts


class ProxyChild(Child):
    """``stewart-dock link-proxy``: the upper sends to ``upper_side``, States go to ``upper``."""

    def __init__(self, upper_side, lower_side, lower, upper, seed=0, **impairment):
        argv = [
            "link-proxy", "--upper-side", f"127.0.0.1:{upper_side}",
            "--lower-side", f"127.0.0.1:{lower_side}", "--lower", f"127.0.0.1:{lower}",
            "--upper", f"127.0.0.1:{upper}", "--seed", str(seed),
        ]  # fmt: skip
        for key, value in impairment.items():
            argv += [f"--{key.replace('_', '-')}", str(value)]
        # under SCHED_FIFO as both ends (the proxy has no option of its own for it)
        chrt = ("chrt", "-f", str(RT)) if shutil.which("chrt") else ()
        super().__init__(argv, "link-proxy: upper side", timeout=60.0, prefix=chrt)


def recording(remote: RemoteLower) -> dict:
    """Record every Command the upper sends: {(session, sequence): CRC-32 of its bytes
    before its CRC field} (that of a whole valid datagram is the constant 0x2144DF1C)."""
    sent = {}
    transport = remote.link.transport
    send = transport.send

    def recording_send(data, to=None):
        cmd = decode_command(data)
        sent[(cmd.session, cmd.sequence)] = zlib.crc32(data[:-4])
        return send(data, to)

    transport.send = recording_send
    return sent


def audit_violations(applied_log, sent) -> list[str]:
    """Every applied command must answer the newest State, come in order, and be bit for bit
    one the upper sent."""
    out, last = [], {}
    for session, sequence, echo, newest, crc, *_when in applied_log:
        if echo != newest:
            out.append(f"seq {sequence} echoes {echo}, newest was {newest}")
        if sequence <= last.get(session, 0):
            out.append(f"seq {sequence} applied again or out of order")
        last[session] = sequence
        if sent.get((session, sequence)) != crc:
            out.append(f"seq {sequence} is not what the upper sent")
    return out
