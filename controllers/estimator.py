"""State estimator: complementary filters fusing the IMU and leg kinematics (paper §II and [20], authors' code).

Frames. ``world`` below is the world frame with the yaw measured at :meth:`Estimator.reset`
removed (z up, gravity along -z): the robot starts with yaw 0 in it. ``base`` is the trunk
frame of the pinocchio model; ``h`` (horizontal) is the world frame turned by the current yaw
only. The IMU sits at the base origin with its axes along the base axes, so IMU quantities are
base-frame quantities and "moving the kinematic velocity to the IMU point" is the identity.

Filter scheme, one call of :meth:`Estimator.update` per control tick dt (1 ms):

* Attitude and angular rate straight from the IMU: world_R_base = R_z(-yaw_0) · R_imu,
  roll/pitch/yaw from it (yaw wrapped to [-π, π]), base_angvel_b = gyro.
* Kinematic velocity. A foot counts when it has been in planned stance for at least
  ``min_contact_ticks`` consecutive ticks (this one included) and is assumed not to slip. For a
  still foot at r (base frame), 0 = v_b + ω × r + ṙ, so each such foot gives
  ``v_kin_b = -(ṙ + ω × r)``; the estimate is the mean over those feet. Pinocchio gives ṙ + ω × r
  directly as the LOCAL_WORLD_ALIGNED linear velocity of the foot frame when the base is put at
  the origin with identity orientation, zero linear velocity and the gyro as angular velocity.
* Velocity filter in the world frame, with a_world = world_R_base · f_imu + g (f_imu the
  specific force, g = (0, 0, -9.81)):
  ``v ← α (v + a_world dt) + (1 - α) world_R_base · v_kin_b``.
  This single recursion equals high-pass(∫ a_world) + low-pass(v_kin) with the same α
  (HP ← α (HP + a dt), LP ← α LP + (1 - α) v_kin, v = HP + LP). α schedule ("stance phase"):
  α = 1 (IMU only) when no foot counts or a contact switch (any change of the planned contact
  vector, or the reset) happened within the last ``switch_window`` ticks (one MPC period);
  otherwise α = ``alpha_velocity_min`` (0.97: time constant dt / (1 - α) ≈ 33 ms).
  A constant accelerometer bias b then gives a bounded error ≈ α b dt / (1 - α) ≈ 0.03 s · b
  during stance, plus b · window · dt of drift in each IMU-only window.
* Height: each counting foot gives h_kin = FOOT_RADIUS - (world_R_base · r)_z (ground at the
  foot-sphere's lowest point); the estimate is ``h ← α_h h + (1 - α_h) mean(h_kin)``,
  α_h = ``alpha_height``, held when no foot counts. The reset initialises it from all four
  feet (the robot is assumed to stand on them).
* ``base_linvel_h_avg``: moving average of ``base_linvel_h`` over the last ``average_window``
  updates (one gait period, for the footstep planner), as a ring buffer with a running sum
  (exactly re-summed at each wrap to keep rounding from accumulating); before the buffer is
  full it averages the samples seen since the reset.

With ``EstimatorConfig.ground_truth`` the filters are bypassed: :meth:`Estimator.update` formats
the simulator truth it is given (in the same yaw-offset-removed world frame) and still computes
the moving average.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from controllers.config import CONTROL_TICK, GRAVITY, N_JOINTS, N_LEGS, TICKS_PER_MPC, EstimatorConfig
from controllers.errors import ControllerError
from controllers.interface import GroundTruth, Measurement
from controllers.robot import FOOT_RADIUS, Q_JOINTS, V_BASE_ANG, V_JOINTS, RobotModel

_TWO_PI = 2.0 * math.pi
_LWA = pin.LOCAL_WORLD_ALIGNED


class EstimatedState(NamedTuple):
    """Estimated base state of one tick; all arrays are fresh copies owned by the caller."""

    base_rpy: np.ndarray  # (3,) roll pitch yaw, radians, yaw relative to the yaw at reset
    world_R_base: np.ndarray  # (3, 3) base orientation in the yaw-offset-removed world frame
    base_linvel_b: np.ndarray  # (3,) base linear velocity, base frame, metres/second
    base_linvel_h: np.ndarray  # (3,) base linear velocity, horizontal (yaw-only) frame, m/s
    base_angvel_b: np.ndarray  # (3,) base angular velocity, base frame, radians/second
    base_height: float  # base origin above the ground, metres
    base_linvel_h_avg: np.ndarray  # (3,) mean of base_linvel_h over one gait period, m/s
    q_joints: np.ndarray  # (12,) joint angles, radians
    v_joints: np.ndarray  # (12,) joint velocities, radians/second


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Return R = R_z(yaw) R_y(pitch) R_x(roll) (3, 3) of ``rpy`` (3,), radians."""
    rpy = _vector("rpy", rpy, 3)
    return pin.rpy.rpyToMatrix(rpy)


def matrix_to_rpy(rotation: np.ndarray) -> np.ndarray:
    """Return roll pitch yaw (3,), radians, of a rotation matrix (3, 3); inverse of :func:`rpy_to_matrix`."""
    rotation = np.asarray(rotation, dtype=float)
    if rotation.shape != (3, 3):
        raise ValueError(f"rotation: expected shape (3, 3), got {rotation.shape}")
    return pin.rpy.matrixToRpy(rotation)


def _vector(name: str, value: np.ndarray, size: int) -> np.ndarray:
    """Return ``value`` as a float array of shape (size,), or raise ValueError."""
    array = np.asarray(value, dtype=float)
    if array.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {array.shape}")
    return array


def _rotation_from_quat(name: str, quat_xyzw: np.ndarray) -> np.ndarray:
    """Return the (3, 3) rotation of a quaternion x y z w (normalised here), or raise ValueError."""
    quat = _vector(name, quat_xyzw, 4)
    x, y, z, w = quat.tolist()
    norm_sq = x * x + y * y + z * z + w * w
    if not norm_sq > 1e-12:  # also catches NaN
        raise ValueError(f"{name}: expected a non-zero finite quaternion (x y z w), got {quat}")
    return pin.Quaternion(quat).normalized().matrix()


def _raise_non_finite(measurement: Measurement, vwx: float, vwy: float, vwz: float, height: float) -> None:
    """Raise for a filter state that is no longer finite: ValueError if the measurement was, else ControllerError."""
    for name, value in zip(measurement._fields, measurement, strict=True):
        array = np.asarray(value, dtype=float)
        if not np.isfinite(array).all():
            raise ValueError(f"measurement.{name}: expected finite values, got {array.tolist()}")
    raise ControllerError(
        f"estimator state is not finite after a finite measurement: velocity ({vwx}, {vwy}, {vwz}) m/s, "
        f"height {height} m"
    )


def ground_truth_items(ground_truth: GroundTruth | tuple | None) -> tuple:
    """Return the four items of the simulator truth given in ground-truth mode, or raise ValueError."""
    if ground_truth is None:
        raise ValueError(
            "ground_truth: expected (base_pos_world, base_quat_xyzw, base_linvel_world, "
            "base_angvel_b) since config.ground_truth is set, got None"
        )
    if len(ground_truth) != 4:
        raise ValueError(
            "ground_truth: expected 4 items (base_pos_world, base_quat_xyzw, base_linvel_world, "
            f"base_angvel_b), got {len(ground_truth)}"
        )
    return tuple(ground_truth)


class Estimator:
    """Complementary-filter estimator of the base state (see the module docstring for the scheme).

    Args:
        robot: the pinocchio model; the estimator keeps its own ``pin.Data``.
        config: filter parameters.
        dt: seconds between two :meth:`update` calls.
        switch_window: ticks after a contact switch during which the velocity filter uses the
            IMU only (one MPC period in the authors' code; the stack passes its own).
    """

    def __init__(
        self,
        robot: RobotModel,
        config: EstimatorConfig | None = None,
        dt: float = CONTROL_TICK,
        switch_window: int = TICKS_PER_MPC,
    ) -> None:
        config = EstimatorConfig() if config is None else config
        if not 0.0 < config.alpha_velocity_min <= 1.0:
            raise ValueError(f"alpha_velocity_min: expected in (0, 1], got {config.alpha_velocity_min}")
        if not 0.0 <= config.alpha_height < 1.0:
            raise ValueError(f"alpha_height: expected in [0, 1), got {config.alpha_height}")
        if config.min_contact_ticks < 1:
            raise ValueError(f"min_contact_ticks: expected >= 1, got {config.min_contact_ticks}")
        if config.average_window < 1:
            raise ValueError(f"average_window: expected >= 1, got {config.average_window}")
        if not dt > 0.0:
            raise ValueError(f"dt: expected > 0 seconds, got {dt}")
        if switch_window < 0:
            raise ValueError(f"switch_window: expected >= 0 ticks, got {switch_window}")
        if len(robot.foot_frame_ids) != N_LEGS:
            raise ValueError(f"robot: expected {N_LEGS} foot frames, got {len(robot.foot_frame_ids)}")
        self.robot = robot
        self.config = config
        self.dt = float(dt)
        self.switch_window = int(switch_window)
        self._model = robot.model
        self._data = robot.model.createData()
        self._foot_ids = tuple(robot.foot_frame_ids)
        # Kinematics buffers: base at the origin, identity orientation, zero linear velocity.
        self._q_fk = pin.neutral(self._model)
        self._v_fk = np.zeros(self._model.nv)
        self._q_fk_joints = self._q_fk[Q_JOINTS]
        self._v_fk_gyro = self._v_fk[V_BASE_ANG]
        self._v_fk_joints = self._v_fk[V_JOINTS]
        self._window = int(config.average_window)
        self._clear()

    def _clear(self) -> None:
        """Forget the filter state; :meth:`update` then needs a :meth:`reset`."""
        self._is_reset = False
        self._yaw_offset = 0.0  # radians
        self._vel_world = [0.0, 0.0, 0.0]  # metres/second, filter state
        self._height = 0.0  # metres
        self._contact_ticks = [0] * N_LEGS
        self._prev_contacts: list[bool] | None = None
        self._ticks_since_switch = 0
        self._alpha = 1.0
        self._n_kin_feet = 0
        self._vel_kin_b: list[float] | None = None
        self._ring: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0)] * self._window
        self._ring_index = 0
        self._ring_count = 0
        self._ring_sum = [0.0, 0.0, 0.0]

    # ----------------------------------------------------------------------------------------
    def reset(self, measurement: Measurement) -> None:
        """Start a new estimate: store the current yaw as offset, zero velocity, height from 4 feet."""
        self._clear()
        rotation_imu = _rotation_from_quat("imu_quat_xyzw", measurement.imu_quat_xyzw)
        roll, pitch, yaw = pin.rpy.matrixToRpy(rotation_imu).tolist()
        self._yaw_offset = yaw
        q_joints = _vector("q_joints", measurement.q_joints, N_JOINTS)
        self._q_fk_joints[:] = q_joints
        pin.forwardKinematics(self._model, self._data, self._q_fk)
        rz = pin.rpy.rpyToMatrix(roll, pitch, 0.0)[2]
        heights = [
            FOOT_RADIUS - float(rz @ pin.updateFramePlacement(self._model, self._data, fid).translation)
            for fid in self._foot_ids
        ]
        self._height = sum(heights) / N_LEGS
        self._is_reset = True

    def update(
        self,
        measurement: Measurement,
        contacts: np.ndarray,
        ground_truth: GroundTruth | tuple | None = None,
    ) -> EstimatedState:
        """Advance the filters by one tick and return the estimate.

        Args:
            measurement: sensor readings of this tick.
            contacts: (4,) bool, planned stance of each foot (FL FR HL HR) at this tick.
            ground_truth: simulator truth (see :class:`GroundTruth`); required, and returned
                formatted, when ``config.ground_truth`` is set; ignored otherwise.

        Raises:
            ValueError: a reading has the wrong shape or is not finite.
            ControllerError: the filter state is not finite after finite readings.
        """
        if not self._is_reset:
            raise RuntimeError("Estimator.update called before reset(measurement)")
        contacts_arr = np.asarray(contacts, dtype=bool)
        if contacts_arr.shape != (N_LEGS,):
            raise ValueError(f"contacts: expected shape ({N_LEGS},), got {contacts_arr.shape}")
        gyro = _vector("imu_gyro_b", measurement.imu_gyro_b, 3)
        q_joints = _vector("q_joints", measurement.q_joints, N_JOINTS)
        v_joints = _vector("v_joints", measurement.v_joints, N_JOINTS)
        if self.config.ground_truth:
            truth = self._check_truth(ground_truth)
            self._update_contact_counters(contacts_arr.tolist())
            return self._format_truth(truth, q_joints, v_joints)

        acc = _vector("imu_acc_b", measurement.imu_acc_b, 3)
        rotation_imu = _rotation_from_quat("imu_quat_xyzw", measurement.imu_quat_xyzw)
        self._update_contact_counters(contacts_arr.tolist())  # after validation: a bad call changes nothing
        rpy = pin.rpy.matrixToRpy(rotation_imu)
        roll, pitch, yaw_imu = rpy.tolist()
        yaw = math.remainder(yaw_imu - self._yaw_offset, _TWO_PI)
        rpy[2] = yaw
        rotation = pin.rpy.rpyToMatrix(roll, pitch, yaw)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()

        # Leg kinematics of the counting feet, base at the origin (module docstring).
        min_ticks = self.config.min_contact_ticks
        counting = [fid for fid, k in zip(self._foot_ids, self._contact_ticks, strict=True) if k >= min_ticks]
        n_feet = len(counting)
        self._n_kin_feet = n_feet
        if n_feet:
            self._q_fk_joints[:] = q_joints
            self._v_fk_gyro[:] = gyro
            self._v_fk_joints[:] = v_joints
            model, data = self._model, self._data
            pin.forwardKinematics(model, data, self._q_fk, self._v_fk)
            sx = sy = sz = sh = 0.0
            # The foot sphere rolls on the ground: the point at rest is its lowest point, not its
            # centre (the FOOT frame): v_rest = v_centre + ω_foot × (−radius ẑ_world).
            radius = FOOT_RADIUS if self.config.rolling_feet else 0.0
            zx, zy, zz = -radius * r20, -radius * r21, -radius * r22
            for fid in counting:
                motion = pin.getFrameVelocity(model, data, fid, _LWA)
                vx, vy, vz = motion.linear.tolist()
                wx, wy, wz = motion.angular.tolist()
                vx += wy * zz - wz * zy
                vy += wz * zx - wx * zz
                vz += wx * zy - wy * zx
                px, py, pz = pin.updateFramePlacement(model, data, fid).translation.tolist()
                sx += vx
                sy += vy
                sz += vz
                sh += r20 * px + r21 * py + r22 * pz
            inv = -1.0 / n_feet
            kx, ky, kz = sx * inv, sy * inv, sz * inv  # v_kin_b, metres/second
            self._vel_kin_b = [kx, ky, kz]
            alpha_h = self.config.alpha_height
            self._height = alpha_h * self._height + (1.0 - alpha_h) * (FOOT_RADIUS + sh * inv)
        else:
            self._vel_kin_b = None

        # Velocity complementary filter in the world frame.
        fx, fy, fz = acc.tolist()
        dt = self.dt
        vwx, vwy, vwz = self._vel_world
        vwx += (r00 * fx + r01 * fy + r02 * fz) * dt
        vwy += (r10 * fx + r11 * fy + r12 * fz) * dt
        vwz += (r20 * fx + r21 * fy + r22 * fz - GRAVITY) * dt
        if n_feet and self._ticks_since_switch >= self.switch_window:
            alpha = self.config.alpha_velocity_min
            beta = 1.0 - alpha
            vwx = alpha * vwx + beta * (r00 * kx + r01 * ky + r02 * kz)
            vwy = alpha * vwy + beta * (r10 * kx + r11 * ky + r12 * kz)
            vwz = alpha * vwz + beta * (r20 * kx + r21 * ky + r22 * kz)
        else:
            alpha = 1.0
        if not math.isfinite(vwx + vwy + vwz + self._height):
            _raise_non_finite(measurement, vwx, vwy, vwz, self._height)
        self._alpha = alpha
        self._vel_world = [vwx, vwy, vwz]

        base_linvel_b = np.array(
            [
                r00 * vwx + r10 * vwy + r20 * vwz,
                r01 * vwx + r11 * vwy + r21 * vwz,
                r02 * vwx + r12 * vwy + r22 * vwz,
            ]
        )
        return self._estimate(rpy, rotation, base_linvel_b, (vwx, vwy, vwz), gyro, self._height, q_joints, v_joints)

    # ----------------------------------------------------------------------------------------
    @property
    def alpha_velocity(self) -> float:
        """Weight on the IMU used by the last velocity update (1 = IMU only)."""
        return self._alpha

    @property
    def n_kinematic_feet(self) -> int:
        """Number of feet that entered the kinematic estimates at the last update."""
        return self._n_kin_feet

    @property
    def base_linvel_kin_b(self) -> np.ndarray | None:
        """Kinematic base velocity (3,) of the last update, base frame, m/s; None without feet."""
        return None if self._vel_kin_b is None else np.array(self._vel_kin_b)

    # ----------------------------------------------------------------------------------------
    def _update_contact_counters(self, contacts: list[bool]) -> None:
        """Count consecutive stance ticks per foot and ticks since the last contact switch."""
        ticks = self._contact_ticks
        for i, in_contact in enumerate(contacts):
            ticks[i] = ticks[i] + 1 if in_contact else 0
        if self._prev_contacts is None or contacts != self._prev_contacts:  # reset counts as one
            self._ticks_since_switch = 0
        else:
            self._ticks_since_switch += 1
        self._prev_contacts = contacts

    def _push_average(self, sample: tuple[float, float, float]) -> np.ndarray:
        """Add ``sample`` to the ring buffer and return the mean (3,) of the buffered samples."""
        index = self._ring_index
        ox, oy, oz = self._ring[index]
        self._ring[index] = sample
        total = self._ring_sum
        total[0] += sample[0] - ox
        total[1] += sample[1] - oy
        total[2] += sample[2] - oz
        index += 1
        if index == self._window:
            index = 0
            # Exact re-sum once per window so rounding errors cannot pile up.
            self._ring_sum = [math.fsum(column) for column in zip(*self._ring, strict=True)]
        self._ring_index = index
        if self._ring_count < self._window:
            self._ring_count += 1
        inv = 1.0 / self._ring_count
        sx, sy, sz = self._ring_sum
        return np.array((sx * inv, sy * inv, sz * inv))

    @staticmethod
    def _check_truth(ground_truth: GroundTruth | tuple | None) -> tuple[np.ndarray, ...]:
        """Return (base_pos_world, world_R_base, base_linvel_world, base_angvel_b) or raise ValueError."""
        pos, quat, linvel_world, angvel_b = ground_truth_items(ground_truth)
        truth = (
            _vector("ground_truth.base_pos_world", pos, 3),
            _rotation_from_quat("ground_truth.base_quat_xyzw", quat),
            _vector("ground_truth.base_linvel_world", linvel_world, 3),
            _vector("ground_truth.base_angvel_b", angvel_b, 3),
        )
        for name, value in zip(GroundTruth._fields, truth, strict=True):
            if not np.isfinite(value).all():
                raise ValueError(f"ground_truth.{name}: expected finite values, got {value.tolist()}")
        return truth

    def _format_truth(
        self, truth: tuple[np.ndarray, ...], q_joints: np.ndarray, v_joints: np.ndarray
    ) -> EstimatedState:
        """Return checked simulator truth as an EstimatedState in the yaw-offset-removed world frame."""
        pos, rotation_true, linvel_world, angvel_b = truth
        rpy = pin.rpy.matrixToRpy(rotation_true)
        yaw = math.remainder(float(rpy[2]) - self._yaw_offset, _TWO_PI)
        rpy[2] = yaw
        rotation = pin.rpy.rpyToMatrix(rpy)
        base_linvel_b = rotation_true.T @ linvel_world
        vw = (rotation @ base_linvel_b).tolist()
        self._alpha = 1.0
        self._vel_kin_b = None
        return self._estimate(rpy, rotation, base_linvel_b, vw, angvel_b, float(pos[2]), q_joints, v_joints)

    def _estimate(
        self,
        rpy: np.ndarray,
        rotation: np.ndarray,
        base_linvel_b: np.ndarray,
        vel_world: tuple[float, float, float] | list[float],
        angvel_b: np.ndarray,
        height: float,
        q_joints: np.ndarray,
        v_joints: np.ndarray,
    ) -> EstimatedState:
        """Return the EstimatedState of this tick (copies) and push its velocity in h into the average."""
        # Velocity in h: only the yaw-free part of the orientation matters, R_h = R_z(yaw).
        c, s = math.cos(rpy[2]), math.sin(rpy[2])
        vwx, vwy, vwz = vel_world
        vh = (c * vwx + s * vwy, -s * vwx + c * vwy, vwz)
        return EstimatedState(
            base_rpy=rpy,
            world_R_base=rotation,
            base_linvel_b=base_linvel_b,
            base_linvel_h=np.array(vh),
            base_angvel_b=angvel_b.copy(),
            base_height=height,
            base_linvel_h_avg=self._push_average(vh),
            q_joints=q_joints.copy(),
            v_joints=v_joints.copy(),
        )
