"""The error plots read well, in Debian's Chromium against the seeded demo (`demo_workbench`).

1. The comparison of the UR5's three demo runs: every plot's traces are named by the series'
   labels ("before (nominal)", "#5 direct (24)", …; never "trace …") and shown in a legend;
   the calibrated-only histogram has bins of its own, narrower than the API's shared ones, with
   counts equal to numpy's histogram of the API's per-point |e| on those edges; the ECDF
   curves are the API's sorted |e| against i/n (monotone, ending at exactly 1); hovering a bar
   names the series, the bin range and the count; the per-point log axis has ≥ 3 tick labels.
2. A run page (UR5, direct (24)): a histogram of |e| before / after whose counts equal numpy's
   on the page's edges; the per-point log axis has ≥ 3 tick labels; the residual components
   are per-axis histograms (≤ 60 bars a trace, each summing to the validation poses); the
   convergence plot marks every rise of the cost and says that rejected trial steps are not
   in the history.
3. At 800 px and 1400 px wide, every table of the compare and run pages sits in its own
   horizontal scroll container, and no panel (nor the page) overflows: wide content scrolls
   inside the container instead of being clipped.
Screenshots: docs/screenshots/compare.png and docs/screenshots/run.png.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from .conftest import Workbench

BEFORE = "before (nominal)"


def check(r: httpx.Response, status: int = 200) -> Any:
    assert r.status_code == status, (f"{r.request.method} {r.request.url}: expected {status}, "
                                     f"got {r.status_code}: {r.text}")
    return r.json()


@pytest.fixture(scope="module")
def demo(demo_workbench: Workbench) -> dict[str, Any]:
    """The demo's runs once every job finished: {"bench", "runs" (by robot name, by scheme)}."""
    bench = demo_workbench
    deadline = time.monotonic() + 240
    with bench.api() as c:
        while True:
            runs = check(c.get("/api/runs"))["items"]
            if len(runs) == 6 and all(r["status"] in ("succeeded", "failed", "cancelled") for r in runs):
                break
            assert time.monotonic() < deadline, f"demo runs not finished: {[(r['id'], r['status']) for r in runs]}"
            time.sleep(1)
        robots = {r["id"]: r["name"] for r in check(c.get("/api/robots"))["items"]}
    assert all(r["status"] == "succeeded" for r in runs), [(r["id"], r["status"]) for r in runs]
    by_robot: dict[str, dict[str, dict]] = {}
    for r in runs:
        by_robot.setdefault(robots[r["robot_id"]], {})[r["scheme"]] = r
    return {"bench": bench, "runs": by_robot}


def open_ready(page, url: str, width: int = 1280) -> None:
    page.set_viewport_size({"width": width, "height": 800})
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=60_000)


def traces(page, plot_id: str) -> list[dict]:
    """The plot's traces as Plotly holds them (gd.data), with the legend's state."""
    return page.evaluate("""id => { const gd = document.getElementById(id);
        return gd.data.map(t => ({type: t.type, name: t.name, meta: t.meta || null,
            x: t.x ? Array.from(t.x) : [], y: t.y ? Array.from(t.y) : [],
            customdata: t.customdata ? Array.from(t.customdata, c => Array.isArray(c) ? Array.from(c) : c) : null,
            showlegend: gd._fullData.find(f => f.index === gd.data.indexOf(t)).showlegend && gd._fullLayout.showlegend,
            marker: t.marker ? {color: t.marker.color} : null})); }""", plot_id)


def tick_labels(page, plot_id: str, axis: str = "y") -> list[str]:
    return page.evaluate("""([id, a]) => Array.from(document.querySelectorAll('#' + id + ' .' + a + 'tick text'))
        .map(t => t.textContent.trim()).filter(Boolean)""", [plot_id, axis])


def norms(errors: list[list[float]]) -> np.ndarray:
    return np.linalg.norm(np.asarray(errors, dtype=float), axis=1)


def edges_of(customdata: list[list[float]]) -> np.ndarray:
    """Contiguous bin edges from [lo, hi] pairs (asserting they are contiguous)."""
    lo = np.array([c[0] for c in customdata])
    hi = np.array([c[1] for c in customdata])
    np.testing.assert_allclose(lo[1:], hi[:-1], rtol=0, atol=1e-12)
    return np.append(lo, hi[-1])


# --- 1. the comparison --------------------------------------------------------------------

def test_compare_plots_name_the_schemes_and_resolve_them(page, page_errors, demo, screenshots_dir: Path) -> None:
    bench, runs = demo["bench"], demo["runs"]["UR5"]
    ids = sorted(r["id"] for r in runs.values())
    with bench.api() as c:
        comparison = check(c.get("/api/runs/compare", params={"ids": ",".join(map(str, ids))}))
    labels = {"before": BEFORE} | {str(r["id"]): f"#{r['id']} {r['scheme_label']}" for r in runs.values()}
    assert {r["scheme_label"] for r in runs.values()} == {"full", "direct (24)", "re-identified (24)"}
    n_poses = len(comparison["pose_ids"])
    assert n_poses == 200
    open_ready(page, f"{bench.url}/compare?ids={','.join(map(str, ids))}")

    # legends: the series' labels, in the plots and above the table; no "trace" anywhere
    assert "trace" not in page.text_content("#compare-legend")
    for plot_id in ("hist-norm", "hist-x", "hist-y", "hist-z", "plot-ecdf", "plot-mae", "plot-per-point"):
        shown = traces(page, plot_id)
        assert sorted(t["name"] for t in shown) == sorted(labels.values()), (plot_id, [t["name"] for t in shown])
        assert all(t["showlegend"] for t in shown), plot_id
        assert all(t["meta"][1] == t["name"] == labels[t["meta"][0]] for t in shown), plot_id
        legend = page.evaluate("id => Array.from(document.querySelectorAll('#' + id + ' .legend .legendtext'))"
                               ".map(t => t.textContent)", plot_id)
        assert sorted(legend) == sorted(labels.values()), (plot_id, legend)
        assert not any("trace" in name.lower() for name in legend), (plot_id, legend)

    # the calibrated-only panel: the runs only, bins of its own, numpy's counts on them
    api_width = float(np.diff(comparison["histograms"]["norm"]["edges"])[0])
    calibrated = traces(page, "hist-calibrated")
    assert sorted(t["name"] for t in calibrated) == sorted(v for k, v in labels.items() if k != "before")
    assert all(t["type"] == "bar" for t in calibrated)
    colors = {t["marker"]["color"] for t in calibrated}
    assert len(colors) == len(calibrated) and all(c.startswith("#") for c in colors), colors   # distinct, opaque
    for t in calibrated:
        edges = edges_of(t["customdata"])
        widths = np.diff(edges)
        np.testing.assert_allclose(widths, widths[0], rtol=1e-9)
        assert widths[0] < api_width / 4, f"calibrated bins {widths[0]} mm, shared bins {api_width} mm"
        assert len(widths) <= 40
        expected, _ = np.histogram(norms(comparison["errors_mm"][t["meta"][0]]), bins=edges)
        assert t["y"] == expected.tolist(), t["name"]
        assert sum(t["y"]) == n_poses
        np.testing.assert_allclose(t["x"], (edges[:-1] + edges[1:]) / 2, rtol=0, atol=1e-12)

    # the ECDF: the API's sorted |e| against i/n, from 0 to exactly 1
    for t in traces(page, "plot-ecdf"):
        x, y = np.array(t["x"]), np.array(t["y"])
        assert np.all(np.diff(x) >= 0) and np.all(np.diff(y) >= 0), t["name"]
        assert y[0] == 0 and y[-1] == 1, (t["name"], y[0], y[-1])
        np.testing.assert_allclose(x[1:], np.sort(norms(comparison["errors_mm"][t["meta"][0]])), rtol=0, atol=1e-12)
        np.testing.assert_allclose(y[1:], np.arange(1, n_poses + 1) / n_poses, rtol=0, atol=1e-15)
    assert len(tick_labels(page, "plot-ecdf", "x")) >= 3

    # hovering a calibrated bar names the series, the bin and the count
    t0 = calibrated[0]
    k = int(np.argmax(t0["y"]))
    box = page.evaluate("""([k]) => { const p = document.querySelectorAll('#hist-calibrated g.trace.bars')[0]
        .querySelectorAll('g.point')[k].getBoundingClientRect();
        return [p.x + p.width / 2, p.y + p.height / 2]; }""", [k])
    page.mouse.move(*box)
    page.wait_for_selector("#hist-calibrated .hoverlayer .hovertext")
    hover = page.text_content("#hist-calibrated .hoverlayer")
    lo, hi = t0["customdata"][k]
    assert t0["name"] in hover and f"{t0['y'][k]} pose(s)" in hover, hover
    assert f"{lo:.4g}" in hover and f"{hi:.4g}" in hover, (hover, lo, hi)

    # the per-point plot's log axis: readable ticks (not a single "1")
    ticks = tick_labels(page, "plot-per-point")
    assert len(ticks) >= 3, ticks
    page.mouse.move(0, 0)
    assert not page_errors.exceptions, page_errors.exceptions
    page.screenshot(path=str(screenshots_dir / "compare.png"), full_page=True)


# --- 2. the run page ----------------------------------------------------------------------

def test_run_page_histograms_ticks_and_convergence(page, page_errors, demo, screenshots_dir: Path) -> None:
    bench = demo["bench"]
    run_id = demo["runs"]["UR5"]["d10"]["id"]
    with bench.api() as c:
        run = check(c.get(f"/api/runs/{run_id}"))
    v = run["result"]["validation"]
    n_poses = v["n_poses"]
    open_ready(page, f"{bench.url}/runs/{run_id}")
    page.wait_for_selector("#plot-hist .main-svg")

    # the histogram of |e| before / after: numpy's counts on the page's (log-spaced) edges
    hist = traces(page, "plot-hist")
    assert [t["name"] for t in hist] == [BEFORE, f"after ({run['scheme_label']})"]
    for t, errors in zip(hist, (v["errors_before_mm"], v["errors_after_mm"]), strict=True):
        assert t["type"] == "bar"
        edges = edges_of(t["customdata"])
        ratios = edges[1:] / edges[:-1]
        assert np.all((ratios > 1.3) & (ratios < 1.7)), edges   # log-spaced (1, 1.5, 2, 3, 5, 7 × 10^k)
        expected, _ = np.histogram(norms(errors), bins=edges)
        assert t["y"] == expected.tolist() and sum(t["y"]) == n_poses, t["name"]
    assert len(tick_labels(page, "plot-hist", "x")) >= 3

    # the per-point plot: ≥ 3 tick labels on its log axis
    ticks = tick_labels(page, "plot-residuals")
    assert len(ticks) >= 3, ticks

    # residual components: per-axis histograms, not one bar per pose
    xyz = traces(page, "plot-residuals-xyz")
    assert [t["name"] for t in xyz] == ["ex", "ey", "ez"]
    after = np.asarray(v["errors_after_mm"])
    for k, t in enumerate(xyz):
        assert t["type"] == "scatter" or len(t["x"]) <= 60, (t["name"], len(t["x"]))
        edges = edges_of(t["customdata"])
        expected, _ = np.histogram(after[:, k], bins=edges)
        assert t["y"] == expected.tolist() and sum(t["y"]) == n_poses, t["name"]

    # convergence: every rise of the cost marked, and the note says what the history holds
    history = run["result"]["fit"]["history"]
    rises = sum(b > a * (1 + 1e-9) for a, b in itertools.pairwise(history))
    marked = page.evaluate("""() => { const t = document.getElementById('plot-history').data[0];
        return Array.from(t.marker.color).filter(c => c === '#b3261e').length; }""")
    assert marked == rises
    note = page.text_content("#history-hint")
    assert "rejected" in note and "stages" in note, note
    assert len(tick_labels(page, "plot-history")) >= 3
    assert not page_errors.exceptions, page_errors.exceptions
    page.screenshot(path=str(screenshots_dir / "run.png"), full_page=True)


# --- 3. responsive tables -----------------------------------------------------------------

OVERFLOW = """() => {
    const scrolls = (el) => ['auto', 'scroll'].includes(getComputedStyle(el).overflowX)
        && !el.classList.contains('panel');
    const name = (el) => el.tagName.toLowerCase() + (el.id ? '#' + el.id : '')
        + (el.className ? '.' + String(el.className).split(' ').join('.') : '');
    const tables = Array.from(document.querySelectorAll('main table')).filter(t => t.offsetParent !== null);
    const out = tables.map(t => {
        let el = t.parentElement, scroller = null; const overflowing = [];
        while (el && el !== document.body) {
            if (!scroller && scrolls(el)) scroller = el;
            else if (scroller && el.scrollWidth > el.clientWidth + 1) overflowing.push(name(el));
            el = el.parentElement;
        }
        return {table: name(t), scroller: scroller && name(scroller), overflowing,
                width: t.scrollWidth, visible: scroller ? scroller.clientWidth : null};
    });
    const panels = Array.from(document.querySelectorAll('main .panel'))
        .filter(p => p.scrollWidth > p.clientWidth + 1).map(name);
    return {tables: out, panels, page: [document.documentElement.scrollWidth, window.innerWidth]};
}"""


@pytest.mark.parametrize("width", [800, 1400])
def test_tables_scroll_inside_their_panels(page, demo, width: int) -> None:
    bench = demo["bench"]
    ur5 = demo["runs"]["UR5"]
    ids = ",".join(str(r["id"]) for r in ur5.values())
    pages = (f"/compare?ids={ids}", f"/runs/{ur5['t10']['id']}", f"/runs/{demo['runs']['RS010N']['t10']['id']}")
    for url in (bench.url + p for p in pages):
        open_ready(page, url, width)
        page.wait_for_timeout(300)   # Plotly's responsive relayout
        found = page.evaluate(OVERFLOW)
        assert len(found["tables"]) >= 2, (url, found)
        for t in found["tables"]:
            assert t["scroller"], f"{url} at {width} px: {t['table']} has no scroll container of its own"
            assert not t["overflowing"], f"{url} at {width} px: {t['table']} overflows {t['overflowing']}"
        assert not found["panels"], f"{url} at {width} px: panels overflow {found['panels']}"
        assert found["page"][0] <= found["page"][1], f"{url} at {width} px: the page scrolls sideways {found['page']}"
