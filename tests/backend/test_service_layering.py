"""The service's own layering: no import cycle among `backend/services/*` (imports inside
functions count too), and the dashboard converts no units — it shows the API's values in the
units the API names."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.databases("sqlite")  # no database: the import structure

SERVICES = Path(__file__).resolve().parents[2] / "backend" / "services"
STATIC = Path(__file__).resolve().parents[2] / "frontend" / "static"


def service_imports() -> dict[str, set[str]]:
    """module -> the service modules it imports (anywhere in the module)."""
    names = {p.stem for p in SERVICES.glob("*.py") if p.stem != "__init__"}
    graph: dict[str, set[str]] = {}
    for path in SERVICES.glob("*.py"):
        if path.stem == "__init__":
            continue
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                module = node.module or ""
                if node.level == 1:
                    deps |= {module.split(".")[0]} & names if module else {a.name for a in node.names} & names
                elif module.startswith("robocal_workbench.backend.services."):
                    deps.add(module.split(".")[3])
            elif isinstance(node, ast.Import):
                deps |= {a.name.split(".")[3] for a in node.names
                         if a.name.startswith("robocal_workbench.backend.services.")}
        graph[path.stem] = deps - {path.stem}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == "open":
                found.append(path[path.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, path + [dep])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return found


def test_no_import_cycle_among_the_services() -> None:
    graph = service_imports()
    assert {"runs", "campaigns", "iso9283", "exports"} <= set(graph)
    assert "runs" not in graph["campaigns"]           # the cycle ISO 9283 made, gone with its own module
    assert cycles(graph) == [], cycles(graph)


def test_the_cycle_check_can_fail() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]


UNIT_CODE = re.compile(r"RAD2DEG|DEG2RAD|Math\.PI|180\s*/|/\s*180|displayParam|deg3\b")


@pytest.mark.parametrize("script", sorted(p.name for p in STATIC.glob("*.js")))
def test_the_dashboard_converts_no_units(script: str) -> None:
    text = (STATIC / script).read_text(encoding="utf-8")
    assert not UNIT_CODE.findall(text), f"{script} converts units: {UNIT_CODE.findall(text)}"
    assert '["frames", "full"' not in text, f"{script} lists the schemes itself (GET /api/schemes has them)"
