"""Benchmark: distributed solver workers (`robocal worker`) sharing one PostgreSQL queue.

Every phase gets a fresh database (on a throw-away PostgreSQL started here by
`tests.pg_server`, or on the server of `--database-url`), filled in-process through the API
(FastAPI TestClient, no solver): a UR5 (`POST /api/robots {"builtin": "ur5"}`), a simulated
`--poses`-pose tracker campaign (default 200) and a 40-pose validation campaign, then
`--runs` (default 200) queued runs of scheme "frames" — light solves, a fraction of a second
each. The API app is shut down before the workers start; the workers are `robocal worker
--processes 1` subprocesses, each in its own process group and data directory, its log in a
file, stale limit `--stale` (3 s) and heartbeat `--heartbeat` (0.5 s) in both phases.

  (a) the queue drained by 1 worker, then (fresh database) by 4 (`--workers 1,4`): wall time
      from the start of the first worker process until the last job's `finished_at` (the
      workers' start-up — interpreter, migration check, solver spawn — included); the
      database's own span, first `started_at` to last `finished_at`; throughput runs/s of
      both; the speed-up of the largest count over the first. Exactly once: jobs with
      `attempts != 1`, runs without a result, jobs not `succeeded` (all must be 0); and the
      jobs each worker did (fairness: min / max).
  (b) the same runs on 4 workers; once a quarter of the jobs (`--kill-at 0.25`) succeeded,
      one worker holding a running job is SIGKILLed with its process group (worker and its
      solver process, no goodbye). Another worker takes the job over once its heartbeat is
      older than the stale limit. Checked: every job succeeded, one result per run and the
      row counts of robots/campaigns/measurements/runs/jobs unchanged, the number of jobs
      with `attempts == 2` (the taken-over ones: at most one, the victim ran one job at a
      time) and none more; the time from the kill to the takeover claim; wall time against
      the 4-worker row of (a).

On a 2-core machine 4 workers (4 solver processes, 4 dispatchers, PostgreSQL and this
process) cannot be 4x faster than 1: the numbers are what was measured, with the machine's
load average printed before and after (other work on the machine shows there).

Prints the machine (cores, load average, Python), the PostgreSQL version, one block per
phase and a final table; `--json` prints the raw figures instead. Every worker is stopped
(SIGTERM, then SIGKILL of its group) and the throw-away server removed at the end.

    python benchmarks/bench_workers.py [--runs 200] [--workers 1,4] [--poses 200]
                                       [--stale 3] [--heartbeat 0.5] [--kill-at 0.25]
                                       [--database-url postgresql+psycopg://…] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from contextlib import ExitStack, suppress
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # tests.pg_server, tests.backend.test_runs_api (its helpers)
warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")

from fastapi.testclient import TestClient  # noqa: E402
from sqlalchemy import func, select, text  # noqa: E402
from sqlalchemy.engine import make_url  # noqa: E402

from robocal.io.robot_file import robot_from_dict  # noqa: E402
from robocal_workbench.backend.core.config import Settings  # noqa: E402
from robocal_workbench.backend.core.db import make_engine, make_session_factory, migrate  # noqa: E402
from robocal_workbench.backend.main import create_app  # noqa: E402
from robocal_workbench.backend.models import (  # noqa: E402
    CampaignRow,
    JobRow,
    JobStatus,
    MeasurementRow,
    RobotRow,
    RunRow,
)
from tests.backend.test_runs_api import add_campaign, simulated  # noqa: E402
from tests.support import Proc  # noqa: E402

TERMINAL = (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)
APP_NAME = "robocal-bench-worker"  # the workers' connections, as pg_stat_activity names them


# --- databases: one fresh database per phase --------------------------------------------------
class ThrowAwayServer:
    """A PostgreSQL cluster in a temporary directory (tests.pg_server), removed at the end."""

    def __init__(self) -> None:
        from tests.pg_server import start_server

        self.server = start_server()

    def new(self) -> str:
        return self.server.url(self.server.new_database("bench"))

    def close(self) -> None:
        self.server.stop()


class ExternalServer:
    """The server of `--database-url`: each phase on a new database created there (the role
    needs CREATEDB), migrated, and dropped at the end."""

    def __init__(self, url: str) -> None:
        self.url = make_url(url)
        self.created: list[str] = []

    def _execute(self, sql: str) -> None:
        import psycopg

        conninfo = self.url.set(drivername="postgresql").render_as_string(hide_password=False)
        with psycopg.connect(conninfo, autocommit=True) as conn:
            conn.execute(sql)  # type: ignore[arg-type]  # our own literal statements

    def new(self) -> str:
        name = f"{self.url.database}_bench_{os.getpid()}_{len(self.created) + 1}"
        self._execute(f'CREATE DATABASE "{name}"')
        self.created.append(name)
        url = self.url.set(database=name).render_as_string(hide_password=False)
        migrate(url)
        return url

    def close(self) -> None:
        for name in self.created:
            with suppress(Exception):
                self._execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


# --- worker processes (tests/support.py's Proc) -------------------------------------------
def _env(data_dir: Path, url: str, stale: float, heartbeat: float) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOCAL_")}
    sep = "&" if "?" in url else "?"
    env.update(ROBOCAL_DATA_DIR=str(data_dir), ROBOCAL_DATABASE_URL=f"{url}{sep}application_name={APP_NAME}",
               ROBOCAL_SEED_DEMO="false", ROBOCAL_HEARTBEAT_SECONDS=f"{heartbeat:g}",
               ROBOCAL_STALE_AFTER_SECONDS=f"{stale:g}", OPENBLAS_NUM_THREADS="1")
    return env


class Worker(Proc):
    """`robocal worker --processes 1` in its own process group, its output in a log file."""

    def __init__(self, env: dict[str, str], log: Path) -> None:
        Path(env["ROBOCAL_DATA_DIR"]).mkdir(parents=True, exist_ok=True)
        super().__init__(["worker", "--processes", "1"], env, log)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def stop(self, timeout: float = 30.0) -> int | None:
        """SIGTERM (its running job goes back to the queue) and wait, then SIGKILL what is left of
        its group. Returns its exit code (None: it had to be killed)."""
        try:
            return self.terminate(timeout)
        except subprocess.TimeoutExpired:
            return None


def _worker_pid(worker_id: str | None) -> int | None:
    """The pid in a worker id `host:pid:nonce`."""
    return int(worker_id.split(":")[-2]) if worker_id else None


# --- one phase -----------------------------------------------------------------------------------
def _populate(url: str, root: Path, n_runs: int, n_poses: int) -> tuple[list[int], float]:
    """A UR5, its campaigns and `n_runs` queued frames runs, through the API in-process.
    Returns the run ids and the seconds it took."""
    t0 = time.perf_counter()
    settings = Settings(data_dir=root / "api", database_url=url, workers=0, seed_demo=False, viewer=False,
                        allowed_hosts=["testserver"])
    with TestClient(create_app(settings)) as client:
        factory = client.app.state.session_factory
        r = client.post("/api/robots", json={"builtin": "ur5"})
        assert r.status_code == 201, r.text
        robot_id = r.json()["id"]
        with factory() as s:
            nominal = robot_from_dict(s.get(RobotRow, robot_id).spec)
        ident, valid = simulated(nominal, n_poses, 40, seed=1)
        cid = add_campaign(factory, robot_id, ident)
        vid = add_campaign(factory, robot_id, valid, name="v")
        run_ids = []
        for _ in range(n_runs):
            r = client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": cid,
                                               "validation_campaign_id": vid, "scheme": "frames"})
            assert r.status_code == 202, r.text
            run_ids.append(r.json()["run"]["id"])
    return run_ids, time.perf_counter() - t0


def _counts(factory: Any) -> dict[str, int]:
    with factory() as s:
        return {t.__tablename__: s.scalar(select(func.count()).select_from(t))
                for t in (RobotRow, CampaignRow, MeasurementRow, RunRow, JobRow)}


def _wait(what: str, check: Callable[[], bool], workers: list[Worker], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if check():
            return
        time.sleep(0.2)
    logs = "\n".join(f"--- worker {i}\n{w.output()[-2000:]}" for i, w in enumerate(workers))
    raise RuntimeError(f"{what}: not within {timeout:g} s\n{logs}")


def phase(dbs: ThrowAwayServer | ExternalServer, root: Path, *, label: str, n_workers: int, n_runs: int,
          n_poses: int, stale: float, heartbeat: float, kill_at: float | None, timeout: float) -> dict:
    url = dbs.new()
    root.mkdir(parents=True)
    run_ids, populate_s = _populate(url, root, n_runs, n_poses)
    engine = make_engine(url)
    factory = make_session_factory(engine)
    before = _counts(factory)

    def n_done(statuses: tuple[JobStatus, ...] = TERMINAL) -> int:
        with factory() as s:
            return int(s.scalar(select(func.count()).select_from(JobRow).where(JobRow.status.in_(statuses))))

    out: dict[str, Any] = {"label": label, "workers": n_workers, "runs": n_runs, "populate_s": populate_s,
                           "load_average_at_start": os.getloadavg()}
    with ExitStack() as stack:
        stack.callback(engine.dispose)
        workers: list[Worker] = []
        t_start = datetime.now(UTC)
        for i in range(n_workers):
            w = Worker(_env(root / f"worker{i}", url, stale, heartbeat), root / f"worker{i}.log")
            stack.callback(w.kill_group)
            workers.append(w)
        victim: Worker | None = None
        if kill_at is not None:
            _wait(f"{kill_at:.0%} of the jobs done",
                  lambda: n_done((JobStatus.SUCCEEDED,)) >= math.ceil(kill_at * n_runs), workers, timeout)
            deadline = time.monotonic() + 30
            while victim is None and time.monotonic() < deadline:
                with factory() as s:
                    running = s.execute(select(JobRow.id, JobRow.worker_id).where(
                        JobRow.status == JobStatus.RUNNING).order_by(JobRow.id)).all()
                by_pid = {w.pid: w for w in workers}
                for job_id, worker_id in running:
                    if (pid := _worker_pid(worker_id)) in by_pid:
                        victim, victim_job = by_pid[pid], job_id
                        break
                else:
                    time.sleep(0.02)
            if victim is None:
                raise RuntimeError("no worker held a running job to kill")
            killed_at = datetime.now(UTC)
            done_at_kill = n_done((JobStatus.SUCCEEDED,))
            victim.kill_group()   # SIGKILL to the worker and its solver process
            out["kill"] = {"worker": workers.index(victim), "job_id": victim_job, "jobs_done_at_kill": done_at_kill,
                           "group_gone": not victim.group_alive(),
                           "seconds_after_start": (killed_at - t_start).total_seconds()}
        _wait(f"{n_runs} jobs done", lambda: n_done() == n_runs, workers, timeout)
        t_seen = datetime.now(UTC)

        with factory() as s:
            jobs = list(s.scalars(select(JobRow).order_by(JobRow.id)))
            with_result = s.scalar(select(func.count()).select_from(RunRow).where(RunRow.result.is_not(None)))
            result_ids = set(s.scalars(select(RunRow.id).where(RunRow.result.is_not(None))))
            pg_version = s.execute(text("SHOW server_version")).scalar()
        after = _counts(factory)
        exit_codes = ["SIGKILLed" if w is victim else w.stop() for w in workers]
        tracebacks = sum("Traceback" in w.output() for w in workers if w is not victim)

    first_start = min(j.started_at for j in jobs if j.started_at)
    last_finish = max(j.finished_at for j in jobs if j.finished_at)
    wall = (last_finish - t_start).total_seconds()
    span = (last_finish - first_start).total_seconds()
    per_worker = dict.fromkeys(range(n_workers), 0)
    index = {w.pid: i for i, w in enumerate(workers)}
    for j in jobs:
        pid = _worker_pid(j.worker_id)
        if pid in index:
            per_worker[index[pid]] += 1
    out.update(
        postgresql=pg_version, wall_s=wall, db_span_s=span, startup_s=(first_start - t_start).total_seconds(),
        seen_done_after_s=(t_seen - t_start).total_seconds(), runs_per_s_wall=n_runs / wall,
        runs_per_s_db=n_runs / span, attempts_not_1=sum(j.attempts != 1 for j in jobs),
        attempts_2=sum(j.attempts == 2 for j in jobs), attempts_over_2=sum(j.attempts > 2 for j in jobs),
        runs_without_result=len(set(run_ids) - result_ids), results_stored=with_result,
        not_succeeded=sum(j.status is not JobStatus.SUCCEEDED for j in jobs),
        rows_before=before, rows_after=after, rows_unchanged=before == after,
        per_worker=per_worker, fair_min=min(per_worker.values()), fair_max=max(per_worker.values()),
        exit_codes=exit_codes, workers_with_traceback=tracebacks, load_average_at_end=os.getloadavg())
    if kill_at is not None:
        job = next(j for j in jobs if j.id == out["kill"]["job_id"])
        out["kill"].update(
            job_attempts=job.attempts, job_status=job.status.value,
            taken_over_by=index.get(_worker_pid(job.worker_id)),   # type: ignore[arg-type]
            takeover_claim_after_kill_s=(job.started_at - killed_at).total_seconds() if job.started_at else None,
            attempts_2_jobs=[j.id for j in jobs if j.attempts == 2])
    return out


def machine() -> dict:
    return {"cores": os.cpu_count(), "load_average": os.getloadavg(), "python": platform.python_version(),
            "platform": platform.platform()}


def run(args: argparse.Namespace) -> dict:
    counts = [int(x) for x in args.workers.split(",")]
    out: dict[str, Any] = {"machine": machine(), "phases": []}
    with ExitStack() as stack:
        dbs: ThrowAwayServer | ExternalServer
        dbs = ExternalServer(args.database_url) if args.database_url else ThrowAwayServer()
        stack.callback(dbs.close)
        root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="robocal-bench-workers-")))
        common = dict(n_runs=args.runs, n_poses=args.poses, stale=args.stale, heartbeat=args.heartbeat,
                      timeout=args.timeout)
        for k, n in enumerate(counts):
            out["phases"].append(phase(dbs, root / f"a{k}", label=f"(a) {n} worker{'s' if n != 1 else ''}",
                                       n_workers=n, kill_at=None, **common))
            _progress(out["phases"][-1])
        out["phases"].append(phase(dbs, root / "b", label="(b) 4 workers, 1 killed", n_workers=4,
                                   kill_at=args.kill_at, **common))
        _progress(out["phases"][-1])
    out["stale_s"] = args.stale
    out["server"] = "external (--database-url)" if args.database_url else "throw-away (tests.pg_server)"
    out["load_average_at_end"] = os.getloadavg()
    return out


def _progress(p: dict) -> None:
    print(f"  done: {p['label']}: {p['wall_s']:.1f} s", file=sys.stderr, flush=True)


def _la(values: tuple[float, ...] | list[float]) -> str:
    return " / ".join(f"{x:.2f}" for x in values)


def _print(out: dict) -> None:
    m = out["machine"]
    phases = out["phases"]
    print(f"machine: {m['cores']} cores, load average (1/5/15 min) before {_la(m['load_average'])}, "
          f"after {_la(out['load_average_at_end'])}; Python {m['python']}, {m['platform']}")
    print(f"PostgreSQL {phases[0]['postgresql']}, {out['server']}; a fresh database per phase")
    first = phases[0]
    print(f"jobs: {first['runs']} runs of scheme 'frames' on a UR5, {first['rows_before']['measurements'] - 40}-pose "
          f"campaign + 40 validation poses; `robocal worker --processes 1` each")
    for p in phases:
        print(f"\n{p['label']}  (load average at start {_la(p['load_average_at_start'])}; "
              f"{p['runs']} runs queued through the API in {p['populate_s']:.1f} s)")
        print(f"    wall, first worker start -> last finished_at: {p['wall_s']:7.1f} s  "
              f"({p['runs_per_s_wall']:.2f} runs/s); start-up to first claim {p['startup_s']:.1f} s")
        print(f"    database, first started_at -> last finished_at: {p['db_span_s']:5.1f} s  "
              f"({p['runs_per_s_db']:.2f} runs/s)")
        print(f"    exactly once: attempts != 1: {p['attempts_not_1']}, runs without result: "
              f"{p['runs_without_result']}, jobs not succeeded: {p['not_succeeded']}; "
              f"results stored {p['results_stored']} for {p['runs']} runs")
        print(f"    rows before == after: {p['rows_unchanged']} {p['rows_after']}")
        print(f"    jobs per worker: {p['per_worker']} (min {p['fair_min']}, max {p['fair_max']}); "
              f"exit codes after SIGTERM {p['exit_codes']}, logs with a Traceback: {p['workers_with_traceback']}")
        if "kill" in p:
            k = p["kill"]
            print(f"    killed worker {k['worker']} (SIGKILL to its group, gone: {k['group_gone']}) "
                  f"{k['seconds_after_start']:.1f} s in, at {k['jobs_done_at_kill']} jobs done, holding job "
                  f"{k['job_id']}")
            print(f"    job {k['job_id']}: {k['job_status']}, attempts {k['job_attempts']}, taken over by worker "
                  f"{k['taken_over_by']}, claimed again {k['takeover_claim_after_kill_s']:.1f} s after the kill; "
                  f"jobs with attempts == 2: {p['attempts_2']} {k['attempts_2_jobs']}, attempts > 2: "
                  f"{p['attempts_over_2']}")

    base = phases[0]
    four = next((p for p in phases if p["workers"] == 4 and "kill" not in p), None)
    print(f"\n{'phase':<26}{'wall s':>8}{'runs/s':>8}{'db s':>7}{'runs/s':>8}{'speed-up':>9}"
          f"{'att!=1':>7}{'no res':>7}{'!succ':>6}{'att=2':>6}{'min/max':>9}")
    for p in phases:
        print(f"{p['label']:<26}{p['wall_s']:8.1f}{p['runs_per_s_wall']:8.2f}{p['db_span_s']:7.1f}"
              f"{p['runs_per_s_db']:8.2f}{base['wall_s'] / p['wall_s']:8.2f}x{p['attempts_not_1']:7d}"
              f"{p['runs_without_result']:7d}{p['not_succeeded']:6d}{p['attempts_2']:6d}"
              f"{p['fair_min']:>5}/{p['fair_max']:<3}")
    last = next(p for p in reversed(phases) if "kill" not in p)
    if last is not base:
        print(f"speed-up {last['workers']}/{base['workers']} workers: wall x{base['wall_s'] / last['wall_s']:.2f}, "
              f"database span x{base['db_span_s'] / last['db_span_s']:.2f} "
              f"(ideal x{last['workers'] / base['workers']:g}; {m['cores']} cores)")
    if four is not None:
        b = phases[-1]
        print(f"(b) vs (a) 4 workers: wall {b['wall_s']:.1f} s vs {four['wall_s']:.1f} s "
              f"({b['wall_s'] - four['wall_s']:+.1f} s, x{b['wall_s'] / four['wall_s']:.2f}); stale limit "
              f"{out['stale_s']:g} s")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=200, help="queued runs per phase")
    p.add_argument("--workers", default="1,4", help="worker counts of (a), comma-separated")
    p.add_argument("--poses", type=int, default=200, help="poses of the identification campaign")
    p.add_argument("--stale", type=float, default=3.0, help="the workers' stale limit, s")
    p.add_argument("--heartbeat", type=float, default=0.5, help="the workers' heartbeat, s")
    p.add_argument("--kill-at", type=float, default=0.25, help="(b): kill a worker after this fraction succeeded")
    p.add_argument("--timeout", type=float, default=900.0, help="give up on a phase after this long, s")
    p.add_argument("--database-url", default=None,
                   help="a PostgreSQL server to use instead of a throw-away one (a database per phase is "
                        "created there and dropped; the role needs CREATEDB)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    out = run(args)
    if args.json:
        print(json.dumps(out, indent=1, default=str))
    else:
        _print(out)


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        main()
