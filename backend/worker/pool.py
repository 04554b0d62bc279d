"""Worker pool: a dispatcher thread claims jobs and runs each in a solver process.

Solves are CPU-bound and must never run in a request or the event loop, so each job body
runs in a `ProcessPoolExecutor` (spawn) process, under the lease its claim gave the attempt
(`queue`): its heartbeats, progress, result and final status are written only while the job
row still holds that lease.

Who heartbeats: the solver process, from a thread every `heartbeat_seconds` and with each
progress report; its beats record its pid in the job row (`solver_pid`). Until the first —
a cold spawn takes seconds — the dispatcher beats for the job, for `start_grace_seconds` at
most; from then on the solver alone keeps its job alive, so a stopped (SIGSTOP) or wedged
solver, whose threads all stop, goes stale.

The dispatcher watches the jobs it holds, every `heartbeat_seconds`:
* stale (no beat for `stale_after_seconds`): the pool's processes are killed (SIGKILL, which
  also ends a stopped process) and the pool rebuilt; the job is recovered as a lost attempt
  (re-queued, failed after `max_attempts`);
* running longer than `job_timeout_seconds` since its solver started it (the start itself is
  bounded by `start_grace_seconds`): the job is failed with an error that says so (not
  retried), the pool killed and rebuilt;
* no longer this attempt's (recovered as stale, here or by another worker): the zombie is
  killed likewise;
* its solver died (killed, out of memory: `BrokenProcessPool`): the pool is rebuilt and its
  jobs recovered as lost attempts.
A `ProcessPoolExecutor` breaks as a whole when one of its processes dies, so the other jobs of
a pool killed for one job go back to the queue without counting an attempt. Stale jobs of any
worker are recovered every few seconds. A child whose parent dies (SIGKILL of the server)
exits instead of lingering as an orphan; its job is recovered after restart.

Pickup is pushed: an enqueue in this process (a request of the `robocal serve` the pool runs
in) wakes the dispatcher once its transaction commits, and so does a finished attempt (a free
solver process); on PostgreSQL every process on the database hears of it (`pg_channel`: a
`robocal worker` on another machine claims at once) — the poll of the queue remains for
notices lost (0.1 s; 1 s where the database notifies).
The solvers' progress and final writes reach this process's listeners (the event streams of
`GET /api/jobs/{id}/events`) as datagrams through a `notify.Relay`.

Priority: solver processes run `solver_niceness` (10) steps below the server's CPU priority
(`nice`, every thread of the process), so that on a small machine a long solve leaves the
API process, its requests and its dispatcher the CPU they need.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import socket
import threading
import time
import traceback
import uuid
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from robocal.identify import Cancelled

from ..core.config import Settings
from ..core.db import make_engine, make_session_factory, utcnow
from ..models import JobRow, JobStatus
from . import notify, pg_channel, queue
from .tasks import JobContext, resolve

log = logging.getLogger("robocal.worker")

_child_factory: sessionmaker[Session] | None = None


def lower_priority(steps: int) -> int:
    """Lower this process's CPU priority by `steps` nice levels (capped at 19), in every
    thread: on Linux a nice value belongs to a thread, and those started before this call
    (BLAS threads started at import) would keep the old one. Returns the new nice value."""
    if steps < 0:
        raise ValueError(f"expected a number of nice steps >= 0 (lower priority only), got {steps}")
    if not hasattr(os, "setpriority"):  # no nice values on this platform (Windows)
        return 0
    target = min(os.getpriority(os.PRIO_PROCESS, 0) + steps, 19)
    tasks = Path("/proc/self/task")
    threads = [int(p.name) for p in tasks.iterdir()] if tasks.is_dir() else [0]
    for tid in threads:
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.setpriority(os.PRIO_PROCESS, tid, target)
    return target


def _init_child(database_url: str, parent_pid: int, relay_address: str | None = None, niceness: int = 0) -> None:
    """Solver process start-up: a lower CPU priority, own engine, notices to the dispatcher's
    process; exit if the parent goes away."""
    global _child_factory
    # Ctrl+C reaches the whole process group: the server shuts the pool down; the solver
    # must not die first in the middle of a write
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    lower_priority(niceness)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    _child_factory = make_session_factory(make_engine(database_url))
    notify.forward_to(relay_address)

    def watch_parent() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch_parent, daemon=True).start()


def run_job(job_id: int, kind: str, payload: dict[str, Any], lease: str, heartbeat_seconds: float) -> str:
    """Execute one claimed attempt in this (child) process; returns its final status
    ("lost" when the job was no longer this attempt's and nothing was written)."""
    factory = _child_factory
    assert factory is not None, "solver process not initialised"
    state = {"stop": False, "last": 0.0}
    lock = threading.Lock()
    done = threading.Event()

    # Every beat records this process's pid in the job row: once it is there the dispatcher stops
    # heartbeating for the job (this process alone keeps it alive, and its timeout runs), and its
    # log and the row name the process that runs the job. The row rather than a message to the
    # dispatcher (a multiprocessing queue, a Manager): the pid is written by the same lease-guarded
    # statement as the beat, so it can never belong to another attempt, and there is no extra
    # channel that a killed solver could leave locked or half-written. (The dispatcher then kills
    # the whole pool, not this pid alone: a ProcessPoolExecutor breaks when any process dies.)
    pid = os.getpid()

    def beat(progress: float | None = None, message: str | None = None) -> None:
        try:
            stop = queue.heartbeat(factory, job_id, lease=lease, progress=progress, message=message, solver_pid=pid)
        except Exception:  # a busy database: the next beat tries again
            log.warning("job %s: heartbeat not written", job_id, exc_info=True)
            return
        state["stop"] = stop or state["stop"]  # a cancel, or the job is no longer this attempt's

    def beat_until_done() -> None:
        # heartbeat only: progress is written by report() alone, so it never goes backwards
        while not done.wait(heartbeat_seconds):
            beat()

    def report(fraction: float, message: str) -> bool:
        now = time.monotonic()
        with lock:
            if now - state["last"] > 0.2:  # progress rows at most 5 per second
                state["last"] = now
                beat(progress=fraction, message=message)
        return bool(state["stop"])

    def final(status: JobStatus, **kw: str) -> str:
        written = queue.finish(factory, job_id, status, lease=lease, **kw)
        return status.value if written else "lost"

    beat()  # at once: the dispatcher covers a cold start only until it sees this
    # ...and it stands for the body's first report (a short solve's commit fewer: each syncs the disk)
    state["last"] = time.monotonic()
    thread = threading.Thread(target=beat_until_done, daemon=True)
    thread.start()
    try:
        task = resolve(kind)
        ctx = JobContext(job_id=job_id, kind=kind, payload=payload, session_factory=factory, report=report,
                         lease=lease)
        task(ctx)
    except Cancelled as exc:  # from a progress report or from inside a solve
        return final(JobStatus.CANCELLED, message=str(exc) or "cancelled")
    except DBAPIError as exc:
        if not exc.connection_invalidated:
            return final(JobStatus.FAILED, message="failed", error=_detail(exc))
        # the database went away under the attempt (a restart, a network cut): no fault of the
        # job's — count the attempt as lost, as a dead solver's; should the database not answer
        # yet, the job goes stale and is recovered all the same. Its result was not committed.
        log.warning("job %s: the database connection was lost: %s", job_id, exc)
        with contextlib.suppress(Exception):
            queue.recover(factory, job_id, lease=lease, why=f"its database connection was lost ({exc.orig!r})")
        return "lost"
    except Exception as exc:  # noqa: BLE001 — any failure of a job body is the job's failure
        return final(JobStatus.FAILED, message="failed", error=_detail(exc))
    finally:
        done.set()
        thread.join(timeout=5)
    return JobStatus.SUCCEEDED.value if ctx.completed else final(JobStatus.SUCCEEDED, message="done")


def _detail(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


@dataclass
class _Held:
    """A job this dispatcher claimed and handed to its pool."""

    job: queue.ClaimedJob
    future: Future[str]
    claimed_at: float  # time.monotonic()
    started_at: float | None = None  # time.monotonic() when the solver's first beat was seen


class WorkerPool:
    """Claims jobs from the database and runs them in `settings.workers` processes."""

    # how long the dispatcher heartbeats for a claimed job whose solver process has not yet
    # started it: a cold spawn (interpreter, imports) takes 1-3 s, far more on a loaded machine;
    # past this an idle process that never picks the job up (stopped, wedged) lets it go stale
    start_grace_seconds: float = 60.0

    # nice levels the solver processes run below the dispatcher's process (see the module docstring)
    solver_niceness: int = 10

    # the dispatcher's poll of the queue, for jobs this process is not told about (enqueued by
    # another process on the same database)
    poll_seconds: float = 0.1
    # ...and where the database tells every process (PostgreSQL's NOTIFY: `pg_channel`), the poll
    # is only the fallback for a lost notice: N idle workers then claim N times a second, not 10 N
    notified_poll_seconds: float = 1.0

    def __init__(self, settings: Settings, factory: sessionmaker[Session], *, processes: int | None = None) -> None:
        self.settings = settings
        self.factory = factory
        self.processes = processes if processes is not None else settings.workers
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._executor: ProcessPoolExecutor | None = None
        self._held: dict[int, _Held] = {}
        self._wake = threading.Event()  # set: the dispatcher looks at the queue now
        self._relay: notify.Relay | None = None
        self._unsubscribe: Callable[[], None] | None = None
        self._last_round_trip = time.monotonic()  # the dispatcher's last pass that reached the database
        self._poll = self.poll_seconds
        self._unlisten: Callable[[], None] | None = None

    def start(self) -> None:
        if self.processes <= 0:
            return
        self._relay = notify.Relay()
        self._unsubscribe = notify.subscribe(self._on_notice)
        url = self.settings.resolved_database_url()
        self._unlisten = pg_channel.listen(url)
        if pg_channel.listening(url):
            self._poll = max(self.poll_seconds, self.notified_poll_seconds)
        self._executor = self._new_executor()
        queue.recover_stale(self.factory, self.settings.stale_after_seconds)
        self._thread = threading.Thread(target=self._loop, name="robocal-dispatcher", daemon=True)
        self._thread.start()

    def _on_notice(self, job_id: int, claimable: bool) -> None:
        if claimable:  # a job was queued in this process (or handed back): claim it now
            self._wake.set()

    def _new_executor(self) -> ProcessPoolExecutor:
        relay = self._relay.address if self._relay is not None else None
        return ProcessPoolExecutor(
            max_workers=self.processes, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_child,
            initargs=(self.settings.resolved_database_url(), os.getpid(), relay, self.solver_niceness))

    def _kill_processes(self, *, wait: bool = False) -> None:
        """SIGKILL every solver process of the pool and drop the pool: SIGKILL ends a stopped
        process too, where SIGTERM would wait for a SIGCONT (and the executor's shutdown with it).
        `wait`: until the executor's own thread has wound down (it cannot hang: every process is
        dead) — at exit, so that it does not race the interpreter's shutdown of the executor."""
        assert self._executor is not None
        for proc in list((getattr(self._executor, "_processes", None) or {}).values()):
            with contextlib.suppress(OSError, ValueError):  # already gone
                proc.kill()
        self._executor.shutdown(wait=wait, cancel_futures=True)

    def _restart(self, reason: str, *, settled: tuple[int, ...] = ()) -> None:
        """Kill the pool and start a new one; the jobs it held, except those `settled` by the
        caller, go back to the queue without counting an attempt."""
        log.error("restarting the solver pool: %s", reason)
        self._kill_processes()
        self._executor = self._new_executor()
        held, self._held = self._held, {}
        for job_id, h in held.items():
            if job_id not in settled:
                queue.requeue(self.factory, job_id, lease=h.job.lease,
                              message=f"re-queued: its solver pool was restarted ({reason})")

    def _submit(self, job: queue.ClaimedJob) -> None:
        """Run a claimed job; a broken pool (a solver killed by the OS) is rebuilt and the
        job handed back to the queue rather than left to go stale."""
        assert self._executor is not None
        try:
            future = self._executor.submit(run_job, job.id, job.kind, job.payload, job.lease,
                                           self.settings.heartbeat_seconds)
        except BrokenProcessPool:
            queue.requeue(self.factory, job.id, lease=job.lease)
            self._restart("solver processes died")
            return
        self._held[job.id] = _Held(job, future, time.monotonic())
        future.add_done_callback(lambda _: self._attempt_ended(job.id))

    def _attempt_ended(self, job_id: int) -> None:
        """A solver process is free (its attempt returned, failed or its pool broke): the
        dispatcher reaps it and claims the next job now; the job's row changed (listeners
        may have heard it from the solver already — one notice more costs one read)."""
        self._wake.set()
        notify.announce(job_id)

    def _reap(self) -> None:
        """Forget finished attempts; a solver that died under its job (killed, out of memory)
        broke the whole pool: rebuild it, and count every attempt it held as lost — the pool
        cannot tell which process died first, and a job that kills its solver every time must
        end failed rather than loop."""
        done = [h for h in self._held.values() if h.future.done()]
        errors = {h.job.id: None if h.future.cancelled() else h.future.exception() for h in done}
        broken = [h for h in done if isinstance(errors[h.job.id], BrokenProcessPool)]
        for h in done:
            if errors[h.job.id] is not None and h not in broken:
                log.error("job %s: solver error %r", h.job.id, errors[h.job.id])
            del self._held[h.job.id]
        if broken:
            lost = broken + list(self._held.values())
            self._restart("a solver process died", settled=tuple(self._held))
            for h in lost:
                queue.recover(self.factory, h.job.id, lease=h.job.lease, why="its solver process died")

    def _watch(self) -> None:
        """Heartbeat for jobs whose solver has not started yet; kill the pool for a job that is
        stale, past its timeout, or no longer this attempt's (see the module docstring)."""
        if not self._held:
            return
        with self.factory() as session:
            rows = {r.id: r for r in session.execute(
                select(JobRow.id, JobRow.status, JobRow.lease, JobRow.heartbeat_at, JobRow.solver_pid)
                .where(JobRow.id.in_(list(self._held))))}
        now, stale_after = time.monotonic(), self.settings.stale_after_seconds
        for job_id, h in list(self._held.items()):
            r = rows.get(job_id)
            if h.future.done():
                continue
            if r is None or r.lease != h.job.lease:
                # recovered (stale) while its solver still runs here: kill that zombie
                self._restart(f"job {job_id} was recovered from this attempt, whose solver still ran",
                              settled=(job_id,))
                return
            if r.status is not JobStatus.RUNNING:
                continue  # its solver wrote the final status; the future completes next
            if r.solver_pid is not None and h.started_at is None:
                h.started_at = now  # seen within one watch interval of the solver's first beat
            timeout = self.settings.job_timeout_seconds
            if h.started_at is not None and now - h.started_at > timeout:
                if queue.finish(self.factory, job_id, JobStatus.FAILED, lease=h.job.lease, message="timed out",
                                error=f"timed out: still running {timeout:g} s after its solver process started "
                                      f"it, the job timeout (ROBOCAL_JOB_TIMEOUT_SECONDS); that process was killed"):
                    self._restart(f"job {job_id} timed out after {timeout:g} s", settled=(job_id,))
                    return
                continue
            if r.solver_pid is None and now - h.claimed_at < self.start_grace_seconds:
                queue.heartbeat(self.factory, job_id, lease=h.job.lease)  # a cold spawn: cover it
                continue
            beat = queue.as_aware(r.heartbeat_at)
            if beat is None or (utcnow() - beat).total_seconds() > stale_after:
                why = (f"its solver process (pid {r.solver_pid}) sent no heartbeat for {stale_after:g} s "
                       f"(stopped or stuck) and was killed" if r.solver_pid is not None else
                       f"no solver process started it within {self.start_grace_seconds:g} s")
                # kill first: should the recovery write fail, the job still goes stale and is recovered
                self._restart(f"job {job_id}: {why}", settled=(job_id,))
                queue.recover(self.factory, job_id, lease=h.job.lease, why=why)
                return

    def _loop(self) -> None:
        last_recovery = last_watch = time.monotonic()
        while not self._stop.is_set():
            self._wake.clear()  # a notice from here on makes the wait below return at once
            try:
                self._reap()
                if time.monotonic() - last_watch > self.settings.heartbeat_seconds:
                    last_watch = time.monotonic()
                    self._watch()
                if len(self._held) < self.processes:
                    job = queue.claim(self.factory, self.worker_id)
                    self._last_round_trip = time.monotonic()
                    if job is not None:
                        self._submit(job)
                        continue
                if time.monotonic() - last_recovery > max(1.0, self.settings.stale_after_seconds / 3):
                    last_recovery = time.monotonic()
                    recovered = queue.recover_stale(self.factory, self.settings.stale_after_seconds)
                    if recovered:
                        log.warning("recovered stale jobs %s", recovered)
                self._last_round_trip = time.monotonic()
            except Exception:  # keep dispatching: the database may be busy, or gone for a while (a
                # restart, a network cut): the engine's pre-ping reconnects once it answers again;
                # meanwhile the solvers' writes fail and their jobs go stale — none is written twice
                log.exception("dispatcher error")
            # holding jobs, the watch keeps its heartbeat cadence (the cover of a cold start, the
            # stale and timeout checks); idle, the poll's
            self._wake.wait(min(self._poll, self.settings.heartbeat_seconds) if self._held else self._poll)

    def dispatching(self) -> bool:
        """Whether the dispatcher thread runs (it ends only with `stop`)."""
        return self._thread is not None and self._thread.is_alive()

    def healthy(self, within_seconds: float) -> bool:
        """The dispatcher runs and reached the database in its last `within_seconds`."""
        return self.dispatching() and time.monotonic() - self._last_round_trip < within_seconds

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._unsubscribe is not None:
            self._unsubscribe()
        if self._unlisten is not None:
            self._unlisten()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
        if self._executor is not None:
            # solver processes hold no state worth waiting for: stop them, hand their jobs back
            self._kill_processes(wait=True)
            queue.requeue_own(self.factory, self.worker_id)
        if self._relay is not None:
            self._relay.close()
