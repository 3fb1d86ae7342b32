"""Swing-foot trajectories (SPEC §4, §7): a quintic in xy re-planned every tick, a bump in z.

Feet are tracked in the odometry frame o (the world as the reference velocity moves the
robot): stance feet stay still there, swing feet travel to targets given there.
"""

from __future__ import annotations

import numpy as np

from controllers.config import N_LEGS, SwingConfig


def quintic_coefficients(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, pf: np.ndarray, tau: np.ndarray):
    """Return c (6, …) of p(s) = Σ c_k s^k going from (p0, v0, a0) to (pf, 0, 0) in tau seconds."""
    d = pf - p0
    tau2, tau3 = tau * tau, tau * tau * tau
    c3 = (20.0 * d - 12.0 * v0 * tau - 3.0 * a0 * tau2) / (2.0 * tau3)
    c4 = (-30.0 * d + 16.0 * v0 * tau + 3.0 * a0 * tau2) / (2.0 * tau3 * tau)
    c5 = (12.0 * d - 6.0 * v0 * tau - a0 * tau2) / (2.0 * tau3 * tau2)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5])


def quintic_eval(c: np.ndarray, s: np.ndarray):
    """Return position, velocity, acceleration of the quintic c at local time s."""
    p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
    v = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])))
    a = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]))
    return p, v, a


def bump(t: np.ndarray, duration: np.ndarray, height: float):
    """Return z, ż, z̈ of h·t³(T−t)³/(T/2)⁶ (apex h at T/2; zero velocity and acceleration at both ends)."""
    t = np.clip(t, 0.0, duration)
    k = height / (0.5 * duration) ** 6
    u, w = t, duration - t
    z = k * u**3 * w**3
    dz = k * (3.0 * u**2 * w**3 - 3.0 * u**3 * w**2)
    ddz = k * (6.0 * u * w**3 - 18.0 * u**2 * w**2 + 6.0 * u**3 * w)
    return z, dz, ddz


class SwingTrajectories:
    """Desired position, velocity and acceleration of the four feet in the odometry frame."""

    def __init__(self, config: SwingConfig, ground_z: float) -> None:
        self.config = config
        self.ground_z = ground_z  # foot-sphere centre height when standing, metres
        self.pos = np.zeros((N_LEGS, 3))
        self.vel = np.zeros((N_LEGS, 3))
        self.acc = np.zeros((N_LEGS, 3))
        self._coeffs = np.zeros((6, N_LEGS, 2))
        self._coeff_t0 = np.zeros(N_LEGS)  # swing time at which the coefficients start

    def reset(self, feet_xy: np.ndarray) -> None:
        """Place the four feet on the ground at feet_xy (4, 2) in the odometry frame."""
        self.pos[:, :2] = feet_xy
        self.pos[:, 2] = self.ground_z
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        self._coeffs[:] = 0.0
        self._coeffs[0] = feet_xy

    def update(
        self, swing: np.ndarray, elapsed: np.ndarray, duration: np.ndarray, targets_xy: np.ndarray, dt: float
    ) -> None:
        """Advance the desired feet to this tick.

        ``swing`` (4,) bool feet in the air; ``elapsed`` (4,) seconds since lift-off at this
        tick; ``duration`` (4,) swing durations; ``targets_xy`` (4, 2) touchdown points in o.
        Stance feet keep their position. Results in ``pos``, ``vel``, ``acc`` (4, 3).
        """
        cfg = self.config
        t_end = duration - cfg.horizontal_margin
        prev_t = elapsed - dt
        replan = swing & (prev_t >= cfg.horizontal_margin) & (duration - prev_t > cfg.freeze_before_touchdown)
        replan &= t_end - prev_t > 1e-9
        if replan.any():
            tau = (t_end - prev_t)[replan, None]
            self._coeffs[:, replan] = quintic_coefficients(
                self.pos[replan, :2], self.vel[replan, :2], self.acc[replan, :2], targets_xy[replan], tau
            )
            self._coeff_t0[replan] = prev_t[replan]
        moving = swing & (elapsed > cfg.horizontal_margin)
        if moving.any():
            s = np.minimum(elapsed, t_end)[moving] - self._coeff_t0[moving]
            p, v, a = quintic_eval(self._coeffs[:, moving], s[:, None])
            self.pos[moving, :2], self.vel[moving, :2], self.acc[moving, :2] = p, v, a
        still = ~moving | (elapsed >= t_end)
        self.vel[still, :2] = 0.0
        self.acc[still, :2] = 0.0
        z, dz, ddz = bump(elapsed, duration, cfg.apex_height)
        self.pos[:, 2] = self.ground_z + np.where(swing, z, 0.0)
        self.vel[:, 2] = np.where(swing, dz, 0.0)
        self.acc[:, 2] = np.where(swing, ddz, 0.0)
