"""The distribution installs the library as `robocal` and the workbench under one namespace,
`robocal_workbench` (backend, frontend, migrations): a user's environment gets no top-level
`backend`, `frontend` or `migrations` package to collide with anything else so named."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytestmark = pytest.mark.databases("sqlite")  # no database: what the wheel holds

REPO = Path(__file__).resolve().parents[2]
MAPPED = {"backend": "robocal_workbench.backend", "frontend": "robocal_workbench.frontend",
          "migrations": "robocal_workbench.migrations"}


def _setuptools() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def test_every_package_folder_is_listed_under_its_installed_name() -> None:
    folders = {str(p.parent.relative_to(REPO)).replace("/", ".")
               for top in ("robocal", *MAPPED) for p in (REPO / top).rglob("__init__.py")
               if "__pycache__" not in p.parts}
    installed = set()
    for name in folders:
        top, _, rest = name.partition(".")
        installed.add(f"{MAPPED[top]}.{rest}".rstrip(".") if top in MAPPED else name)
    assert set(_setuptools()["packages"]) == installed
    assert _setuptools()["package-dir"] == {v: k for k, v in MAPPED.items()}


def test_the_environment_has_no_top_level_backend() -> None:
    """Run outside the repository (its folders are not on the path there)."""
    program = ("import importlib.util as u; import robocal_workbench.backend.main, robocal_workbench.frontend; "
               "print([n for n in ('backend', 'frontend', 'migrations') if u.find_spec(n)])")
    run = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, cwd="/", timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"
