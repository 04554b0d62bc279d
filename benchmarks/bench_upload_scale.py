"""Benchmark: a 1 000 000-pose tracker campaign uploaded over HTTP, on SQLite and on PostgreSQL.

A real `robocal serve` on 127.0.0.1 (no solver processes, the default 64 MB upload limit), once
on a SQLite file in a temporary data directory and once on PostgreSQL (`ROBOCAL_DATABASE_URL`
in the server's environment: a fresh database on a throw-away cluster, `tests/pg_server.py`,
unless `--database-url` names one: empty, or migrated by robocal). Measured on each:

  (a) upload — `--rows` (default 1 000 000) synthetic UR5 poses in the shared 'tracker-grid'
      CSV layout, posted as `--rows / --chunk` multipart uploads of `--chunk` (100 000) rows
      each, one after the other, to one campaign: total seconds (request to stored rows, the
      sum of the uploads) and rows/s; the first, median and last upload's seconds show whether
      an upload slows as the campaign grows. SQLite is the baseline: the PG / SQLite ratio of
      the total time.
  (b) keyset paging at the end of the campaign, `GET …/measurements?after_seq=<rows-100>&limit=100`,
      against the first page (`after_seq=-1`): median ms of `--requests` (20) requests each,
      one keep-alive connection, after one request each not counted.

The same CSV files (made once, before either server starts) go to both databases. The
throw-away PostgreSQL cluster runs with fsync off (see tests/pg_server.py); the SQLite file
syncs every commit (`synchronous=FULL`): with one commit per 100 000 rows that difference is
small. The machine (cores, load average at the start, Python, SQLite, PostgreSQL) is printed.

    python benchmarks/bench_upload_scale.py [--rows 1000000] [--chunk 100000] [--requests 20]
                                            [--database-url postgresql+psycopg://…] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_service import RawClient, Server, _campaign, _ok, _upload, machine  # noqa: E402

from robocal.kinematics import forward_kinematics  # noqa: E402
from robocal.library import load_robot  # noqa: E402
from robocal.measure.virtual import Instrument, measure, perturb, sample_joints  # noqa: E402

PAGE = 100


def write_chunk(path: Path, n: int, first_id: int, seed: int) -> None:
    """n UR5 poses (tool z 31 mm) in the tracker-grid layout, ids `first_id` …, measured on a
    perturbed copy with 0.02 mm tracker noise (as bench_service.py's file)."""
    rng = np.random.default_rng(seed)
    nominal = load_robot("ur5").with_frames(tool={"z": 31.0})
    q = sample_joints(nominal, n, rng)
    measured = measure(perturb(nominal, (0.5, 0.5e-3), rng), q, Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    p_nominal = forward_kinematics(nominal, q)[:, :3, 3]
    table = np.column_stack([np.arange(first_id, first_id + n), p_nominal, measured.position - p_nominal,
                             np.degrees(q)])
    header = "step_order,x_t,y_t,z_t,x_dif,y_dif,z_dif," + ",".join(f"joint_{k + 1}" for k in range(6))
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt=["%d"] + ["%.6f"] * 6 + ["%.9f"] * 6)


def start_server(data_dir: Path, log: Path, database_url: str | None) -> Server:
    """`robocal serve` on 127.0.0.1 with `database_url` (None: SQLite in `data_dir`), no solver
    processes and the default upload limit (64 MB: a million poses take ten uploads)."""
    chosen = {} if database_url is None else {"ROBOCAL_DATABASE_URL": database_url}
    return Server(data_dir, log, workers=0, ROBOCAL_UPLOAD_LIMIT_MB="64", **chosen)


@contextlib.contextmanager
def postgres_url(given: str | None) -> Iterator[tuple[str, str]]:
    """(URL, server version) of the PostgreSQL database to use: `given`, or a fresh database on a
    throw-away cluster started here and stopped at the end."""
    if given is not None:
        yield given, _pg_version(given)
        return
    sys.path.insert(0, str(ROOT))
    from tests.pg_server import start_server

    server = start_server()
    try:
        url = server.url(server.empty_database("bench"))
        yield url, _pg_version(url)
    finally:
        server.stop()


def _pg_version(url: str) -> str:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return str(conn.execute(text("SHOW server_version")).scalar())
    finally:
        engine.dispose()


def _median_ms(raw: RawClient, path: str, n: int) -> tuple[float, int]:
    """Median ms of `n` GETs of `path` (after one not counted) and the items of the last answer."""
    raw.get(path)
    times, body = [], b""
    for _ in range(n):
        t0 = time.perf_counter()
        code, body = raw.get(path)
        times.append((time.perf_counter() - t0) * 1e3)
        if code != 200:
            raise RuntimeError(f"GET {path}: {code} {body[:300]!r}")
    return statistics.median(times), len(json.loads(body)["items"])


def measure_database(files: list[Path], rows: int, n_requests: int, tmp: Path, name: str,
                     database_url: str | None) -> dict:
    """(a) and (b) on one server."""
    server = start_server(tmp / f"data-{name}", tmp / f"server-{name}.log", database_url)
    try:
        with httpx.Client(base_url=server.url, timeout=1800) as client:
            robot_id = _ok(client.post("/api/robots", json={"builtin": "ur5", "tool": {"z": 31.0}}), 201)["id"]
            cid = _campaign(client, robot_id, f"1M {name}")
            upload_s = []
            for path in files:
                dt, _added = _upload(client, cid, path)
                upload_s.append(dt)
            n_poses = _ok(client.get(f"/api/campaigns/{cid}"), 200)["n_poses"]
        if n_poses != rows:
            raise RuntimeError(f"{name}: the campaign holds {n_poses} poses, expected {rows}")
        base = f"/api/campaigns/{cid}/measurements?limit={PAGE}&after_seq="
        raw = RawClient(server.port, timeout=60)
        try:
            first_ms, first_n = _median_ms(raw, base + "-1", n_requests)
            end_ms, end_n = _median_ms(raw, base + str(rows - PAGE), n_requests)
        finally:
            raw.close()
    finally:
        server.stop()
    total = sum(upload_s)
    return {"upload_total_s": total, "rows_per_s": rows / total, "upload_s": upload_s,
            "first_page_ms": first_ms, "first_page_items": first_n, "end_page_ms": end_ms, "end_page_items": end_n}


def run(rows: int, chunk: int, n_requests: int, database_url: str | None) -> dict:
    host = machine()
    with tempfile.TemporaryDirectory(prefix="robocal-bench-upload-") as tmp_s:
        tmp = Path(tmp_s)
        sizes = [min(chunk, rows - k) for k in range(0, rows, chunk)]
        files = []
        for i, n in enumerate(sizes):
            files.append(tmp / f"ur5_tracker_{i:02d}.csv")
            write_chunk(files[-1], n, first_id=i * chunk, seed=i)
        csv_mb = [p.stat().st_size / 2**20 for p in files]
        out = {"machine": host, "rows": rows, "uploads": len(files), "chunk": chunk, "csv_mb_max": max(csv_mb),
               "csv_mb_total": sum(csv_mb), "requests": n_requests}
        out["sqlite"] = measure_database(files, rows, n_requests, tmp, "sqlite", None)
        with postgres_url(database_url) as (url, version):
            out["machine"]["postgresql"] = version
            out["postgresql"] = measure_database(files, rows, n_requests, tmp, "postgresql", url)
    out["pg_over_sqlite"] = out["postgresql"]["upload_total_s"] / out["sqlite"]["upload_total_s"]
    return out


def _print(out: dict) -> None:
    m = out["machine"]
    print(f"machine: {m['cores']} cores, load average at start {' / '.join(f'{x:.2f}' for x in m['load_average'])}, "
          f"Python {m['python']}, SQLite {m['sqlite']}, PostgreSQL {m.get('postgresql', '?')} ({m['platform']})")
    print(f"(a) {out['rows']} tracker poses over HTTP to one campaign: {out['uploads']} CSV uploads of up to "
          f"{out['chunk']} rows ({out['csv_mb_max']:.1f} MB each, {out['csv_mb_total']:.1f} MB in all)")
    print(f"    {'database':<12}{'total s':>10}{'rows/s':>10}{'first s':>10}{'median s':>10}{'last s':>10}")
    for name in ("sqlite", "postgresql"):
        d = out[name]
        s = d["upload_s"]
        print(f"    {name:<12}{d['upload_total_s']:10.2f}{d['rows_per_s']:10.0f}{s[0]:10.2f}"
              f"{statistics.median(s):10.2f}{s[-1]:10.2f}")
    print(f"    PostgreSQL / SQLite total time: x{out['pg_over_sqlite']:.2f} (baseline: SQLite, same files, same run)")
    deep = out["rows"] - PAGE
    print(f"(b) keyset pages of {PAGE} at the end of the campaign vs the first page, median ms of "
          f"{out['requests']} requests")
    print(f"    {'database':<12}{'after_seq=-1':>14}{f'after_seq={deep}':>20}{'end / first':>13}")
    for name in ("sqlite", "postgresql"):
        d = out[name]
        items = f"({d['first_page_items']} / {d['end_page_items']} items)"
        print(f"    {name:<12}{d['first_page_ms']:14.2f}{d['end_page_ms']:20.2f}"
              f"{d['end_page_ms'] / d['first_page_ms']:13.2f}   {items}")
    print("summary")
    print(f"    {'database':<12}{'upload s':>10}{'rows/s':>10}{'first page ms':>15}{'end page ms':>13}")
    for name in ("sqlite", "postgresql"):
        d = out[name]
        print(f"    {name:<12}{d['upload_total_s']:10.2f}{d['rows_per_s']:10.0f}{d['first_page_ms']:15.2f}"
              f"{d['end_page_ms']:13.2f}")
    print(f"    {'PG / SQLite':<12}{out['pg_over_sqlite']:10.2f}{1 / out['pg_over_sqlite']:10.2f}"
          f"{out['postgresql']['first_page_ms'] / out['sqlite']['first_page_ms']:15.2f}"
          f"{out['postgresql']['end_page_ms'] / out['sqlite']['end_page_ms']:13.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000, help="poses in the campaign (e.g. 200000: a quick run)")
    ap.add_argument("--chunk", type=int, default=100_000, help="rows per upload (one CSV under the 64 MB limit)")
    ap.add_argument("--requests", type=int, default=20, help="GETs per page (bounded)")
    ap.add_argument("--database-url", default=None,
                    help="an empty PostgreSQL database (postgresql+psycopg://…) instead of a throw-away cluster")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not (args.rows > PAGE and 1 <= args.chunk <= 200_000 and 1 <= args.requests <= 1000):
        ap.error(f"--rows must exceed {PAGE}, --chunk be 1..200000 and --requests 1..1000")
    out = run(args.rows, args.chunk, args.requests, args.database_url)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        _print(out)


if __name__ == "__main__":
    main()
