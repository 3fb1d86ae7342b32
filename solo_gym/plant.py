"""The plant a control stack runs against during one env step: MuJoCo read and stepped per tick.

:meth:`controllers.stack.ControlStack.run_ticks` drives either plant through one interface:
``measure()`` gives a tick's reading (:class:`~controllers.interface.Measurement`, and the
ground truth in the estimator's ground-truth mode), ``actuate(output)`` applies the tick's PD
commands for one control tick and says whether the simulation diverged, and ``finish()`` closes
the step (the stack's input log, tick statistics, sensor noise stream) and returns the ticks begun.

- :class:`PythonPlant`: MuJoCo stepped from Python, each reading through the env's
  ``sensor_noise`` and ``measurement_hook``; the reference, and the only plant of a
  ``measurement_hook`` (a Python call per tick).
- :class:`solo_gym.native.MujocoPlant`: MuJoCo stepped from C++ inside the native stack's calls
  (the readings, the noise, the tick statistics and the log taken there); it has a ``capsule``.
  When the stack's core solves its MPC itself, the step's whole native part is one call
  (:class:`NativeStep`): the plant's step opened and closed and the state read there too.

:class:`EnvPlants` holds an env's plants for its physics and picks one per step (the native one
is kept from step to step). Both give the same episodes exactly (``tests/test_native_stack.py``).

After a step the env reads the state reached through :meth:`EnvPlants.readout`: the sensors of
its observation and the numbers its reward and fall check need (:class:`Readout`), in C++ when
the native backend is built (:meth:`solo_gym.native.MujocoPlant.readout`), else by
:func:`python_readout`, which gives the same numbers. Of them, the base velocity in the yaw frame
and the torques' Σ τ² are derived (:func:`python_derived`): on the native backend in C++ (the
same to rounding: the C library's atan2 and a sum in joint order against numpy's arctan2 and
BLAS dot product), on the Python backend in Python.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from controllers.interface import GroundTruth, Measurement, StackOutput
from solo_gym.conversions import ground_truth_from_physics
from solo_gym.rewards import torque_squared
from solo_gym.stack_replay import StackInputLog


class PythonPlant:
    """MuJoCo stepped from Python, one reading per tick (see the module docstring)."""

    capsule = None  # no native plant: the stack ticks from Python

    def __init__(
        self,
        physics,
        substeps_per_tick: int,
        read: Callable[[], Measurement],
        log: StackInputLog,
        ground_truth: bool,
    ) -> None:
        self.physics = physics
        self.substeps_per_tick = int(substeps_per_tick)
        self._read = read  # the env's reading: tick statistics, sensor noise, measurement hook
        self._log = log
        self._ground_truth = bool(ground_truth)
        self.readings = 0

    def measure(self) -> tuple[Measurement, GroundTruth | None]:
        """Return this tick's reading and ground truth (None unless asked for); log them."""
        measurement = self._read()  # a hook's exception is the caller's
        truth = ground_truth_from_physics(self.physics) if self._ground_truth else None
        self._log.record(self.readings, measurement, truth)  # failed or not, a replay runs the tick again
        self.readings += 1
        return measurement, truth

    def actuate(self, out: StackOutput) -> bool:
        """Step the physics one control tick under the motor PD; return whether it diverged."""
        self.physics.step_pd(out.q_des, out.v_des, out.tau_ff, n_substeps=self.substeps_per_tick)
        return self.physics.diverged()

    def finish(self) -> int:
        """Return the ticks begun (their readings logged)."""
        return self.readings


class Readout(NamedTuple):
    """What an env step reads of the state reached (world frame, metres, radians, seconds)."""

    rot_10: float  # world_R_base[1, 0]: yaw = atan2(rot_10, rot_00)
    rot_00: float  # world_R_base[0, 0]
    vx: float  # base linear velocity, world, m/s
    vy: float
    yaw_rate: float  # world z component of the base angular velocity, rad/s
    x: float  # base origin, world, m
    y: float
    z: float
    rot_22: float  # cosine of the base's tilt (base z axis . world z)
    shank_contact: float  # 1.0 when a shank touches the ground, else 0.0
    trunk_contact: float  # 1.0 when the trunk box touches the ground, else 0.0
    trunk_lowest: float  # z of the trunk box's lowest point, world, m
    trunk_x: float  # trunk box centre, world, m
    trunk_y: float
    # Derived from the above and the motor torques (python_derived; C++ on the native backend).
    vx_h: float  # base linear velocity in the yaw frame, m/s
    vy_h: float
    torque_sq: float  # Σ τ² of the motor torques (actuator forces), Nm²


RAW_READOUT = 14  # the Readout's values read as they are; the rest are derived (python_derived)


def readout_yaw(state: Readout) -> float:
    """Return the yaw of the base, radians (world frame), from a step's readout."""
    return float(np.arctan2(state.rot_10, state.rot_00))  # as controllers.geometry.yaw_from_matrix(world_R_base)


def readout_velocity_h(state: Readout) -> tuple[float, float, float]:
    """Return the true (vx, vy) of the base origin in the yaw frame (m/s) and wz (rad/s) from a readout."""
    return state.vx_h, state.vy_h, state.yaw_rate


def python_derived(raw: list[float], torque: np.ndarray) -> list[float]:
    """Return the derived :class:`Readout` values (vx_h, vy_h, torque_sq) from the raw ones and the motor torques."""
    yaw = float(np.arctan2(raw[0], raw[1]))  # rot_10, rot_00: as controllers.geometry.yaw_from_matrix(world_R_base)
    c, s = np.cos(-yaw), np.sin(-yaw)  # world -> yaw frame, as rotate_xy(-yaw, (vx, vy))
    vx, vy = raw[2], raw[3]
    return [float(c * vx - s * vy), float(s * vx + c * vy), torque_squared(torque)]


OBS_SENSORS = 31  # the observation's sensor values: IMU quaternion wxyz, gyro, encoder positions and velocities


def python_readout(physics, obs: np.ndarray | None) -> list[float]:
    """Return the :class:`Readout` values of ``physics`` as it is now; fill obs[0:31] when given (the reference)."""
    data = physics.data
    if obs is not None:
        sensordata, sl = physics.sensordata_view, physics.sensor_slices
        obs[0:4] = sensordata[sl.imu_quat]
        obs[4:7] = sensordata[sl.imu_gyro]
        obs[7:19] = sensordata[sl.joint_pos]
        obs[19:31] = sensordata[sl.joint_vel]
    rot = physics.xmat_base_view.tolist()  # world_R_base, row-major (9,)
    vx, vy, _, wx, wy, wz = physics.qvel_view[:6].tolist()  # world linear, base angular
    x, y, z = physics.qpos_view[:3].tolist()
    ncon = data.ncon
    geoms = data.contact.geom[:ncon]
    shank = ncon > 0 and bool(np.isin(geoms, physics.shank_geoms).any())
    trunk = ncon > 0 and bool((geoms == physics.trunk_geom).any())
    trunk_rot_z = data.geom_xmat[physics.trunk_geom, 6:9].tolist()  # world z row of world_R_trunk
    hx, hy, hz = physics.model.geom_size[physics.trunk_geom].tolist()
    support = abs(trunk_rot_z[0]) * hx + abs(trunk_rot_z[1]) * hy + abs(trunk_rot_z[2]) * hz
    tx, ty, tz = data.geom_xpos[physics.trunk_geom].tolist()
    raw = [
        rot[3],
        rot[0],
        vx,
        vy,
        rot[6] * wx + rot[7] * wy + rot[8] * wz,
        x,
        y,
        z,
        rot[8],
        1.0 if shank else 0.0,
        1.0 if trunk else 0.0,
        tz - support,
        tx,
        ty,
    ]
    return raw + python_derived(raw, physics.actuator_force_view)


class NativeStep:
    """The env step on the native plant whose native part is one call (``ControlStack.env_step``).

    One per native plant, opened for each step by :meth:`EnvPlants.for_step` when the stack's core
    solves its MPC itself: it holds what goes in (the footstep residual, the commands, the plant's
    log rows, noise rows and statistics flag, the observation whose sensors it fills), then
    :meth:`ran` takes what came out (:class:`controllers.native.stack.EnvStepResult`, of the env's
    call or of a pool's) and :meth:`close` does the Python side of closing the step (log, tick
    statistics, noise stream, MuJoCo's warnings and the foothold regions handed, fetched only when
    there are any) and gives the state reached.
    """

    __slots__ = (
        "plant",
        "capsule",
        "residual",
        "commands",
        "rows",
        "truth_column",
        "noise",
        "observe",
        "obs",
        "readout",
        "result",
    )

    def __init__(self, plant) -> None:
        self.plant = plant  # solo_gym.native.MujocoPlant
        self.capsule = plant.capsule
        self.readout = plant.summary  # the state reached, written in the call
        self.rows = self.noise = self.obs = self.residual = self.commands = self.result = None
        self.truth_column, self.observe = -1, False

    def open(self, residual: np.ndarray, commands: np.ndarray, log, noise_hook, tick_stats, obs) -> NativeStep:
        """Open a step of the footstep ``residual`` (4, 2) and the ``commands`` (n_ticks, 3), float64 C-contiguous.

        The plant's arrays of it: :meth:`MujocoPlant.prepare_step` (the step's block opened in
        ``log``: the call writes the commands and residual there as it opens the step, each reading
        as it takes it); ``obs``: None or (>= OBS_SENSORS,) float64, its first OBS_SENSORS values
        filled in the call. Returns self.
        """
        log.begin_step(len(commands), None, None)
        self.rows, self.truth_column, self.noise, self.observe = self.plant.prepare_step(
            len(commands), log, noise_hook, tick_stats
        )
        self.residual, self.commands, self.obs = residual, commands, obs
        self.result = None
        return self

    def arrays(self) -> tuple:
        """The plant's part of the call's arguments: (rows, truth_column, noise, observe, obs, readout)."""
        return self.rows, self.truth_column, self.noise, self.observe, self.obs, self.readout

    def ran(self, result) -> str | None:
        """Take the native part's ``result``; return its ``ControllerError`` as ``info["error"]`` says it (None: none).

        Raises the ``ValueError`` (bad input, e.g. a map that cannot be built) or other error of the ticks.
        """
        self.result = result
        return result.controller_error()

    def close(self) -> tuple[int, list, Readout]:
        """Close the step in Python after :meth:`ran`; return (ticks begun, regions handed, state reached).

        The regions: (tick k, regions) each; the state: :meth:`EnvPlants.readout`'s, read in the call.
        """
        result, plant = self.result, self.plant
        if result.warnings:
            plant.log_warnings()
        ticks = plant.close_step(result.ticks, result.noise_used, result.tick_stats if self.observe else None)
        return ticks, plant.take_regions() if result.regions else [], Readout._make(self.readout.tolist())


class EnvPlants:
    """The plants of one env's steps on one physics, and its readout of the state after a step.

    ``native``: use the native plant (``solo_gym.native``, when built) for the steps it can run;
    the readout is native whenever the extension is built (the same numbers either way; the
    derived ones C++'s only on the native backend). The plant of a step logs its inputs
    (:meth:`for_step`).
    """

    def __init__(self, physics, substeps_per_tick: int, log: StackInputLog | None, ground_truth: bool, native: bool):
        from solo_gym import native as native_plant

        self.physics = physics
        self.substeps_per_tick = int(substeps_per_tick)
        self._log = log
        self._ground_truth = bool(ground_truth)
        self._native = native_plant.MujocoPlant(physics, substeps_per_tick) if native_plant.AVAILABLE else None
        self._native_steps = bool(native) and self._native is not None
        self._native_step = NativeStep(self._native) if self._native_steps else None

    def for_step(
        self,
        residual: np.ndarray,
        commands: np.ndarray,
        read: Callable[[], Measurement],
        noise_hook=None,
        tick_stats=None,
        per_tick_hook: bool = False,
        one_call: bool = False,
        foothold_map=None,
        obs: np.ndarray | None = None,
    ):
        """Return the plant of one env step under the footstep ``residual`` (4, 2) and ``commands`` (n_ticks, 3).

        The step's inputs are logged (the input log's block opened). The native plant unless
        ``per_tick_hook`` (a ``measurement_hook``, Python per tick) or the simulation has already
        diverged; else a Python plant, whose readings come from ``read`` (which applies
        ``noise_hook`` and ``tick_stats`` itself). ``one_call``: the stack's core solves its MPC,
        so a native step is the :class:`NativeStep` (one native call), the plant handing it
        ``foothold_map``'s regions (a :class:`solo_gym.terrain.MapRegions`, or None) and filling
        ``obs``' sensors; else the native plant begun, its ticks run from Python.
        """
        n_ticks = len(commands)
        if self._native_steps and not per_tick_hook and not self.physics.diverged():
            native = self._native
            if one_call:
                native.use_map(foothold_map)
                return self._native_step.open(residual, commands, self._log, noise_hook, tick_stats, obs)
            native.use_map(None)
            self._log.begin_step(n_ticks, residual, commands)
            return native.begin_step(n_ticks, self._log, noise_hook, tick_stats)
        self._log.begin_step(n_ticks, residual, commands)
        return PythonPlant(self.physics, self.substeps_per_tick, read, self._log, self._ground_truth)

    def readout(self, obs: np.ndarray | None = None) -> Readout:
        """Return what a step reads of the state now (:class:`Readout`); fill obs[0:31] with the sensors when given.

        Read in C++ when the extension is built; the derived values C++'s on the native backend, else Python's.
        """
        if self._native is None:
            return Readout._make(python_readout(self.physics, obs))
        values = self._native.readout(obs)
        if not self._native_steps:
            values[RAW_READOUT:] = python_derived(values, self.physics.actuator_force_view)
        return Readout._make(values)
