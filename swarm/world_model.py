"""Ground truth of a run: robot poses, the virtual reference (2), sensing and integration.

Shared by the in-process engine and the world process, so both compute sensor
readings, formation errors and the next state with the same code.
"""

from __future__ import annotations

import numpy as np

from swarm.config import Config
from swarm.geometry import wrap
from swarm.kinematics import unicycle_step


class WorldModel:
    """Poses of n robots (config order) plus the virtual reference robot (index n)."""

    def __init__(self, config: Config):
        self.config = config
        self.graph = config.graph()
        self.n = len(config.robots)
        self.dt = config.run.dt_s
        self.tick = 0
        # row n is the virtual reference robot
        self.poses = np.array([r.pose for r in config.robots] + [config.reference.pose], float)
        g = self.graph
        self._starts = np.flatnonzero(np.r_[True, np.diff(g.dst) > 0])
        self._norm = g.weight / np.add.reduceat(g.weight, self._starts)[g.dst]
        self._inputs = np.zeros((2, self.n + 1))  # (v, omega) of robots and the reference

    @property
    def t(self) -> float:
        """Simulated time of the current tick, s (k * dt, no accumulated sum)."""
        return self.tick * self.dt

    def reference_velocity(self) -> tuple[float, float]:
        """(v_d, omega_d) at the current tick."""
        ref = self.config.reference
        return ref.v_d(self.t), ref.omega_d(self.t)

    def sense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every robot's readings at the current tick, edges in graph order.

        Returns heading (n,) rad; rel_pos (E,) complex x + iy: the in-neighbour's
        position in the receiving robot's BODY frame, m; rel_heading (E,)
        wrap(theta_j - theta_i), rad.
        """
        g, p = self.graph, self.poses
        xy = p[:, 0] + 1j * p[:, 1]
        theta = p[:, 2]
        own = theta[g.dst]
        rel = (xy[g.src] - xy[g.dst]) * np.exp(-1j * own)
        return theta[: self.n].copy(), rel, wrap(theta[g.src] - own)

    def references(self) -> np.ndarray:
        """(n, 2) reference positions pbar_i of (6), world frame, from ground truth."""
        g = self.graph
        cols = (self.poses[g.src, :2] + g.offset) * self._norm[:, None]
        return np.add.reduceat(cols, self._starts, axis=0)

    def formation_errors(self, refs: np.ndarray | None = None) -> np.ndarray:
        """(n,) |p_i - pbar_i|: each robot's position error to its reference, m."""
        d = self.poses[: self.n, :2] - (self.references() if refs is None else refs)
        return np.hypot(d[:, 0], d[:, 1])

    def advance(self, v: np.ndarray, omega: np.ndarray) -> None:
        """Integrate every robot and the reference over [t_k, t_k+1) and move to k+1."""
        v_d, w_d = self.reference_velocity()
        u = self._inputs
        u[0, : self.n], u[1, : self.n] = v, omega
        u[0, self.n], u[1, self.n] = v_d, w_d
        self.poses = unicycle_step(self.poses, u[0], u[1], self.dt)
        self.tick += 1
