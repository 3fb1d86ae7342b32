"""Perturbations of the simulated world: extra masses, pushes on the base, sensor noise.

Each is an option of the env, so it travels with the env through pickling, copying and vector
envs, and works with plain ``gym.make``::

    gym.make(ENV_ID, controller="linear",
             extra_masses=(ExtraMass(0.1, (0.15, 0.0, 0.02)),),   # built into the MuJoCo model
             pushes=(BasePush(25.0, direction=90.0, start=2.0, duration=0.1),),
             sensor_noise=SensorNoise(gyro=0.01, seed=3))

- extra masses: point masses merged into the base body's mass, CoM and inertia when the model is
  built (:func:`solo_gym.model.add_point_masses`); the controller's pinocchio model does not know
  them (an unmodelled payload, like the paper's outdoor batteries, §V-B);
- pushes: a horizontal force on the base (``MjData.xfrc_applied``) during whole env steps;
- sensor noise: white Gaussian noise on the IMU and encoder readings the stack gets at every
  control tick (:class:`SensorNoiseHook`, the same stream for every episode of a given seed);
  :meth:`SensorNoise.solo12` has the magnitudes of Solo-12's sensors, and :func:`solo12_imu_tilt`
  a seeded mounting error of its IMU (the env's ``imu_tilt`` option, built into the model).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from controllers.config import N_JOINTS
from controllers.interface import Measurement, field_slices
from solo_gym.validation import check_int, check_number


@dataclass(frozen=True)
class ExtraMass:
    """A point mass fixed to the base that the controller does not know about."""

    mass: float  # kilograms
    position: tuple[float, float, float]  # metres, base frame

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", check_number(self.mass, "extra mass (kg)", low=0.0))  # floats: stable keys
        try:
            position = tuple(float(p) for p in self.position)
        except (TypeError, ValueError):
            position = ()
        if len(position) != 3 or not all(math.isfinite(p) for p in position):
            raise ValueError(f"extra mass position must be 3 finite numbers (m, base frame), got {self.position!r}")
        object.__setattr__(self, "position", position)


@dataclass(frozen=True)
class BasePush:
    """A horizontal force of ``force`` N on the base from ``start`` s for ``duration`` s.

    Applied over whole env steps: from step round(start / control_period), for
    max(1, round(duration / control_period)) steps. ``direction`` is an angle in the robot's yaw
    frame at the onset (0: forward, 90: to the left), held fixed in the world during the push.
    """

    force: float  # newtons
    direction: float = 90.0  # degrees
    start: float = 0.0  # seconds after reset
    duration: float = 0.1  # seconds

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", check_number(self.force, "push force (N)", low=0.0))
        object.__setattr__(self, "direction", check_number(self.direction, "push direction (deg)"))
        object.__setattr__(self, "start", check_number(self.start, "push start (s)", low=0.0))
        object.__setattr__(self, "duration", check_number(self.duration, "push duration (s)", low=0.0, low_open=True))

    def steps(self, control_period: float) -> range:
        """Return the env steps under the force (step k runs from t = k·control_period)."""
        first = int(round(self.start / control_period))
        return range(first, first + max(1, int(round(self.duration / control_period))))


class PushSchedule:
    """An episode's pushes on the base: the world force (3,) N during each env step."""

    def __init__(self, pushes: tuple[BasePush, ...] = (), control_period: float = 1.0) -> None:
        self.pushes = tuple(pushes)  # empty: no force ever (force() is then None)
        self._pushes = tuple((push, push.steps(control_period)) for push in pushes)
        self._world: dict[int, np.ndarray] = {}  # a push's force in the world, fixed at its onset

    def force(self, step: int, yaw: Callable[[], float]) -> np.ndarray | None:
        """Return the force during env step ``step`` (None: the episode has no pushes).

        ``yaw()``: the base's yaw (rad, world frame) now, asked at a push's first step.
        """
        if not self._pushes:
            return None
        force = np.zeros(3)
        for i, (push, steps) in enumerate(self._pushes):
            if step in steps:
                if i not in self._world:
                    angle = yaw() + math.radians(push.direction)
                    self._world[i] = push.force * np.array([math.cos(angle), math.sin(angle), 0.0])
                force += self._world[i]
        return force


# Solo-12's sensors (Grimminger et al., "An Open Torque-Controlled Modular Robot Architecture for
# Legged Locomotion Research", RA-L 2020): a VectorNav VN-100 IMU read at 1 kHz, and optical
# encoders (Avago AEDT-9810, 5000 counts per revolution, read in quadrature) on the motors behind
# the 9:1 joint reduction. Per-tick standard deviations, from the VN-100 datasheet's noise
# densities taken over the 500 Hz band of a 1 kHz reading, and from the encoders' resolution:
SOLO12_GYRO_NOISE = math.radians(0.0035) * math.sqrt(500.0)  # 0.0035 °/s/√Hz -> 1.4e-3 rad/s
SOLO12_ACC_NOISE = 0.14e-3 * 9.80665 * math.sqrt(500.0)  # 0.14 mg/√Hz -> 0.031 m/s²
SOLO12_ATTITUDE_NOISE = math.radians(0.05)  # the VN-100's attitude resolution (< 0.05°), as jitter
SOLO12_ENCODER_STEP = 2.0 * math.pi / (5000 * 4 * 9)  # rad per count at the joint: 3.5e-5 rad
SOLO12_ENCODER_NOISE = SOLO12_ENCODER_STEP / math.sqrt(12.0)  # rounding to a count: 1.0e-5 rad
SOLO12_ENCODER_VEL_NOISE = SOLO12_ENCODER_STEP / 0.001 / math.sqrt(12.0)  # one count per 1 ms tick: 0.010 rad/s
# The VN-100's roll/pitch accuracy (0.5° RMS, static) is an error that drifts slowly rather than
# white noise: drawn once per episode as a mounting error of the IMU (solo12_imu_tilt).
SOLO12_IMU_TILT = math.radians(0.5)  # radians, standard deviation per axis


def solo12_imu_tilt(seed: int) -> tuple[float, float]:
    """Return a seeded (roll, pitch) IMU mounting error, radians: Gaussian, SOLO12_IMU_TILT per axis.

    Drawn from ``np.random.default_rng([seed, 2])`` (a stream apart from the noise's own).
    """
    roll, pitch = np.random.default_rng([check_int(seed, "IMU tilt seed"), 2]).normal(0.0, SOLO12_IMU_TILT, 2)
    return float(roll), float(pitch)


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white Gaussian noise on the robot's sensors, per tick and axis."""

    imu_orientation: float = 0.0  # radians, a random rotation of the IMU attitude
    gyro: float = 0.0  # radians/second
    accelerometer: float = 0.0  # metres/second²
    encoder_pos: float = 0.0  # radians
    encoder_vel: float = 0.0  # radians/second
    seed: int = 0  # seed of the noise stream

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "seed":
                object.__setattr__(self, "seed", check_int(self.seed, "sensor noise seed"))
            else:
                value = check_number(getattr(self, f.name), f"sensor noise {f.name}", low=0.0)
                object.__setattr__(self, f.name, value)

    @classmethod
    def solo12(cls, seed: int = 0) -> SensorNoise:
        """Return the white noise of Solo-12's sensors (module constants SOLO12_*), stream ``seed``."""
        return cls(
            imu_orientation=SOLO12_ATTITUDE_NOISE,
            gyro=SOLO12_GYRO_NOISE,
            accelerometer=SOLO12_ACC_NOISE,
            encoder_pos=SOLO12_ENCODER_NOISE,
            encoder_vel=SOLO12_ENCODER_VEL_NOISE,
            seed=seed,
        )

    @property
    def active(self) -> bool:
        """Whether any standard deviation is non-zero."""
        return any(getattr(self, f.name) > 0 for f in fields(self) if f.name != "seed")


def _quat_mul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


# One tick's noise row: the attitude error as a rotation vector (rad), gyro (rad/s), accelerometer
# (m/s²), encoder positions (rad) and velocities (rad/s); the native plant adds the same row in C++.
NOISE_SIZES = (3, 3, 3, N_JOINTS, N_JOINTS)
_NOISE = field_slices(NOISE_SIZES)


class SensorNoiseHook:
    """A ``measurement_hook`` adding :class:`SensorNoise` to the IMU and encoder readings.

    The noise is drawn from ``np.random.default_rng(noise.seed)``, restarted by :meth:`reset`
    (the env calls it at every reset, so an episode depends only on its seeds): per tick,
    :data:`NOISE_DIM` standard normals scaled by the standard deviations, in the order
    orientation (3), gyro (3), accelerometer (3), encoder positions (12), encoder velocities (12).
    The attitude noise is a rotation by a random vector of that standard deviation per axis.

    :meth:`draw` takes the noise of several ticks in one call (the same stream: numpy draws the
    normals of a block one after the other), which the native env step applies in C++
    (:class:`solo_gym.native.MujocoPlant`); :meth:`apply` is what a tick does with its row.
    """

    NOISE_DIM = sum(NOISE_SIZES)

    def __init__(self, noise: SensorNoise) -> None:
        if not isinstance(noise, SensorNoise):
            raise TypeError(f"noise must be a SensorNoise, got {type(noise).__name__}")
        self.noise = noise
        stds = (noise.imu_orientation, noise.gyro, noise.accelerometer, noise.encoder_pos, noise.encoder_vel)
        self._std = np.repeat(np.array(stds, dtype=float), NOISE_SIZES)
        self._block_start: dict | None = None
        self.reset()

    @property
    def active(self) -> bool:
        """Whether the hook adds any noise."""
        return self._rng is not None

    def reset(self) -> None:
        """Restart the noise stream from its seed."""
        self._rng = np.random.default_rng(self.noise.seed) if self.noise.active else None
        self._block_start = None

    def draw(self, n_ticks: int) -> np.ndarray:
        """Return the scaled noise of the next ``n_ticks`` ticks, (n_ticks, NOISE_DIM) C-contiguous.

        The rows are those the next ``n_ticks`` calls would add. If fewer ticks use them (an env
        step that stopped early), :meth:`used` puts the stream back after the ones used.
        """
        if self._rng is None:
            raise RuntimeError("draw: this SensorNoise has no non-zero standard deviation")
        self._block_start = self._rng.bit_generator.state
        return self._rng.standard_normal((n_ticks, self.NOISE_DIM)) * self._std

    def used(self, n_ticks: int, drawn: int) -> None:
        """Say that only ``n_ticks`` of the ``drawn`` rows of the last :meth:`draw` were applied."""
        if n_ticks == drawn:
            self._block_start = None
            return
        if self._block_start is None or not 0 <= n_ticks <= drawn:
            raise RuntimeError(f"used: {n_ticks} of {drawn} rows, without a matching draw")
        self._rng.bit_generator.state = self._block_start
        self._block_start = None
        if n_ticks:
            self._rng.standard_normal((n_ticks, self.NOISE_DIM))  # the rows applied

    @staticmethod
    def apply(m: Measurement, e: np.ndarray) -> Measurement:
        """Return ``m`` with one tick's scaled noise ``e`` (NOISE_DIM,) added (attitude: rotated)."""
        quat = m.imu_quat_xyzw
        orientation, gyro, acc, encoder_pos, encoder_vel = _NOISE
        delta = e[orientation]
        angle = float(np.linalg.norm(delta))
        if angle > 0:
            axis = delta / angle
            dq = np.concatenate([axis * math.sin(angle / 2), [math.cos(angle / 2)]])
            quat = _quat_mul_xyzw(quat, dq)
        return m._replace(
            imu_quat_xyzw=quat,
            imu_gyro_b=m.imu_gyro_b + e[gyro],
            imu_acc_b=m.imu_acc_b + e[acc],
            q_joints=m.q_joints + e[encoder_pos],
            v_joints=m.v_joints + e[encoder_vel],
        )

    def __call__(self, physics: object, m: Measurement) -> Measurement:
        """Return the noisy reading (``m`` itself when every standard deviation is zero)."""
        if self._rng is None:
            return m
        return self.apply(m, self._rng.standard_normal(self.NOISE_DIM) * self._std)
