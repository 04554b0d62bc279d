"""A plain finite-difference identification, the baseline the identification benchmark runs
in the same process: what an engineer writes with numpy and scipy alone.

* FK: the chain's elementary motions (robocal's robot description read as data — motion
  codes, driving parameter and joint, constant part) composed as batched 4×4 products,
  one per motion; nothing shared with robocal's kernels.
* Pass 1: the base and tool frames alone, `least_squares(method="lm", jac="2-point")` from
  the nominal model.
* Pruning: the forward-difference Jacobian of every selected parameter there, columns
  scaled (angles by the reach), QR with column pivoting; the columns whose pivot clears
  the noise threshold σ/τ (τ = 1 mm, as robocal argues it) are kept.
* Pass 2: `least_squares(method="lm", jac="2-point")` on the kept columns.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import qr
from scipy.optimize import least_squares

TOL = 1e-10


def fk_positions(motion: np.ndarray, param: np.ndarray, joint: np.ndarray, const: np.ndarray,
                 x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """TCP positions (N, 3) mm: the product of every motion's 4×4 transform, batched over poses."""
    N = q.shape[0]
    T = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    for k in range(motion.size):
        v = np.full(N, const[k])
        if param[k] >= 0:
            v = v + x[param[k]]
        if joint[k] >= 0:
            v = v + q[:, joint[k]]
        E = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
        a = int(motion[k]) % 3
        if motion[k] < 3:
            i, j = [(1, 2), (2, 0), (0, 1)][a]
            c, s = np.cos(v), np.sin(v)
            E[:, i, i], E[:, j, i], E[:, i, j], E[:, j, j] = c, s, -s, c
        else:
            E[:, a, 3] = v
        T = T @ E
    return T[:, :3, 3]


def identify_fd(chain, x0: np.ndarray, is_angle: np.ndarray, frames: np.ndarray, selected: np.ndarray,
                q: np.ndarray, p_meas: np.ndarray, noise_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(identified parameter vector, indices kept by the pruning)."""
    args = (chain.motion, chain.param, chain.joint, chain.const)

    def residual(z: np.ndarray, idx: np.ndarray, base: np.ndarray) -> np.ndarray:
        x = base.copy()
        x[idx] = z
        return (fk_positions(*args, x, q) - p_meas).ravel()

    reach = float(np.linalg.norm(fk_positions(*args, x0, q), axis=1).max())
    scale = np.where(is_angle, 1.0 / reach, 1.0)
    pass1 = least_squares(residual, x0[frames], args=(frames, x0), method="lm", jac="2-point",
                          x_scale=scale[frames], xtol=TOL, ftol=TOL, gtol=TOL)
    x1 = x0.copy()
    x1[frames] = pass1.x
    # forward differences of every selected column at the pass-1 estimate
    r0 = residual(x1[selected], selected, x1)
    J = np.empty((r0.size, selected.size))
    for c, k in enumerate(selected):
        h = 1e-7 if is_angle[k] else 1e-4
        z = x1[selected].copy()
        z[c] += h
        J[:, c] = (residual(z, selected, x1) - r0) / h
    _, R, piv = qr(J * scale[selected], mode="economic", pivoting=True)
    keep = np.sort(selected[piv[np.abs(np.diag(R)) > noise_mm / 1.0]])
    pass2 = least_squares(residual, x1[keep], args=(keep, x1), method="lm", jac="2-point",
                          x_scale=scale[keep], xtol=TOL, ftol=TOL, gtol=TOL)
    x2 = x1.copy()
    x2[keep] = pass2.x
    return x2, keep
