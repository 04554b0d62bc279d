"""Tests for robocal.models.convert: conversions keep the joint axes, zeros and FK exactly.

Tolerances: positions 1e-9 mm and rotation entries 1e-12 on arms of ~1–2 m; double
rounding through ~40 elementary motions gives ~1e-13 mm and ~1e-15, so these bounds are
loose enough to be robust and tight enough to catch any dropped term (a wrong sign or a
lost offset moves the TCP by millimetres).
"""

from __future__ import annotations

import numpy as np
import pytest

from robocal.kinematics import forward_kinematics
from robocal.library import builtin_robot_names, load_robot
from robocal.models.convert import (
    euler_xyz,
    frames_at,
    joint_axes,
    nominally_parallel_joints,
    to_dh,
    to_mcpc,
    to_mdh,
)
from robocal.robot import Convention, Joint, JointType, Robot

D2R = np.pi / 180.0
POS_TOL = 1e-9   # mm
ROT_TOL = 1e-12  # rotation-matrix entries

CONVERSIONS = {
    "dh": to_dh,
    "mcpc": to_mcpc,
    "mdh->mcpc": lambda r: to_mcpc(to_mdh(r)),
    "mcpc->dh": lambda r: to_dh(to_mcpc(r)),
    "dh->mcpc": lambda r: to_mcpc(to_dh(r)),
}


def random_q(robot: Robot, n: int, seed: int) -> np.ndarray:
    lim = robot.joint_limits
    return np.random.default_rng(seed).uniform(lim[:, 0], lim[:, 1], (n, robot.n_joints))


def assert_same_fk(a: Robot, b: Robot, q: np.ndarray) -> None:
    Ta, Tb = forward_kinematics(a, q), forward_kinematics(b, q)
    np.testing.assert_allclose(Tb[..., :3, 3], Ta[..., :3, 3], rtol=0, atol=POS_TOL)
    np.testing.assert_allclose(Tb[..., :3, :3], Ta[..., :3, :3], rtol=0, atol=ROT_TOL)
    np.testing.assert_array_equal(Tb[..., 3, :], Ta[..., 3, :])


def random_frame(rng: np.random.Generator) -> dict[str, float]:
    return dict(zip(("x", "y", "z"), rng.uniform(-500, 500, 3), strict=True)) | dict(
        zip(("rx", "ry", "rz"), rng.uniform(-np.pi, np.pi, 3), strict=True))


def random_dh(seed: int, convention: str = "dh") -> Robot:
    """A random revolute DH/MDH arm with exactly parallel, anti-parallel, perpendicular and
    intersecting (a = 0) consecutive axes mixed with generic ones; MDH β ≠ 0 on parallel joints."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    alphas = [0.0, 0.0, np.pi / 2, -np.pi / 2, np.pi, None]
    links, betas = [], []
    for i in range(1, n + 1):
        alpha = alphas[rng.integers(len(alphas))]
        alpha = float(rng.uniform(-np.pi, np.pi)) if alpha is None else alpha
        row = dict(theta=float(rng.uniform(-np.pi, np.pi)), alpha=alpha,
                   d=float(rng.choice([0.0, rng.uniform(-400, 400)])),
                   a=float(rng.choice([0.0, rng.uniform(-600, 600)])))
        if convention == "mdh" and i < n and abs(np.sin(alpha)) < 1e-9:
            row["beta"] = float(rng.choice([0.0, 1.0]) * rng.choice([-1, 1]) * rng.uniform(0.1, 0.3))
            betas.append(i)
        links.append(row)
    joints = [Joint(lower=-np.pi, upper=np.pi)] * n
    return Robot.from_table(f"random {convention} {seed}", convention, joints, links, beta_joints=betas,
                            base=random_frame(rng), tool=random_frame(rng), compensable=())


def random_mcpc(seed: int) -> Robot:
    """A random MCPC arm with canonical angles (β ∈ (−80°, 80°)), identity base and tool."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    links = [dict(alpha=float(rng.uniform(-np.pi, np.pi)), beta=float(rng.uniform(-1.4, 1.4)),
                  x=float(rng.uniform(-500, 500)), y=float(rng.uniform(-500, 500))) for _ in range(n)]
    links.append(dict(alpha=float(rng.uniform(-np.pi, np.pi)), beta=float(rng.uniform(-1.4, 1.4)),
                      gamma=float(rng.uniform(-np.pi, np.pi)), x=float(rng.uniform(-100, 100)),
                      y=float(rng.uniform(-100, 100)), z=float(rng.uniform(0, 200))))
    return Robot.from_table(f"random mcpc {seed}", "mcpc", [Joint()] * n, links)


# --- FK is kept ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", builtin_robot_names())
@pytest.mark.parametrize("route", sorted(CONVERSIONS))
def test_builtin_conversions_keep_fk(name: str, route: str) -> None:
    robot = load_robot(name)
    assert_same_fk(robot, CONVERSIONS[route](robot), random_q(robot, 1000, seed=7))


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("convention", ["dh", "mdh"])
@pytest.mark.parametrize("route", sorted(CONVERSIONS))
def test_random_dh_mdh_conversions_keep_fk(seed: int, convention: str, route: str) -> None:
    robot = random_dh(seed, convention)
    assert_same_fk(robot, CONVERSIONS[route](robot), random_q(robot, 1000, seed=seed))


@pytest.mark.parametrize("seed", range(8))
def test_random_mcpc_conversions_keep_fk(seed: int) -> None:
    robot = random_mcpc(seed)
    q = random_q(robot, 1000, seed=seed)
    for route in ("dh", "mcpc", "mcpc->dh", "dh->mcpc"):
        assert_same_fk(robot, CONVERSIONS[route](robot), q)
    assert_same_fk(robot, to_mdh(robot), q)


def test_random_geometries_include_the_special_cases() -> None:
    """The seeded geometries above really contain parallel, intersecting and β ≠ 0 links."""
    robots = [random_dh(s, c) for s in range(12) for c in ("dh", "mdh")]
    alphas = np.concatenate([[r.value(f"alpha[{i}]") for i in range(1, r.n_joints)] for r in robots])
    a = np.concatenate([[r.value(f"a[{i}]") for i in range(1, r.n_joints)] for r in robots])
    betas = [r.value(f"beta[{b}]") for r in robots for b in r.beta_joints]
    assert (np.abs(np.sin(alphas)) < 1e-9).sum() >= 10
    assert (np.abs(np.abs(alphas) - np.pi / 2) < 1e-12).sum() >= 10
    assert (a == 0.0).sum() >= 10
    assert sum(abs(b) > 0 for b in betas) >= 3


# --- axes, zeros and frames -------------------------------------------------------------------------
@pytest.mark.parametrize("name", builtin_robot_names())
def test_joint_axes_keep_line_sense_and_zero(name: str) -> None:
    """Every conversion turns joint i about the same world line in the same sense (q = 0)."""
    robot = load_robot(name)
    p0, u0 = joint_axes(robot)
    for route, convert in CONVERSIONS.items():
        p1, u1 = joint_axes(convert(robot))
        np.testing.assert_allclose(u1, u0, atol=1e-12, err_msg=route)
        offset = p1 - p0
        off_line = offset - np.sum(offset * u0, axis=1, keepdims=True) * u0
        np.testing.assert_allclose(off_line, 0.0, atol=1e-9, err_msg=route)


@pytest.mark.parametrize("seed", range(6))
def test_dh_to_mdh_keeps_every_link_frame(seed: int) -> None:
    robot = random_dh(seed, "dh")
    mdh = to_mdh(robot)
    assert mdh.convention is Convention.MDH
    assert mdh.beta_joints == nominally_parallel_joints(robot)
    assert all(mdh.value(f"beta[{b}]") == 0.0 for b in mdh.beta_joints)
    for q in random_q(robot, 5, seed):
        fa, fb = frames_at(robot, q), frames_at(mdh, q)
        for name in robot.frame_names:
            np.testing.assert_allclose(fb[name], fa[name], atol=1e-12)


def generic_dh(seed: int) -> Robot:
    """A DH arm whose consecutive axes are never parallel and whose θ offsets lie in (−80°, 80°):
    the DH frames of links 1 … n−1 are then unique and `to_dh` must give them back."""
    rng = np.random.default_rng(100 + seed)
    n = 6
    links = [dict(theta=float(rng.uniform(-1.4, 1.4)), d=float(rng.uniform(-300, 300)),
                  a=float(rng.uniform(-500, 500)),
                  alpha=float(rng.choice([-1, 1]) * rng.uniform(0.3, 2.8))) for _ in range(n)]
    return Robot.from_table("generic", "dh", [Joint()] * n, links, base=random_frame(rng), tool=random_frame(rng))


@pytest.mark.parametrize("seed", range(5))
def test_to_dh_recovers_a_dh_robot_and_its_frames(seed: int) -> None:
    robot = generic_dh(seed)
    n = robot.n_joints
    inner = [f"{p}[{i}]" for i in range(1, n) for p in ("theta_off", "d", "a", "alpha")]
    frames = ["base"] + [f"link{i}" for i in range(1, n)]
    for converted in (to_dh(robot), to_dh(to_mcpc(robot)), to_dh(to_mdh(robot))):
        np.testing.assert_allclose(converted.params[converted.indices(inner)],
                                   robot.params[robot.indices(inner)], atol=1e-9)
        for q in random_q(robot, 3, seed):
            fa, fb = frames_at(robot, q), frames_at(converted, q)
            for name in frames:
                np.testing.assert_allclose(fb[name], fa[name], atol=1e-9, err_msg=name)
        # the last link is folded into the tool: d_n = a_n = α_n = θ_n = 0
        assert [converted.value(f"{p}[{n}]") for p in ("theta_off", "d", "a", "alpha")] == [0.0] * 4


@pytest.mark.parametrize("seed", range(5))
def test_to_mcpc_recovers_an_mcpc_robot_and_its_frames(seed: int) -> None:
    """MCPC frames are fixed by the axes and the base (x_i = projection of x_{i−1}), so an MCPC
    arm with β ∈ (−90°, 90°) comes back from DH with the same internal links and frames."""
    robot = random_mcpc(seed)
    n = robot.n_joints
    back = to_mcpc(to_dh(robot))
    inner = [f"{p}[{i}]" for i in range(1, n) for p in ("alpha", "beta", "x", "y")]
    np.testing.assert_allclose(back.params[back.indices(inner)], robot.params[robot.indices(inner)], atol=1e-9)
    for q in random_q(robot, 3, seed):
        fa, fb = frames_at(robot, q), frames_at(back, q)
        for name in [f"link{i}" for i in range(n)]:
            np.testing.assert_allclose(fb[name], fa[name], atol=1e-9, err_msg=name)


def test_to_mcpc_keeps_base_and_tool() -> None:
    robot = random_dh(3, "mdh")
    mcpc = to_mcpc(robot)
    for nm in robot.param_names:
        if nm.startswith(("base.", "tool.")):
            assert mcpc.value(nm) == robot.value(nm)
    assert mcpc.compensable == ()
    assert mcpc.joints == robot.joints
    assert mcpc.meta["converted_from"] == "mdh"
    assert "MCPC" in mcpc.name


def test_euler_xyz_in_and_out_of_gimbal_lock() -> None:
    from scipy.spatial.transform import Rotation
    for angles in ([0.3, -1.2, 2.0], [0.3, np.pi / 2, 0.0], [-2.0, -np.pi / 2, 0.0]):
        R = Rotation.from_euler("XYZ", angles).as_matrix()
        back = Rotation.from_euler("XYZ", euler_xyz(R)).as_matrix()
        np.testing.assert_allclose(back, R, atol=1e-15)
    np.testing.assert_allclose(euler_xyz(Rotation.from_euler("XYZ", [0.3, -1.2, 2.0]).as_matrix()),
                               [0.3, -1.2, 2.0], atol=1e-14)


# --- compensable names, defaults and errors --------------------------------------------------------
def test_compensable_names_are_mapped_where_they_exist() -> None:
    rs = load_robot("rs010n")
    assert to_dh(rs).compensable == rs.compensable        # θ offsets, d4, a1..a3 exist in DH
    assert to_mcpc(rs).compensable == ()
    mdh = to_mdh(to_dh(rs))
    assert mdh.beta_joints == (2,)
    assert mdh.compensable == rs.compensable
    ur5 = load_robot("ur5")
    assert len(ur5.compensable) == 24 and to_dh(ur5).compensable == ur5.compensable


def test_default_beta_joints_follow_nominally_parallel_axes() -> None:
    assert to_mdh(to_dh(load_robot("rs010n"))).beta_joints == (2,)
    assert to_mdh(load_robot("puma560_dh")).beta_joints == (2,)
    ur5_dh = to_dh(load_robot("ur5"))
    assert nominally_parallel_joints(ur5_dh) == (2, 3)


def test_mdh_to_mdh_moves_beta_only_when_the_dropped_one_is_zero() -> None:
    ur5 = load_robot("ur5")                                  # β on 2 and 3, both 0
    assert to_mdh(ur5, beta_joints=[2]).beta_joints == (2,)
    tilted = ur5.with_params({"beta[3]": 0.01})
    assert to_mdh(tilted).beta_joints == (2, 3)              # the default keeps β ≠ 0 joints
    with pytest.raises(ValueError, match=r"cannot drop beta\[3\] = 0.01 rad"):
        to_mdh(tilted, beta_joints=[2])


def test_prismatic_joints_are_refused_by_geometric_conversions() -> None:
    joints = [Joint(), Joint(), Joint(JointType.PRISMATIC, 0.0, 300.0)]
    robot = Robot.from_table("rrp", "dh", joints, [dict(alpha=np.pi / 2), dict(a=300.0), {}])
    for convert in (to_dh, to_mcpc):
        with pytest.raises(ValueError, match="geometric conversion supports revolute joints; joint 3 is prismatic"):
            convert(robot)
    assert to_mdh(robot).beta_joints == (2,)                # DH -> MDH is exact for any joint type


def test_nominally_parallel_joints_needs_dh_twists() -> None:
    with pytest.raises(ValueError, match="needs a DH or MDH robot, got mcpc"):
        nominally_parallel_joints(load_robot("puma560_mcpc"))


# --- PUMA 560: seed 000 Table 1 against the standard DH geometry -------------------------------------
TABLE1 = {  # seed 000 Table 1, links 0..6: x mm, alpha deg, y mm, beta deg
    "x": [-100, 0, 431.8, -20.32, 0, 0, 0], "alpha": [90, -90, 0, 90, -90, 90, 0],
    "y": [-1000, -700, 0, 149.09, -433.07, 0, 0], "beta": [180, 0, 0, 0, 0, 0, 0],
}


def _mcpc_link(robot: Robot, i: int) -> dict[str, float]:
    return {"x": robot.value(f"x[{i}]"), "y": robot.value(f"y[{i}]"),
            "alpha": robot.value(f"alpha[{i}]") / D2R, "beta": robot.value(f"beta[{i}]") / D2R}


def test_puma_table1_has_the_dh_geometry_invariants() -> None:
    """`to_dh(Table 1)` against `puma560_dh`, the invariants of the axis lines.

    Match (to 1e-6): |a_i| and |α_i| for links 1–5 (the common normals and twists between axes
    1–6: a2 = 431.8, a3 = 20.32, twists 90, 0, 90, 90, 90) and |d_i| for d2 … d5 (offsets along
    the interior axes: 0, 149.09, 433.07, 0). Depend on frame placement: d1 (Table 1 puts the
    world 700 mm below the shoulder along axis 1, the DH file puts frame 0 at the shoulder), the
    base, the θ offsets (zeros), link 6 and the tool (d6 = 56.25 in the DH file sits in the tool
    of the converted robot). Signs of α_i and a_i depend on the x-axis choices, hence |·|.
    """
    dh = load_robot("puma560_dh")
    table = to_dh(load_robot("puma560_mcpc"))
    for i in range(1, 6):
        np.testing.assert_allclose(abs(table.value(f"a[{i}]")), abs(dh.value(f"a[{i}]")), atol=1e-6)
        np.testing.assert_allclose(abs(table.value(f"alpha[{i}]")), abs(dh.value(f"alpha[{i}]")), atol=1e-9)
    for i in range(2, 6):
        np.testing.assert_allclose(abs(table.value(f"d[{i}]")), abs(dh.value(f"d[{i}]")), atol=1e-6)
    np.testing.assert_allclose(table.value("d[1]"), 700.0, atol=1e-9)        # world placement
    np.testing.assert_allclose(table.value("tool.z"), 56.25, atol=1e-9)     # flange offset


def test_puma_dh_to_mcpc_matches_table1_interior_links() -> None:
    """`to_mcpc(puma560_dh)` against Table 1, links 2–5.

    Magnitudes |x|, |y|, |α|, |β| match Table 1 exactly. Signs do not: α3, x3, y3, α4, y4, α5
    come out opposite, because MCPC frames inherit their x axes from the base and the joint
    zeros. With the zeros of joints 1, 2, 3 turned by 180° (joint 1's half turn is Table 1's
    β0 = 180° world frame) `to_mcpc` gives Table 1's links 1–5 with their signs; link 0 is the
    world placement and γ6 (−180° here, 0 in Table 1) the tool placement, both free.
    """
    dh = load_robot("puma560_dh")
    plain = to_mcpc(dh)
    for i in range(2, 6):
        got = _mcpc_link(plain, i)
        for key in ("x", "y", "alpha", "beta"):
            np.testing.assert_allclose(abs(got[key]), abs(TABLE1[key][i]), atol=1e-6, err_msg=f"{key}[{i}]")
    assert plain.value("x[3]") == pytest.approx(20.32) and TABLE1["x"][3] == -20.32
    turned = to_mcpc(dh.with_params({f"theta_off[{j}]": np.pi for j in (1, 2, 3)}))
    for i in range(1, 6):
        got = _mcpc_link(turned, i)
        for key in ("x", "y", "alpha", "beta"):
            if i == 1 and key == "y":
                continue  # y1 = −700: height of Table 1's world origin below the shoulder
            np.testing.assert_allclose(got[key], TABLE1[key][i], atol=1e-9, err_msg=f"{key}[{i}]")
    np.testing.assert_allclose(turned.value("z[6]"), 56.25, atol=1e-9)


def _shoulder_frame(robot: Robot) -> np.ndarray:
    """Frame on the intersection of axes 1 and 2: z = axis 1, x = axis1 × axis2 (q = 0)."""
    p, u = joint_axes(robot)
    c = np.cross(u[0], u[1])
    t = np.cross(p[1] - p[0], u[1]) @ c / (c @ c)
    T = np.eye(4)
    x = c / np.linalg.norm(c)
    T[:3, :3] = np.column_stack([x, np.cross(u[0], x), u[0]])
    T[:3, 3] = p[0] + t * u[0]
    return T


@pytest.mark.parametrize("zero_shift_deg, same", [((0, 180, 180, 0, 0, 0), True), ((0,) * 6, False)])
def test_puma_table1_is_the_dh_arm_with_joints_2_and_3_zeroed_half_a_turn_away(zero_shift_deg, same) -> None:
    """T_table1(q) = W · T_dh(q + o) · U for every q, with W, U fixed, iff o = (·, 180°, 180°, 0, 0, ·).

    Table 1 therefore describes exactly the standard-DH PUMA 560 (same axis lines, same senses),
    with joint 2 and 3 zeros half a turn apart from Corke's — or, equivalently, with x2 = −431.8
    instead of +431.8 at Corke's zeros (a lost minus sign in the OCR is possible; the other signs
    of Table 1 are consistent). W and U are solved at q = 0 from the shoulder frames.
    """
    table = load_robot("puma560_mcpc")
    dh = load_robot("puma560_dh")
    shifted = dh.with_params({f"theta_off[{j + 1}]": dh.value(f"theta_off[{j + 1}]") + o * D2R
                              for j, o in enumerate(zero_shift_deg)})
    W = _shoulder_frame(table) @ np.linalg.inv(_shoulder_frame(shifted))
    U = np.linalg.inv(W @ forward_kinematics(shifted, np.zeros(6))) @ forward_kinematics(table, np.zeros(6))
    q = random_q(table, 1000, seed=3)
    err = np.abs(forward_kinematics(table, q) - W @ forward_kinematics(shifted, q) @ U)[..., :3, :].max()
    if same:
        assert err < 1e-9
    else:
        assert err > 100.0


@pytest.mark.parametrize("beta", [1e-2, 1e-3, 1e-6])
def test_nearly_parallel_axes_are_exact_in_mcpc_and_ill_conditioned_in_dh(beta: float) -> None:
    """A tiny β between parallel UR axes: MCPC stays exact with small parameters; standard DH
    moves the common normal ~a/β away (the discontinuity that MDH and MCPC exist to avoid), and
    its FK carries rounding of order eps·|d|, still exact in every other respect."""
    ur5 = load_robot("ur5").with_params({"beta[2]": beta, "beta[3]": -beta / 2})
    q = random_q(ur5, 1000, seed=11)
    mcpc = to_mcpc(ur5)
    assert_same_fk(ur5, mcpc, q)
    assert max(abs(mcpc.value(f"{p}[{i}]")) for p in "xy" for i in range(7)) < 500.0
    dh = to_dh(ur5)
    d_max = max(abs(dh.value(f"d[{i}]")) for i in range(1, 7))
    assert d_max > 300.0 / beta
    err = np.abs(forward_kinematics(dh, q) - forward_kinematics(ur5, q))[..., :3, 3].max()
    assert err < 10 * np.finfo(float).eps * d_max
