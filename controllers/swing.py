"""Swing-foot trajectories (paper §II, authors' code): a quintic in xy re-planned every tick, a bump in z.

Feet are tracked in the odometry frame o (the world as the reference velocity moves the
robot): stance feet stay still there, swing feet travel to targets given there.

The helpers work on floats or arrays alike; the per-tick update runs on Python floats, which
for four feet costs a fraction of the same arithmetic on tiny numpy arrays.
"""

from __future__ import annotations

import numpy as np

from controllers.config import N_LEGS, SwingConfig


def quintic_coefficients(p0, v0, a0, pf, tau):
    """Return (c0..c5) of p(s) = Σ c_k s^k going from (p0, v0, a0) to (pf, 0, 0) in tau seconds."""
    d = pf - p0
    tau2 = tau * tau
    tau3 = tau2 * tau
    c3 = (20.0 * d - 12.0 * v0 * tau - 3.0 * a0 * tau2) / (2.0 * tau3)
    c4 = (-30.0 * d + 16.0 * v0 * tau + 3.0 * a0 * tau2) / (2.0 * tau3 * tau)
    c5 = (12.0 * d - 6.0 * v0 * tau - a0 * tau2) / (2.0 * tau3 * tau2)
    return (p0, v0, 0.5 * a0, c3, c4, c5)


def quintic_eval(c, s):
    """Return position, velocity, acceleration of the quintic c = (c0..c5) at local time s."""
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    v = c1 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)))
    a = 2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))
    return p, v, a


def bump(t, duration, height: float):
    """Return z, ż, z̈ of h·t³(T−t)³/(T/2)⁶ at 0 ≤ t ≤ T (apex h at T/2; zero velocity and acceleration at both ends)."""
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
        # Per foot: the quintic coefficients of x and y, and the swing time they start at.
        self._coeffs: list[tuple[tuple[float, ...], tuple[float, ...]] | None] = [None] * N_LEGS
        self._coeff_t0 = [0.0] * N_LEGS

    def reset(self, feet_xy: np.ndarray) -> None:
        """Place the four feet on the ground at feet_xy (4, 2) in the odometry frame."""
        self.pos[:, :2] = feet_xy
        self.pos[:, 2] = self.ground_z
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        self._coeffs = [None] * N_LEGS
        self._coeff_t0 = [0.0] * N_LEGS

    def update(
        self, swing: np.ndarray, elapsed: np.ndarray, duration: np.ndarray, targets_xy: np.ndarray, dt: float
    ) -> None:
        """Advance the desired feet to this tick.

        ``swing`` (4,) bool feet in the air; ``elapsed`` (4,) seconds since lift-off at this
        tick; ``duration`` (4,) swing durations; ``targets_xy`` (4, 2) touchdown points in o.
        Stance feet keep their position. Results in ``pos``, ``vel``, ``acc`` (4, 3).
        """
        cfg = self.config
        margin, freeze, apex = cfg.horizontal_margin, cfg.freeze_before_touchdown, cfg.apex_height
        pos, vel, acc = self.pos.tolist(), self.vel.tolist(), self.acc.tolist()
        targets = targets_xy.tolist()
        ground = self.ground_z
        for i, (in_air, t, period) in enumerate(zip(swing.tolist(), elapsed.tolist(), duration.tolist(), strict=True)):
            p, v, a = pos[i], vel[i], acc[i]
            if not in_air:
                p[2] = ground
                v[0] = v[1] = v[2] = a[0] = a[1] = a[2] = 0.0
                continue
            t_end = period - margin
            prev_t = t - dt
            if prev_t >= margin and period - prev_t > freeze and t_end - prev_t > 1e-9:
                # Re-plan from the desired state of the previous tick (continuity of p, v, a).
                tau = t_end - prev_t
                tx, ty = targets[i]
                self._coeffs[i] = (
                    quintic_coefficients(p[0], v[0], a[0], tx, tau),
                    quintic_coefficients(p[1], v[1], a[1], ty, tau),
                )
                self._coeff_t0[i] = prev_t
            coeffs = self._coeffs[i]
            if t > margin and coeffs is not None:
                s = min(t, t_end) - self._coeff_t0[i]
                p[0], v[0], a[0] = quintic_eval(coeffs[0], s)
                p[1], v[1], a[1] = quintic_eval(coeffs[1], s)
                if t >= t_end:
                    v[0] = v[1] = a[0] = a[1] = 0.0
            else:
                v[0] = v[1] = a[0] = a[1] = 0.0
            z, v[2], a[2] = bump(min(max(t, 0.0), period), period, apex)
            p[2] = ground + z
        self.pos[:] = pos
        self.vel[:] = vel
        self.acc[:] = acc
