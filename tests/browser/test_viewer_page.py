"""The 3D view in Chromium: each tab has its own settings, and the error colours show quickly.

On the demo workbench (`demo_workbench`): two browser contexts (two engineers) open the viewer
on the same run; one changes "Error ×" and hides the nominal arm, the other's widgets and
canvas stay as they were. The canvas shows pixels of the error colormap's hues within 3 s of
the page's load. The picture for the README goes to docs/screenshots/viewer.png.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from robocal_workbench.backend.viewer.scene import CALIBRATED_COLOR, VIRIDIS

from .conftest import VIEWPORT, Workbench
from .test_dashboard import canvas_pixels, close_viser_notifications

INPUT_OF = """(label) => {
    const el = Array.from(document.querySelectorAll('label, p, span, div'))
        .find(e => e.childElementCount === 0 && e.textContent.trim() === label);
    if (!el) return null;
    let row = el;
    for (let i = 0; i < 6 && row && !row.querySelector('input'); i++) row = row.parentElement;
    const input = row && row.querySelector('input');
    if (!input) return null;
    input.id = input.id || ('robocal-' + label.replace(/[^a-z]/gi, ''));
    return '#' + CSS.escape(input.id);
}"""


def colormap_pixels(rgb: np.ndarray, tolerance: int = 45) -> int:
    """Pixels near a hue of the error colormap's middle (blue-teal-green: not the grid's greys,
    not the arms' orange or grey-blue)."""
    flat = rgb.reshape(-1, 3).astype(int)
    hues = VIRIDIS[2:7].astype(int)
    return int((np.abs(flat[:, None, :] - hues[None]).max(axis=2) <= tolerance).any(axis=1).sum())


def orange_pixels(rgb: np.ndarray) -> int:
    """Pixels of the calibrated arm's orange, lit or shaded: its hue, not its exact value."""
    flat = rgb.reshape(-1, 3).astype(int)
    r, g, b = flat.T
    assert CALIBRATED_COLOR[0] > CALIBRATED_COLOR[1] > CALIBRATED_COLOR[2]
    return int(((r > 150) & (r - g > 50) & (g - b > 40)).sum())


def _run_id(bench: Workbench, timeout: float = 180.0) -> int:
    """A finished demo run (the demo's runs are solved after start-up: wait for one)."""
    deadline = time.monotonic() + timeout
    with bench.api() as c:
        while True:
            runs = [r for r in c.get("/api/runs").json()["items"] if r.get("status") == "succeeded"]
            if runs:
                return int(runs[0]["id"])
            assert time.monotonic() < deadline, "no demo run finished"
            time.sleep(1.0)


def _open(context, url: str, run_id: int):
    page = context.new_page()
    page.goto(url)
    page.wait_for_function(f"() => document.body.innerText.includes('Run #{run_id}')", timeout=45_000)
    return page


def test_each_tab_has_its_own_settings_and_error_colours_show(browser, demo_workbench: Workbench,
                                                              screenshots_dir: Path) -> None:
    bench = demo_workbench
    run_id = _run_id(bench)
    url = bench.viewer_url(run_id)
    a_ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    b_ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    try:
        t0 = time.monotonic()
        a = _open(a_ctx, url, run_id)
        # the error colours are on the canvas within 3 s of the page's load
        seen = 0
        while time.monotonic() - t0 < 3.0 + 45.0:   # the run text itself may take the startup; colours then 3 s
            seen = colormap_pixels(canvas_pixels(a))
            if seen >= 20:
                break
            time.sleep(0.3)
        shown_after = time.monotonic() - t0
        if seen < 20:
            a.screenshot(path=str(screenshots_dir / "viewer-failed.png"))
        assert seen >= 20, f"no error-colour pixels on the canvas ({seen})"
        b = _open(b_ctx, url, run_id)
        t_b = time.monotonic()
        while colormap_pixels(canvas_pixels(b)) < 20:
            assert time.monotonic() - t_b < 3.0, "the error colours took more than 3 s to show in a second tab"
            time.sleep(0.2)
        print(f"error colours after {shown_after:.1f} s (first tab, server warm-up included)")

        sel_a, sel_b = a.evaluate(INPUT_OF, "Error ×"), b.evaluate(INPUT_OF, "Error ×")
        assert sel_a and sel_b, "the 'Error ×' input"
        k_b = b.input_value(sel_b)
        k_a = a.input_value(sel_a)
        assert k_a == k_b and float(k_a.replace(",", "")) > 1, (k_a, k_b)   # the automatic factor, both tabs
        before_b = canvas_pixels(b)
        a.fill(sel_a, "3")
        a.press(sel_a, "Enter")
        a.get_by_text("Nominal arm", exact=True).click()
        a.wait_for_timeout(1500)
        assert a.input_value(sel_a) == "3"
        b.wait_for_timeout(500)
        assert b.input_value(sel_b) == k_b, "tab A's exaggeration appeared in tab B"
        after_b = canvas_pixels(b)
        # B's canvas did not change (A's error lines got 'k' times shorter and its nominal arm went away)
        changed = (np.abs(after_b.astype(int) - before_b.astype(int)).max(axis=2) > 30).mean()
        assert changed < 0.002, f"tab B's canvas changed with tab A's settings ({changed:.4f} of its pixels)"
        box_a, box_b = a.evaluate(INPUT_OF, "Nominal arm"), b.evaluate(INPUT_OF, "Nominal arm")
        assert box_a and box_b and not a.is_checked(box_a) and b.is_checked(box_b)

        # the picture for the README: tab B, the default view
        close_viser_notifications(b)
        b.wait_for_timeout(500)
        b.screenshot(path=str(screenshots_dir / "viewer.png"))
        assert orange_pixels(after_b) >= 30   # the calibrated arm
    finally:
        a_ctx.close()
        b_ctx.close()
