"""Benchmark: the workbench service over HTTP, on loopback only.

  (a) upload — a synthetic 100k-row laser-tracker CSV (UR5 joints, the shared
      'tracker-grid' layout) posted as multipart to a real `robocal serve` on 127.0.0.1,
      end to end (request to stored rows), median over repeats, rows/s. Baseline measured in
      the same run: robocal parsing the same file in-process (`read_tracker_grid`), so the
      ratio is what HTTP + validation + the database add.
  (b) reads under load — GET latency p50/p99 with 20 concurrent clients (threads, one
      keep-alive connection each) on `/api/runs` and `/api/campaigns/{id}`, a bounded
      number of requests: once with the solver idle (baseline), once WHILE full
      identifications of the 100k-pose campaign run in the solver process. Only requests
      that finished while a solve was running count for the second row.

The clients of (b) are plain HTTP/1.1 over a socket each (`RawClient`: a GET line, the
response read by its Content-Length), about 0.1 ms of CPU per request here; an httpx client
costs about 2 ms per request, as much as the server, and its 20 threads contending for one
interpreter lock on a 2-core machine measured mostly themselves. `--client httpx` measures
with httpx clients as before. The client CPU per request is printed with the latencies, and
the machine (cores, load average at the start, Python, SQLite) with the results.

Every request goes to 127.0.0.1; request counts are bounded, the server is stopped at the end.

    python benchmarks/bench_service.py [--rows 100000] [--repeats 3] [--requests 2000]
                                       [--clients 20] [--client raw|httpx] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

from robocal.io.datasets import bundled_dataset_path, read_tracker_grid
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints

HOST = "127.0.0.1"  # loopback only


def write_tracker_csv(path: Path, n: int, seed: int = 0) -> None:
    """n UR5 poses (tool z 31 mm) measured on a perturbed copy with 0.02 mm tracker noise."""
    rng = np.random.default_rng(seed)
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    q = sample_joints(nominal, n, rng)
    measured = measure(perturb(nominal, (0.5, 0.5e-3), rng), q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    p_nominal = forward_kinematics(nominal, q)[:, :3, 3]
    table = np.column_stack([np.arange(n), p_nominal, measured.position - p_nominal, np.degrees(q)])
    header = "step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif," + ",".join(f"joint_{k + 1}" for k in range(6))
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt=["%d"] + ["%.6f"] * 6 + ["%.9f"] * 6)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _robocal() -> list[str]:
    exe = Path(sys.executable).parent / "robocal"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "robocal.cli"]


class Server:
    """`robocal serve` on 127.0.0.1 with `workers` solver processes and the settings `env`
    (ROBOCAL_*) on top of these defaults; stopped by `stop()`."""

    def __init__(self, data_dir: Path, log: Path, *, workers: int = 1, **settings: str) -> None:
        self.port = _free_port()
        self.url = f"http://{HOST}:{self.port}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOCAL_")}
        env.update(ROBOCAL_SEED_DEMO="false", ROBOCAL_UPLOAD_LIMIT_MB="256", OPENBLAS_NUM_THREADS="1")
        env.update(settings)
        with open(log, "wb") as out:   # the server writes to its own copy of the descriptor
            self.proc = subprocess.Popen(_robocal() + ["serve", "--host", HOST, "--port", str(self.port),
                                                       "--data-dir", str(data_dir), "--workers", str(workers),
                                                       "--log-level", "warning"],
                                         env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"robocal serve exited: {log.read_text()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/api/health", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        self.stop()
        raise RuntimeError("robocal serve did not answer /api/health in 90 s")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(30)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)


def _ok(r: httpx.Response, status: int) -> dict:
    if r.status_code != status:
        raise RuntimeError(f"{r.request.method} {r.request.url}: {r.status_code} {r.text[:500]}")
    return r.json()


def _campaign(client: httpx.Client, robot_id: int, name: str) -> int:
    return _ok(client.post("/api/campaigns", json={"name": name, "robot_id": robot_id,
                                                   "instrument": "laser_tracker"}), 201)["id"]


def _upload(client: httpx.Client, campaign_id: int, path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    with open(path, "rb") as fh:
        out = _ok(client.post(f"/api/campaigns/{campaign_id}/measurements",
                              files={"file": (path.name, fh, "text/csv")}), 201)
    return time.perf_counter() - t0, int(out["added"])


def _wait(client: httpx.Client, job_id: int, timeout: float = 600) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = _ok(client.get(f"/api/jobs/{job_id}"), 200)
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.2)
    raise RuntimeError(f"job {job_id} did not finish in {timeout} s")


class RawClient:
    """GETs over one keep-alive HTTP/1.1 connection to 127.0.0.1, as lean as a client can be:
    the request line and Host header written, the response read up to its Content-Length."""

    def __init__(self, port: int, timeout: float = 30) -> None:
        self.host = f"{HOST}:{port}"
        self.sock = socket.create_connection((HOST, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buffer = b""

    def _fill(self) -> None:
        chunk = self.sock.recv(1 << 16)
        if not chunk:
            raise ConnectionError("the server closed the connection")
        self.buffer += chunk

    def get(self, path: str) -> tuple[int, bytes]:
        """(status, body) of `GET path`."""
        self.sock.sendall(f"GET {path} HTTP/1.1\r\nHost: {self.host}\r\n\r\n".encode())
        while b"\r\n\r\n" not in self.buffer:
            self._fill()
        head, _, self.buffer = self.buffer.partition(b"\r\n\r\n")
        lines = head.split(b"\r\n")
        fields = dict(line.split(b":", 1) for line in lines[1:])
        length = int({k.strip().lower(): v for k, v in fields.items()}[b"content-length"])
        while len(self.buffer) < length:
            self._fill()
        body, self.buffer = self.buffer[:length], self.buffer[length:]
        return int(lines[0].split()[1]), body

    def close(self) -> None:
        self.sock.close()


def _load(url: str, paths: list[str], n_requests: int, n_clients: int,
          client: str = "raw") -> list[tuple[str, float, float]]:
    """`n_requests` GETs spread over `n_clients` threads, cycling through `paths`, with
    `RawClient`s (or httpx clients); returns (path, finish time (monotonic), latency s) per
    request."""
    per_client = [n_requests // n_clients + (1 if i < n_requests % n_clients else 0) for i in range(n_clients)]
    port = int(url.rsplit(":", 1)[1])

    def client_loop(k: int) -> list[tuple[str, float, float]]:
        out = []
        if client == "httpx":
            with httpx.Client(base_url=url, timeout=30) as c:
                for i in range(per_client[k]):
                    path = paths[(i + k) % len(paths)]
                    t0 = time.perf_counter()
                    r = c.get(path)
                    dt = time.perf_counter() - t0
                    r.raise_for_status()
                    out.append((path, time.monotonic(), dt))
            return out
        raw = RawClient(port)
        try:
            for i in range(per_client[k]):
                path = paths[(i + k) % len(paths)]
                t0 = time.perf_counter()
                code, _ = raw.get(path)
                dt = time.perf_counter() - t0
                if code != 200:
                    raise RuntimeError(f"GET {path}: {code}")
                out.append((path, time.monotonic(), dt))
        finally:
            raw.close()
        return out

    with ThreadPoolExecutor(n_clients) as pool:
        return [row for rows in pool.map(client_loop, range(n_clients)) for row in rows]


def machine() -> dict:
    """Where the benchmark runs: cores, load average when it starts, Python, SQLite."""
    return {"cores": os.cpu_count(), "load_average": os.getloadavg(), "python": platform.python_version(),
            "sqlite": sqlite3.sqlite_version, "platform": platform.platform()}


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def run(rows: int, repeats: int, n_requests: int, n_clients: int, client_kind: str = "raw") -> dict:
    host = machine()
    with tempfile.TemporaryDirectory(prefix="robocal-bench-") as tmp_s:
        tmp = Path(tmp_s)
        csv_path = tmp / f"ur5_tracker_{rows}.csv"
        write_tracker_csv(csv_path, rows)
        size_mb = csv_path.stat().st_size / 2**20

        parse_s = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            parsed = read_tracker_grid(csv_path)
            parse_s.append(time.perf_counter() - t0)
        assert parsed.n_poses == rows

        server = Server(tmp / "data", tmp / "server.log")
        try:
            with httpx.Client(base_url=server.url, timeout=600) as client:
                robot_id = _ok(client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}), 201)["id"]
                # (a) uploads, each into a fresh campaign
                upload_s, big_campaigns = [], []
                for k in range(repeats):
                    cid = _campaign(client, robot_id, f"bench {k}")
                    dt, added = _upload(client, cid, csv_path)
                    assert added == rows
                    upload_s.append(dt)
                    big_campaigns.append(cid)

                # something in /api/runs: a finished T-10 run on the shipped UR5 grid
                small = _campaign(client, robot_id, "ur5 grid 1000")
                _upload(client, small, bundled_dataset_path("ur5_grid_1000"))
                started = _ok(client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": small,
                                                             "scheme": "t10"}), 202)
                assert _wait(client, started["job"]["id"])["status"] == "succeeded"

                paths = ["/api/runs", f"/api/campaigns/{big_campaigns[0]}"]
                _load(server.url, paths, min(n_requests, 200), n_clients, client_kind)   # warm-up, not counted
                cpu0 = time.process_time()
                idle = _load(server.url, paths, n_requests, n_clients, client_kind)
                client_ms = (time.process_time() - cpu0) / n_requests * 1e3

                # (b) the same load while full identifications of the big campaigns run
                jobs = [_ok(client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": cid,
                                                           "scheme": "full"}), 202)["job"]["id"]
                        for cid in big_campaigns[:2]]
                windows: dict[int, list[float]] = {}
                stop = threading.Event()

                def monitor() -> None:
                    with httpx.Client(base_url=server.url, timeout=30) as m:
                        while not stop.is_set():
                            now = time.monotonic()
                            for j in jobs:
                                if m.get(f"/api/jobs/{j}").json()["status"] == "running":
                                    w = windows.setdefault(j, [now, now])
                                    w[1] = now
                            time.sleep(0.1)

                mon = threading.Thread(target=monitor, daemon=True)
                mon.start()
                deadline = time.monotonic() + 300
                while not windows and time.monotonic() < deadline:
                    time.sleep(0.05)
                busy = _load(server.url, paths, n_requests, n_clients, client_kind)
                for j in jobs:
                    assert _wait(client, j)["status"] == "succeeded"
                stop.set()
                mon.join()
                solve_s = [w[1] - w[0] for w in windows.values()]
                in_solve = [r for r in busy if any(w[0] <= r[1] <= w[1] for w in windows.values())]
        finally:
            server.stop()

    def stats(rows_: list[tuple[str, float, float]], path: str | None) -> dict:
        lat = [dt * 1e3 for p, _, dt in rows_ if path is None or p == path]
        return {"n": len(lat), "p50_ms": _pct(lat, 50), "p99_ms": _pct(lat, 99)}

    up_med, parse_med = statistics.median(upload_s), statistics.median(parse_s)
    return {
        "machine": host, "rows": rows, "csv_mb": size_mb, "repeats": repeats,
        "upload": {"median_s": up_med, "rows_per_s": rows / up_med, "all_s": upload_s,
                   "parse_only_median_s": parse_med, "parse_rows_per_s": rows / parse_med,
                   "http_over_parse": up_med / parse_med, "rate_of_parse": parse_med / up_med},
        "latency": {
            "clients": n_clients, "requests": n_requests, "client": client_kind, "client_cpu_ms_per_request": client_ms,
            "idle": {p: stats(idle, p) for p in paths} | {"all": stats(idle, None)},
            "during_solve": {p: stats(in_solve, p) for p in paths} | {"all": stats(in_solve, None)},
            "solve_windows_s": solve_s,
        },
    }


def _print(out: dict) -> None:
    m = out["machine"]
    print(f"machine: {m['cores']} cores, load average at start {' / '.join(f'{x:.2f}' for x in m['load_average'])}, "
          f"Python {m['python']}, SQLite {m['sqlite']} ({m['platform']})")
    u = out["upload"]
    print(f"(a) upload of a {out['rows']}-row tracker CSV ({out['csv_mb']:.1f} MB) over HTTP, "
          f"median of {out['repeats']}")
    print(f"    {'':<34}{'median s':>10}{'rows/s':>12}")
    print(f"    {'HTTP multipart, end to end':<34}{u['median_s']:10.2f}{u['rows_per_s']:12.0f}")
    print(f"    {'baseline: in-process parse only':<34}{u['parse_only_median_s']:10.2f}{u['parse_rows_per_s']:12.0f}")
    print(f"    upload rows/s / parse rows/s: {u['rate_of_parse']:.2f} (time x{u['http_over_parse']:.1f}); "
          "all uploads: " + ", ".join(f"{s:.2f} s" for s in u["all_s"]))
    lat = out["latency"]
    print(f"(b) GET latency, {lat['clients']} concurrent {lat['client']} clients "
          f"({lat['client_cpu_ms_per_request']:.2f} ms client CPU per request), {lat['requests']} requests per phase "
          f"(solves ran {', '.join(f'{s:.1f} s' for s in lat['solve_windows_s'])})")
    print(f"    {'endpoint':<22}{'phase':<14}{'n':>6}{'p50 ms':>10}{'p99 ms':>10}")
    for key in lat["idle"]:
        for phase in ("idle", "during_solve"):
            s = lat[phase][key]
            print(f"    {key:<22}{phase:<14}{s['n']:>6}{s['p50_ms']:10.1f}{s['p99_ms']:10.1f}")
    a, b = lat["idle"]["all"], lat["during_solve"]["all"]
    print(f"    during solve / idle: p50 x{b['p50_ms'] / a['p50_ms']:.2f}, p99 x{b['p99_ms'] / a['p99_ms']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--requests", type=int, default=2000, help="GETs per phase (bounded)")
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--client", choices=["raw", "httpx"], default="raw",
                    help="the clients of (b): plain HTTP/1.1 sockets, or httpx clients")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not (1 <= args.requests <= 20_000 and 1 <= args.clients <= 64):
        ap.error("--requests must be 1..20000 and --clients 1..64 (a bounded load)")
    out = run(args.rows, args.repeats, args.requests, args.clients, args.client)
    print(json.dumps(out, indent=1) if args.json else "", end="\n" if args.json else "")
    if not args.json:
        _print(out)


if __name__ == "__main__":
    main()
