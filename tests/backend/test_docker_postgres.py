"""docker/compose.postgres.yaml (PostgreSQL, the workbench, scalable workers), checked without a Docker engine.

One checker, `_problems(text)`, reads the compose text as compose would (YAML, then `${VAR}`
interpolation) and lists what is wrong with it; the real file must give none, and deliberately
broken copies of it must each be refused. The worker's healthcheck runs for real against a
fresh, an old and a missing alive file. `docker compose config` runs when the plugin exists.
"""

from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from sqlalchemy.engine import make_url

from robocal_workbench.backend.core.config import Settings

pytestmark = pytest.mark.databases("sqlite")

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker" / "compose.postgres.yaml"
ALIVE = "/tmp/robocal-worker.alive"       # the literal the worker's command and healthcheck share
REQUIRED_VARS = ("ROBOCAL_API_TOKEN", "ROBOCAL_DB_PASSWORD")
EXTRA_VARS = {"ROBOCAL_DB_PASSWORD", "ROBOCAL_WORKER_ALIVE_FILE"}   # not Settings fields
SAMPLE_ENV = {"ROBOCAL_API_TOKEN": "t0ken", "ROBOCAL_DB_PASSWORD": "s3cret"}

_VAR = re.compile(r"\$\{(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<op>:?[-?+])?(?P<arg>[^}]*)\}")


def _interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's `${VAR}`, `${VAR:-default}`, `${VAR:?message}` (enough for this file)."""
    def one(m: re.Match[str]) -> str:
        name, op, arg = m["name"], m["op"], m["arg"]
        current = env.get(name)
        if op in (":?", "?") and not current:
            raise ValueError(f"required variable {name} is missing: {arg}")
        if op in (":-", "-") and not current:
            return arg
        return current or ""
    return _VAR.sub(one, value)


def _resolved(node: Any, env: dict[str, str]) -> Any:
    if isinstance(node, str):
        return _interpolate(node, env)
    if isinstance(node, list):
        return [_resolved(item, env) for item in node]
    if isinstance(node, dict):
        return {key: _resolved(value, env) for key, value in node.items()}
    return node


def _settings_vars() -> set[str]:
    return {f"ROBOCAL_{name.upper()}" for name in Settings.model_fields}


def _python_of(healthcheck: dict[str, Any]) -> str | None:
    test = healthcheck.get("test") or []
    if test[:1] == ["CMD"] and test[1:3] == ["python", "-c"] and len(test) == 4:
        return test[3]
    return None


def _host_ip(port: str) -> str | None:
    """The host address of a "[ip:]host:container" port; None when bound to all interfaces."""
    parts = str(port).rsplit(":", 2)
    return parts[0].strip("[]") if len(parts) == 3 else None


def _problems(text: str) -> list[str]:
    """What is wrong with a compose text, as messages; [] when nothing."""
    out: list[str] = []
    doc = yaml.safe_load(text)
    services = doc.get("services") or {}
    if set(services) != {"postgres", "workbench", "worker"}:
        return [f"services are {sorted(services)}, not postgres, workbench, worker"]

    # required variables: every use of the two secrets refuses to start without them
    for name in REQUIRED_VARS:
        uses = [m for m in _VAR.finditer(text) if m["name"] == name]
        if not uses:
            out.append(f"{name} is not used")
        out += [f"{m[0]} does not require {name} (`:?`)" for m in uses if m["op"] != ":?"]
    for env in ({}, {"ROBOCAL_API_TOKEN": "x"}, {"ROBOCAL_DB_PASSWORD": "x"}):
        try:
            _resolved(doc, env)
            out.append(f"the file resolves with only {sorted(env)} set")
        except ValueError:
            pass
    names = set(re.findall(r"\bROBOCAL_[A-Z0-9_]+", text))
    out += [f"{n} is neither a Settings field nor a known extra" for n in sorted(names - _settings_vars() - EXTRA_VARS)]
    try:
        doc = _resolved(doc, SAMPLE_ENV)
    except ValueError as exc:
        return [*out, str(exc)]
    services = doc["services"]
    pg, wb, wk = services["postgres"], services["workbench"], services["worker"]

    # postgres: a pinned image, its own volume, ready over TCP, never published
    image = str(pg.get("image", ""))
    repo, _, tag = image.partition(":")
    if repo != "postgres" or not re.fullmatch(r"15\.\d+(-[a-z0-9.]+)?", tag):
        out.append(f"postgres image {image!r} is not pinned to a 15.x minor version")
    penv = pg.get("environment") or {}
    if penv.get("POSTGRES_DB") != "robocal" or penv.get("POSTGRES_USER") != "robocal":
        out.append("POSTGRES_DB and POSTGRES_USER must be robocal")
    if penv.get("POSTGRES_PASSWORD") != SAMPLE_ENV["ROBOCAL_DB_PASSWORD"]:
        out.append("POSTGRES_PASSWORD is not ROBOCAL_DB_PASSWORD")
    if "ports" in pg or "expose" in pg or pg.get("network_mode") == "host":
        out.append("postgres is published on the host")
    pvol = [str(v) for v in pg.get("volumes") or []]
    if not any(v.endswith(":/var/lib/postgresql/data") and v.split(":")[0] in (doc.get("volumes") or {})
               for v in pvol):
        out.append("postgres data is not in a named volume")
    ptest = (pg.get("healthcheck") or {}).get("test") or []
    if ptest[:2] != ["CMD", "pg_isready"] or not {"-U", "-d"} <= set(ptest) or "robocal" not in ptest:
        out.append(f"postgres healthcheck {ptest} is not pg_isready -U robocal -d robocal")

    # the two robocal services: one image, the database URL naming the postgres service
    for name, svc in (("workbench", wb), ("worker", wk)):
        build = svc.get("build") or {}
        if "image" not in svc or (build and build != {"context": "..", "dockerfile": "docker/Dockerfile"}):
            out.append(f"{name} does not use the docker/Dockerfile image")
        if svc.get("init") is not True or svc.get("restart") != "unless-stopped" or "stop_grace_period" not in svc:
            out.append(f"{name} lacks init, restart: unless-stopped or stop_grace_period")
        url = make_url((svc.get("environment") or {}).get("ROBOCAL_DATABASE_URL", "sqlite://"))
        if (url.drivername != "postgresql+psycopg" or url.host != "postgres" or url.port != 5432
                or url.database != "robocal" or url.username != "robocal"
                or url.password != SAMPLE_ENV["ROBOCAL_DB_PASSWORD"]):
            out.append(f"{name}'s ROBOCAL_DATABASE_URL {url!r} is not postgresql+psycopg://robocal:…@postgres:5432/robocal")
        deps = svc.get("depends_on") or {}
        if not isinstance(deps, dict) or (deps.get("postgres") or {}).get("condition") != "service_healthy":
            out.append(f"{name} does not wait for postgres to be healthy")
        hc = svc.get("healthcheck") or {}
        if _python_of(hc) is None or not {"interval", "timeout", "retries"} <= set(hc):
            out.append(f"{name} has no Python healthcheck with interval, timeout and retries")
    if wb.get("image") != wk.get("image"):
        out.append(f"workbench and worker run different images {wb.get('image')}, {wk.get('image')}")

    wenv = wb.get("environment") or {}
    if wenv.get("ROBOCAL_WORKERS") != "0":
        out.append("the workbench starts solver processes (ROBOCAL_WORKERS is not \"0\")")
    if wenv.get("ROBOCAL_API_TOKEN") != SAMPLE_ENV["ROBOCAL_API_TOKEN"]:
        out.append("the workbench has no ROBOCAL_API_TOKEN")
    if wb.get("ports") != ["127.0.0.1:8000:8000", "127.0.0.1:8080:8080"]:
        out.append(f"workbench ports {wb.get('ports')} are not 8000 and 8080 on loopback")
    wvol = [str(v) for v in wb.get("volumes") or []]
    if not any(v.endswith(":/data") and v.split(":")[0] in (doc.get("volumes") or {}) for v in wvol):
        out.append("the workbench's /data is not a named volume")
    if "/api/health" not in (_python_of(wb.get("healthcheck") or {}) or ""):
        out.append("the workbench's healthcheck does not GET /api/health")

    # worker: scalable, its own command, waits for the migrations (workbench healthy)
    if "ports" in wk or "container_name" in wk:
        out.append("the worker has ports or a container_name: it cannot be scaled")
    if wk.get("command") != ["robocal", "worker", "--alive-file", ALIVE]:
        out.append(f"worker command {wk.get('command')} is not robocal worker --alive-file {ALIVE}")
    if ((wk.get("depends_on") or {}).get("workbench") or {}).get("condition") != "service_healthy":
        out.append("the worker does not wait for the workbench (the migrations) to be healthy")
    if ALIVE not in (_python_of(wk.get("healthcheck") or {}) or ""):
        out.append("the worker's healthcheck does not read its alive file")

    # every published port, in any service, on a loopback address
    for name, svc in services.items():
        for port in svc.get("ports") or []:
            host = _host_ip(port)
            if host is None or not ipaddress.ip_address(host).is_loopback:
                out.append(f"{name} publishes {port} beyond loopback")
    return out


def _compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text())


# --- the file as it is ----------------------------------------------------------------------

def test_compose_postgres_file_passes_the_checklist() -> None:
    assert _problems(COMPOSE.read_text()) == []


def test_three_services_and_the_secrets_required() -> None:
    text = COMPOSE.read_text()
    assert set(_compose()["services"]) == {"postgres", "workbench", "worker"}
    assert "${ROBOCAL_DB_PASSWORD:?" in text and "${ROBOCAL_API_TOKEN:?" in text
    with pytest.raises(ValueError, match="ROBOCAL_DB_PASSWORD"):
        _resolved(_compose(), {"ROBOCAL_API_TOKEN": "x"})


def test_postgres_image_is_pinned_and_not_published() -> None:
    pg = _compose()["services"]["postgres"]
    tag = pg["image"].split(":", 1)[1]
    assert tag != "latest" and re.match(r"15\.\d+", tag), pg["image"]
    assert "ports" not in pg and "expose" not in pg


def test_env_var_names_are_settings_or_known_extras() -> None:
    names = set(re.findall(r"\bROBOCAL_[A-Z0-9_]+", COMPOSE.read_text()))
    assert {"ROBOCAL_DATABASE_URL", "ROBOCAL_WORKERS", "ROBOCAL_API_TOKEN", "ROBOCAL_DB_PASSWORD"} <= names
    assert names <= _settings_vars() | EXTRA_VARS, names - _settings_vars() - EXTRA_VARS


def test_every_python_healthcheck_compiles() -> None:
    checks = {name: _python_of(svc["healthcheck"]) for name, svc in _compose()["services"].items()}
    assert checks["workbench"] and checks["worker"] and checks["postgres"] is None
    for name, code in checks.items():
        if code is not None:
            assert "$" not in code, f"{name}: compose would interpolate $ in the healthcheck"
            compile(code, f"{name}-healthcheck", "exec")


# --- the worker's healthcheck, run --------------------------------------------------------------

def _worker_check(path: Path) -> int:
    code = _python_of(_compose()["services"]["worker"]["healthcheck"])
    assert code is not None and code.count(ALIVE) == 1
    proc = subprocess.run([sys.executable, "-c", code.replace(ALIVE, str(path))],
                          capture_output=True, text=True, timeout=30)
    return proc.returncode


def test_worker_healthcheck_passes_on_a_fresh_alive_file(tmp_path: Path) -> None:
    alive = tmp_path / "alive"
    alive.touch()
    assert _worker_check(alive) == 0


def test_worker_healthcheck_fails_on_an_old_alive_file(tmp_path: Path) -> None:
    alive = tmp_path / "alive"
    alive.touch()
    old = time.time() - 60
    os.utime(alive, (old, old))
    assert _worker_check(alive) != 0


def test_worker_healthcheck_fails_without_an_alive_file(tmp_path: Path) -> None:
    assert _worker_check(tmp_path / "never-written") != 0


# --- the checker can fail ----------------------------------------------------------------------

BAD_COPIES = {
    "password not required": ("PASSWORD: ${ROBOCAL_DB_PASSWORD:?", "PASSWORD: ${ROBOCAL_DB_PASSWORD:-"),
    "token not required": ("${ROBOCAL_API_TOKEN:?", "${ROBOCAL_API_TOKEN-"),
    "postgres latest": ("image: postgres:15.", "image: postgres:latest #"),
    "postgres published": ("    volumes:\n      - robocal-pg:",
                           "    ports: ['5432:5432']\n    volumes:\n      - robocal-pg:"),
    "workbench on all interfaces": ('"127.0.0.1:8000:8000"', '"8000:8000"'),
    "workbench with solvers": ('ROBOCAL_WORKERS: "0"', 'ROBOCAL_WORKERS: "2"'),
    "database on localhost": ("@postgres:5432/", "@localhost:5432/"),
    "psycopg2 driver": ("URL: postgresql+psycopg://", "URL: postgresql+psycopg2://"),
    "worker pinned": ("  worker:\n", "  worker:\n    container_name: robocal-worker\n"),
    "worker not waiting for migrations": ("      workbench:\n        condition: service_healthy",
                                          "      workbench:\n        condition: service_started"),
    "unknown setting": ("ROBOCAL_WORKERS:", "ROBOCAL_SOLVERS: \"1\"\n      ROBOCAL_WORKERS:"),
    "healthcheck on another file": ("os.stat('/tmp/robocal-worker.alive')", "os.stat('/tmp/other.alive')"),
}


@pytest.mark.parametrize("label", sorted(BAD_COPIES))
def test_checker_refuses_a_broken_copy(label: str) -> None:
    old, new = BAD_COPIES[label]
    text = COMPOSE.read_text()
    assert old in text, f"the mutation {label!r} no longer applies to the compose file"
    bad = text.replace(old, new, 1)
    assert _problems(bad), f"the checker accepted a copy with {label}"


# --- docker compose itself, when installed ------------------------------------------------------

def _compose_cli() -> bool:
    if shutil.which("docker") is None:
        return False
    proc = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True, timeout=30)
    return proc.returncode == 0


def test_docker_compose_config_accepts_the_file() -> None:
    if not _compose_cli():
        pytest.skip("`docker compose` is not installed")
    env = {**os.environ, **SAMPLE_ENV}
    proc = subprocess.run(["docker", "compose", "-f", str(COMPOSE), "config", "-q"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    missing = {k: v for k, v in os.environ.items() if k not in REQUIRED_VARS}
    refused = subprocess.run(["docker", "compose", "-f", str(COMPOSE), "config", "-q"],
                             cwd=REPO, env=missing, capture_output=True, text=True, timeout=60)
    assert refused.returncode != 0 and "ROBOCAL_" in refused.stderr
