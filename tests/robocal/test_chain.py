"""Property tests of the kernel (robocal.chain through robocal.kinematics).

Random chains of every convention (DH, MDH with β ≠ 0, MCPC; revolute and prismatic joints;
random base and tool frames) × batch shapes × {random, near-singular} configurations:

* the analytic identification and joint Jacobians against central finite differences of FK;
* FK and the link frames against a product of 4×4 matrices written here, independently;
* seed 002 Eq. 8 (one MDH link's G_i) against the kernel's Jacobian in the link frame.

Finite-difference step (argued once, used everywhere). A central difference has truncation
error h²/6·|f'''| and rounding error ≈ eps·|f|/h. Positions here reach |p| ≲ 6000 mm.
* Angles: f''' ~ lever arm ≲ 6000 mm, so h = 1e-5 rad gives truncation ≲ 1e-7 mm and
  rounding ≲ 2.2e-16·6000/1e-5 ≈ 1.3e-7 mm — both ≪ 1e-6 × the column scale (≥ 100 mm,
  see `_L_REF`). h ≈ eps^(1/3)·(scale) is the classical optimum; 1e-5 sits next to it.
* Lengths: FK is affine in every length (p = Σ R_k v_k), so the truncation error is exactly
  zero and only rounding remains, eps·|p|/h ≈ 1.3e-9 mm for h = 1e-3 mm against a unit column.
* Orientation rows: log(R(p+h)·R(p−h)ᵀ)/(2h) is the world angular rate up to O(h²) ≈ 1e-10;
  rounding eps/h ≈ 2e-11 rad.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robocal import kinematics, tcp_kernel
from robocal.geometry import rotation_error
from robocal.robot import Joint, Robot

H_ANGLE = 1e-5  # rad
H_LENGTH = 1e-3  # mm
RTOL = 1e-6
# Column scale = max(|position column| mm/unit, L_REF·|orientation column| rad/unit): an angle
# column is measured as the motion of a point L_REF from its axis, so a rotation whose axis
# passes through the TCP (position column ≈ 0) is still judged on a sensible scale.
_L_REF = 100.0  # mm

PROPERTY = settings(max_examples=10, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
BATCHES = st.sampled_from([(), (1,), (7,), (2, 3)])


# ------------------------------------------------------------------ independent reference FK

def _rot(axis: int, v: float) -> np.ndarray:
    c, s = np.cos(v), np.sin(v)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    M = np.eye(4)
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
    return M


def Rx(v: float) -> np.ndarray:
    return _rot(0, v)


def Ry(v: float) -> np.ndarray:
    return _rot(1, v)


def Rz(v: float) -> np.ndarray:
    return _rot(2, v)


def Trans(x: float, y: float, z: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = x, y, z
    return M


def _frame(f: dict) -> np.ndarray:
    return Trans(f["x"], f["y"], f["z"]) @ Rx(f["rx"]) @ Ry(f["ry"]) @ Rz(f["rz"])


def reference_frames(spec: dict, q: np.ndarray) -> list[np.ndarray]:
    """World frames [base, link…, flange, tcp] for ONE joint vector, by 4×4 products.

    DH/MDH link: Rz(θ)·Tz(d)·Tx(a)·Rx(α)[·Ry(β)] with q added to θ (revolute) or d (prismatic);
    MCPC (seed 000 Eq. 3.1/3.2): B_i = Q_i·Rx(α)·Ry(β)·Trans(x, y, 0), B_n = Q_n·Rx·Ry·Rz(γ)·Trans(x, y, z).
    """
    T = _frame(spec["base"])
    out = [T]
    prism = spec["prismatic"]
    for r, row in enumerate(spec["links"]):
        if spec["convention"] == "mcpc":
            Q = np.eye(4) if r == 0 else (Trans(0, 0, q[r - 1]) if prism[r - 1] else Rz(q[r - 1]))
            A = Q @ Rx(row["alpha"]) @ Ry(row["beta"])
            if r < len(prism):
                A = A @ Trans(row["x"], row["y"], 0.0)
            else:
                A = A @ Rz(row["gamma"]) @ Trans(row["x"], row["y"], row["z"])
        else:
            th = row["theta"] + (0.0 if prism[r] else q[r])
            d = row["d"] + (q[r] if prism[r] else 0.0)
            A = Rz(th) @ Trans(0, 0, d) @ Trans(row["a"], 0, 0) @ Rx(row["alpha"])
            if "beta" in row:
                A = A @ Ry(row["beta"])
        T = T @ A
        out.append(T)
    out.append(T)  # flange
    out.append(T @ _frame(spec["tool"]))
    return out


# ------------------------------------------------------------------------ random chains

def random_spec(seed: int, convention: str, n: int, parallel: bool) -> dict:
    """A random robot table; `parallel` makes all consecutive joint axes (nearly) parallel."""
    rng = np.random.default_rng(seed)
    prism = [bool(b) for b in rng.random(n) < 0.3]

    def frame(s):
        return dict(zip(("x", "y", "z"), rng.uniform(-s, s, 3), strict=True),
                    **dict(zip(("rx", "ry", "rz"), rng.uniform(-np.pi, np.pi, 3), strict=True)))

    links = []
    if convention == "mcpc":
        for i in range(n + 1):
            ab = rng.uniform(-1e-6, 1e-6, 2) if parallel and i < n else rng.uniform(-np.pi, np.pi, 2)
            row = dict(alpha=ab[0], beta=ab[1], x=rng.uniform(-300, 300), y=rng.uniform(-300, 300))
            if i == n:
                row.update(gamma=rng.uniform(-np.pi, np.pi), z=rng.uniform(-300, 300))
            links.append(row)
        betas: tuple[int, ...] = ()
    else:
        betas = ()
        if convention == "mdh":  # at least one β joint, |β| ≥ 0.01 rad
            betas = tuple(int(b) + 1 for b in np.nonzero(rng.random(n) < 0.5)[0]) or (int(rng.integers(1, n + 1)),)
        for i in range(1, n + 1):
            alpha = rng.choice([0.0, np.pi]) + rng.uniform(-1e-6, 1e-6) if parallel else rng.uniform(-np.pi, np.pi)
            row = dict(theta=rng.uniform(-np.pi, np.pi), d=rng.uniform(-300, 300),
                       a=rng.uniform(-300, 300), alpha=alpha)
            if i in betas:
                row["beta"] = rng.choice([-1, 1]) * rng.uniform(0.01, 0.5)
            links.append(row)
    return dict(convention=convention, prismatic=prism, links=links, beta_joints=betas,
                base=frame(1000.0), tool=frame(200.0))


def build(spec: dict) -> Robot:
    # compensable=(): from_table's default (seed 002's θ-offset set for any 6-joint DH/MDH arm)
    # names theta_off[i] even for prismatic joints, whose offset is called theta[i].
    joints = [Joint("prismatic", -500.0, 500.0) if p else Joint() for p in spec["prismatic"]]
    return Robot.from_table("random", spec["convention"], joints, spec["links"], base=spec["base"],
                            tool=spec["tool"], beta_joints=spec["beta_joints"], compensable=())


def random_q(spec: dict, kind: str, batch: tuple[int, ...], seed: int) -> np.ndarray:
    """Joint vectors (*batch, n): random, or near a wrist singularity / stretched arm."""
    rng = np.random.default_rng(seed + 1)
    prism = np.array(spec["prismatic"])
    n = prism.size
    q = np.where(prism, rng.uniform(-300, 300, batch + (n,)), rng.uniform(-np.pi, np.pi, batch + (n,)))
    if kind == "wrist":  # q5 ≈ 0 (the last joint on shorter chains)
        j = min(4, n - 1)
        q[..., j] = rng.choice([-1, 1], batch) * 10.0 ** rng.uniform(-7, -4, batch)
    elif kind == "stretched":  # all link rotations zero: links in line
        theta = np.zeros(n) if spec["convention"] == "mcpc" else np.array([r["theta"] for r in spec["links"]])
        q[...] = np.where(prism, 0.0, -theta) + rng.uniform(-1e-7, 1e-7, batch + (n,))
    return q


def case(seed: int, convention: str, n: int, kind: str, batch: tuple[int, ...]):
    spec = random_spec(seed, convention, n, parallel=kind == "parallel")
    return spec, build(spec), random_q(spec, kind, batch, seed)


# Convention × configuration are parametrized (every pair is always covered); hypothesis draws
# the chain (seed → link table, base, tool, joint types), its length and the batch shape.
CASES = st.tuples(st.integers(0, 2**31 - 1), st.integers(1, 7), BATCHES)
GRID = pytest.mark.parametrize("convention, kind", [(c, k) for c in ("dh", "mdh", "mcpc")
                                                    for k in ("random", "wrist", "stretched", "parallel")])


# ------------------------------------------------------------------------ FD comparison

def fd_mismatch(J: np.ndarray, J_fd: np.ndarray) -> float:
    """Worst |J − J_fd| over a column, relative to that column's scale (see `_L_REF`)."""
    J = J.reshape(-1, 6, J.shape[-1])
    J_fd = J_fd.reshape(J.shape)
    scale = np.maximum(np.linalg.norm(J[:, :3], axis=1), _L_REF * np.linalg.norm(J[:, 3:], axis=1))
    err = np.maximum(np.abs(J - J_fd)[:, :3].max(axis=1), _L_REF * np.abs(J - J_fd)[:, 3:].max(axis=1))
    return float((err / np.maximum(scale, 1.0)).max())


def fd_columns(fk, x: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Central differences of pose `fk(x) (..., 4, 4)` w.r.t. each component of x: (..., 6, len(x))."""
    cols = []
    for c, h in enumerate(steps):
        dx = np.zeros_like(x)
        dx[..., c] = h
        Tp, Tm = fk(x + dx), fk(x - dx)
        dp = (Tp[..., :3, 3] - Tm[..., :3, 3]) / (2 * h)
        dw = rotation_error(Tp[..., :3, :3], Tm[..., :3, :3]) / (2 * h)
        cols.append(np.concatenate([dp, dw], axis=-1))
    return np.stack(cols, axis=-1)


def identification_mismatch(robot: Robot, q: np.ndarray) -> float:
    T, J = kinematics.identification_jacobian(robot, q)
    assert T.shape == q.shape[:-1] + (4, 4) and J.shape == q.shape[:-1] + (6, robot.n_params)
    steps = np.where(robot.is_angle(), H_ANGLE, H_LENGTH)
    J_fd = fd_columns(lambda p: kinematics.forward_kinematics(robot, q, p), robot.params.copy(), steps)
    return fd_mismatch(J, J_fd)


def joint_mismatch(robot: Robot, q: np.ndarray) -> float:
    T, J = kinematics.joint_jacobian(robot, q)
    assert T.shape == q.shape[:-1] + (4, 4) and J.shape == q.shape[:-1] + (6, robot.n_joints)
    steps = np.array([H_LENGTH if j.type.value == "prismatic" else H_ANGLE for j in robot.joints])
    J_fd = fd_columns(lambda x: kinematics.forward_kinematics(robot, x), q, steps)
    return fd_mismatch(J, J_fd)


# ------------------------------------------------------------------------------ the tests

@GRID
@PROPERTY
@given(CASES)
def test_identification_jacobian_matches_central_differences(convention: str, kind: str, args) -> None:
    seed, n, batch = args
    _, robot, q = case(seed, convention, n, kind, batch)
    assert identification_mismatch(robot, q) < RTOL


@GRID
@PROPERTY
@given(CASES)
def test_joint_jacobian_matches_central_differences(convention: str, kind: str, args) -> None:
    seed, n, batch = args
    _, robot, q = case(seed, convention, n, kind, batch)
    assert joint_mismatch(robot, q) < RTOL


@GRID
@PROPERTY
@given(CASES)
def test_forward_kinematics_matches_matrix_product(convention: str, kind: str, args) -> None:
    seed, n, batch = args
    spec, robot, q = case(seed, convention, n, kind, batch)
    T = kinematics.forward_kinematics(robot, q)
    frames = kinematics.link_frames(robot, q)
    assert T.shape == q.shape[:-1] + (4, 4)
    qf, Tf = q.reshape(-1, robot.n_joints), T.reshape(-1, 4, 4)
    Ff = frames.reshape((-1,) + frames.shape[-3:])
    for b in range(qf.shape[0]):
        ref = reference_frames(spec, qf[b])
        np.testing.assert_allclose(Tf[b, :3, 3], ref[-1][:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(Tf[b], ref[-1], rtol=0, atol=1e-12 * max(1.0, np.abs(ref[-1]).max()))
        # First frame is the base, last the TCP, last-but-one the flange.
        np.testing.assert_allclose(Ff[b, 0], ref[0], rtol=0, atol=1e-9)
        # FK composes runs of constant motions differently when no frame is wanted: equal
        # to rounding, not bit for bit
        np.testing.assert_allclose(Ff[b, -1], Tf[b], rtol=0, atol=1e-12 * max(1.0, np.abs(Tf[b]).max()))
        np.testing.assert_allclose(Ff[b, -2], ref[-2], rtol=0, atol=1e-9)
        assert Ff.shape[1] == len(ref) == len(robot.frame_names)
        for k in range(1, Ff.shape[1] - 1):  # the link frames, in order
            np.testing.assert_allclose(Ff[b, k], ref[k], rtol=0, atol=1e-9)


def _ur5() -> Robot:
    d, a = [89.159, 0, 0, 109.15, 94.65, 82.3], [0, -425.0, -392.25, 0, 0, 0]
    alpha = np.deg2rad([90, 0, 0, 90, -90, 0])
    links = [dict(d=x, a=y, alpha=z) for x, y, z in zip(d, a, alpha, strict=True)]
    return Robot.from_table("UR5", "dh", [Joint()] * 6, links, tool=dict(z=50.0, rx=0.1))


@pytest.mark.parametrize("where", ["wrist", "elbow", "both"])
@pytest.mark.parametrize("eps", [1e-7, 1e-5, 1e-4])
def test_jacobians_at_real_singularities(where: str, eps: float) -> None:
    """A real arm (UR5) next to its wrist (q5 → 0) and elbow (q3 → 0, arm stretched) singularities."""
    robot = _ur5()
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (5, 6))
    if where in ("wrist", "both"):
        q[:, 4] = eps
    if where in ("elbow", "both"):
        q[:, 2] = -eps
    _, J = kinematics.joint_jacobian(robot, q)
    # Really singular: the smallest singular value vanishes with eps (≈ 0.75·eps at the wrist,
    # ≈ 3.6·eps at the elbow, mixed units), far below the ~100 of a generic pose.
    assert np.linalg.svd(J, compute_uv=False)[:, -1].max() < 5 * eps
    assert identification_mismatch(robot, q) < RTOL
    assert joint_mismatch(robot, q) < RTOL


@pytest.mark.parametrize("convention", ["dh", "mdh", "mcpc"])
def test_link_frames_align_with_frame_names(convention: str) -> None:
    """One frame per name, even where two names mark the same motion (last link = flange)."""
    spec, robot, q = case(3, convention, 6, "random", (4,))
    frames = kinematics.link_frames(robot, q)
    assert frames.shape == (4, len(robot.frame_names), 4, 4)
    names = list(robot.frame_names)
    assert names[0] == "base" and names[-2:] == ["flange", "tcp"]
    for b in range(4):
        ref = reference_frames(spec, q[b])
        assert len(ref) == len(names)
        for k, name in enumerate(names):
            np.testing.assert_allclose(frames[b, k], ref[k], rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_array_equal(frames[b, -2], frames[b, -3])  # flange is the last link frame


def seed002_G(theta: float, a: float, alpha: float, beta: float) -> np.ndarray:
    """Seed 002 Eq. 8: (6, 5) map of (Δθ, Δd, Δa, Δα, Δβ) to (dx, dy, dz, δx, δy, δz) in frame i.

    Eq. 8 as printed has +cα·sβ for dx/Δd; Eq. 6 (ΔP row 1: −cα·sβ·Δd), k² of Eq. 13 and the
    derivation (Δd moves along z_{i−1} = Ry(−β)Rx(−α)·z in frame i) all give −cα·sβ: the print is
    an OCR/typesetting slip, the minus sign is used here. θ does not appear (G is in frame i).
    """
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    return np.array([
        [a * sa * sb, -ca * sb, cb, 0, 0],
        [a * ca, sa, 0, 0, 0],
        [-a * sa * cb, ca * cb, sb, 0, 0],
        [-ca * sb, 0, 0, cb, 0],
        [sa, 0, 0, 0, 1],
        [ca * cb, 0, 0, sb, 0],
    ])


@settings(max_examples=25, derandomize=True, deadline=None, database=None)
@given(st.integers(0, 2**31 - 1))
def test_seed002_eq8_single_mdh_link(seed: int) -> None:
    rng = np.random.default_rng(seed)
    theta, alpha, beta = rng.uniform(-np.pi, np.pi, 3)
    d, a = rng.uniform(-500, 500, 2)
    base_values = np.r_[rng.uniform(-1000, 1000, 3), rng.uniform(-np.pi, np.pi, 3)]
    base = dict(zip(("x", "y", "z", "rx", "ry", "rz"), base_values, strict=True))
    robot = Robot.from_table("one link", "mdh", [Joint()],
                             [dict(theta=theta, d=d, a=a, alpha=alpha, beta=beta)], base=base, beta_joints=(1,))
    q = rng.uniform(-np.pi, np.pi, (5, 1))
    T, J = kinematics.identification_jacobian(robot, q)
    cols = robot.indices(["theta_off[1]", "d[1]", "a[1]", "alpha[1]", "beta[1]"])
    Rt = np.swapaxes(T[:, :3, :3], 1, 2)  # world -> link frame i (tool is identity: TCP = frame i)
    J_local = np.concatenate([Rt @ J[:, :3, cols], Rt @ J[:, 3:, cols]], axis=1)
    G = seed002_G(theta, a, alpha, beta)
    np.testing.assert_allclose(J_local, np.broadcast_to(G, J_local.shape), rtol=0, atol=1e-9 * max(1.0, abs(a)))


# ------------------------------------------------------------------------- input checks

def _six_axis() -> Robot:
    return build(random_spec(0, "mdh", 6, parallel=False))


@pytest.mark.parametrize("fn", [kinematics.forward_kinematics, kinematics.identification_jacobian,
                                kinematics.joint_jacobian, kinematics.link_frames])
def test_wrong_joint_count_raises(fn) -> None:
    robot = _six_axis()
    with pytest.raises(ValueError, match=r"expected q with shape \(\.\.\., 6\).*got \(5, 7\)"):
        fn(robot, np.zeros((5, 7)))
    with pytest.raises(ValueError, match=r"expected q with shape \(\.\.\., 6\).*got \(\)"):
        fn(robot, 0.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_q_raises(bad: float) -> None:
    robot = _six_axis()
    q = np.zeros((3, 6))
    q[1, 2] = bad
    with pytest.raises(ValueError, match="q must be finite"):
        kinematics.forward_kinematics(robot, q)
    with pytest.raises(ValueError, match="q must be finite"):
        kinematics.identification_jacobian(robot, q)


def test_wrong_params_length_raises() -> None:
    robot = _six_axis()
    P = robot.n_params
    with pytest.raises(ValueError, match=rf"expected params with shape \({P},\), got \({P - 1},\)"):
        kinematics.forward_kinematics(robot, np.zeros(6), robot.params[:-1])
    with pytest.raises(ValueError, match=rf"expected params with shape \({P},\), got \({P},\s*1\)"):
        kinematics.identification_jacobian(robot, np.zeros(6), robot.params[:, None])
    with pytest.raises(ValueError, match=rf"expected params with shape \({P},\)"):
        tcp_kernel.chain_forward_kinematics(robot.chain, np.zeros(P + 1), np.zeros((2, 6)))
