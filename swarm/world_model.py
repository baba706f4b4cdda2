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

        Returns heading (n,) rad; rel_pos (E, 2): in-neighbour's position in the
        receiving robot's BODY frame, m; rel_heading (E,) wrap(theta_j - theta_i).
        """
        g, p = self.graph, self.poses
        own = p[g.dst]
        d = p[g.src, :2] - own[:, :2]
        c, s = np.cos(own[:, 2]), np.sin(own[:, 2])
        rel = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
        return p[: self.n, 2].copy(), rel, wrap(p[g.src, 2] - own[:, 2])

    def references(self) -> np.ndarray:
        """(n, 2) reference positions pbar_i of (6), world frame, from ground truth."""
        g = self.graph
        cols = (self.poses[g.src, :2] + g.offset) * self._norm[:, None]
        return np.add.reduceat(cols, self._starts, axis=0)

    def formation_errors(self) -> np.ndarray:
        """(n,) |p_i - pbar_i|: each robot's position error to its reference, m."""
        return np.hypot(*(self.poses[: self.n, :2] - self.references()).T)

    def advance(self, v: np.ndarray, omega: np.ndarray) -> None:
        """Integrate every robot and the reference over [t_k, t_k+1) and move to k+1."""
        v_d, w_d = self.reference_velocity()
        self.poses = unicycle_step(self.poses, np.r_[v, v_d], np.r_[omega, w_d], self.dt)
        self.tick += 1
