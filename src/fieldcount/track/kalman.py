"""A bank of constant-velocity Kalman filters, one per track, run all at once.

The seed paper's model: state [px, py, vx, vy] (pixels, pixels per second), transition
A = [[I, dT I], [0, I]], measurement H = [I 0], Q from the discrete white-noise model of an
acceleration with variance ``q`` (filterpy's ``Q_discrete_white_noise(dim=2, block_size=2,
order_by_dim=False)``), R = r I. Predict and update are vectorised over tracks; the update uses
the Joseph form, as ``filterpy.kalman.KalmanFilter.update`` does, so the bank equals one filterpy
filter per track to rounding.

Motion-aware prediction: trees stand still on the ground, so a track's image position moves with
the camera. ``predict(dt, warp=H)`` first maps each position through the frame-to-frame
homography H (and its covariance through H's local Jacobian); the velocity then only carries the
residual the homography does not explain.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KalmanBank", "cv_matrices"]


def cv_matrices(
    dt: float, q: float, r: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """F (4, 4), Q (4, 4), H (2, 4), R (2, 2) of the constant-velocity model."""
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    # discrete white-noise acceleration, per axis [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] * q
    a, b, c = dt**4 / 4.0, dt**3 / 2.0, dt**2
    Q = q * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]], float)
    H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], float)
    R = r * np.eye(2)
    return F, Q, H, R


class KalmanBank:
    """States ``x`` (N, 4) and covariances ``P`` (N, 4, 4) of N tracks."""

    def __init__(self, q: float, r: float, p0_pos: float = 10.0, p0_vel: float = 1e4):
        self.q, self.r = float(q), float(r)
        self.p0 = np.diag([p0_pos, p0_pos, p0_vel, p0_vel]).astype(float)
        self.x = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))

    def __len__(self) -> int:
        return len(self.x)

    def add(self, z: np.ndarray, v0: np.ndarray | None = None) -> np.ndarray:
        """New tracks at measured positions z (M, 2); returns their indices."""
        z = np.asarray(z, float).reshape(-1, 2)
        x = np.zeros((len(z), 4))
        x[:, :2] = z
        if v0 is not None:
            x[:, 2:] = v0
        start = len(self.x)
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, np.repeat(self.p0[None], len(z), axis=0)])
        return np.arange(start, start + len(z))

    def reset(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Tracks ``idx`` (M,) start again at measured positions z (M, 2), at rest, with the
        initial covariance (a track found again after its prediction went astray)."""
        idx = np.asarray(idx, int)
        if not len(idx):
            return
        self.x[idx] = 0.0
        self.x[idx, :2] = np.asarray(z, float).reshape(-1, 2)
        self.P[idx] = self.p0

    def keep(self, mask: np.ndarray) -> None:
        """Keep the filters where ``mask`` (K,) is true."""
        self.x, self.P = self.x[mask], self.P[mask]

    def predict(self, dt: float, warp: np.ndarray | None = None, warp_sigma: float = 0.0) -> None:
        """x = F x, P = F P F' + Q; with ``warp`` (3x3 homography, previous frame to this one)
        the positions and their covariance are first carried by the camera's motion, whose own
        error (``warp_sigma`` px) adds to the position covariance."""
        if not len(self.x):
            return
        F, Q, _, _ = cv_matrices(dt, self.q, self.r)
        if warp is not None:
            p = self.x[:, :2]
            W = np.asarray(warp, float)
            hp = p @ W[:, :2].T + W[:, 2]
            w = hp[:, 2:3]
            new = hp[:, :2] / w
            # local Jacobian of the homography at each point
            J = (W[None, :2, :2] - new[:, :, None] * W[None, 2:3, :2]) / w[:, :, None]
            self.x[:, :2] = new
            self.x[:, 2:] = np.einsum("nij,nj->ni", J, self.x[:, 2:])
            T = np.zeros((len(p), 4, 4))
            T[:, :2, :2] = J
            T[:, 2:, 2:] = J
            self.P = T @ self.P @ np.transpose(T, (0, 2, 1))
        self.x = self.x @ F.T
        self.P = F @ self.P @ F.T + Q
        if warp is not None and warp_sigma > 0:
            self.P[:, 0, 0] += warp_sigma**2
            self.P[:, 1, 1] += warp_sigma**2

    def innovation_cov(self, idx: np.ndarray | None = None) -> np.ndarray:
        """S = H P H' + R for tracks ``idx`` (all by default): (K, 2, 2)."""
        P = self.P if idx is None else self.P[idx]
        return P[:, :2, :2] + self.r * np.eye(2)

    def update(self, idx: np.ndarray, z: np.ndarray) -> None:
        """Measurement z (M, 2) for tracks idx (M,), Joseph-form covariance update."""
        if len(idx) == 0:
            return
        idx = np.asarray(idx)
        x, P = self.x[idx], self.P[idx]
        _, _, H, R = cv_matrices(1.0, self.q, self.r)
        S = P[:, :2, :2] + R
        PHt = P[:, :, :2]  # P H'
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        Sinv = np.empty_like(S)  # analytic 2x2 inverse
        Sinv[:, 0, 0], Sinv[:, 1, 1] = S[:, 1, 1] / det, S[:, 0, 0] / det
        Sinv[:, 0, 1], Sinv[:, 1, 0] = -S[:, 0, 1] / det, -S[:, 1, 0] / det
        K = PHt @ Sinv  # (M, 4, 2)
        y = np.asarray(z, float) - x[:, :2]
        x = x + np.einsum("nij,nj->ni", K, y)
        IKH = np.eye(4)[None] - K @ H
        P = IKH @ P @ np.transpose(IKH, (0, 2, 1)) + K @ R @ np.transpose(K, (0, 2, 1))
        self.x[idx], self.P[idx] = x, P
