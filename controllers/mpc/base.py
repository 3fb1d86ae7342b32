"""What every MPC variant is, takes and returns, and the centroidal model they share (paper eq. 10, 16).

:class:`MPCVariant` is what the stack asks of a variant (what it optimises, how far its
footholds may reach, reset, solve); each variant is built from a :class:`CentroidalBody`. A
registered variant's class declares the rest (:func:`variant_declaration`: its solve delay and
horizon).

All positions of one problem are in one common frame (the stack uses the horizontal
frame h of the solve instant: z up, gravity along -z). State x (12,) = [CoM position (3),
roll pitch yaw (3), CoM linear velocity (3), angular velocity (3)], metres, radians,
metres/second, radians/second, all in that frame. Forces f (12,) = 3 newtons per foot,
leg order FL FR HL HR, in that frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from controllers.config import FORCE_DIM, GRAVITY, N_LEGS, MPCConfig, PlannerConfig
from controllers.footholds import RegionSet
from controllers.footsteps import base_displacement
from controllers.geometry import rot_z, rotate_xy, transform_xy

STATE_DIM = 12  # [CoM position, roll pitch yaw, CoM linear velocity, angular velocity]
X_POS = slice(0, 3)
X_RPY = slice(3, 6)
X_LINVEL = slice(6, 9)
X_ANGVEL = slice(9, 12)


@dataclass
class MPCProblem:
    """Inputs of one solve over a horizon of N nodes.

    Node k (0..N-1) applies forces f_k with contact status ``contacts[k]`` at contact
    points ``footholds[k]`` and moves the state from x_k to x_{k+1}; x_0 = ``x0``.
    """

    x0: np.ndarray  # (12,) measured state
    x_ref: np.ndarray  # (N, 12) reference for x_1..x_N
    contacts: np.ndarray  # (N, 4) bool, stance of each foot at node k
    footholds: np.ndarray  # (N, 4, 3) contact points r_i used at node k, metres
    # The foothold map's regions in h (controllers.footholds.RegionSet), None: no map. The
    # footholds are already projected onto them; the footsteps variant keeps its optimised
    # touchdowns inside the region assigned to each; the other variants ignore them.
    regions: RegionSet | None = None


class MPCSolution(NamedTuple):
    """Output of one solve."""

    forces: np.ndarray  # (N, 12) f_0..f_{N-1}, newtons; zero for swing feet
    states: np.ndarray  # (N, 12) predicted x_1..x_N
    footholds: np.ndarray  # (N, 4, 3) contact points the solution uses (optimised by "footsteps")
    success: bool
    status: str  # solver's own status text
    iterations: int
    solve_time: float  # seconds, wall clock


class CentroidalBody(NamedTuple):
    """The single rigid body of the centroidal model (paper eq. 10) and where its shoulders are.

    The stack passes the robot at its nominal stance: ``RobotModel.mass``, ``inertia_init``,
    ``com_offset_init`` and ``PlannerConfig.shoulders_xy``.
    """

    mass: float  # kg
    inertia: np.ndarray  # (3, 3) about the CoM, body frame, kg m²
    com_offset: np.ndarray = (0.0, 0.0, 0.0)  # (3,) CoM in the base frame, metres
    shoulders_xy: np.ndarray = PlannerConfig.shoulders_xy  # (4, 2) shoulder projections, base frame, metres


@runtime_checkable
class MPCVariant(Protocol):
    """What the stack asks of a centroidal MPC variant (paper §IV, Table I)."""

    #: Whether the touchdowns are decisions (paper eq. 14): then ``MPCSolution.footholds[0]``
    #: holds the next optimised touchdown of each swing foot, to replace the heuristic one.
    optimises_footsteps: bool
    #: Largest distance, metres, of an optimised touchdown from its shoulder (eq. 21); inf if none.
    reach_limit: float
    horizon: int  # nodes
    # A registered (plug-in) variant's class also declares ``solve_latency``, seconds (see
    # :func:`variant_declaration`); the built-in variants' delays are StackConfig.latency's.

    @classmethod
    def from_body(cls, config: MPCConfig, body: CentroidalBody, **options) -> MPCVariant:
        """Build the variant for ``body``; ``options`` are the variant's own keyword arguments."""
        ...

    def reset(self) -> None:
        """Forget the warm start: the next solve is a cold start (an episode reset)."""
        ...

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Solve one problem; a solver failure returns ``success=False``, never raises."""
        ...


class VariantDeclaration(NamedTuple):
    """What a registered variant's class declares to the stack (class attributes of that name)."""

    optimises_footsteps: bool  # whether its touchdowns are decisions (eq. 14; then it also has reach_limit)
    solve_latency: float | None  # seconds from the state to the solution taking effect (fixed latency model)
    horizon: int | None  # nodes of its problems; None: the stack's MPCConfig.horizon


def variant_declaration(cls: type, where: str = "MPC variant") -> VariantDeclaration:
    """Return what the variant class ``cls`` declares; TypeError (naming ``where``) if it is no MPC variant.

    A variant class has the methods of :class:`MPCVariant` (``from_body``, ``reset``, ``solve``)
    and the class attributes ``optimises_footsteps`` (bool), ``solve_latency`` (seconds >= 0; the
    delay :class:`~controllers.config.StackConfig` ``latency`` gives the built-in variants; it may
    be left out when the stack's config names the variant) and optionally ``horizon`` (nodes >= 1;
    the stack then builds problems of that many nodes and passes it in ``MPCConfig.horizon``).
    """
    if not isinstance(cls, type):
        raise TypeError(f"{where} must be a class, got {type(cls).__name__} {cls!r}")
    missing = [m for m in ("from_body", "reset", "solve") if not callable(getattr(cls, m, None))]
    if missing:
        raise TypeError(f"{where}: {cls.__name__} is no MPC variant: it lacks {', '.join(missing)} (see MPCVariant)")
    optimises = getattr(cls, "optimises_footsteps", None)
    if not isinstance(optimises, bool):
        raise TypeError(
            f"{where}: {cls.__name__}.optimises_footsteps must be a class attribute True or False, got {optimises!r}"
        )
    latency = getattr(cls, "solve_latency", None)
    if latency is not None and (
        isinstance(latency, bool) or not isinstance(latency, (int, float)) or not 0.0 <= latency < math.inf
    ):
        raise TypeError(f"{where}: {cls.__name__}.solve_latency must be seconds >= 0, got {latency!r}")
    horizon = getattr(cls, "horizon", None)
    if isinstance(horizon, property):  # set per instance from the config: not a declaration
        horizon = None
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1):
        raise TypeError(f"{where}: {cls.__name__}.horizon must be a number of nodes >= 1, got {horizon!r}")
    return VariantDeclaration(optimises, None if latency is None else float(latency), horizon)


def reference_states(
    v_ref: np.ndarray, n_nodes: int, dt: float, com_offset: np.ndarray, com_height: float
) -> np.ndarray:
    """Return x_ref (n_nodes, 12) for nodes 1..N in h: the base moved by v_ref = (vx, vy, wz).

    Position = the base displacement along the reference arc plus the CoM offset (body frame,
    xy) turned by the reference yaw, at ``com_height``; roll = pitch = 0, yaw = wz t; velocity =
    v_ref turned by that yaw (authors' code).
    """
    v_ref = np.asarray(v_ref, dtype=float)
    disp, yaw = base_displacement(v_ref, dt * np.arange(1, n_nodes + 1))
    off = np.asarray(com_offset, dtype=float)
    x_ref = np.zeros((n_nodes, STATE_DIM))
    x_ref[:, 0:2] = transform_xy(disp, yaw, off[:2])
    x_ref[:, 2] = com_height
    x_ref[:, 5] = yaw
    x_ref[:, 6:8] = rotate_xy(yaw, v_ref[:2])
    x_ref[:, 11] = v_ref[2]
    return x_ref


def check_body(mass: float, inertia_body: np.ndarray) -> np.ndarray:
    """Validate the centroidal body (kg; (3, 3) kg m² about the CoM) and return a read-only inertia copy."""
    if not np.isfinite(mass) or mass <= 0.0:
        raise ValueError(f"mass must be a positive number of kg, got {mass!r}")
    inertia = np.array(inertia_body, dtype=float)
    if inertia.shape != (3, 3):
        raise ValueError(f"inertia_body must have shape (3, 3), got {inertia.shape}")
    if not np.allclose(inertia, inertia.T, atol=1e-9) or np.any(np.linalg.eigvalsh(inertia) <= 0.0):
        raise ValueError(f"inertia_body must be symmetric positive definite, got {inertia.tolist()}")
    inertia.setflags(write=False)
    return inertia


def failed_solution(problem: MPCProblem, horizon: int, status: str, iterations: int, solve_time: float) -> MPCSolution:
    """Return the solution of a failed solve: NaN forces and states, the problem's footholds."""
    return MPCSolution(
        forces=np.full((horizon, FORCE_DIM), np.nan),
        states=np.full((horizon, STATE_DIM), np.nan),
        footholds=np.asarray(problem.footholds, dtype=float).copy(),
        success=False,
        status=status,
        iterations=iterations,
        solve_time=solve_time,
    )


def check_problem_shapes(problem: MPCProblem, horizon: int) -> None:
    """Raise ValueError naming the field, expected and received shape of a malformed problem."""
    expected = {
        "x0": (STATE_DIM,),
        "x_ref": (horizon, STATE_DIM),
        "contacts": (horizon, N_LEGS),
        "footholds": (horizon, N_LEGS, 3),
    }
    for name, shape in expected.items():
        value = np.asarray(getattr(problem, name))
        if value.shape != shape:
            raise ValueError(f"MPCProblem.{name}: expected shape {shape}, got {value.shape}")


def problem_is_finite(problem: MPCProblem) -> bool:
    """Return whether the state, reference and footholds are all finite."""
    return all(
        np.isfinite(np.asarray(getattr(problem, name), dtype=float)).all() for name in ("x0", "x_ref", "footholds")
    )


def centroidal_step(
    x: np.ndarray,
    forces: np.ndarray,
    contacts: np.ndarray,
    footholds: np.ndarray,
    lever_origin: np.ndarray,
    mass: float,
    inertia_body: np.ndarray,
    yaw: float,
    dt: float,
) -> np.ndarray:
    """Return x_{k+1} of paper eq. 16 (semi-implicit Euler of eq. 10, ω×Iω neglected).

    ``lever_origin`` (3,) is the point the lever arms start from: the reference CoM p*
    (linear variant, eq. 12) or the predicted CoM p = x[0:3] (eq. 13, 14). The world
    inertia is the body inertia turned by ``yaw`` (the reference yaw of the node).
    """
    f = forces.reshape(N_LEGS, 3) * contacts[:, None]
    total_force = f.sum(axis=0)
    torque = np.cross(footholds - lever_origin, f).sum(axis=0)
    rot = rot_z(yaw)
    inertia_world = rot @ inertia_body @ rot.T
    lin_acc = total_force / mass - np.array([0.0, 0.0, GRAVITY])
    ang_acc = np.linalg.solve(inertia_world, torque)
    x_next = np.empty(STATE_DIM)
    x_next[X_LINVEL] = x[X_LINVEL] + dt * lin_acc
    x_next[X_ANGVEL] = x[X_ANGVEL] + dt * ang_acc
    x_next[X_POS] = x[X_POS] + dt * x_next[X_LINVEL]
    x_next[X_RPY] = x[X_RPY] + dt * x_next[X_ANGVEL]
    return x_next
