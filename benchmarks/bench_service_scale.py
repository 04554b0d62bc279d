"""Benchmark: the workbench service at scale, over HTTP on loopback only.

A real `robocal serve` on 127.0.0.1 with one campaign of `--rows` (default 200k) UR5 tracker
poses and one finished `frames` run on it (its validation part is a fifth of the poses, so
its result carries per-pose arrays of that length). Measured, each case `--repeats` times
and reported as the median over the repeats:

  (a) measurement paging, `limit=100`, with `--clients` concurrent keep-alive clients:
      p50 / p99 latency at offset 0 and at offset 150k (`?offset=`), and the same two pages
      by the keyset cursor (`?after_seq=`); baseline in the same run: the first page.
  (b) `GET /api/runs`: response size and time.
  (c) `GET /api/campaigns/{id}/iso9283` on the big campaign (no cycle data): time to its 422.
  (d) durability cost, in-process app on a SQLite file in the temporary directory: a
      100k-row upload and ten 10-row uploads with `PRAGMA synchronous=FULL` (what the service
      uses) and with NORMAL (set on the app's engine for the comparison only), the order of
      the two alternating between repeats; the ratio FULL / NORMAL is the cost.

A server that does not know `after_seq` (no `next_after_seq` in its answer) gets "n/a" in
the keyset rows. Request counts are bounded; the server is stopped at the end.

    python benchmarks/bench_service_scale.py [--rows 200000] [--repeats 3] [--requests 200]
                                             [--clients 4] [--sync-rows 100000]
                                             [--only scale|durability] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
from sqlalchemy import event

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_service import Server, _campaign, _ok, _upload, _wait, write_tracker_csv

PAGE = 100
DEEP = 150_000


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def _timed_gets(url: str, path: str, params: dict, n_requests: int, n_clients: int) -> tuple[list[float], dict]:
    """`n_requests` GETs of one page over `n_clients` threads: latencies (ms) and the last answer."""
    per = [n_requests // n_clients + (1 if i < n_requests % n_clients else 0) for i in range(n_clients)]

    def loop(k: int) -> tuple[list[float], dict]:
        out, last = [], {}
        with httpx.Client(base_url=url, timeout=60) as c:
            for _ in range(per[k]):
                t0 = time.perf_counter()
                r = c.get(path, params=params)
                out.append((time.perf_counter() - t0) * 1e3)
                last = _ok(r, 200)
        return out, last

    with ThreadPoolExecutor(n_clients) as pool:
        results = list(pool.map(loop, range(n_clients)))
    return [x for lat, _ in results for x in lat], results[0][1]


def paging(url: str, campaign_id: int, repeats: int, n_requests: int, n_clients: int) -> dict:
    path = f"/api/campaigns/{campaign_id}/measurements"
    probe = _ok(httpx.get(url + path, params={"limit": 1}, timeout=60), 200)
    keyset = "next_after_seq" in probe
    cases = {"offset 0": {"offset": 0}, f"offset {DEEP}": {"offset": DEEP}}
    if keyset:
        cases |= {"after_seq -1 (first page)": {"after_seq": -1}, f"after_seq {DEEP - 1}": {"after_seq": DEEP - 1}}
    out: dict[str, dict] = {}
    first_seq: dict[str, int] = {}
    for name, params in cases.items():
        p50, p99 = [], []
        for _ in range(repeats):
            lat, last = _timed_gets(url, path, {**params, "limit": PAGE}, n_requests, n_clients)
            p50.append(_pct(lat, 50))
            p99.append(_pct(lat, 99))
        first_seq[name] = last["items"][0]["seq"]
        out[name] = {"p50_ms": statistics.median(p50), "p99_ms": statistics.median(p99), "first_seq": first_seq[name]}
    if not keyset:
        for name in ("after_seq -1 (first page)", f"after_seq {DEEP - 1}"):
            out[name] = None
    return out


def runs_listing(url: str, repeats: int) -> dict:
    times, size = [], 0
    with httpx.Client(base_url=url, timeout=120) as c:
        for _ in range(max(repeats, 5)):
            t0 = time.perf_counter()
            r = c.get("/api/runs")
            times.append((time.perf_counter() - t0) * 1e3)
            _ok(r, 200)
            size = len(r.content)
    return {"median_ms": statistics.median(times), "bytes": size}


def iso_422(url: str, campaign_id: int, repeats: int) -> dict:
    times = []
    with httpx.Client(base_url=url, timeout=300) as c:
        for _ in range(max(repeats, 5)):
            t0 = time.perf_counter()
            r = c.get(f"/api/campaigns/{campaign_id}/iso9283")
            times.append((time.perf_counter() - t0) * 1e3)
            if r.status_code != 422:
                raise RuntimeError(f"iso9283: expected 422, got {r.status_code} {r.text[:300]}")
    return {"median_ms": statistics.median(times), "all_ms": times}


def durability(tmp: Path, sync_rows: int, repeats: int) -> dict:
    """Upload times with synchronous FULL (the service's) vs NORMAL, in-process, alternating."""
    from fastapi.testclient import TestClient

    from robocal_workbench.backend.core.config import Settings
    from robocal_workbench.backend.main import create_app

    big, small = tmp / f"sync_{sync_rows}.csv", tmp / "sync_10.csv"
    write_tracker_csv(big, sync_rows, seed=1)
    write_tracker_csv(small, 10, seed=2)
    settings = Settings(data_dir=tmp / "sync-data", workers=0, seed_demo=False, viewer=False, upload_limit_mb=256)
    times: dict[str, dict[str, list[float]]] = {m: {"big": [], "small": []} for m in ("FULL", "NORMAL")}
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        engine = client.app.state.engine
        mode = {"value": "FULL"}

        def set_mode(dbapi_connection, _record) -> None:
            cur = dbapi_connection.cursor()
            cur.execute(f"PRAGMA synchronous={mode['value']}")
            cur.close()

        event.listen(engine, "connect", set_mode)
        robot_id = _ok(client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}), 201)["id"]
        for k in range(repeats):
            for m in (("FULL", "NORMAL") if k % 2 == 0 else ("NORMAL", "FULL")):
                mode["value"] = m
                engine.dispose()  # the next connection gets the mode
                dt, _ = _upload(client, _campaign(client, robot_id, f"sync {m} {k} big"), big)
                times[m]["big"].append(dt * 1e3)
                for j in range(10):  # the file's pose ids are 0..9: one campaign each
                    dt, _ = _upload(client, _campaign(client, robot_id, f"sync {m} {k} small {j}"), small)
                    times[m]["small"].append(dt * 1e3)
        with engine.connect() as conn:
            check = conn.exec_driver_sql("PRAGMA synchronous").scalar()
    med = {m: {k: statistics.median(v) for k, v in d.items()} for m, d in times.items()}
    return {"rows": sync_rows, "median_ms": med, "last_mode_check": check,
            "full_over_normal": {k: med["FULL"][k] / med["NORMAL"][k] for k in ("big", "small")}}


def run(rows: int, repeats: int, n_requests: int, n_clients: int, sync_rows: int, only: str | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="robocal-bench-scale-") as tmp_s:
        tmp = Path(tmp_s)
        if only == "durability":
            return {"repeats": repeats, "durability": durability(tmp, sync_rows, repeats)}
        csv_path = tmp / f"ur5_tracker_{rows}.csv"
        write_tracker_csv(csv_path, rows)
        server = Server(tmp / "data", tmp / "server.log")
        try:
            with httpx.Client(base_url=server.url, timeout=900) as client:
                robot_id = _ok(client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}), 201)["id"]
                cid = _campaign(client, robot_id, f"scale {rows}")
                upload_s, added = _upload(client, cid, csv_path)
                assert added == rows
                started = _ok(client.post("/api/runs", json={"robot_id": robot_id, "campaign_id": cid,
                                                             "scheme": "frames"}), 202)
                t0 = time.perf_counter()
                assert _wait(client, started["job"]["id"], timeout=1800)["status"] == "succeeded"
                solve_s = time.perf_counter() - t0
            out = {"rows": rows, "upload_s": upload_s, "solve_s": solve_s, "repeats": repeats,
                   "clients": n_clients, "requests": n_requests,
                   "paging": paging(server.url, cid, repeats, n_requests, n_clients),
                   "runs": runs_listing(server.url, repeats), "iso9283_422": iso_422(server.url, cid, repeats)}
        finally:
            server.stop()
        if only is None:
            out["durability"] = durability(tmp, sync_rows, repeats)
    return out


def _print(out: dict) -> None:
    if "paging" in out:
        _print_scale(out)
    if "durability" in out:
        _print_durability(out)


def _print_scale(out: dict) -> None:
    print(f"campaign of {out['rows']} poses (upload {out['upload_s']:.1f} s), a frames run on it "
          f"(solve {out['solve_s']:.1f} s); medians over {out['repeats']} repeats")
    print(f"(a) measurement pages of {PAGE}, {out['requests']} requests x {out['clients']} clients per repeat")
    print(f"    {'page':<28}{'p50 ms':>10}{'p99 ms':>10}{'first seq':>11}")
    base = out["paging"]["offset 0"]["p50_ms"]
    for name, s in out["paging"].items():
        if s is None:
            print(f"    {name:<28}{'n/a':>10}{'n/a':>10}")
        else:
            print(f"    {name:<28}{s['p50_ms']:10.1f}{s['p99_ms']:10.1f}{s['first_seq']:>11}"
                  f"   p50 x{s['p50_ms'] / base:.2f} of offset 0")
    r = out["runs"]
    print(f"(b) GET /api/runs: {r['bytes']} bytes, median {r['median_ms']:.1f} ms")
    print(f"(c) iso9283 without cycle data: 422 in median {out['iso9283_422']['median_ms']:.1f} ms")


def _print_durability(out: dict) -> None:
    d = out["durability"]
    print(f"(d) upload time, synchronous FULL vs NORMAL, medians over {out['repeats']} repeats (in-process; "
          f"PRAGMA synchronous of the last connection: {d['last_mode_check']})")
    for key, label in (("big", f"{d['rows']} rows"), ("small", "10 rows")):
        full, normal = d["median_ms"]["FULL"][key], d["median_ms"]["NORMAL"][key]
        print(f"    {label:<12} FULL {full:9.1f} ms  NORMAL {normal:9.1f} ms  "
              f"FULL/NORMAL {d['full_over_normal'][key]:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--requests", type=int, default=200, help="GETs per page case and repeat (bounded)")
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--sync-rows", type=int, default=100_000)
    ap.add_argument("--only", choices=["scale", "durability"], help="run (a)-(c) or (d) only")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not (DEEP + PAGE <= args.rows <= 1_000_000 and 1 <= args.requests <= 5000 and 1 <= args.clients <= 32):
        ap.error(f"--rows must be {DEEP + PAGE}..1000000, --requests 1..5000, --clients 1..32 (a bounded load)")
    out = run(args.rows, args.repeats, args.requests, args.clients, args.sync_rows, args.only)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        _print(out)


if __name__ == "__main__":
    main()
