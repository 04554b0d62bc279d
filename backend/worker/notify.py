"""Notices that a job's row changed, within one process and from its solver processes.

A notice carries a job id and whether the job may now be claimable; it is a hint, never the
truth: whoever hears one re-reads the row. Losing one costs latency only — the dispatcher
still polls the queue and an event stream still re-reads its job every fraction of a second —
so a notice that cannot be delivered is dropped, never waited for.

* In a process: `announce(job_id)` calls every `subscribe`d listener at once (the dispatcher
  wakes to claim a queued job; an event stream wakes to send its job's new state).
  `announce_after_commit(session, job_id)` defers it until the session's transaction commits:
  a job enqueued in a request is claimable only then (a rollback drops the notice).
* From a solver process: `Relay` (in the dispatcher's process) binds a datagram socket
  (a Unix socket in a fresh private directory); `forward_to(address)`, called at the solver's
  start-up, makes the solver's own announcements datagrams to it, and the relay re-announces
  them in its process. A datagram is one whole notice or none — a solver killed mid-send
  leaves no half-written message and no lock behind, unlike a shared queue or pipe.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import socket
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

from sqlalchemy import event
from sqlalchemy.orm import Session

log = logging.getLogger("robocal.worker")

Listener = Callable[[int, bool], None]
"""Called with (job id, claimable): claimable when the job is queued (new or handed back)."""

_listeners: set[Listener] = set()
_lock = threading.Lock()

_PENDING = "robocal.job_notices"  # Session.info key: notices waiting for the commit


def subscribe(listener: Listener) -> Callable[[], None]:
    """Call `listener` for every notice of this process from now on; returns the unsubscribe.
    It runs in the announcing thread (a request, the dispatcher, the relay): it must not block."""
    with _lock:
        _listeners.add(listener)

    def unsubscribe() -> None:
        with _lock:
            _listeners.discard(listener)

    return unsubscribe


def announce(job_id: int, *, claimable: bool = False) -> None:
    """Tell this process's listeners that job `job_id` changed (its row is committed)."""
    with _lock:
        listeners = list(_listeners)
    for listener in listeners:
        try:
            listener(job_id, claimable)
        except Exception:  # a notice is a hint: a failing listener must not fail the write
            log.warning("job %s: a change listener failed", job_id, exc_info=True)


def announce_after_commit(session: Session, job_id: int, *, claimable: bool = False) -> None:
    """`announce(job_id)` once `session`'s transaction has committed; nothing if it rolls back."""
    pending: dict[int, bool] | None = session.info.get(_PENDING)
    if pending is None:
        pending = session.info[_PENDING] = {}
        event.listen(session, "after_commit", _flush_pending)
        event.listen(session, "after_rollback", _drop_pending)
    pending[job_id] = pending.get(job_id, False) or claimable


def _flush_pending(session: Session) -> None:
    pending: dict[int, bool] = session.info.get(_PENDING) or {}
    notices = list(pending.items())
    pending.clear()
    for job_id, claimable in notices:
        announce(job_id, claimable=claimable)


def _drop_pending(session: Session) -> None:
    pending: dict[int, bool] | None = session.info.get(_PENDING)
    if pending:
        pending.clear()


# --- from the solver processes --------------------------------------------------------------

def encode(job_id: int, claimable: bool) -> bytes:
    return f"{job_id} {int(claimable)}".encode("ascii")


def decode(data: bytes) -> tuple[int, bool] | None:
    try:
        job, flag = data.decode("ascii").split()
        return int(job), flag == "1"
    except (UnicodeDecodeError, ValueError):
        return None


class Relay:
    """A datagram socket that re-announces, in this process, the notices its solver
    processes send (`forward_to`). `address` is None where Unix sockets do not exist:
    then the solvers' changes are seen by polling alone."""

    def __init__(self) -> None:
        self.address: str | None = None
        self._dir: Path | None = None
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        if not hasattr(socket, "AF_UNIX"):
            return
        # a fresh directory only this user can enter: no other account can send notices
        self._dir = Path(tempfile.mkdtemp(prefix="robocal-jobs-"))
        path = self._dir / "notices"
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            sock.bind(str(path))
        except OSError:  # a path too long for a Unix socket (a very deep TMPDIR): poll only
            sock.close()
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None
            log.warning("no notice socket under %s: the dispatcher and event streams poll only", path.parent)
            return
        self._sock, self.address = sock, str(path)
        self._thread = threading.Thread(target=self._receive, name="robocal-job-notices", daemon=True)
        self._thread.start()

    def _receive(self) -> None:
        assert self._sock is not None
        while True:
            try:
                data = self._sock.recv(64)
            except OSError:  # closed
                return
            if self._closing.is_set():
                return
            notice = decode(data)
            if notice is not None:
                announce(notice[0], claimable=notice[1])

    def close(self) -> None:
        self._closing.set()
        if self._sock is not None and self.address is not None:
            # wake the receiving thread: a datagram it ignores, then the socket closed
            with contextlib.suppress(OSError), socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
                s.sendto(b"", self.address)
            if self._thread is not None:
                self._thread.join(timeout=2)
            self._sock.close()
            self._sock = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None


def forward_to(address: str | None) -> None:
    """In a solver process: send every notice of this process to the `Relay` at `address`
    as well (None: no relay, nothing to do). Sends never block; a full or gone socket
    drops the notice."""
    if address is None or not hasattr(socket, "AF_UNIX"):
        return
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.setblocking(False)
    pid = os.getpid()

    def send(job_id: int, claimable: bool) -> None:
        if os.getpid() != pid:  # a forked child of the solver has no business here
            return
        with contextlib.suppress(OSError):
            sock.sendto(encode(job_id, claimable), address)

    subscribe(send)
