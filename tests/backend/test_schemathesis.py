"""The OpenAPI document against the real server: schemathesis generates requests from
`/openapi.json` of a running `robocal serve` (with a token and the demo data) and checks
every answer: no 5xx, status codes, content types, bodies and headers as documented, 405
with the right `Allow`, writes refused without the token, bad input refused.

Bounded for CI (examples per operation, a time budget, a fixed seed so that a failure
reproduces); `ROBOCAL_FUZZ_SEED` and `ROBOCAL_FUZZ_EXAMPLES` widen the search by hand.
`positive_data_acceptance` is left out: the schema cannot say everything the server
checks (a robot file's geometry, a CSV's content), so a schema-valid request may rightly be
refused with a 422 that names the field.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.backend.test_server import running_server
from tests.support import free_port

pytestmark = pytest.mark.slow

TOKEN = "fuzz-token"


def _schemathesis() -> list[str]:
    exe = Path(sys.executable).parent / "schemathesis"
    if not exe.exists():
        pytest.fail("schemathesis is not installed: it is in the test extra (pip install -e '.[test]')")
    return [str(exe)]


def test_the_running_server_keeps_its_openapi_promises(tmp_path: Path) -> None:
    seed = os.environ.get("ROBOCAL_FUZZ_SEED", "1")
    examples = os.environ.get("ROBOCAL_FUZZ_EXAMPLES", "25")
    report = tmp_path / "schemathesis.xml"
    with running_server(tmp_path / "data", tmp_path / "server.log", ROBOCAL_API_TOKEN=TOKEN,
                        ROBOCAL_SEED_DEMO="true", ROBOCAL_VIEWER_PORT=str(free_port())) as server:
        run = subprocess.run(
            _schemathesis() + ["run", f"{server.url}/openapi.json", "-H", f"Authorization: Bearer {TOKEN}",
                               "--checks", "all", "--exclude-checks", "positive_data_acceptance",
                               "--max-examples", examples, "--max-time", "150", "--seed", seed, "--workers", "2",
                               "--request-timeout", "30", "--no-color",
                               "--report", "junit", "--report-junit-path", str(report)],
            capture_output=True, text=True, timeout=600, cwd=tmp_path)
        log = server.output()
    out = run.stdout + run.stderr
    summary = out[out.rfind("SUMMARY"):] if "SUMMARY" in out else out[-3000:]
    assert run.returncode == 0, f"schemathesis found failures (seed {seed}):\n{out[-12000:]}"
    suite = ET.parse(report).getroot()
    assert int(suite.get("tests", 0)) >= 25, summary  # every operation was exercised
    assert (suite.get("failures"), suite.get("errors")) == ("0", "0"), summary
    cases = re.search(r"(\d+) generated, (\d+) passed", out)
    assert cases is not None and int(cases.group(1)) >= 500 and cases.group(1) == cases.group(2), summary
    assert " 500 " not in log and "Traceback" not in log, log[-6000:]
    print(f"schemathesis: {cases.group(1)} cases, all passed (seed {seed})")
