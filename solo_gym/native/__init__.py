"""The simulator side of the native backend: MuJoCo stepped from C++ between native ticks.

:class:`controllers.native.stack.NativeControlStack` runs the ticks of an env step in one call
against the plant built here (:func:`mujoco_plant`), which reads the sensors and steps the
physics exactly as :meth:`solo_gym.model.Physics.step_pd` and
:func:`solo_gym.conversions.measurement_from_physics` do. Built with the native backend (see
:mod:`controllers.native`); ``AVAILABLE`` says whether it is.
"""

from __future__ import annotations

import importlib

import mujoco
import numpy as np

from controllers import native as native_stack

_plant = None
IMPORT_ERROR: str | None = native_stack.IMPORT_ERROR
if native_stack.AVAILABLE:
    try:
        _plant = importlib.import_module("solo_gym.native._plant")
        if _plant.MUJOCO_VERSION != mujoco.mj_versionString():
            raise ImportError(
                f"built against MuJoCo {_plant.MUJOCO_VERSION}, running MuJoCo {mujoco.mj_versionString()}"
            )
    except ImportError as err:
        _plant = None
        IMPORT_ERROR = f"{type(err).__name__}: {err}"

AVAILABLE = _plant is not None


class MujocoPlant:
    """The plant of one physics for one env step (keeps the physics alive while in use)."""

    def __init__(self, physics, n_substeps: int) -> None:
        from solo_gym.model import _DIVERGENCE_WARNINGS

        sl = physics.sensor_slices
        self.physics = physics
        self._impl = _plant.MujocoPlant(
            physics.model._address,
            physics.data._address,
            (sl.imu_quat.start, sl.imu_gyro.start, sl.imu_acc.start, sl.joint_pos.start, sl.joint_vel.start),
            physics.kp,
            physics.kd,
            int(n_substeps),
            _DIVERGENCE_WARNINGS,
        )
        self.capsule = self._impl.capsule()
        self._rows = None
        self._noise = None

    def record(self, rows: np.ndarray, truth_column: int) -> None:
        """Copy every reading handed to the stack into the next row of ``rows`` (n, width), float64.

        Columns [0, 34): the measurement; from ``truth_column`` on (-1: none) the ground truth, as
        :class:`solo_gym.stack_replay.StackInputLog` lays them out.
        """
        if rows.dtype != np.float64 or not rows.flags.c_contiguous:
            raise ValueError(
                f"rows: expected a C-contiguous float64 array, got {rows.dtype} (contiguous: {rows.flags.c_contiguous})"
            )
        self._rows = rows  # kept alive while the plant writes into it
        self._impl.record(rows, int(truth_column))

    @property
    def recorded(self) -> int:
        """Readings recorded since :meth:`record`."""
        return self._impl.recorded

    def add_noise(self, noise: np.ndarray) -> None:
        """Add row k of ``noise`` (n, 33), float64, to the k-th reading from now on, in C++.

        The rows are :meth:`solo_gym.perturbations.SensorNoiseHook.draw`'s, applied as
        :meth:`~solo_gym.perturbations.SensorNoiseHook.apply` does (before the reading is recorded).
        """
        if noise.dtype != np.float64 or not noise.flags.c_contiguous:
            raise ValueError(
                f"noise: expected a C-contiguous float64 array, got {noise.dtype} "
                f"(contiguous: {noise.flags.c_contiguous})"
            )
        self._noise = noise  # kept alive while the plant reads it
        self._impl.add_noise(noise)

    @property
    def noise_used(self) -> int:
        """Readings taken since :meth:`add_noise` (each took one noise row)."""
        return self._impl.noise_used

    def observe(self, stats) -> None:
        """Take :meth:`solo_gym.tick_stats.TickStats.observe` at every reading from now on, in C++.

        ``stats.contact_ticks`` is updated in place; :meth:`tick_stats` gives the rest, for
        :meth:`~solo_gym.tick_stats.TickStats.add`.
        """
        from controllers.robot import FOOT_RADIUS
        from solo_gym.tick_stats import SLIP_SETTLE_TICKS

        self._stats = stats  # its counter is written by the plant
        self._impl.observe(stats.contact_ticks, *stats.plant_ids, float(FOOT_RADIUS), SLIP_SETTLE_TICKS)

    def tick_stats(self) -> tuple[float, float, float, int]:
        """Return (torque_peak, slip_max, slip_sum, slip_count) of the readings since :meth:`observe`."""
        return self._impl.tick_stats()

    def read(self) -> np.ndarray:
        """Return the reading (34,) the stack would get now, as a tick takes it (noise, record)."""
        return self._impl.read()
