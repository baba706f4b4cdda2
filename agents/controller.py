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
    v = -k1 * rho * np.cos(alpha)
    w = -k2 * alpha - k1 * sinc(2 * alpha) * (alpha - lam2 * phi)
    if at_zero.any():
        v = np.where(at_zero, 0.0, v)
        w = np.where(at_zero, -k2 * theta_err - k1 * sinc(2 * theta_err) * theta_err, w)
    return v, w


def tracking_law(rho, alpha, theta_err, at_zero, v_bar, w_bar, k1, k2):
    """(20)-(21), switched to (23) where at_zero. Returns (v, omega)."""
    v = v_bar - k1 * rho * np.cos(alpha)
    if at_zero.any():
        v = np.where(at_zero, v_bar, v)
    return v, w_bar - k2 * theta_err


def unified_law(rho, phi, alpha, theta_err, at_zero, v_bar, w_bar, z, k1, k2, lam2):
    """(25)-(26), switched to (27)-(28) where at_zero. Returns (v, omega)."""
    v = v_bar - k1 * rho * np.cos(alpha)
    w = -z * (k2 * alpha + k1 * sinc(2 * alpha) * (alpha - lam2 * phi))
    if at_zero.any():
        v = np.where(at_zero, v_bar, v)
        w = np.where(at_zero, -z * k1 * sinc(2 * theta_err) * theta_err, w)
    return v, w_bar - k2 * theta_err + w


class FormationController:
    """The controller of n robots whose in-edges are given once.

    owner: (E,) index 0..n-1 of the robot each edge belongs to, non-decreasing, every
    robot with at least one edge; weight: (E,) a_ij; offset: (E, 2) world-frame d_ij.
    State (kept between ticks): the continuous phi_i and z_i.
    Planar vectors are complex numbers x + iy throughout (one op rotates a vector).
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
        self._norm = (weight / np.add.reduceat(weight, self._starts)[owner])[:, None]
        offset = np.asarray(offset, dtype=float).reshape(-1, 2)
        self._offset = offset[:, 0] + 1j * offset[:, 1]
        self.gains = gains
        self.phi = np.zeros(self.n)
        self.phi_valid = np.zeros(self.n, dtype=bool)
        self.z = np.ones(self.n)
        self._cols = np.empty((len(owner), 4), dtype=complex)  # averaged by (6)/(7)

    def step(self, heading, rel_pos, rel_heading, nb) -> Output:
        """One tick.

        heading: (n,) own compass heading, rad; rel_pos: (E,) complex, in-neighbour's
        position in the BODY frame, m; rel_heading: (E,) wrap(theta_j - theta_i), rad;
        nb: (E, 4) what each in-neighbour broadcast: v, omega, ref_v, ref_omega.
        Returns an :class:`Output` and advances phi and z.
        """
        g = self.gains
        cols = self._cols
        # (p_j + d_ij) - p_i in world-aligned axes: rotate the body-frame reading by theta_i
        cols[:, 0] = np.exp(1j * heading)[self._owner] * rel_pos + self._offset
        cols[:, 1] = np.exp(1j * rel_heading)  # circular mean of headings
        cols[:, 2] = nb[:, 0] + 1j * nb[:, 1]  # (v_j, omega_j) for (7)
        cols[:, 3] = nb[:, 2] + 1j * nb[:, 3]  # reference-velocity estimates
        avg = np.add.reduceat(cols * self._norm, self._starts, axis=0)
        err = -avg[:, 0]  # p_i - pbar_i, world-aligned axes
        rho = np.abs(err)
        theta_err = wrap(-np.angle(avg[:, 1]))  # theta_i - thetabar_i
        v_bar, w_bar = avg[:, 2].real, avg[:, 2].imag
        ref_v, ref_w = avg[:, 3].real, avg[:, 3].imag

        at_zero = rho < g.rho_eps
        # phi = psi - thetabar = (psi - theta_i) + theta~, kept continuous along the trajectory
        raw = wrap(np.angle(err) - heading + theta_err)
        phi = np.where(self.phi_valid, self.phi + wrap(raw - self.phi), raw)
        if at_zero.any():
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

        drive = avg[:, 2] if g.z_source == "neighbors" else avg[:, 3]
        self.z = z * np.exp(-g.z_gain * g.dt_s * (np.abs(drive.real) + np.abs(drive.imag)))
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
