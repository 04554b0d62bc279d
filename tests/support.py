"""Helpers shared by the tests that start a real `robocal serve` subprocess."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import suppress
from pathlib import Path

import httpx


def robocal_command() -> list[str]:
    """The `robocal` console script of this interpreter's environment (or `-m robocal.cli`)."""
    exe = Path(sys.executable).parent / "robocal"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "robocal.cli"]


def free_port() -> int:
    """A loopback port free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(url: str, popen: subprocess.Popen[bytes] | subprocess.Popen[str], output: Callable[[], str],
                 timeout: float) -> None:
    """Poll `{url}/api/health` until it answers ok; fail with the server's log when the
    process exits first or the time runs out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if popen.poll() is not None:
            raise AssertionError(f"robocal serve exited with {popen.returncode}:\n{output()[-4000:]}")
        try:
            if httpx.get(f"{url}/api/health", timeout=2).json() == {"status": "ok"}:
                return
        except (httpx.HTTPError, ValueError):
            pass
        time.sleep(0.2)
    raise AssertionError(f"no /api/health answer from {url} in {timeout} s:\n{output()[-4000:]}")


class Proc:
    """A `robocal …` subprocess in its own process group, its output in a log file."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        with open(log, "ab") as out:   # the process writes to its own copy of the descriptor
            self.popen = subprocess.Popen(robocal_command() + args, env=env, cwd=log.parent, stdout=out,
                                          stderr=subprocess.STDOUT, start_new_session=True)
        self.pgid = self.popen.pid  # start_new_session: the group id is the leader's pid

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def group_alive(self) -> bool:
        try:
            os.killpg(self.pgid, 0)
        except ProcessLookupError:
            return False
        return True

    def terminate(self, timeout: float = 30.0) -> int:
        """SIGTERM to the main process (as `docker stop` or systemd do), then wait."""
        if self.alive():
            self.popen.send_signal(signal.SIGTERM)
        try:
            return self.popen.wait(timeout)
        finally:
            self.kill_group()

    def kill_group(self) -> None:
        """SIGKILL every process of the group (server and solver processes) and reap the leader."""
        with suppress(ProcessLookupError):
            os.killpg(self.pgid, signal.SIGKILL)
        self.popen.wait(30)
        deadline = time.monotonic() + 10
        while self.group_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
