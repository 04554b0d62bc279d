"""The real server, used the way a tracker script uses it: `robocal serve` in a subprocess on
127.0.0.1 and a free port, HTTP only (httpx), the database a file in a temporary directory.

* round trip: robot (UR5 built-in, tool z = 31 mm), campaign, the shipped UR5 tracker CSV as
  a multipart upload, a T-10 run, the job polled to completion — and the run's validation
  numbers equal what the library computes on the same file, split and scheme;
* crash: SIGKILL of the whole server (its solver process included) in the middle of a solve;
  after a restart on the same data directory the job is recovered from its stale heartbeat,
  re-run, and stored once; no measurement, run or job is lost or duplicated;
* `serve --workers 0` with a separate `robocal worker`; writes guarded by the API token;
  the default bind address is loopback.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.pool import NullPool

from robocal.identify import identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints
from robocal.report import validation_stats
from robocal.schemes import run_scheme
from tests.backend.conftest import current_database
from tests.support import Proc, robocal_command, wait_healthy
from tests.support import free_port as _free_port

UR5_CSV = bundled_dataset_path("ur5_grid_1000")
TOOL = {"x": 0.0, "y": 0.0, "z": 31.0, "rx": 0.0, "ry": 0.0, "rz": 0.0}
STAT_KEYS = ("mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z")
TERMINAL = ("succeeded", "failed", "cancelled")


# --- running the server ---------------------------------------------------------------------

def _env(data_dir: Path, **extra: str) -> dict[str, str]:
    """The test servers' environment: no demo (its runs would occupy the solver), and a short
    stale limit so that recovery after a kill takes seconds (a solver still spawning is covered
    by the dispatcher until its first beat, so the limit need not exceed the spawn time)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOCAL_")}
    env.update(ROBOCAL_DATA_DIR=str(data_dir), ROBOCAL_SEED_DEMO="false", ROBOCAL_HEARTBEAT_SECONDS="0.25",
               ROBOCAL_STALE_AFTER_SECONDS="5", OPENBLAS_NUM_THREADS="1")
    env.update(current_database().env_for(data_dir))   # the test's PostgreSQL database, on that param
    env.update(extra)
    return env


class Server(Proc):
    def __init__(self, data_dir: Path, log: Path, *, args: tuple[str, ...] = (), port: int | None = None,
                 **env: str) -> None:
        self.port = port or _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        super().__init__(["serve", "--port", str(self.port), "--data-dir", str(data_dir), *args],
                         _env(data_dir, **env), log)

    def wait_healthy(self, timeout: float = 60.0) -> None:
        wait_healthy(self.url, self.popen, self.output, timeout)


@contextmanager
def running_server(data_dir: Path, log: Path, **kw) -> Iterator[Server]:
    server = Server(data_dir, log, **kw)
    try:
        server.wait_healthy()
        yield server
    finally:
        server.terminate()


def _check(r: httpx.Response, status: int) -> dict:
    assert r.status_code == status, (f"{r.request.method} {r.request.url}: expected {status}, "
                                     f"got {r.status_code}: {r.text}")
    return r.json()


def _wait_for_job(client: httpx.Client, job_id: int, timeout: float) -> tuple[dict, list[dict]]:
    """Poll the job until it is finished; returns the last JobRead and what was seen."""
    seen: list[dict] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = _check(client.get(f"/api/jobs/{job_id}"), 200)
        seen.append(job)
        if job["status"] in TERMINAL:
            return job, seen
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} not finished after {timeout} s: {seen[-1] if seen else None}")


def _create_ur5_campaign(client: httpx.Client, name: str, headers: dict | None = None) -> tuple[int, int]:
    robot = _check(client.post("/api/robots", json={"builtin": "ur5", "name": "UR5 cell 3", "tool": TOOL},
                               headers=headers), 201)
    tool_z = next(p for p in robot["parameters"] if p["name"] == "tool.z")
    assert tool_z["unit"] == "mm" and tool_z["value"] == pytest.approx(31.0, abs=1e-12)
    campaign = _check(client.post("/api/campaigns", json={"name": name, "robot_id": robot["id"],
                                                          "instrument": "laser_tracker",
                                                          "frame_notes": "tracker on the cell floor"},
                                  headers=headers), 201)
    assert campaign["status"] == "open" and campaign["n_poses"] == 0
    return robot["id"], campaign["id"]


def _upload(client: httpx.Client, campaign_id: int, path: Path, headers: dict | None = None) -> dict:
    with open(path, "rb") as fh:
        return _check(client.post(f"/api/campaigns/{campaign_id}/measurements", headers=headers,
                                  files={"file": (path.name, fh, "text/csv")}), 201)


def _query(data_dir: Path, sql: str, **params: object) -> list[tuple]:
    """Rows of `sql` on the database of a server on `data_dir` (its SQLite file, or the test's
    PostgreSQL database), read behind the server's back."""
    engine = create_engine(current_database().url_for(data_dir), poolclass=NullPool)
    try:
        with engine.connect() as conn:
            return [tuple(row) for row in conn.execute(text(sql), params)]
    finally:
        engine.dispose()


def _db_counts(data_dir: Path) -> dict[str, int]:
    return {t: _query(data_dir, f"SELECT count(*) FROM {t}")[0][0]
            for t in ("robots", "campaigns", "measurements", "jobs", "runs")}


def _listening_addresses(port: int) -> list[str]:
    """Local addresses of the TCP sockets listening on `port` (from /proc/net/tcp{,6})."""
    found = []
    for name, width in (("/proc/net/tcp", 8), ("/proc/net/tcp6", 32)):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, _, hexport = local.partition(":")
            if state == "0A" and int(hexport, 16) == port:  # 0A = LISTEN
                if width == 8:
                    found.append(socket.inet_ntop(socket.AF_INET, bytes.fromhex(addr)[::-1]))
                else:
                    raw = b"".join(bytes.fromhex(addr[i:i + 8])[::-1] for i in range(0, 32, 8))
                    found.append(socket.inet_ntop(socket.AF_INET6, raw))
    return found


# --- the tests ------------------------------------------------------------------------------

def test_flags_override_the_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from robocal_workbench.backend.cli import settings_from_args

    for k in list(os.environ):
        if k.startswith("ROBOCAL_"):
            monkeypatch.delenv(k)
    none = argparse.Namespace(host=None, port=None, data_dir=None, workers=None)
    s = settings_from_args(none)
    assert (s.host, s.port, s.workers, s.data_dir) == ("127.0.0.1", 8000, 1, Path("robocal-data"))
    monkeypatch.setenv("ROBOCAL_PORT", "9001")
    monkeypatch.setenv("ROBOCAL_WORKERS", "3")
    monkeypatch.setenv("ROBOCAL_DATA_DIR", str(tmp_path / "env"))
    s = settings_from_args(none)
    assert (s.port, s.workers, s.data_dir) == (9001, 3, tmp_path / "env")
    s = settings_from_args(argparse.Namespace(host="::1", port=9002, data_dir=str(tmp_path / "flag"), workers=0))
    assert (s.host, s.port, s.workers, s.data_dir) == ("::1", 9002, 0, tmp_path / "flag")


def test_serve_and_worker_are_robocal_subcommands() -> None:
    out = subprocess.run(robocal_command() + ["--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "serve" in out.stdout and "worker" in out.stdout, out.stdout + out.stderr
    out = subprocess.run(robocal_command() + ["serve", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--data-dir" in out.stdout and "--workers" in out.stdout
    out = subprocess.run(robocal_command() + ["worker", "--processes", "0"], capture_output=True, text=True,
                         timeout=60, env=_env(Path("/nonexistent-robocal-test")))
    assert out.returncode == 2 and "--processes must be >= 1" in out.stderr


def test_robocal_finds_commands_through_entry_points(monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The library's hook: each `robocal.commands` entry point registers a subparser with
    `func`; one that fails to load is reported and the others keep working."""
    import robocal.cli as cli

    class FakeEntryPoint:
        def __init__(self, name: str, target) -> None:
            self.name, self.value, self._target = name, f"fake:{name}", target

        def load(self):
            if isinstance(self._target, Exception):
                raise self._target
            return self._target

    def register_hello(sub) -> None:
        sub.add_parser("hello").set_defaults(func=lambda args: 7)

    fakes = [FakeEntryPoint("hello", register_hello), FakeEntryPoint("broken", ImportError("no module named x"))]
    monkeypatch.setattr(cli, "entry_points", lambda group: fakes if group == cli.PLUGIN_GROUP else [])
    assert cli.main(["hello"]) == 7
    assert "command plugin 'broken' (fake:broken) not loaded: no module named x" in capsys.readouterr().err


def test_tracker_script_round_trip_matches_the_library(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    with running_server(data_dir, tmp_path / "server.log") as server:
        # started without --host: loopback only
        assert _listening_addresses(server.port) == ["127.0.0.1"]
        with httpx.Client(base_url=server.url, timeout=30) as client:
            assert "ur5" in client.get("/api/robots/builtin").json()
            robot_id, campaign_id = _create_ur5_campaign(client, "UR5 grid 1000")
            up = _upload(client, campaign_id, UR5_CSV)
            assert up["added"] == 1000 and up["campaign"]["n_poses"] == 1000
            started = _check(client.post("/api/runs", json={
                "robot_id": robot_id, "campaign_id": campaign_id, "split": {"fraction": 0.8, "seed": 0},
                "scheme": "t10", "options": {"loss": "linear"}}), 202)
            run_id, job_id = started["run"]["id"], started["job"]["id"]
            assert started["run"]["result"] is None
            job, seen = _wait_for_job(client, job_id, timeout=180)
            assert job["status"] == "succeeded", job
            assert job["progress"] == 1.0 and job["attempts"] == 1
            assert all(0.0 <= j["progress"] <= 1.0 for j in seen)
            run = _check(client.get(f"/api/runs/{run_id}"), 200)
            listed = _check(client.get("/api/runs", params={"campaign_id": campaign_id}), 200)
    assert run["status"] == "succeeded" and run["scheme"] == "t10"
    assert [r["id"] for r in listed["items"]] == [run_id]

    # the same computation, by the library, on the same file
    nominal = load_robot("ur5").with_frames(tool={"x": 0.0, "y": 0.0, "z": 31.0})
    ident, valid = load_dataset(UR5_CSV).split(0.8, 0)
    model, result = run_scheme(nominal, ident, "t10")
    # "registered" against a separate frames-only identification on the same poses
    frames_only = identify(nominal, ident, parameters="frames").robot
    expected = {part: validation_stats(robot, valid).as_dict()
                for part, robot in (("before", nominal), ("after", model), ("registered", frames_only))}
    v = run["result"]["validation"]
    assert v["n_poses"] == valid.n_poses == 200
    assert v["pose_ids"] == [str(i) for i in valid.ids]
    # The service parses the same CSV, stores q in rad and positions in mm as JSON doubles
    # (exact round trip) and the robot as a robot file in mm/deg (deg <-> rad may move the last
    # bit); both then run the same deterministic code. 1e-6 mm is far above that float noise
    # and five orders of magnitude below the 0.1 mm the calibration reaches.
    for part in ("before", "registered", "after"):
        for key in STAT_KEYS:
            assert v[part][key] == pytest.approx(expected[part][key], abs=1e-6), (part, key)
    # and it is a calibration: millimetres before, a tenth of a millimetre after
    assert v["before"]["rms"] > 2.0 and v["after"]["rms"] < 0.25 * v["registered"]["rms"]
    identified = {p["name"]: p for p in run["result"]["parameters"]}
    for name in result.selected:   # mm, and deg for angles
        i = nominal.index(name)
        want = np.degrees(model.params[i]) if nominal.is_angle()[i] else model.params[i]
        assert identified[name]["unit"] == ("deg" if nominal.is_angle()[i] else "mm")
        tol = 1e-7 * (np.degrees(1.0) if nominal.is_angle()[i] else 1.0)   # 1e-7 mm / 1e-7 rad, as before
        assert identified[name]["identified"] == pytest.approx(float(want), abs=tol), name
    assert run["result"]["fit"]["rms_mm"] == pytest.approx(result.rms_mm, abs=1e-6)


def _synthetic_tracker_csv(path: Path, n: int, seed: int = 0) -> None:
    """A UR5 laser-tracker grid file (the shared 'tracker-grid' layout) of n poses measured
    on a perturbed UR5 (0.5 mm / 0.5 mrad errors) with 0.02 mm tracker noise."""
    rng = np.random.default_rng(seed)
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    q = sample_joints(nominal, n, rng)
    measured = measure(perturb(nominal, (0.5, 0.5e-3), rng), q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    p_nominal = forward_kinematics(nominal, q)[:, :3, 3]
    table = np.column_stack([np.arange(n), p_nominal, measured.position - p_nominal, np.degrees(q)])
    header = "step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif," + ",".join(f"joint_{k + 1}" for k in range(6))
    np.savetxt(path, table, delimiter=",", header=header, comments="",
               fmt=["%d"] + ["%.6f"] * 6 + ["%.9f"] * 6)


def test_sigkill_during_a_solve_is_recovered_after_restart(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    n_poses = 40_000  # a full MDH identification of 32k poses: several seconds of solve
    big = tmp_path / "ur5_grid_40k.csv"
    t0 = time.monotonic()
    _synthetic_tracker_csv(big, n_poses)
    print(f"csv written {time.monotonic() - t0:.1f} s")
    first = Server(data_dir, tmp_path / "first.log")
    try:
        first.wait_healthy()
        with httpx.Client(base_url=first.url, timeout=120) as client:
            robot_id, campaign_id = _create_ur5_campaign(client, "UR5 40k")
            assert _upload(client, campaign_id, big)["added"] == n_poses
            print(f"uploaded {time.monotonic() - t0:.1f} s")
            started = _check(client.post("/api/runs", json={
                "robot_id": robot_id, "campaign_id": campaign_id, "split": {"fraction": 0.8, "seed": 1},
                "scheme": "full"}), 202)
            run_id, job_id = started["run"]["id"], started["job"]["id"]
            deadline = time.monotonic() + 60
            job = started["job"]
            while job["status"] == "queued" and time.monotonic() < deadline:
                time.sleep(0.05)
                job = _check(client.get(f"/api/jobs/{job_id}"), 200)
            assert job["status"] == "running", job
            print(f"running {time.monotonic() - t0:.1f} s")
            time.sleep(1.0)  # well inside the solve
            assert _check(client.get(f"/api/jobs/{job_id}"), 200)["status"] == "running"
        first.kill_group()  # SIGKILL: no shutdown code runs, in the server or the solver process
    except BaseException:
        first.kill_group()
        raise
    assert first.popen.returncode == -signal.SIGKILL and not first.group_alive()

    before = _db_counts(data_dir)
    assert before == {"robots": 1, "campaigns": 1, "measurements": n_poses, "jobs": 1, "runs": 1}
    # killed mid-job: nobody handed it back
    assert _query(data_dir, "SELECT status, attempts FROM jobs WHERE id = :j", j=job_id) == [("running", 1)]
    assert _query(data_dir, "SELECT result FROM runs WHERE id = :r", r=run_id) == [(None,)]

    print(f"killed {time.monotonic() - t0:.1f} s")
    with running_server(data_dir, tmp_path / "second.log") as second:
        print(f"restarted {time.monotonic() - t0:.1f} s")
        with httpx.Client(base_url=second.url, timeout=60) as client:
            job, _ = _wait_for_job(client, job_id, timeout=240)
            print(f"recovered and finished {time.monotonic() - t0:.1f} s")
            assert job["status"] == "succeeded", (job, second.output()[-3000:])
            assert job["attempts"] == 2, job  # the killed attempt, and the re-run after recovery
            run = _check(client.get(f"/api/runs/{run_id}"), 200)
            campaign = _check(client.get(f"/api/campaigns/{campaign_id}"), 200)
            runs = _check(client.get("/api/runs"), 200)
    assert run["status"] == "succeeded" and run["result"] is not None
    assert run["result"]["validation"]["n_poses"] == n_poses - round(0.8 * n_poses)
    # the full model fits down to the tracker noise: RMS of the 3D error = 0.02 mm * sqrt(3);
    # over 96k residual components its relative sampling error is ~0.3 %
    assert run["result"]["fit"]["rms_mm"] == pytest.approx(0.02 * np.sqrt(3.0), rel=0.02)
    assert campaign["n_poses"] == n_poses and runs["count"] == 1

    assert _db_counts(data_dir) == before  # nothing lost, nothing duplicated
    assert _query(data_dir, "SELECT count(*) FROM runs WHERE result IS NOT NULL") == [(1,)]
    assert _query(data_dir, "SELECT count(DISTINCT pose_id) FROM measurements") == [(n_poses,)]
    assert _query(data_dir, "SELECT status, attempts FROM jobs") == [("succeeded", 2)]


def test_serve_without_workers_and_a_separate_worker_process(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    with (running_server(data_dir, tmp_path / "server.log", args=("--workers", "0")) as server,
          httpx.Client(base_url=server.url, timeout=30) as client):
        robot_id, campaign_id = _create_ur5_campaign(client, "UR5 grid")
        _upload(client, campaign_id, UR5_CSV)
        started = _check(client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": campaign_id,
                                                        "scheme": "d10"}), 202)
        job_id = started["job"]["id"]
        time.sleep(1.5)
        assert _check(client.get(f"/api/jobs/{job_id}"), 200)["status"] == "queued"  # no solver yet
        worker = Proc(["worker", "--processes", "1"], _env(data_dir), tmp_path / "worker.log")
        try:
            job, _ = _wait_for_job(client, job_id, timeout=120)
            assert job["status"] == "succeeded", (job, worker.output()[-3000:])
            run = _check(client.get(f"/api/runs/{started['run']['id']}"), 200)
            assert run["result"]["validation"]["after"]["rms"] < 0.5 * run["result"]["validation"]["before"]["rms"]
            code = worker.terminate(timeout=30)
        finally:
            if worker.alive():
                worker.kill_group()
    assert code == 0, worker.output()[-3000:]
    assert "SIGTERM received" in worker.output() and "Traceback" not in worker.output()


def test_writes_need_the_token_over_http(tmp_path: Path) -> None:
    with (running_server(tmp_path / "data", tmp_path / "server.log", args=("--workers", "0"),
                         ROBOCAL_API_TOKEN="tr4cker-s3cret") as server,
          httpx.Client(base_url=server.url, timeout=30) as client):
        body = {"builtin": "ur5", "tool": TOOL}
        assert client.post("/api/robots", json=body).status_code == 401
        assert client.post("/api/robots", json=body, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get("/api/robots").json()["count"] == 0  # refused writes stored nothing
        auth = {"Authorization": "Bearer tr4cker-s3cret"}
        _, campaign_id = _create_ur5_campaign(client, "with token", headers=auth)
        with open(UR5_CSV, "rb") as fh:
            r = client.post(f"/api/campaigns/{campaign_id}/measurements",
                            files={"file": (UR5_CSV.name, fh, "text/csv")})
        assert r.status_code == 401
        assert _upload(client, campaign_id, UR5_CSV, headers=auth)["added"] == 1000
        assert client.get(f"/api/campaigns/{campaign_id}").json()["n_poses"] == 1000  # reads need no token
