"""Stored run results take the typed result's format (robocal.report.RunResult.as_dict()):
angles in deg on every parameter row and redundancy coefficient, statistics with an int
`n` and both orientation keys, no histograms (the comparison computes them), and the
calibrated robot file the scheme gives the controller — built here from the run's robot
row and the result's parameter rows. Summaries get the runs' validation key. Campaigns'
noise records (`meta.simulated.instrument`, `meta.pose_noise`) show `rotation_sigma_deg`
instead of `rotation_sigma_rad`, as every answer shows angles in deg.

The conversions are a copy frozen with this revision (a migration does not follow later
code); the robot file is robocal's own reader and writer.

Revision ID: 3f8a61c2d9e4
Revises: 9c41d6e2a5f7
Create Date: 2026-12-14 23:30:00
"""

from __future__ import annotations

import hashlib
import json
import math
from typing import Any

import numpy as np
import sqlalchemy as sa
from alembic import op

from robocal.io.robot_file import robot_from_dict, robot_to_dict

revision = '3f8a61c2d9e4'
down_revision = '9c41d6e2a5f7'
branch_labels = None
depends_on = None

DEG_PER_RAD = 180.0 / math.pi
HISTOGRAM_BINS = 20
STAT_KEYS = ("mean", "rms", "std", "max", "p95") + tuple(f"{s}_{a}" for s in ("mae", "mean", "rms", "std", "max")
                                                          for a in "xyz")


# --- the conversions, frozen ------------------------------------------------------------------
def _to_deg(value: float, unit: str) -> float:
    return value * DEG_PER_RAD if unit == "rad" else value


def _from_deg(value: float, unit: str) -> float:
    return value / DEG_PER_RAD if unit == "deg" else value


def _describe(parameter: str, combination: list[str], coefficients: list[float]) -> str:
    if not combination:
        return f"{parameter}: no effect on these measurements (unobservable)"
    return f"{parameter} ≡ " + " ".join(f"{c:+.4g}·{n}" for n, c in zip(combination, coefficients, strict=True))


def _combinations(items: list[dict[str, Any]], units: dict[str, str], direction: bool, forward: bool
                  ) -> list[dict[str, Any]]:
    """Coefficients rad -> deg (`forward`) or back; `units`: internal unit of every parameter.
    A direction's components are in each member's unit; a redundancy's coefficients in unit
    of the parameter per unit of the member."""
    def up(v: float) -> float:     # × 180/π on the way to deg, ÷ back
        return v * DEG_PER_RAD if forward else v / DEG_PER_RAD

    def down(v: float) -> float:
        return v / DEG_PER_RAD if forward else v * DEG_PER_RAD

    out = []
    for c in items:
        coef = []
        for name, v in zip(c["combination"], c["coefficients"], strict=True):
            if direction:
                coef.append(up(v) if units[name] == "rad" else v)
            elif units[c["parameter"]] == units[name]:
                coef.append(v)
            else:
                coef.append(up(v) if units[c["parameter"]] == "rad" else down(v))
        out.append({"parameter": c["parameter"], "combination": list(c["combination"]), "coefficients": coef,
                    "text": _describe(c["parameter"], list(c["combination"]), coef)})
    return out


def _identifiability(d: dict[str, Any], units: dict[str, str], forward: bool) -> dict[str, Any]:
    return {**d, "redundant": _combinations(d.get("redundant", []), units, False, forward),
            "null_space": _combinations(d.get("null_space", []), units, True, forward)}


def _stats_new(s: dict[str, Any] | None) -> dict[str, Any] | None:
    if s is None:
        return None
    out: dict[str, Any] = {"n": int(s["n"])}
    out.update({k: s[k] for k in STAT_KEYS})
    out["orientation_mean_deg"] = s.get("orientation_mean_deg")
    out["orientation_max_deg"] = s.get("orientation_max_deg")
    return out


def _stats_old(s: dict[str, Any] | None) -> dict[str, Any] | None:
    if s is None:
        return None
    out = {k: s[k] for k in STAT_KEYS}
    out["n"] = float(s["n"])
    for key in ("orientation_mean_deg", "orientation_max_deg"):
        if s.get(key) is not None:
            out[key] = s[key]
    return out


def _validation_key(v: dict[str, Any]) -> str:
    text = json.dumps([list(v["pose_ids"]), [list(e) for e in v["errors_before_mm"]]], separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _summary(result: dict[str, Any], with_key: bool) -> dict[str, Any]:
    v, f = result.get("validation"), result["fit"]
    out = {"validation": None if v is None else {"n_poses": v["n_poses"], "before": v["before"],
                                                  "registered": v.get("registered"), "after": v["after"]},
           "fit": {k: f[k] for k in ("rms_mm", "iterations", "converged")}, "parameters": result["parameters"]}
    if with_key:
        out["validation_key"] = None if v is None else _validation_key(v)
    return out


def _histograms(errors: dict[str, np.ndarray]) -> dict[str, dict[str, list[Any]]]:
    """The histograms the previous format stored: the norm (0 .. max) and each signed axis
    (−m .. m), 20 bins on edges shared by the series."""
    out: dict[str, dict[str, list[Any]]] = {}
    for key, axis in (("norm", None), ("x", 0), ("y", 1), ("z", 2)):
        values = {k: (np.linalg.norm(e, axis=1) if axis is None else e[:, axis]) for k, e in errors.items()}
        top = max(float(np.abs(v).max()) for v in values.values()) or 1.0
        lo = -top if axis is not None else 0.0
        hist = {k: np.histogram(v, bins=HISTOGRAM_BINS, range=(lo, top)) for k, v in values.items()}
        out[key] = {"edges": next(iter(hist.values()))[1].astype(float).tolist()}
        out[key].update({k: h[0].astype(int).tolist() for k, h in hist.items()})
    return out


# --- one result ----------------------------------------------------------------------------------
def upgrade_result(result: dict[str, Any], robot_spec: dict[str, Any], run_id: int) -> dict[str, Any]:
    """A result of the previous format in the new one."""
    units = {p["name"]: p["unit"] for p in result["parameters"]}
    rows = [{"name": p["name"], **{k: _to_deg(float(p[k]), p["unit"]) for k in ("nominal", "identified", "delta",
                                                                               "sigma")},
             "unit": "deg" if p["unit"] == "rad" else "mm", "status": p["status"]} for p in result["parameters"]]
    try:
        nominal = robot_from_dict(robot_spec)
        model = nominal.with_params({p["name"]: float(p["identified"]) for p in result["parameters"]})
    except ValueError as exc:
        raise RuntimeError(f"run {run_id}: cannot build its calibrated robot from robot row and result: {exc}") from exc
    meta = {**model.meta, "calibration": {"scheme": result["scheme"]}}
    v = result.get("validation")
    validation = None if v is None else {
        "n_poses": v["n_poses"], "pose_ids": [str(i) for i in v["pose_ids"]], "before": _stats_new(v["before"]),
        "registered": _stats_new(v.get("registered")), "after": _stats_new(v["after"]),
        "errors_before_mm": v["errors_before_mm"], "errors_after_mm": v["errors_after_mm"]}
    return {"scheme": result["scheme"], "robot": result["robot"], "parameters": rows,
            "identifiability": _identifiability(result["identifiability"], units, True),
            "identifiability_at_estimate": _identifiability(result["identifiability_at_estimate"], units, True),
            "fit": result["fit"], "validation": validation, "controller_table": result["controller_table"],
            "calibrated_robot_file": robot_to_dict(model.replace(meta=meta))}


def downgrade_result(result: dict[str, Any]) -> dict[str, Any]:
    """A result of the new format in the previous one (histograms recomputed, robot file dropped)."""
    units = {p["name"]: "rad" if p["unit"] == "deg" else "mm" for p in result["parameters"]}
    rows = [{"name": p["name"], **{k: _from_deg(float(p[k]), p["unit"]) for k in ("nominal", "identified", "delta",
                                                                                 "sigma")},
             "unit": units[p["name"]], "status": p["status"]} for p in result["parameters"]]
    v = result.get("validation")
    validation = None
    if v is not None:
        validation = {"n_poses": v["n_poses"], "pose_ids": v["pose_ids"], "before": _stats_old(v["before"]),
                      "registered": _stats_old(v.get("registered")), "after": _stats_old(v["after"]),
                      "errors_before_mm": v["errors_before_mm"], "errors_after_mm": v["errors_after_mm"],
                      "histograms": _histograms({"before": np.array(v["errors_before_mm"], dtype=float),
                                                 "after": np.array(v["errors_after_mm"], dtype=float)})}
    return {"scheme": result["scheme"], "robot": result["robot"], "parameters": rows,
            "identifiability": _identifiability(result["identifiability"], units, False),
            "identifiability_at_estimate": _identifiability(result["identifiability_at_estimate"], units, False),
            "fit": result["fit"], "validation": validation, "controller_table": result["controller_table"]}


# --- the table ---------------------------------------------------------------------------------
_CAMPAIGNS = sa.table('campaigns', sa.column('id', sa.Integer), sa.column('meta', sa.JSON))


def _noise(record: Any, forward: bool) -> Any:
    """A noise record's rotation σ in deg (`forward`) or back in rad (the previous format kept
    a simulated instrument's deg value beside it)."""
    if not isinstance(record, dict):
        return record
    out = dict(record)
    if forward and out.get("rotation_sigma_rad") is not None:
        rad = out.pop("rotation_sigma_rad")
        out.setdefault("rotation_sigma_deg", rad * DEG_PER_RAD)
    elif not forward and out.get("rotation_sigma_deg") is not None:
        out["rotation_sigma_rad"] = out["rotation_sigma_deg"] / DEG_PER_RAD
    return out


def _rewrite_campaigns(forward: bool) -> None:
    conn = op.get_bind()
    for campaign_id, meta in conn.execute(sa.select(_CAMPAIGNS.c.id, _CAMPAIGNS.c.meta)).all():
        if not isinstance(meta, dict):
            continue
        new = dict(meta)
        if isinstance(meta.get("simulated"), dict) and "instrument" in meta["simulated"]:
            sim = dict(meta["simulated"])
            sim["instrument"] = _noise(sim["instrument"], forward)
            new["simulated"] = sim
        if "pose_noise" in meta:
            new["pose_noise"] = _noise(meta["pose_noise"], forward)
            if not forward and isinstance(new["pose_noise"], dict):
                new["pose_noise"].pop("rotation_sigma_deg", None)
        if new != meta:
            conn.execute(_CAMPAIGNS.update().where(_CAMPAIGNS.c.id == campaign_id).values(meta=new))


_RUNS = sa.table('runs', sa.column('id', sa.Integer), sa.column('robot_id', sa.Integer),
                 sa.column('result', sa.JSON), sa.column('summary', sa.JSON))
_ROBOTS = sa.table('robots', sa.column('id', sa.Integer), sa.column('spec', sa.JSON))


def _rewrite(convert: Any, with_key: bool) -> None:
    conn = op.get_bind()
    ids = conn.execute(sa.select(_RUNS.c.id).where(_RUNS.c.result.is_not(None))).scalars().all()
    for run_id in ids:  # one result in memory at a time
        result, robot_id = conn.execute(sa.select(_RUNS.c.result, _RUNS.c.robot_id)
                                        .where(_RUNS.c.id == run_id)).one()
        if not isinstance(result, dict):
            continue
        new = convert(result, run_id, robot_id, conn)
        conn.execute(_RUNS.update().where(_RUNS.c.id == run_id).values(result=new, summary=_summary(new, with_key)))


def upgrade() -> None:
    def convert(result: dict[str, Any], run_id: int, robot_id: int, conn: Any) -> dict[str, Any]:
        if "calibrated_robot_file" in result:   # written by this format already
            return result
        spec = conn.execute(sa.select(_ROBOTS.c.spec).where(_ROBOTS.c.id == robot_id)).scalar_one()
        return upgrade_result(result, spec, run_id)

    _rewrite(convert, with_key=True)
    _rewrite_campaigns(forward=True)


def downgrade() -> None:
    def convert(result: dict[str, Any], run_id: int, robot_id: int, conn: Any) -> dict[str, Any]:
        return downgrade_result(result) if "calibrated_robot_file" in result else result

    _rewrite(convert, with_key=False)
    _rewrite_campaigns(forward=False)
