"""Fixtures of the browser tests: the real workbench and a real Chromium.

* `workbench`: `robocal serve --host 127.0.0.1 --port <free> --data-dir <tmp>` in a subprocess
  (own process group, log in the temporary directory), environment ROBOCAL_VIEWER_PORT=<free>,
  ROBOCAL_WORKERS=1, ROBOCAL_SEED_DEMO=false; `demo_workbench`: the same on another data
  directory with the demo seeded, as `make start` does on a fresh machine. Both wait for
  `GET /api/health` and are stopped with SIGTERM (then SIGKILL of the group) at the end.
* `browser`: Debian's Chromium (`/usr/bin/chromium`, never `playwright install`), headless,
  with the flags of /work/shared/TESTING.md and SwiftShader WebGL for the viser view.
  Without Chromium the tests are SKIPPED with a loud reason, unless ROBOCAL_REQUIRE_BROWSER=1
  (set by `.ci/run`): then they FAIL.
* `page`: a fresh browser context per test (1280 x 800); every request it makes (HTTP and
  websockets, every page of the context) is appended to the session's `request_log`, which
  `test_no_request_leaves_the_workbench` checks.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from tests.support import free_port, robocal_command, wait_healthy

CHROMIUM = Path(os.environ.get("ROBOCAL_CHROMIUM", "/usr/bin/chromium"))   # Debian's; override for odd layouts
REQUIRE_ENV = "ROBOCAL_REQUIRE_BROWSER"
MISSING_REASON = ("Chromium not installed: apt-get install -y chromium "
                  f"({CHROMIUM} is missing; the browser tests of tests/browser did NOT run; .ci/run installs it "
                  f"and sets {REQUIRE_ENV}=1 so that CI fails instead)")
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
]
VIEWPORT = {"width": 1280, "height": 800}
REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "docs" / "screenshots"

_skipped_for_browser: list[str] = []
STARTED: list[Workbench] = []   # every workbench of the session (their ports are the allowed ones)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "browser: needs Chromium (/usr/bin/chromium) and Playwright")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    for item in items:
        if here in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.browser)
            item.add_marker(pytest.mark.slow)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.skipped and "Chromium not installed" in str(report.longrepr):
        _skipped_for_browser.append(report.nodeid)


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    if _skipped_for_browser:
        terminalreporter.write_sep("!", "BROWSER TESTS SKIPPED", red=True, bold=True)
        terminalreporter.write_line(f"{len(_skipped_for_browser)} browser test(s) did not run: {MISSING_REASON}",
                                    red=True, bold=True)


def _missing_browser(reason: str) -> None:
    if os.environ.get(REQUIRE_ENV, "").strip() not in ("", "0", "false", "no"):
        pytest.fail(f"{REQUIRE_ENV} is set but the browser cannot run: {reason}", pytrace=False)
    pytest.skip(reason)


# --- the workbench ------------------------------------------------------------------------

@dataclass
class Workbench:
    """A running `robocal serve`: its address, its viewer's configured port, its log."""

    data_dir: Path
    log: Path
    port: int
    viewer_port: int
    popen: subprocess.Popen = field(repr=False)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def api(self) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=30)

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def viewer_url(self, run_id: int | None = None) -> str:
        """The viewer's address (the port may be the next free one), after `POST /api/viewer`
        showed `run_id` when one is given."""
        if run_id is None:
            r = httpx.get(f"{self.url}/api/viewer", timeout=30)
        else:
            r = httpx.post(f"{self.url}/api/viewer", json={"run_id": run_id}, timeout=30)
        assert r.status_code == 200, f"/api/viewer {run_id}: {r.status_code} {r.text}"
        return r.json()["url"]

    def allowed_ports(self) -> set[int]:
        """The app's port and the viewer's (configured, and the one /api/viewer reports)."""
        ports = {self.port, self.viewer_port}
        try:
            from urllib.parse import urlsplit

            ports.add(urlsplit(self.viewer_url()).port or 80)
        except Exception:  # noqa: BLE001 - no viewer: only the configured port is allowed
            pass
        return ports

    def wait_healthy(self, timeout: float = 90.0) -> None:
        wait_healthy(self.url, self.popen, self.output, timeout)

    def stop(self) -> None:
        """SIGTERM (as systemd or docker do), then SIGKILL of whatever is left of the group."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(20)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, signal.SIGKILL)
        self.popen.wait(20)


def start_workbench(root: Path, *, seed_demo: bool) -> Workbench:
    data_dir = root / "data"
    log = root / "serve.log"
    port, viewer_port = free_port(), free_port()
    while viewer_port == port:
        viewer_port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROBOCAL_")}
    env.update(ROBOCAL_VIEWER_PORT=str(viewer_port), ROBOCAL_WORKERS="1",
               ROBOCAL_SEED_DEMO="true" if seed_demo else "false", OPENBLAS_NUM_THREADS="1")
    with open(log, "ab") as out:
        popen = subprocess.Popen(
            robocal_command() + ["serve", "--host", "127.0.0.1", "--port", str(port), "--data-dir", str(data_dir)],
            env=env, cwd=root, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    bench = Workbench(data_dir=data_dir, log=log, port=port, viewer_port=viewer_port, popen=popen)
    STARTED.append(bench)
    try:
        bench.wait_healthy()
    except BaseException:
        bench.stop()
        raise
    return bench


@pytest.fixture(scope="session")
def workbench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workbench]:
    """An empty workbench (no demo), one solver process."""
    bench = start_workbench(tmp_path_factory.mktemp("workbench"), seed_demo=False)
    try:
        yield bench
    finally:
        bench.stop()


@pytest.fixture(scope="session")
def demo_workbench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workbench]:
    """A fresh workbench whose empty database got the demo (RS010N and UR5, three campaigns, six runs)."""
    bench = start_workbench(tmp_path_factory.mktemp("demo-workbench"), seed_demo=True)
    try:
        yield bench
    finally:
        bench.stop()


# --- the browser --------------------------------------------------------------------------

@dataclass
class RequestLog:
    """Every URL a test page asked for: (test id, kind, url)."""

    entries: list[tuple[str, str, str]] = field(default_factory=list)
    benches: list[Workbench] = field(default_factory=list)


@pytest.fixture(scope="session")
def request_log() -> RequestLog:
    return RequestLog()


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not CHROMIUM.exists():
        _missing_browser(MISSING_REASON)
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        _missing_browser(f"Playwright for Python is not installed ({exc}): pip install -e '.[test]'")
    # Playwright launches with a fresh temporary profile (--user-data-dir) of its own
    with sync_playwright() as pw:
        try:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        except Exception as exc:  # noqa: BLE001 - a broken install is the same as a missing one
            _missing_browser(f"Chromium at {CHROMIUM} does not start under Playwright: {exc}")
        try:
            yield browser
        finally:
            browser.close()


@dataclass
class PageErrors:
    """Uncaught exceptions and console errors of a test's pages."""

    exceptions: list[str] = field(default_factory=list)
    console: list[str] = field(default_factory=list)


@pytest.fixture
def page_errors() -> PageErrors:
    return PageErrors()


@pytest.fixture
def page(browser, request_log: RequestLog, page_errors: PageErrors, request: pytest.FixtureRequest):
    """A page in a fresh context; its requests (websockets included) go to `request_log`."""
    context = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    test = request.node.nodeid

    def watch(p) -> None:
        p.on("websocket", lambda ws: request_log.entries.append((test, "websocket", ws.url)))
        p.on("pageerror", lambda exc: page_errors.exceptions.append(f"{p.url}: {exc}"))
        p.on("console", lambda msg: msg.type == "error" and page_errors.console.append(f"{p.url}: {msg.text}"))

    context.on("request", lambda r: request_log.entries.append((test, r.resource_type, r.url)))
    context.on("page", watch)
    context.set_default_timeout(30_000)
    pg = context.new_page()
    try:
        yield pg
    finally:
        context.close()


@pytest.fixture(scope="session")
def screenshots_dir() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
