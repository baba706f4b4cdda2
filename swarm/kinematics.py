"""Unicycle kinematics (1) integrated exactly over a zero-order-hold step."""

import numpy as np

from swarm.geometry import sinc


def unicycle_step(pose: np.ndarray, v, omega, dt: float) -> np.ndarray:
    """Exact solution of (1) after ``dt`` seconds of constant (v, omega).

    pose: (..., 3) world-frame (x, y, theta) in m, m, rad; v in m/s, omega in rad/s,
    broadcast against pose[..., 0]. Returns a new array of the same shape.

    The chord form x' = x + v dt sinc(omega dt / 2) cos(theta + omega dt / 2) is the
    closed-form arc and stays exact and smooth as omega -> 0 (no division by omega).
    """
    pose = np.asarray(pose, dtype=float)
    half = 0.5 * np.asarray(omega, dtype=float) * dt
    chord = np.asarray(v, dtype=float) * dt * sinc(half)
    mid = pose[..., 2] + half
    out = np.empty(np.broadcast_shapes(pose.shape, np.shape(mid) + (3,)))
    out[..., 0] = pose[..., 0] + chord * np.cos(mid)
    out[..., 1] = pose[..., 1] + chord * np.sin(mid)
    out[..., 2] = pose[..., 2] + 2.0 * half
    return out
