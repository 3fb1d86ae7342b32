"""Every number of the paper's control stack, in frozen dataclasses.

Section and equation numbers refer to Léziart et al., RA-L 2022 ("the paper"); numbers
marked "authors' code" were read from their paper-era controller (quadruped-reactive-walking,
late 2021, and its action-model library quadruped-walkgen).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from controllers.footholds import FootholdConfig

GRAVITY = 9.81  # metres/second², paper eq. 11

# The control period, in one place: the stack ticks at 1 kHz and solves the MPC every 20 ticks
# (50 Hz, paper §V-A); one MPC period is also one gait row, one MPC node and one env step.
CONTROL_TICK = 0.001  # seconds
TICKS_PER_MPC = 20
MPC_PERIOD = CONTROL_TICK * TICKS_PER_MPC  # seconds (0.02)

# Leg order everywhere in the stack.
LEGS: tuple[str, ...] = ("FL", "FR", "HL", "HR")
N_LEGS = 4
N_JOINTS = 12
FORCE_DIM = 3 * N_LEGS  # stacked contact forces (x y z per foot, leg order above), newtons

# Nominal stance per leg (HAA, HFE, KFE), radians (authors' code: q_init).
Q_INIT_LEG = (0.0, 0.764, -1.407)


def q_init_joints() -> np.ndarray:
    """Return the nominal joint configuration (12,), radians, leg order FL FR HL HR."""
    return np.tile(np.asarray(Q_INIT_LEG, dtype=float), N_LEGS)


@dataclass(frozen=True)
class GaitConfig:
    """Contact schedule (paper §V-A: trot, period 0.48 s)."""

    dt: float = MPC_PERIOD  # seconds per row = one MPC period
    # One row per MPC period, columns FL FR HL HR; 1 = stance. A trot by default:
    # 12 rows FL+HR in stance, then 12 rows FR+HL.
    pattern: tuple[tuple[int, int, int, int], ...] = ((1, 0, 0, 1),) * 12 + ((0, 1, 1, 0),) * 12

    @property
    def n_rows(self) -> int:
        """Number of rows in one gait period."""
        return len(self.pattern)

    @property
    def period(self) -> float:
        """Gait period, seconds."""
        return self.n_rows * self.dt


@dataclass(frozen=True)
class PlannerConfig:
    """Raibert footstep heuristic (paper eq. 11)."""

    k_feedback: float = 0.03  # k of eq. 11, seconds
    max_offset: float = 0.155  # clamp of the offset from the shoulder (heuristic + residual), metres
    # Foot xy at q_init in the base frame, metres (authors' code "shoulders"), FL FR HL HR.
    shoulders_xy: tuple[tuple[float, float], ...] = (
        (0.18, 0.147),
        (0.18, -0.147),
        (-0.21, 0.147),
        (-0.21, -0.147),
    )
    h_ref: float = 0.244  # base-to-foot-sphere-centre height at q_init, metres (q_z in eq. 11)
    # With a foothold map, targets are projected this far inside a region (foot radius + margin).
    foothold: FootholdConfig = FootholdConfig()


@dataclass(frozen=True)
class SwingConfig:
    """Swing-foot trajectories (paper §II, authors' code)."""

    apex_height: float = 0.05  # metres, reached at mid-swing
    # Horizontal polynomial spans the swing minus this margin at each end, seconds.
    horizontal_margin: float = 0.03
    freeze_before_touchdown: float = 0.04  # seconds: target no longer re-planned


@dataclass(frozen=True)
class MPCConfig:
    """Centroidal MPC (paper §IV, §V-A)."""

    dt: float = MPC_PERIOD  # seconds between nodes = one MPC period
    horizon: int = 24  # nodes = one gait period
    # State tracking weights (paper §V-A), x y z roll pitch yaw vx vy vz wx wy wz.
    state_weights: tuple[float, ...] = (2.0, 2.0, 10.0, 0.25, 0.25, 10.0, 0.2, 0.2, 0.2, 0.0, 0.0, 0.3)
    force_weight: float = 5e-5  # per component toward fz = m g / n_c (paper eq. 19)
    mu: float = 0.9  # friction coefficient of the cone (eq. 20)
    fz_min: float = 0.2  # newtons (authors' code)
    fz_max: float = 25.0  # newtons (authors' code)
    # OSQP settings (authors' code).
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000


@dataclass(frozen=True)
class WBCConfig:
    """Whole-body control: IK (paper eq. 1-5) + QP (eq. 6-9)."""

    kp: float = 10.0  # IK position gain (paper §V-A)
    kd: float = 6.3  # IK velocity gain, 2 sqrt(kp) (paper §V-A)
    damping: float = 1e-6  # damped pseudo-inverse regulariser (paper [21])
    q1: float = 0.1  # weight of δq̈_base (eq. 6)
    q2: float = 10.0  # weight of δf (eq. 6)
    mu: float = 0.9  # friction pyramid of the QP
    fz_max: float = 35.0  # newtons
    compensation: bool = True  # f_comp of eq. 9 on/off (paper Fig. 4)


@dataclass(frozen=True)
class PDConfig:
    """Motor-board impedance controller (paper §V-A)."""

    kp: float = 3.0  # Nm/rad
    kd: float = 0.3  # Nm s/rad
    torque_limit: float = 2.7  # Nm: Kt 0.025 Nm/A x gear 9 x 12 A


@dataclass(frozen=True)
class EstimatorConfig:
    """Complementary filters (paper [20], authors' code)."""

    alpha_velocity_min: float = 0.97  # low bound of the velocity filter weight on the IMU
    alpha_height: float = 0.9  # weight on the previous estimate of the height filter
    min_contact_ticks: int = 16  # a foot counts for kinematics after this many stance ticks
    average_window: int = 480  # ticks of the moving average used by the planner (one gait period)
    ground_truth: bool = False  # bypass the filters and use the simulator state
    # Feet are spheres that roll on the ground: the point at rest is the lowest point of the
    # sphere, not its centre (the FOOT frame). True takes the rolling contact point; False (the
    # default) takes the foot frame as at rest, as the authors' estimator does: it tracks the
    # paper's scenario 1 better in this simulation (controllers/README.md, numbers not in the paper).
    rolling_feet: bool = False


@dataclass(frozen=True)
class StackConfig:
    """The whole stack: one control tick at 1 kHz, the MPC every ``mpc_every`` ticks.

    The control period is :attr:`period` = ``tick`` x ``mpc_every``; the gait rows
    (``gait.dt``) and MPC nodes (``mpc.dt``) must last exactly that long (checked here).
    """

    tick: float = CONTROL_TICK  # seconds
    mpc_every: int = TICKS_PER_MPC  # ticks between MPC solves (50 Hz, paper §V-A)
    # Solve delay per variant, seconds (paper §V-A: ≈2 ms linear/nonlinear, ≈6 ms footsteps).
    latency: Mapping[str, float] = field(
        default_factory=lambda: {"linear": 0.002, "nonlinear": 0.002, "footsteps": 0.006}
    )
    # "fixed": a solution takes effect ``latency`` after the state it was computed from
    # (deterministic); "measured": after its real solve time (wall clock, not repeatable).
    latency_mode: str = "fixed"
    mpc_input_cutoff: float = 15.0  # Hz, first-order low-pass on the MPC inputs (authors' code)
    # Largest reference the stack accepts (vx, vy metres/second, wz radians/second); larger
    # commands are clipped with a warning. The paper reached 1.0 m/s forward.
    command_limits: tuple[float, float, float] = (1.0, 0.5, 1.2)
    gait: GaitConfig = field(default_factory=GaitConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    wbc: WBCConfig = field(default_factory=WBCConfig)
    pd: PDConfig = field(default_factory=PDConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)

    def __post_init__(self) -> None:
        if not self.tick > 0.0:
            raise ValueError(f"tick must be a positive number of seconds, got {self.tick!r}")
        if not isinstance(self.mpc_every, int) or self.mpc_every < 1:
            raise ValueError(f"mpc_every must be a whole number of ticks >= 1, got {self.mpc_every!r}")
        if abs(self.gait.dt - self.period) > 1e-12 or abs(self.mpc.dt - self.period) > 1e-12:
            raise ValueError(
                f"gait row ({self.gait.dt} s), MPC node ({self.mpc.dt} s) and MPC period "
                f"({self.mpc_every} x {self.tick} s) must be equal"
            )
        if self.latency_mode not in ("fixed", "measured"):
            raise ValueError(f"latency_mode must be 'fixed' or 'measured', got {self.latency_mode!r}")
        # Frozen means frozen: the latency table becomes a read-only mapping.
        latency = {str(k): float(v) for k, v in dict(self.latency).items()}
        bad = {k: v for k, v in latency.items() if not v >= 0.0}
        if bad:
            raise ValueError(f"latencies must be >= 0 seconds, got {bad}")
        object.__setattr__(self, "latency", MappingProxyType(latency))

    @property
    def period(self) -> float:
        """Control period, seconds: one MPC solve, one gait row, one MPC node (0.02 s by default)."""
        return self.tick * self.mpc_every

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["latency"] = dict(self.latency)  # a mappingproxy does not pickle
        return state

    def __setstate__(self, state: dict) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "latency", MappingProxyType(dict(state["latency"])))
