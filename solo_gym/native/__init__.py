"""The simulator side of the native backend: MuJoCo stepped from C++ inside the native stack's calls.

:class:`MujocoPlant` is the native plant of :mod:`solo_gym.plant`: the native tick core
(:class:`controllers.native.stack.NativeTickCore`) runs the ticks of an env step against its
``capsule`` in one call, and the plant reads the sensors and steps the physics exactly as
:meth:`solo_gym.model.Physics.step_pd` and :func:`solo_gym.conversions.measurement_from_physics`
do, adds the step's sensor noise, takes the tick statistics and writes each reading into the
stack's input log; with a foothold map it builds each MPC period's regions from the true base
pose, as :class:`solo_gym.terrain.MapRegions` does (:meth:`MujocoPlant.use_map`); one plant
serves every step of its physics (:meth:`MujocoPlant.begin_step`, or the whole native part of
an env step in one call: :class:`solo_gym.plant.NativeStep`).
It also reads what the env's step needs of the state reached (:meth:`MujocoPlant.readout`).
MuJoCo's warnings during the call are collected in C++ (no call back into Python) and logged
after it. Built with the native backend (see :mod:`controllers.native`, whose
loader loads it); ``AVAILABLE`` says whether it is.
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

from controllers.native import load_extension

logger = logging.getLogger("solo_gym.mujoco_log")  # where MuJoCo's warnings go (solo_gym.mujoco_log)


def _same_mujoco(module) -> None:
    if module.MUJOCO_VERSION != mujoco.mj_versionString():
        raise ImportError(f"built against MuJoCo {module.MUJOCO_VERSION}, running MuJoCo {mujoco.mj_versionString()}")


_plant, IMPORT_ERROR = load_extension("solo_gym.native._plant", _same_mujoco)
# The warnings whose count Physics.diverged() watches (MuJoCo resets MjData on each of them).
DIVERGENCE_WARNINGS = tuple(
    int(w)
    for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
)
AVAILABLE = _plant is not None
READOUT_SIZE = 17  # the values of MujocoPlant.readout (solo_gym.plant.Readout)


def window_regions(
    rects: np.ndarray, bx: float, by: float, half: float, c: float, s: float, ex: float, ey: float
) -> np.ndarray:
    """Return the tops ``rects`` (n, 4) meeting the window of half-side ``half`` around (bx, by) as regions in h.

    :meth:`solo_gym.terrain.FootholdMap.regions_h` in C++, the same numbers bit for bit: an array
    (m, 4, 2) of the tops' clipped corners counter-clockwise, relative to the base, rotated by
    R(-yaw) ((c, s): cos and sin of the yaw) and shifted by (ex, ey); the layout's order.
    ``rects``: float64, C-contiguous.
    """
    out = np.empty((len(rects), 4, 2))
    return out[: _plant.window_regions(rects, out, bx, by, half, c, s, ex, ey)]


class MujocoPlant:
    """The native plant of one physics, kept from env step to env step (keeps the physics alive)."""

    def __init__(self, physics, n_substeps: int) -> None:
        sl = physics.sensor_slices
        self.physics = physics
        self._impl = _plant.MujocoPlant(
            physics.model._address,
            physics.data._address,
            (sl.imu_quat.start, sl.imu_gyro.start, sl.imu_acc.start, sl.joint_pos.start, sl.joint_vel.start),
            physics.kp,
            physics.kd,
            int(n_substeps),
            DIVERGENCE_WARNINGS,
        )
        self._impl.set_readout_ids(
            int(physics.base_body), int(physics.trunk_geom), tuple(int(g) for g in physics.shank_geoms)
        )
        self.capsule = self._impl.capsule()
        self._summary = np.empty(READOUT_SIZE)
        self._rows = None
        self._noise = None
        self._log = self._noise_hook = self._stats = None
        self._observed = None  # the TickStats whose feet the plant was given
        self._n_ticks = 0
        self._map = None  # the FootholdMap and map error whose regions the plant hands the stack, or None

    def begin_step(self, n_ticks: int, log, noise_hook=None, tick_stats=None) -> MujocoPlant:
        """Start an env step of ``n_ticks`` ticks and return the plant (the ticks then run from Python's calls).

        The PD gains are the physics' of now; the readings are logged in ``log`` (its open step,
        :meth:`solo_gym.stack_replay.StackInputLog.open_rows`), ``noise_hook``'s noise added to
        them, ``tick_stats`` taken. :meth:`finish` closes it. (An env step in one native call
        opens and closes it in C++ instead: :class:`solo_gym.plant.NativeStep`.)
        """
        rows, truth_column, noise, observe = self.prepare_step(n_ticks, log, noise_hook, tick_stats)
        self._impl.begin_step(rows, truth_column, noise, observe)
        return self

    def prepare_step(self, n_ticks: int, log, noise_hook=None, tick_stats=None) -> tuple:
        """Return what an env step of ``n_ticks`` ticks hands the plant: (log rows, truth column, noise, observe).

        The rows are ``log``'s open step, the noise ``noise_hook``'s draw for the step; the plant
        takes ``tick_stats`` (observe) when given. Kept alive here while the plant writes and reads them.
        """
        rows, truth_column = log.open_rows()
        noise = None if noise_hook is None else noise_hook.draw(n_ticks)  # C-contiguous float64
        if tick_stats is not None and tick_stats is not self._observed:
            self.observe(tick_stats)
        self._rows, self._noise = rows, noise
        self._log, self._noise_hook, self._stats, self._n_ticks = log, noise_hook, tick_stats, int(n_ticks)
        return rows, int(truth_column), noise, tick_stats is not None

    def use_map(self, source) -> None:
        """Hand the stack, at the first tick of each MPC period, the regions ``source(physics)`` would give.

        ``source``: a :class:`solo_gym.terrain.MapRegions` (the physics' foothold map near the true
        base pose, shifted by its map error), the same numbers built in C++ from the state of that
        tick; None: hand none (the caller sets the regions). :meth:`take_regions` gives the regions
        handed. Kept from step to step; the map is taken again when the physics' map or the error changes.
        """
        if source is None:
            if self._map is not None:
                self._impl.set_map(None, 0.0, 0.0, 0.0)
                self._map = None
            return
        fmap = self.physics.foothold_map
        if self._map is not None and self._map[0] is fmap and self._map[1] == source.map_error:
            return
        rects, half, (ex, ey) = source.native_map(self.physics)
        self._impl.set_map(rects, half, ex, ey)
        self._map = (fmap, source.map_error)

    def take_regions(self) -> list[tuple[int, np.ndarray]]:
        """Return the regions handed to the stack in this step: (tick k of the step, regions (m, 4, 2) read-only)."""
        out = self._impl.take_regions()
        for _, regions in out:
            regions.setflags(write=False)
        return out

    def finish(self) -> int:
        """Close the step begun by :meth:`begin_step` and return the ticks begun.

        Logs MuJoCo's warnings of the step, marks its readings logged, folds in the tick statistics.
        """
        impl = self._impl
        self.log_warnings()
        return self.close_step(impl.recorded, impl.noise_used, impl.tick_stats() if self._stats is not None else None)

    def close_step(self, ticks: int, noise_used: int, tick_stats: tuple | None) -> int:
        """Close the step in Python after its ``ticks`` (one reading each): log, tick statistics, noise; return ticks.

        ``noise_used``: the readings that took a noise row; ``tick_stats``: the step's
        (torque_peak, slip_max, slip_sum, slip_count), None when not taken.
        """
        if self._log is not None:
            self._log.set_recorded(ticks)
        if self._stats is not None:
            self._stats.add(*tick_stats)
        if self._noise_hook is not None:
            if noise_used != ticks:
                raise RuntimeError(f"internal error: {noise_used} noisy readings in {ticks} ticks")
            self._noise_hook.used(ticks, self._n_ticks)  # a step cut short leaves the stream after its last tick
        return ticks

    def log_warnings(self) -> None:
        """Log MuJoCo's warnings of the step (collected in C++), then forget them."""
        messages, dropped = self._impl.take_warnings()
        for message in messages:
            logger.warning("MuJoCo warning: %s", message)
        if dropped:
            logger.warning("MuJoCo warning: %d more warnings in this step", dropped)

    @property
    def summary(self) -> np.ndarray:
        """The buffer (READOUT_SIZE,) of the readout an env step writes in C++ (:class:`solo_gym.plant.NativeStep`)."""
        return self._summary

    def readout(self, obs: np.ndarray | None) -> list[float]:
        """Return what the env's step reads of the state (:class:`solo_gym.plant.Readout`); fill obs[0:31].

        ``obs``: None or a C-contiguous float64 array of at least 31 values, whose first 31 get
        the observation's sensors (IMU quaternion wxyz, gyro, encoder positions and velocities).
        The same numbers as :func:`solo_gym.plant.python_readout`, in C++ (its derived ones to rounding).
        """
        self._impl.readout(obs, self._summary)
        return self._summary.tolist()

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

        self._observed = self._stats = stats  # its counter is written by the plant
        self._impl.observe(stats.contact_ticks, *stats.plant_ids, float(FOOT_RADIUS), SLIP_SETTLE_TICKS)

    def tick_stats(self) -> tuple[float, float, float, int]:
        """Return (torque_peak, slip_max, slip_sum, slip_count) of the readings since :meth:`observe`."""
        return self._impl.tick_stats()

    def read(self) -> np.ndarray:
        """Return the reading (34,) the stack would get now, as a tick takes it (noise, record)."""
        return self._impl.read()
