"""The seeds' experiments, simulated, judged by the criteria the issue states."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from robocal.experiments import seed000, seed002

pytestmark = pytest.mark.slow  # Monte-Carlo trials of the seeds' experiments: ~30 s


@pytest.fixture(scope="module")
def seed002_run():
    return seed002.run(trials=20, seed=0)


def test_seed002_full_model_near_the_noise_floor(seed002_run):
    ratio = np.array([t["schemes"]["full"]["rms"] / t["schemes"]["true"]["rms"] for t in seed002_run["trials"]])
    assert np.median(ratio) <= 1.10
    assert ratio.max() <= 1.25
    # and it is a real improvement over the nominal model
    for t in seed002_run["trials"]:
        assert t["schemes"]["full"]["rms"] < 0.1 * t["schemes"]["nominal"]["rms"]


def test_seed002_t10_beats_d10(seed002_run):
    wins = sum(t["schemes"]["t10"]["rms"] < t["schemes"]["d10"]["rms"] for t in seed002_run["trials"])
    assert wins >= 18
    assert seed002_run["summary"]["t10_beats_d10"] == wins


def test_seed002_target_correction_as_good_as_full(seed002_run):
    for t in seed002_run["trials"]:
        assert t["schemes"]["target"]["rms"] <= 1.2 * t["schemes"]["full"]["rms"]
        assert all(t["ik_converged"].values())


def test_seed002_noise_floor_is_the_tracker(seed002_run):
    floor = [t["schemes"]["true"]["rms"] for t in seed002_run["trials"]]
    # RMS of a 3D Gaussian with σ = 0.02 per axis over 25 points: 0.02·√3 ± ~10 %
    assert np.median(floor) == pytest.approx(0.02 * np.sqrt(3), rel=0.1)
    for t in seed002_run["trials"]:
        assert t["vs_true"]["true"]["max"] < 1e-6
        assert set(t["schemes"]) == set(seed002.SCHEMES)
        assert set(t["schemes"]["full"]) == set(seed002.STAT_KEYS)


def test_seed000_error_falls_with_measurements():
    out = seed000.run(trials=4, seed=0)
    rows = {r["n"]: r for r in out["summary"]["by_n"]}
    assert rows[15]["position_mean_mm"] < 0.5 * rows[6]["position_mean_mm"]
    assert rows[15]["orientation_mean_rad"] < rows[6]["orientation_mean_rad"]
    # with 15 poses the model error is below the measurement noise (U[-0.1, 0.1] per axis)
    assert rows[15]["vs_true_position_mean_mm"] < 0.1
    assert rows[15]["O1"] > rows[6]["O1"]


def test_cli_experiment_json_shape():
    out = subprocess.run([sys.executable, "-m", "robocal.cli", "experiment", "seed002", "--trials", "1", "--json"],
                         capture_output=True, text=True, check=True)
    payload = json.loads(out.stdout)
    trial = payload["trials"][0]
    assert trial["seed"] == 0
    assert set(trial["schemes"]) == {"nominal", "frames", "full", "d10", "t10", "target", "true"}
    assert set(trial["schemes"]["d10"]) == {"mean", "rms", "std", "max", "p95", "mae_x", "mae_y", "mae_z"}
    assert "vs_true" in trial and "summary" in payload


def test_iso9283_cycles_accuracy_and_repeatability():
    from robocal.experiments import iso9283

    out = iso9283.run(seed=1)
    s = out["schemes"]
    assert all(v["ik_converged"] for v in s.values())
    # repeatability is the robot's and the tracker's, whatever the controller model:
    # l = |3D Gaussian| with σ = √(0.02² + 0.02²) per axis: mean 1.596σ, std 0.673σ,
    # RP = l̄ + 3 S_l ≈ 3.62σ ≈ 0.102 mm (30 cycles: the estimate scatters by ~15 %)
    sigma = np.hypot(0.02, 0.02)
    rp = [v["RP_max"] for v in s.values()]
    assert np.allclose(rp, rp[0], rtol=0, atol=0.02)
    assert 0.8 * 3.62 * sigma < rp[0] < 1.4 * 3.62 * sigma
    # accuracy: the full model takes AP down to the noise of a 30-cycle mean, D-10/T-10 in between
    assert s["full"]["AP_max"] < 0.05
    assert s["full"]["AP_max"] < s["t10"]["AP_max"] < s["nominal"]["AP_max"]
    assert s["d10"]["AP_max"] < s["nominal"]["AP_max"]
    assert len(s["nominal"]["points"]) == 5 and s["nominal"]["points"][0]["n_cycles"] == 30
