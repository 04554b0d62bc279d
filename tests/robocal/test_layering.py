"""The library stands alone: every `robocal` module imports with the service's packages made
unimportable (a notebook or a controller PC has numpy and scipy, not FastAPI)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

SERVICE_PACKAGES = ("fastapi", "starlette", "sqlalchemy", "alembic", "uvicorn", "pydantic", "pydantic_settings",
                    "jinja2", "viser", "plotly", "multipart", "httpx", "backend", "frontend", "migrations",
                    "robocal_workbench")

PROGRAM = textwrap.dedent("""
    import importlib, importlib.abc, pkgutil, sys

    BLOCKED = set(sys.argv[1].split(","))

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"blocked for this test: {name}")
            return None

    sys.meta_path.insert(0, Block())
    import robocal
    names = [m.name for m in pkgutil.walk_packages(robocal.__path__, "robocal.")]
    for name in names:
        importlib.import_module(name)
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    assert not leaked, leaked
    print(len(names))
""")


def test_every_robocal_module_imports_without_the_service_packages() -> None:
    run = subprocess.run([sys.executable, "-c", PROGRAM, ",".join(SERVICE_PACKAGES)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-4000:]
    assert int(run.stdout.split()[-1]) >= 30  # the walk found the package's modules


def test_the_blocker_does_block() -> None:
    """The check above can fail: importing a blocked package under the same finder raises."""
    program = PROGRAM.replace("import robocal\n", "import robocal\nimport fastapi\n")
    run = subprocess.run([sys.executable, "-c", program, ",".join(SERVICE_PACKAGES)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode != 0 and "blocked for this test: fastapi" in run.stderr
