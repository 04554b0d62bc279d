"""Controller profiles: the files a controller loads reproduce the model they claim.

The UR kinematics YAML is checked against forward kinematics composed here from the YAML
alone, the way ur_description composes its joints (URDF: origin Trans(xyz)·Rz(yaw)·Ry(pitch)·Rx(roll),
then the joint's rotation about its z) — not through robocal's chain — with the base and TCP
taken from the file's own comment lines. The seed 002 table is checked row by row against
an identification's own numbers; the DH table by reading it back into a robot.
"""

from __future__ import annotations

import csv
import io
import json
import re

import numpy as np
import pytest
import yaml

from robocal.compensate import t10
from robocal.controllers import ParameterMap, SchemeLabels, profile, profile_names, sigma_by_name
from robocal.controllers import ur as ur_profile
from robocal.identify import identify
from robocal.io.datasets import bundled_dataset_path, load_dataset
from robocal.io.robot_file import robot_from_dh_table, robot_from_dict, robot_to_dict
from robocal.kinematics import forward_kinematics
from robocal.library import load_robot
from robocal.measure.virtual import Instrument, measure, measure_exact, perturb, sample_joints
from robocal.models.absorb import absorb_beta
from robocal.plan import sample_regular_joints
from robocal.report import run_result, validation_stats
from robocal.robot import Convention, Joint, JointType, Robot
from robocal.schemes import SCHEMES, run_scheme, schemes_for

LINKS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
D2R = np.pi / 180.0
# the FK check: 1000 poses, every TCP within 1e-6 mm (the brief's bar); the models' own
# rounding is ~1e-10 mm (DH terms of hundreds of metres after absorbing β included)
N_POSES, FK_TOL_MM = 1000, 1e-6


# --- an independent URDF composition --------------------------------------------------------
def rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=float)


def ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=float)


def rz_batch(q):
    """(N, 4, 4) rotations about z by q (N,)."""
    c, s = np.cos(q), np.sin(q)
    T = np.zeros((len(q), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    return T


def homogeneous(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def urdf_origin(o):
    """A URDF joint origin from the YAML (m, rad) in mm: Trans(xyz)·Rz(yaw)·Ry(pitch)·Rx(roll)."""
    R = rz_batch(np.array([o["yaw"]]))[0, :3, :3] @ ry(o["pitch"]) @ rx(o["roll"])
    return homogeneous(R, 1000.0 * np.array([o["x"], o["y"], o["z"]]))


def rotvec_matrix(w):
    """Rodrigues' formula."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3)
    k = np.asarray(w) / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def comment_pose(text, key):
    """The `# key (…): p[x, y, z, rx, ry, rz]` comment as a transform in mm."""
    m = re.search(rf"^# {key} \(.*\): p\[([^\]]*)\]$", text, re.MULTILINE)
    assert m, f"no {key} comment"
    v = [float(t) for t in m.group(1).split(",")]
    return homogeneous(rotvec_matrix(v[3:]), 1000.0 * np.array(v[:3]))


def yaml_fk(text, q):
    """world -> TCP (N, 4, 4) mm from the YAML alone: base · Π origin_i·Rz(q_i) · TCP."""
    kin = yaml.safe_load(text)["kinematics"]
    T = np.broadcast_to(comment_pose(text, "base"), (len(q), 4, 4))
    for i, link in enumerate(LINKS):
        T = T @ urdf_origin(kin[link]) @ rz_batch(q[:, i])
    return T @ comment_pose(text, "tcp")


def fk_gap(T_a, T_b):
    """(max TCP distance mm, max orientation difference rad)."""
    dp = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1).max()
    # |R_a − R_b|_F = 2√2·sin(θ/2): the angle θ to rounding, where arccos of the trace loses half the digits
    dr = np.linalg.norm(T_a[:, :3, :3] - T_b[:, :3, :3], axis=(1, 2)) / np.sqrt(2.0)
    return float(dp), float(dr.max())


# --- fixtures ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5").with_frames(tool={"z": 31.0})


@pytest.fixture(scope="module")
def perturbed_ur5(ur5):
    """Every DH term, both β and the frames perturbed (0.5 mm / 1 mrad)."""
    true = perturb(ur5, (0.5, 1e-3), 11)
    assert abs(true.value("beta[2]")) > 1e-4 and abs(true.value("beta[3]")) > 1e-4
    return true


@pytest.fixture(scope="module")
def poses(ur5):
    return sample_joints(ur5, N_POSES, np.random.default_rng(5), margin=0.0)


@pytest.fixture(scope="module")
def ur5_real(ur5):
    ident, valid = load_dataset(bundled_dataset_path("ur5_grid_1000")).split(0.8, seed=0)
    return ident, valid, identify(ur5, ident)


# --- UR: the YAML reproduces the model ---------------------------------------------------------
def test_ur_yaml_reproduces_a_perturbed_ur5_with_beta(ur5, perturbed_ur5, poses):
    file = profile("ur").write(ur5, perturbed_ur5)
    T_true = forward_kinematics(perturbed_ur5, poses)
    dp, dr = fk_gap(yaml_fk(file.content, poses), T_true)
    assert dp < FK_TOL_MM and dr < 1e-9
    # the model the profile claims: standard DH, β gone, same FK
    claimed = ur_profile.controller_model(perturbed_ur5)
    assert claimed.convention is Convention.DH and not any(n.startswith("beta") for n in claimed.param_names)
    dp, dr = fk_gap(forward_kinematics(claimed, poses), T_true)
    assert dp < FK_TOL_MM and dr < 1e-9


def test_ur_reidentified_scheme_is_t_style_and_exports_exactly(ur5, perturbed_ur5, poses):
    """T-style absorption: only UR's 24 DH terms (and the frames) re-fitted to the perturbed
    arm; the YAML reproduces that model, which cannot reproduce β (the reason for the exact
    absorption of the writer)."""
    q = sample_regular_joints(ur5, 300, np.random.default_rng(8))
    model, res = run_scheme(ur5, measure_exact(perturbed_ur5, q).position_only(), "t10")
    assert all(model.value(b) == 0.0 for b in ("beta[2]", "beta[3]")) and res.converged
    file = profile("ur").write(ur5, model, res)
    T_model = forward_kinematics(model, poses)
    dp, dr = fk_gap(yaml_fk(file.content, poses), T_model)
    assert dp < FK_TOL_MM and dr < 1e-9
    # β-free: the controller's numbers are the model's own, the fitted ones with their σ (the
    # others, redundant on these poses — d2 next to d3 on parallel axes … — stayed nominal)
    rows = profile("ur").table(ur5, model, res)
    assert len(rows) == 24
    for r in rows:
        fitted = r.robocal_name in res.fitted
        assert (r.sigma is not None) == fitted and (fitted or r.delta == 0.0), r
    # ... and it misses the true arm by far more than the exact export (0 up to rounding)
    gap_t, _ = fk_gap(T_model, forward_kinematics(perturbed_ur5, poses))
    assert gap_t > 1e-3


def test_ur_yaml_on_the_real_ur5(ur5, ur5_real, poses):
    _, valid, full = ur5_real
    assert abs(full.robot.value("beta[2]")) > 1e-4 and abs(full.robot.value("beta[3]")) > 1e-4
    file = profile("ur").write(ur5, full.robot, full)
    dp, dr = fk_gap(yaml_fk(file.content, poses), forward_kinematics(full.robot, poses))
    assert dp < FK_TOL_MM and dr < 1e-9
    # validation: the YAML's model does what the full model does on the held-out poses
    err_yaml = np.linalg.norm(valid.position - yaml_fk(file.content, valid.q)[:, :3, 3], axis=1)
    full_stats = validation_stats(full.robot, valid)
    assert abs(err_yaml.mean() - full_stats.position.mean) < 1e-6
    assert abs(err_yaml.max() - full_stats.position.max) < 1e-6
    assert 0.03 < err_yaml.mean() < 0.13
    # rows re-expressed to absorb β (links 2–4) have no σ of their own; links 1, 5, 6 keep theirs
    rows = {r.robocal_name: r for r in profile("ur").table(ur5, full.robot, full)}
    assert rows["d[2]"].sigma is None and abs(rows["d[2]"].delta) > 1.0   # metres along near-parallel axes
    assert rows["a[1]"].sigma == pytest.approx(full.sigma[ur5.index("a[1]")] / 1000.0, rel=1e-12)


def test_ur_yaml_keeps_joint_frames_on_the_arm(ur5, perturbed_ur5, poses):
    """A DH source with β absorbed (d2, d3 of hundreds of metres, as UR's own calibration has
    them): the YAML's joint frames are slid along their axes back onto the arm, FK unchanged."""
    claimed = ur_profile.controller_model(perturbed_ur5)
    assert max(abs(claimed.value(f"d[{i}]")) for i in (2, 3)) > 1e4
    file = profile("ur").write(absorb_beta(ur5), claimed)
    kin = yaml.safe_load(file.content)["kinematics"]
    assert max(abs(kin[link][k]) for link in LINKS for k in "xyz") < 0.5          # m: all on a UR5
    dp, dr = fk_gap(yaml_fk(file.content, poses), forward_kinematics(perturbed_ur5, poses))
    assert dp < FK_TOL_MM and dr < 1e-9


def test_ur_yaml_structure_units_and_hash(ur5, perturbed_ur5):
    nominal = profile("ur").write(ur5, ur5)
    assert nominal.media_type == "application/yaml" and nominal.filename.endswith("_calibration.yaml")
    data = yaml.safe_load(nominal.content)
    assert list(data) == ["kinematics"]
    kin = data["kinematics"]
    assert list(kin) == [*LINKS, "hash"]
    assert re.fullmatch(r"calib_\d+", kin["hash"])
    for link in LINKS:
        assert list(kin[link]) == ["x", "y", "z", "roll", "pitch", "yaw"]
        assert all(type(v) is float for v in kin[link].values()), link   # 1e-05 style would read as str
        assert all(abs(kin[link][k]) <= np.pi for k in ("roll", "pitch", "yaw"))
    # m and rad: the nominal UR5 is ur_description's default UR5 kinematics (UR's DH table)
    expected = {"shoulder": (0, 0, 0.089159), "upper_arm": (0, 0, 0), "forearm": (-0.425, 0, 0),
                "wrist_1": (-0.39225, 0, 0.10915), "wrist_2": (0, -0.09465, 0), "wrist_3": (0, 0.0823, 0)}
    twist = {"upper_arm": np.pi / 2, "wrist_2": np.pi / 2, "wrist_3": -np.pi / 2}
    for link, xyz in expected.items():
        np.testing.assert_allclose([kin[link][k] for k in "xyz"], xyz, atol=1e-12)
        np.testing.assert_allclose(urdf_origin(kin[link])[:3, :3], rx(twist.get(link, 0.0)), atol=1e-12)
    # the hash follows the kinematics: same model, same hash; another model, another hash
    assert yaml.safe_load(profile("ur").write(ur5, ur5).content)["kinematics"]["hash"] == kin["hash"]
    other = yaml.safe_load(profile("ur").write(ur5, perturbed_ur5).content)["kinematics"]["hash"]
    assert other != kin["hash"]


def test_ur_comment_gives_uR_dh_corrections(ur5, perturbed_ur5):
    text = profile("ur").write(ur5, perturbed_ur5).content
    claimed = ur_profile.controller_model(perturbed_ur5)
    m = re.search(r"^#   delta_a = \[([^\]]*)\]$", text, re.MULTILINE)
    assert m
    deltas = [float(t) for t in m.group(1).split(",")]
    np.testing.assert_allclose(deltas, [(claimed.value(f"a[{i}]") - ur5.value(f"a[{i}]")) / 1000 for i in range(1, 7)],
                               rtol=1e-15, atol=1e-18)


# --- the exact absorption of β --------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ur5", "rs010n"])
def test_absorb_beta_keeps_fk_and_every_untouched_link(name, poses):
    nominal = load_robot(name)
    true = perturb(nominal, (0.5, 1e-3), 4)
    dh = absorb_beta(true)
    dp, dr = fk_gap(forward_kinematics(dh, poses), forward_kinematics(true, poses))
    assert dp < FK_TOL_MM and dr < 1e-9
    touched = {i for b in nominal.beta_joints for i in (b, b + 1)}
    for nm in dh.param_names:
        index = re.search(r"\[(\d+)\]", nm)
        if index is None or int(index.group(1)) not in touched:
            assert dh.value(nm) == true.value(nm), nm
    # β = 0: the same numbers, only the convention's name changes
    zero = absorb_beta(nominal)
    assert [zero.value(n) for n in zero.param_names] == [nominal.value(n) for n in zero.param_names]


# --- seed 002: the ten in the controller's terms -----------------------------------------------
@pytest.fixture(scope="module")
def rs010n_t10():
    nominal = load_robot("rs010n").with_frames(tool={"z": 100.0})
    rng = np.random.default_rng(2)
    untouched = ("theta_off[6]", "a[1]")
    true = perturb(nominal, (0.5, 0.5e-3), rng, names=[n for n in nominal.param_names if n not in untouched])
    data = measure(true, sample_regular_joints(nominal, 90, rng), Instrument("tracker", "gaussian", 0.02, 0.0), rng)
    ident, valid = data.split(2 / 3, seed=0)
    return nominal, ident, valid, t10(nominal, ident)


def read_csv(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_seed002_table_is_the_ten_with_sigma_and_flag(rs010n_t10):
    nominal, _, _, res = rs010n_t10
    file = profile("seed002").write(nominal, res.robot, res)
    assert file.media_type == "text/csv"
    rows = read_csv(file.content)
    names = ["theta1", "theta2", "theta3", "theta4", "theta5", "theta6", "d4", "a1", "a2", "a3"]
    assert [r["name"] for r in rows[:10]] == names
    assert [r["robocal_name"] for r in rows[:10]] == list(nominal.compensable)
    assert [r["name"] for r in rows[10:]] == [f"{p}.{c}" for p in ("base", "tool") for c in
                                              ("x", "y", "z", "rx", "ry", "rz")]
    assert list(rows[0]) == ["name", "nominal", "calibrated", "delta", "unit", "sigma", "below_3sigma", "robocal_name"]
    # d4 by hand: 700 mm nominal (seed 002 Table I), σ straight from the identification
    d4 = rows[6]
    i = nominal.index("d[4]")
    cal, sig = res.robot.params[i], res.sigma[i]
    assert d4["unit"] == "mm" and float(d4["nominal"]) == 700.0
    assert float(d4["calibrated"]) == pytest.approx(cal, abs=1e-9)
    assert float(d4["delta"]) == pytest.approx(cal - 700.0, abs=1e-9)
    assert float(d4["sigma"]) == pytest.approx(sig, rel=1e-11)
    assert d4["below_3sigma"] == str(abs(cal - 700.0) < 3 * sig).lower()
    # θ2 by hand, in deg: nominal −90 (Table I)
    t2 = rows[1]
    j = nominal.index("theta_off[2]")
    assert t2["unit"] == "deg" and float(t2["nominal"]) == pytest.approx(-90.0, abs=1e-12)
    delta_deg = np.degrees(res.robot.params[j] - nominal.params[j])
    assert float(t2["delta"]) == pytest.approx(delta_deg, abs=1e-9)
    assert float(t2["sigma"]) == pytest.approx(np.degrees(res.sigma[j]), rel=1e-11)
    assert t2["below_3sigma"] == str(abs(delta_deg) < 3 * np.degrees(res.sigma[j])).lower()
    # the flag is a real test on this campaign: some changes are significant, some are not;
    # no flag (nor σ) where the parameter could not be identified and stayed nominal
    assert {r["below_3sigma"] for r in rows[:10]} >= {"true", "false"}
    for r in rows[:10]:
        assert (r["below_3sigma"] == "") == (r["sigma"] == "") == (r["robocal_name"] not in res.fitted), r


def test_seed002_sigma_from_a_run_result_is_the_identifications(rs010n_t10):
    nominal, ident, valid, res = rs010n_t10
    result = run_result(nominal, ident, valid, "t10")
    assert result.calibrated_robot().controller == "seed002"      # the profile travels with the model
    from_result = profile("seed002").table(nominal, result.calibrated_robot(), result)
    from_ident = profile("seed002").table(nominal, res.robot, res)
    for a, b in zip(from_result, from_ident, strict=True):
        assert a.name == b.name and a.sigma == pytest.approx(b.sigma, rel=1e-9)
        assert a.below_3sigma == b.below_3sigma


def test_seed002_refuses_a_model_it_cannot_hold(rs010n_t10):
    nominal, ident, _, _ = rs010n_t10
    full = identify(nominal, ident)
    with pytest.raises(ValueError, match=r"the model changes .*beta\[2\].*export the d10 or t10 model"):
        profile("seed002").write(nominal, full.robot, full)


# --- dh-table: read it back ---------------------------------------------------------------------
def robot_from_dh_csv(text, name="back"):
    rows = read_csv(text)
    joints = [Joint(JointType(r["type"]), -np.pi, np.pi) for r in rows if r["type"] != "frame"]
    mdh = "beta_deg" in rows[0]
    links, beta_joints = [], []
    for i, r in enumerate(rows[:len(joints)], start=1):
        link = {k: float(r[f"{k}_{u}"]) * (D2R if u == "deg" else 1.0)
                for k, u in (("theta", "deg"), ("d", "mm"), ("a", "mm"), ("alpha", "deg"))}
        if mdh and r["beta_deg"] != "":
            link["beta"] = float(r["beta_deg"]) * D2R
            beta_joints.append(i)
        links.append(link)
    frames = {r["link"]: {c: float(r[f"{c}_{'deg' if c.startswith('r') else 'mm'}"]) * (D2R if c.startswith("r")
                                                                                        else 1.0)
                          for c in ("x", "y", "z", "rx", "ry", "rz")} for r in rows[len(joints):]}
    return Robot.from_table(name, "mdh" if mdh else "dh", joints, links, base=frames["base"], tool=frames["tool"],
                            beta_joints=beta_joints)


@pytest.mark.parametrize("name", ["ur5", "puma560_dh", "puma560_mcpc"])
def test_dh_table_round_trip(name, poses):
    nominal = load_robot(name).replace(controller="dh-table")
    calibrated = perturb(nominal, (0.5, 1e-3), 9)
    dh = profile("dh-table")
    T = forward_kinematics(calibrated, poses)
    csv_file = dh.write(nominal, calibrated)
    assert csv_file.media_type == "text/csv" and csv_file.filename.endswith("_dh_table.csv")
    back_csv = robot_from_dh_csv(csv_file.content)
    json_file = dh.write(nominal, calibrated, fmt="json")
    d = json.loads(json_file.content)
    assert d["units"] == {"length": "mm", "angle": "deg"}
    joints = [Joint(JointType(j["type"]), *(np.radians(j["limits"]))) for j in d["joints"]]
    back_json = robot_from_dh_table(d["links"], convention=d["convention"], units=d["units"], joints=joints,
                                    beta_joints=d["beta_joints"], base=d["base"], tool=d["tool"])
    for back in (back_csv, back_json):
        expected = Convention.DH if nominal.convention is Convention.MCPC else nominal.convention
        assert back.convention is expected
        dp, dr = fk_gap(forward_kinematics(back, poses), T)
        assert dp < 1e-9 and dr < 1e-12
    assert sorted(p["robocal_name"] for p in d["parameters"]) == sorted(nominal.compensable)


def test_dh_table_of_another_convention_states_the_set_in_its_own_terms():
    """An MCPC robot's table is its exact DH conversion; its compensable set, MCPC names, keeps
    the MCPC values (MCPC's alpha[2] is not DH's alpha[2])."""
    nominal = load_robot("puma560_mcpc").replace(compensable=("x[1]", "alpha[2]"))
    calibrated = perturb(nominal, (0.5, 1e-3), 3)
    rows = {r.name: r for r in profile("dh-table").table(nominal, calibrated, {"alpha[2]": 1e-4})}
    assert rows["x[1]"].calibrated == pytest.approx(calibrated.value("x[1]"), abs=1e-12)
    assert rows["alpha[2]"].calibrated == pytest.approx(np.degrees(calibrated.value("alpha[2]")), abs=1e-12)
    assert rows["alpha[2]"].sigma == pytest.approx(np.degrees(1e-4)) and rows["x[1]"].sigma is None


# --- labels ------------------------------------------------------------------------------------
def test_labels_count_the_robots_own_set():
    ur5, rs010n = load_robot("ur5"), load_robot("rs010n")
    assert profile("ur").scheme_labels(ur5) == {"d10": "direct (24)", "t10": "re-identified (24)"}
    assert profile("seed002").scheme_labels(rs010n) == {"d10": "D-10", "t10": "T-10"}
    # the robot page edits the set: the count follows
    twenty = ur5.replace(compensable=tuple(c for c in ur5.compensable if not c.startswith("alpha")))
    assert profile("ur").scheme_labels(twenty) == {"d10": "direct (18)", "t10": "re-identified (18)"}
    nine = rs010n.replace(compensable=rs010n.compensable[:-1])
    assert profile("seed002").scheme_labels(nine) == {"d10": "D-9", "t10": "T-9"}
    with pytest.raises(ValueError, match=r"expected a template with \{n\}"):
        SchemeLabels(direct="D-10")


@pytest.mark.parametrize("name", ["ur5", "ur10", "rs010n", "puma560_dh", "puma560_mcpc", "wam"])
def test_scheme_labels_never_say_10_unless_the_set_is_10(name):
    robot = load_robot(name)
    schemes = {s.name: s for s in schemes_for(robot)}
    assert list(schemes) == [s.name for s in SCHEMES]
    for key in ("d10", "t10"):
        text = schemes[key].label + " " + schemes[key].title
        assert ("10" in text) == (len(robot.compensable) == 10), text
        assert str(len(robot.compensable)) in schemes[key].label
    assert schemes["full"] == {s.name: s for s in SCHEMES}["full"]


# --- the robot file's controller key --------------------------------------------------------------
def test_builtin_robots_name_their_profiles():
    expected = {"ur5": "ur", "ur10": "ur", "rs010n": "seed002", "puma560_dh": "dh-table", "puma560_mcpc": "dh-table",
                "wam": "dh-table"}
    assert {n: load_robot(n).controller for n in expected} == expected
    for name in expected:       # each built-in set is one its controller holds, in full for UR and seed 002
        robot = load_robot(name)
        held = profile(robot.controller).parameters(robot)
        assert [m.robocal for m in held] == sorted(robot.compensable, key=[m.robocal for m in held].index)


def test_robot_file_controller_key():
    spec = robot_to_dict(load_robot("ur5"))
    assert spec["controller"] == "ur"
    assert robot_from_dict(spec).controller == "ur"
    with pytest.raises(ValueError, match=r"^controller: unknown controller profile 'kuka-krc': expected one of "
                                         r"dh-table, seed002, ur$"):
        robot_from_dict({**spec, "controller": "kuka-krc"})
    with pytest.raises(ValueError, match=r"^controller: expected a string, got 3$"):
        robot_from_dict({**spec, "controller": 3})
    with pytest.raises(ValueError, match=r"^compensable: beta\[2\] has no place in controller profile 'ur'"):
        robot_from_dict({**spec, "compensable": ["theta_off[1]", "beta[2]"]})
    with pytest.raises(ValueError, match=r"^controller: controller profile 'seed002' takes a 6-joint revolute"):
        robot_from_dict({**robot_to_dict(load_robot("puma560_mcpc")), "controller": "seed002"})
    # an old file (no key) reads as a DH-table robot with its set; a UR file naming no set gets UR's 24
    old = {k: v for k, v in spec.items() if k != "controller"}
    assert robot_from_dict(old).controller == "dh-table" and len(robot_from_dict(old).compensable) == 24
    bare = {k: v for k, v in spec.items() if k != "compensable"}
    assert len(robot_from_dict(bare).compensable) == 24
    assert robot_from_dict({**old, "compensable": []}).compensable == ()
    with pytest.raises(ValueError, match=r"^controller: expected a controller profile name, got ''$"):
        load_robot("ur5").replace(controller="")


def test_registry_and_parameter_map():
    assert profile_names() == ("dh-table", "seed002", "ur")
    with pytest.raises(ValueError, match=r"unknown controller profile 'abb': expected one of dh-table, seed002, ur"):
        profile("abb")
    flipped = ParameterMap("J2", "theta_off[2]", "deg", sign=-1)
    assert flipped.to_controller(np.pi / 2) == pytest.approx(-90.0)
    assert ParameterMap("d4", "d[4]", "m").to_controller(700.0) == pytest.approx(0.7)
    with pytest.raises(ValueError, match=r"J2: unknown unit 'grad'"):
        ParameterMap("J2", "theta_off[2]", "grad")
    with pytest.raises(ValueError, match=r"expected sign 1 or -1, got 2"):
        ParameterMap("J2", "theta_off[2]", "deg", sign=2)
    assert sigma_by_name({"d[4]": 0.1}) == {"d[4]": 0.1} and sigma_by_name(None) == {}
    with pytest.raises(ValueError, match=r"format: controller profile 'ur' writes yaml, got 'csv'"):
        profile("ur").write(load_robot("ur5"), load_robot("ur5"), fmt="csv")
