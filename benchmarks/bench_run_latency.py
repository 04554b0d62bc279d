"""Benchmark: a warm 1000-pose T-10 run over HTTP, from `POST /api/runs` to its result.

A real `robocal serve` on 127.0.0.1 (one solver process, BLAS one thread; the `Server` of
`bench_service.py`), the shipped UR5 laser-tracker grid (1000 poses, tool z 31 mm) as one
campaign, one warm-up run (the solver process spawned and its imports done), then `--runs`
T-10 runs of each kind, interleaved so that both meet the same machine load:

  * pushed — the client follows the job on its event stream (`GET /api/jobs/{id}/events`,
    Server-Sent Events) until the final event;
  * baseline, polled — the client polls `GET /api/jobs/{id}` every 0.1 s until the job is
    finished, as before the stream existed. Only the client differs: in both, the server's
    dispatcher is woken by the enqueue (its pickup, below, was the 0.1 s poll of the queue
    before: ~50 ms median then, by the same measure).

Each measured wall time runs from sending the POST to having `GET /api/runs/{id}` with its
result in hand. Where the time went: the POST's answer; pickup (queued → claimed by the
dispatcher, `started_at − created_at` of the job row); the attempt (`finished_at −
started_at`: load, solve, store); seen (the job's `finished_at` → the client holding the final
state: what the stream or the poll adds; one clock, the same machine); the GET of the result.
Medians and p90 over the runs; ratio = polled / pushed.

    python benchmarks/bench_run_latency.py [--runs 15] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import httpx
import numpy as np
from bench_service import Server  # the real `robocal serve` subprocess on loopback

from robocal.io.datasets import bundled_dataset_path

TERMINAL = ("succeeded", "failed", "cancelled")
PARTS = {"wall_s": "wall", "post_s": "  POST /api/runs answered", "pickup_s": "  pickup (queued -> started)",
         "attempt_s": "  attempt (started -> finished)", "seen_s": "  seen (finished -> client has it)",
         "get_s": "  GET /api/runs/{id} (the result)"}
POLL_SECONDS = 0.1  # the baseline client's poll interval


def checked(r: httpx.Response, status: int) -> dict:
    if r.status_code != status:
        raise RuntimeError(f"{r.request.method} {r.request.url}: expected {status}, got {r.status_code} {r.text[:500]}")
    out: dict = r.json()
    return out


def follow_events(client: httpx.Client, job_id: int, timeout: float = 120.0) -> dict:
    """Read the job's event stream until its final event (reconnecting when the server ends a
    stream early, as an EventSource does); returns the final job."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with client.stream("GET", f"/api/jobs/{job_id}/events") as r:
            if r.status_code != 200:
                raise RuntimeError(f"GET /api/jobs/{job_id}/events: {r.status_code} {r.read()[:300]!r}")
            event, data = "message", ""
            for line in r.iter_lines():
                if line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data += line[5:].strip()
                elif line == "":
                    if data and event == "done":
                        job: dict = json.loads(data)
                        return job
                    event, data = "message", ""
    raise RuntimeError(f"job {job_id}: no final event in {timeout} s")


def poll(client: httpx.Client, job_id: int, timeout: float = 120.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = checked(client.get(f"/api/jobs/{job_id}"), 200)
        if job["status"] in TERMINAL:
            return job
        time.sleep(POLL_SECONDS)
    raise RuntimeError(f"job {job_id} did not finish in {timeout} s")


def seconds_between(a: str | None, b: str | None) -> float:
    if a is None or b is None:
        return float("nan")
    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def one_run(client: httpx.Client, body: dict, pushed: bool) -> dict:
    """POST a run, wait for its job (stream or poll), GET the result; times in s."""
    t0 = time.perf_counter()
    started = checked(client.post("/api/runs", json=body), 202)
    t_post = time.perf_counter()
    job_id, run_id = started["job"]["id"], started["run"]["id"]
    job = follow_events(client, job_id) if pushed else poll(client, job_id)
    seen_at, t_seen = datetime.now(UTC), time.perf_counter()
    run = checked(client.get(f"/api/runs/{run_id}"), 200)
    wall = time.perf_counter() - t0
    if job["status"] != "succeeded" or run.get("result") is None:
        raise RuntimeError(f"run {run_id}: job {job['status']} ({job.get('error')}), result "
                           f"{'present' if run.get('result') else 'missing'}")
    return {"wall_s": wall, "post_s": t_post - t0,
            "pickup_s": seconds_between(job["created_at"], job["started_at"]),
            "attempt_s": seconds_between(job["started_at"], job["finished_at"]),
            "seen_s": seconds_between(job["finished_at"], seen_at.isoformat()),
            "get_s": time.perf_counter() - t_seen}


def machine() -> dict:
    return {"cores": os.cpu_count(), "load_avg": list(os.getloadavg()), "python": sys.version.split()[0],
            "platform": platform.platform(), "processor": platform.processor() or platform.machine()}


def summary(rows: list[dict], key: str) -> dict:
    values = [r[key] * 1e3 for r in rows]
    return {"median_ms": statistics.median(values), "p90_ms": float(np.percentile(values, 90)),
            "min_ms": min(values), "max_ms": max(values)}


def run(n_runs: int) -> dict:
    before = machine()
    with tempfile.TemporaryDirectory(prefix="robocal-bench-") as tmp_s:
        tmp = Path(tmp_s)
        server = Server(tmp / "data", tmp / "server.log")
        try:
            with httpx.Client(base_url=server.url, timeout=120) as client:
                robot_id = checked(client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}), 201)["id"]
                campaign_id = checked(client.post("/api/campaigns", json={
                    "name": "ur5 grid 1000", "robot_id": robot_id, "instrument": "laser_tracker"}), 201)["id"]
                path = bundled_dataset_path("ur5_grid_1000")
                with open(path, "rb") as fh:
                    added = checked(client.post(f"/api/campaigns/{campaign_id}/measurements",
                                                files={"file": (path.name, fh, "text/csv")}), 201)["added"]
                assert added == 1000, added
                body = {"robot_id": robot_id, "campaign_id": campaign_id, "scheme": "t10",
                        "split": {"fraction": 0.8, "seed": 0}}
                for _ in range(2):   # warm-up: the solver process spawned, its imports and caches done
                    one_run(client, body, pushed=False)
                pushed: list[dict] = []
                polled: list[dict] = []
                for k in range(2 * n_runs):   # interleaved: both kinds meet the same load
                    (pushed if k % 2 == 0 else polled).append(one_run(client, body, pushed=k % 2 == 0))
        finally:
            server.stop()
    out = {"runs": n_runs, "poses": 1000, "scheme": "t10", "machine_before": before, "machine_after": machine(),
           "pushed": {k: summary(pushed, k) for k in PARTS},
           "polled": {k: summary(polled, k) for k in PARTS}}
    out["ratio_median_wall"] = out["polled"]["wall_s"]["median_ms"] / out["pushed"]["wall_s"]["median_ms"]
    return out


def print_report(out: dict) -> None:
    m = out["machine_before"]
    print(f"machine: {m['cores']} cores, {m['processor']}, {m['platform']}, python {m['python']}; load avg "
          f"{' '.join(f'{x:.2f}' for x in m['load_avg'])} before, "
          f"{' '.join(f'{x:.2f}' for x in out['machine_after']['load_avg'])} after")
    print(f"warm {out['poses']}-pose {out['scheme']} run, POST /api/runs -> result in hand, {out['runs']} runs each "
          f"(interleaved), one solver process")
    print(f"    {'':<40}{'median ms':>10}{'p90 ms':>10}{'min ms':>9}{'max ms':>9}")
    for kind, label in (("pushed", "pushed (event stream)"), ("polled", "baseline: polled every 0.1 s")):
        for key, what in PARTS.items():
            s = out[kind][key]
            name = f"{label} {what}" if key == "wall_s" else what
            print(f"    {name:<40}{s['median_ms']:10.1f}{s['p90_ms']:10.1f}{s['min_ms']:9.1f}{s['max_ms']:9.1f}")
    print(f"    polled / pushed median wall: {out['ratio_median_wall']:.2f}x "
          f"(goal: pushed median < 120 ms)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=15, help="runs of each kind (bounded: 1..200)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not 1 <= args.runs <= 200:
        ap.error("--runs must be 1..200")
    out = run(args.runs)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print_report(out)


if __name__ == "__main__":
    main()
