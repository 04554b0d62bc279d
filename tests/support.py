"""Helpers shared by the tests that start a real `robocal serve` subprocess."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable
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
