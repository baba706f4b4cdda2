"""The formation controller of the paper, vectorised over robots (pure: no I/O, no clocks).

One :class:`FormationController` serves n robots: the in-process engine builds it for
the whole swarm, a robot process for itself alone (n = 1). Both call :meth:`step` with
the same kind of arrays, so both run exactly this code.

Per tick, robot i knows only (CONTROL.md, DESIGN.md "What travels"):
- its own compass heading theta_i;
- for each in-neighbour j (edge e, j in N_i, the virtual reference for the leader): the
  position of j in i's BODY frame and the relative heading wrap(theta_j - theta_i);
- what j broadcast: its applied (v_j, omega_j) and its reference-velocity estimate
  (for the virtual reference: v_d, omega_d for both).
From these it forms, in axes aligned with the world frame but without any global
position, the error to its reference (6), the polar errors rho, phi, alpha, the
reference heading error theta~ and the reference velocity (7), then applies one of the
laws (12)-(13)/(16), (20)-(21)/(23) or (25)-(28) with z_i from (24).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.geometry import sinc, wrap

LAWS = ("unified", "regulation", "tracking")


@dataclass(frozen=True)
class Gains:
    """Controller parameters; k1, k2, lambda2 are (n,) arrays (per-robot overrides)."""

    k1: np.ndarray
    k2: np.ndarray
    lambda2: np.ndarray
    law: str = "unified"
    z_source: str = "neighbors"  # neighbors: (24) with (7); reference: leader's, propagated
    z_gain: float = 1.0  # gamma in dz/dt = -gamma (|.| + |.|) z; 1 is the paper
    rho_eps: float = 1e-6  # rho below this counts as rho = 0
    dt_s: float = 0.01  # zero-order-hold step, for integrating z exactly


@dataclass(frozen=True)
class Output:
    """Commands, broadcast and telemetry of one tick, each (n,)."""

    v: np.ndarray
    omega: np.ndarray
    ref_v: np.ndarray  # reference-velocity estimate r_i to broadcast
    ref_omega: np.ndarray
    rho: np.ndarray
    phi: np.ndarray
    alpha: np.ndarray
    theta_err: np.ndarray
    z: np.ndarray  # the z_i used this tick
    v_bar: np.ndarray
    omega_bar: np.ndarray


def regulation_law(rho, phi, alpha, theta_err, at_zero, k1, k2, lam2):
    """(12)-(13), switched to (16) where at_zero (rho = 0). Returns (v, omega)."""
    v = np.where(at_zero, 0.0, -k1 * rho * np.cos(alpha))
    w_move = -k2 * alpha - k1 * sinc(2 * alpha) * (alpha - lam2 * phi)
    w_zero = -k2 * theta_err - k1 * sinc(2 * theta_err) * theta_err
    return v, np.where(at_zero, w_zero, w_move)


def tracking_law(rho, alpha, theta_err, at_zero, v_bar, w_bar, k1, k2):
    """(20)-(21), switched to (23) where at_zero. Returns (v, omega)."""
    v = np.where(at_zero, v_bar, v_bar - k1 * rho * np.cos(alpha))
    return v, w_bar - k2 * theta_err


def unified_law(rho, phi, alpha, theta_err, at_zero, v_bar, w_bar, z, k1, k2, lam2):
    """(25)-(26), switched to (27)-(28) where at_zero. Returns (v, omega)."""
    v = np.where(at_zero, v_bar, v_bar - k1 * rho * np.cos(alpha))
    w_move = -z * (k2 * alpha + k1 * sinc(2 * alpha) * (alpha - lam2 * phi))
    w_zero = -z * k1 * sinc(2 * theta_err) * theta_err
    return v, w_bar - k2 * theta_err + np.where(at_zero, w_zero, w_move)


class FormationController:
    """The controller of n robots whose in-edges are given once.

    owner: (E,) index 0..n-1 of the robot each edge belongs to, non-decreasing, every
    robot with at least one edge; weight: (E,) a_ij; offset: (E, 2) world-frame d_ij.
    State (kept between ticks): the continuous phi_i and z_i.
    """

    def __init__(self, owner, weight, offset, gains: Gains):
        owner = np.asarray(owner, dtype=np.int64)
        self.n = len(gains.k1)
        if len(owner) == 0 or np.any(np.diff(owner) < 0) or owner[0] != 0 \
                or set(owner.tolist()) != set(range(self.n)):
            raise ValueError("owner must be sorted and give every robot at least one edge")
        weight = np.asarray(weight, dtype=float)
        self._starts = np.flatnonzero(np.r_[True, np.diff(owner) > 0])
        self._owner = owner
        self._norm = weight / np.add.reduceat(weight, self._starts)[owner]
        self._offset = np.asarray(offset, dtype=float).reshape(-1, 2)
        self.gains = gains
        self.phi = np.zeros(self.n)
        self.phi_valid = np.zeros(self.n, dtype=bool)
        self.z = np.ones(self.n)
        # (E, 8) work array: columns averaged by (6)/(7) in one reduceat per tick
        self._cols = np.empty((len(owner), 8))

    def step(self, heading, rel_pos, rel_heading, nb_v, nb_omega, nb_ref_v, nb_ref_omega):
        """One tick. heading: (n,) rad; rel_pos: (E, 2) body frame m; rel_heading,
        nb_*: (E,). Returns an :class:`Output` and advances phi and z."""
        g = self.gains
        c, s = np.cos(heading), np.sin(heading)
        ce, se = c[self._owner], s[self._owner]
        cols, w = self._cols, self._norm
        # neighbour j relative to i plus d_ij, in world-aligned axes: (p_j + d_ij) - p_i
        cols[:, 0] = (ce * rel_pos[:, 0] - se * rel_pos[:, 1] + self._offset[:, 0]) * w
        cols[:, 1] = (se * rel_pos[:, 0] + ce * rel_pos[:, 1] + self._offset[:, 1]) * w
        cols[:, 2] = np.sin(rel_heading) * w
        cols[:, 3] = np.cos(rel_heading) * w
        cols[:, 4] = nb_v * w
        cols[:, 5] = nb_omega * w
        cols[:, 6] = nb_ref_v * w
        cols[:, 7] = nb_ref_omega * w
        avg = np.add.reduceat(cols, self._starts, axis=0)
        ex, ey = -avg[:, 0], -avg[:, 1]  # p_i - pbar_i, world-aligned axes
        rho = np.hypot(ex, ey)
        theta_err = wrap(-np.arctan2(avg[:, 2], avg[:, 3]))  # theta_i - thetabar_i (circ. mean)
        v_bar, w_bar = avg[:, 4], avg[:, 5]
        ref_v, ref_w = avg[:, 6], avg[:, 7]

        at_zero = rho < g.rho_eps
        # phi = psi - thetabar = (psi - theta_i) + theta~, kept continuous along the trajectory
        raw = wrap(np.arctan2(ey, ex) - heading + theta_err)
        phi = np.where(self.phi_valid, self.phi + wrap(raw - self.phi), raw)
        phi = np.where(at_zero, 0.0, phi)
        alpha = theta_err - phi
        z = self.z

        if g.law == "regulation":
            v, w_cmd = regulation_law(rho, phi, alpha, theta_err, at_zero, g.k1, g.k2, g.lambda2)
        elif g.law == "tracking":
            v, w_cmd = tracking_law(rho, alpha, theta_err, at_zero, v_bar, w_bar, g.k1, g.k2)
        else:
            v, w_cmd = unified_law(rho, phi, alpha, theta_err, at_zero, v_bar, w_bar, z,
                                   g.k1, g.k2, g.lambda2)

        drive_v, drive_w = (v_bar, w_bar) if g.z_source == "neighbors" else (ref_v, ref_w)
        self.z = z * np.exp(-g.z_gain * (np.abs(drive_v) + np.abs(drive_w)) * g.dt_s)
        self.phi, self.phi_valid = phi, ~at_zero
        return Output(v=v, omega=w_cmd, ref_v=ref_v, ref_omega=ref_w, rho=rho, phi=phi,
                      alpha=alpha, theta_err=theta_err, z=z, v_bar=v_bar, omega_bar=w_bar)


def gains_for(config, indices=None) -> Gains:
    """Gains of the robots at ``indices`` (config order; all by default) from a Config."""
    ctl = config.controller
    idx = list(range(len(config.robots))) if indices is None else list(indices)
    pick = lambda name: np.array([config.gains(name)[k] for k in idx], dtype=float)  # noqa: E731
    return Gains(k1=pick("k1"), k2=pick("k2"), lambda2=pick("lambda2"), law=ctl.law,
                 z_source=ctl.z_source, z_gain=ctl.z_gain, rho_eps=ctl.rho_eps,
                 dt_s=config.run.dt_s)
