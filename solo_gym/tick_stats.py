"""What the episode metrics need of the physics at every control tick: the torque peak and foot slip.

An env made with ``tick_stats=True`` keeps a :class:`TickStats` and reports each step's in
``info["tick_stats"]``. At every control tick, before the stack reads the sensors (so on the
state the last physics step left), it takes the largest |motor torque| of that physics step and,
for each foot touching the ground for more than :data:`SLIP_SETTLE_TICKS` ticks (the touchdown
impact excluded), the horizontal speed of its contact point
(:func:`solo_gym.metrics.contact_slip_speed`). On the native backend the MuJoCo plant does the
same in C++ inside the step's native calls (:meth:`solo_gym.native.MujocoPlant.observe`), so a
measured episode keeps the native speed; this class is its reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.robot import FOOT_RADIUS
from solo_gym.metrics import contact_slip_speed

SLIP_SETTLE_TICKS = 10  # ticks (1 ms) a foot must have been touching before its speed counts as slip


class TickStats:
    """Per-tick torque peak and foot slip of a physics, summed up per env step.

    Built from the physics for its ids only (it keeps no reference: it pickles with the env).
    """

    def __init__(self, physics) -> None:
        model = physics.model
        self.foot_geoms = np.asarray(physics.foot_geoms, dtype=np.int32)
        self.foot_sites = np.asarray(physics.foot_sites, dtype=np.int32)
        self.foot_bodies = model.site_bodyid[self.foot_sites].astype(np.int32)
        self.roots = model.body_rootid[self.foot_bodies].astype(np.int32)
        # (geoms, sites, bodies, roots) as the plant takes them (solo_gym.native.MujocoPlant.observe)
        self.plant_ids = tuple(
            tuple(int(i) for i in ids) for ids in (self.foot_geoms, self.foot_sites, self.foot_bodies, self.roots)
        )
        self.contact_ticks = np.zeros(len(self.foot_geoms), dtype=np.int32)  # written in place by the plant too
        self.reset()

    def reset(self) -> None:
        """Forget the contacts and the current step (e.g. after the env's settling at reset)."""
        self.contact_ticks[:] = 0
        self._torque_peak = 0.0
        self._slip_max = 0.0
        self._slip_sum = 0.0
        self._slip_count = 0

    def observe(self, physics) -> None:
        """Take one control tick from ``physics`` as it is now."""
        data = physics.data
        torque = float(np.max(np.abs(data.actuator_force)))
        if torque > self._torque_peak:
            self._torque_peak = torque
        touching = physics.foot_contacts()
        self.contact_ticks[:] = np.where(touching, self.contact_ticks + 1, 0)
        settled = self.contact_ticks > SLIP_SETTLE_TICKS
        if not settled.any():
            return
        cvel = data.cvel[self.foot_bodies[settled]]  # (rot, lin) at the subtree CoM of the root, world axes
        offset = data.site_xpos[self.foot_sites[settled]] - data.subtree_com[self.roots[settled]]
        lin = cvel[:, 3:] + np.cross(cvel[:, :3], offset)
        speeds = contact_slip_speed(lin, cvel[:, :3], FOOT_RADIUS)
        for speed in speeds.tolist():  # one by one, in foot order: the plant sums in that order too
            self._slip_sum += speed
            if speed > self._slip_max:
                self._slip_max = speed
        self._slip_count += len(speeds)

    def add(self, torque_peak: float, slip_max: float, slip_sum: float, slip_count: int) -> None:
        """Fold in ticks taken elsewhere (the native plant's, which updates ``contact_ticks`` itself)."""
        self._torque_peak = max(self._torque_peak, torque_peak)
        self._slip_max = max(self._slip_max, slip_max)
        self._slip_sum += slip_sum
        self._slip_count += slip_count

    def take_step(self) -> dict[str, Any]:
        """Return the step's numbers and start the next step.

        ``torque_peak`` (Nm) and ``slip_max`` (m/s): largest over the step's ticks; ``slip_sum``
        (m/s) and ``slip_count``: sum and number of settled-foot contact speeds (their mean over an
        episode is the sums' ratio).
        """
        out = {
            "torque_peak": self._torque_peak,
            "slip_max": self._slip_max,
            "slip_sum": self._slip_sum,
            "slip_count": self._slip_count,
        }
        self._torque_peak = self._slip_max = self._slip_sum = 0.0
        self._slip_count = 0
        return out
