"""Centroidal action models of the DDP variants (paper eq. 13, 14, 16-22) and the DDP that solves them.

Two kinds of nodes, as in the paper's factor graph (Fig. 6b):

- **running node** (20 ms): state x (12,) = [CoM position, roll pitch yaw, CoM linear
  velocity, angular velocity] (``base.STATE_DIM``), optionally augmented with the 8 foot xy
  coordinates (FL FR HL HR, 20 in all) for the footsteps variant; control = the 12 contact
  forces. Dynamics: eq. 16 exactly as :func:`controllers.mpc.base.centroidal_step` with the
  lever arms r_i - p starting from the *predicted* CoM p = x[0:3] (eq. 13); r_i comes from the
  problem (nonlinear variant) or from the state (footsteps variant, eq. 14, z from the problem).
- **step node** (no duration, footsteps variant only, eq. 17): r <- r + Δr for the feet that
  touch down at the next running node; control = Δr (2 per landing foot).

Costs (no 1/2 factor, like the linear variant: ℓ = Σ w e²):

- state tracking Σ w (x - x_ref)² (eq. 18) on the state a node starts from (node 0 starts from
  the measured x0, so its tracking term is a constant and is left out) and on the terminal
  state;
- force regularisation ``force_weight`` ||f - f_ref||² per component with f_ref = (0, 0,
  m g / n_contacts) for stance feet and 0 for swing feet (eq. 19);
- friction pyramid |fx|, |fy| <= mu fz and fz in [fz_min, fz_max] as squared hinge barriers
  ``friction_weight`` Σ (·)⁺² on stance feet (eq. 20);
- footsteps variant only, for the stance feet of the node: kinematic barrier
  ``kinematic_weight`` ((||sh_i - r_i||² - d_lim²)⁺)² (eq. 21) and shoulder regularisation
  ``shoulder_weight`` ||sh_i - r_i||² (eq. 22), with sh_i = p_xy + R(yaw) o_i the predicted
  shoulder projection (o_i: shoulder offset from the CoM in the base frame); on the step node an
  optional ``step_weight`` ||Δr||² and ``heuristic_weight`` ||r + Δr - r*||² (paper [18]; 0 in
  the paper, used here for cross-checks).

Every cost depends on either the state or the control, never both, so Lxu = 0 on running
nodes. The derivatives are analytic; the Hessians are exact except that, with
``gauss_newton=True`` (what the solvers use), the curvature term of the shoulder position
in yaw (which can make the Hessian indefinite) is dropped so that every Hessian is positive
semi-definite. Dynamics Hessians are never used (DDP in its Gauss-Newton form, as crocoddyl's
``SolverDDP``).

Two solvers run these models and reach the same optimum (tested to 1e-6 N):

- :class:`BatchedDDP`, crocoddyl's ``SolverDDP`` algorithm written for these models in numpy:
  the derivatives of all nodes come from one batched call, only the Riccati sweep and the
  rollout loop over the nodes. The default. Measured on the receding-horizon trot of
  ``scripts/bench_mpc_variants.py`` (this 2-core VM, whose timings drift by ±30 % between
  runs): median 1.7-2.8 ms (nonlinear) and 3.3-5 ms (footsteps) per solve at ≈2.1 iterations.
- crocoddyl's ``SolverDDP`` on subclasses of ``crocoddyl.ActionModelAbstract``
  (:func:`make_running_action_model`, :func:`make_step_action_model`) wrapping the same
  functions: same iterates and iteration counts, median 10-15 ms (nonlinear) and 20-27 ms
  (footsteps), the per-node Python callbacks dominating — a trivial 12-state Python model
  already costs ≈1.9 ms per DDP iteration at 24 nodes. Crocoddyl 3.2 has no built-in C++ model
  of eq. 16 (its multibody models integrate a pinocchio free flyer, not rpy with ω, and its
  actuation models cannot place forces at world contact points), so no faster crocoddyl path
  was found.

Warm start (SPEC §7): controls shifted by one node and the previous predicted states shifted
likewise as an *infeasible* initial guess (``is_feasible=False`` in crocoddyl): measured,
starting instead from the rollout of the shifted controls lets the first solves after a start
hit the 10-iteration limit (the rollout of poor forces tumbles and linearises badly), while the
state warm start converges in 2-3 iterations from the second solve on.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from controllers.config import GRAVITY, N_LEGS, MPCConfig
from controllers.geometry import friction_pyramid, rot_z, rotate_xy, skew
from controllers.mpc.base import (
    FORCE_DIM,
    STATE_DIM,
    X_ANGVEL,
    X_LINVEL,
    X_POS,
    X_RPY,
    MPCProblem,
)

logger = logging.getLogger(__name__)

FEET_XY_DIM = 2 * N_LEGS  # foot xy coordinates appended to the state of the footsteps variant
AUG_STATE_DIM = STATE_DIM + FEET_XY_DIM
X_FEET = slice(STATE_DIM, AUG_STATE_DIM)
YAW = X_RPY.start + 2
BACKENDS = ("numpy", "crocoddyl")


@dataclass(frozen=True)
class NonlinearMPCConfig:
    """Solver and barrier numbers of the DDP variants that ``MPCConfig`` does not hold."""

    # Weight of the squared friction/force barriers of eq. 20, per N². Not in the paper (the
    # authors' value is unknown here). Measured on trot problems that drive fz to fz_min
    # (accelerating from -0.3 to 0.8 m/s, sideways at 0.5 m/s): the largest bound violation is
    # 0.7 mN at 10, 0.1 mN at 1e2 and below 0.05 mN from 1e3 on, with the same iteration
    # counts from 10 to 1e5 (the force regularisation of 5e-5 is so weak that the barriers win
    # easily). 1e3 keeps a margin for harder states.
    friction_weight: float = 1e3
    max_iter: int = 10  # DDP iterations at most (paper §IV-B, SPEC §7)
    # Stop after a step whose predicted decrease (full step) was below this, cost units.
    stop_tol: float = 1e-6
    accept_ratio: float = 0.1  # Armijo: accept a step if actual >= ratio x predicted decrease (crocoddyl's)
    line_search_steps: int = 10  # step lengths 1, 1/2, ..., 2^-(n-1)
    reg_min: float = 1e-9  # Levenberg-Marquardt regularisation of Quu, bounds and factor
    reg_max: float = 1e9
    reg_factor: float = 10.0


@dataclass(frozen=True)
class FootstepsMPCConfig(NonlinearMPCConfig):
    """Numbers of the footsteps variant (paper eq. 14, 17, 21, 22)."""

    d_lim: float = 0.235  # metres, shoulder-to-foot limit of eq. 21 (80 % of the leg reach; SPEC §4)
    kinematic_weight: float = 1.5  # eq. 21 (SPEC §4, authors' code)
    # Eq. 22. The authors' code set the footstep regularisation weights to 0 (SPEC §4). Without
    # this term nothing but the dynamics places a foot inside d_lim: the footholds are barely
    # determined (two landing feet can trade lever arms for the same torques) and, since DDP's
    # Gauss-Newton model omits the r x f curvature of eq. 14, its steps along those cheap
    # directions overshoot. Measured on rolling trot problems (tests/test_mpc_footsteps.py):
    # 0 and 0.05 let cold solves stall at the 10-iteration limit with the footholds 5-20 cm
    # off; from 0.2 up every solve converges (2-4 iterations) and the touchdowns still move
    # ≈2 cm from the heuristic on average (0.2: 1.9 cm, 0.5: 1.9 cm, 2: 2.2 cm). 0.5 keeps a
    # margin over the measured threshold.
    shoulder_weight: float = 0.5
    step_weight: float = 0.0  # ||Δr||² on the step node (authors' code: 0)
    heuristic_weight: float = 0.0  # ||r - r*||² toward the heuristic (paper [18]; 0 = heuristic-free)


def friction_rows(mu: float) -> np.ndarray:
    """Return M (6, 3): M f + c <= 0 is the pyramid and force bounds of eq. 20 (c: friction_offset)."""
    return np.vstack([friction_pyramid(mu), [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])


def friction_offset(fz_min: float, fz_max: float) -> np.ndarray:
    """Return c (6,) of eq. 20: fz_min - fz <= 0 and fz - fz_max <= 0 on the last two rows."""
    return np.array([0.0, 0.0, 0.0, 0.0, fz_min, -fz_max])


@dataclass(frozen=True)
class FeetCosts:
    """Kinematic barrier and shoulder regularisation of the footsteps variant (eq. 21, 22)."""

    shoulders_com_xy: np.ndarray  # (4, 2) shoulder offsets from the CoM in the base frame, metres
    d_lim: float  # metres
    kinematic_weight: float
    shoulder_weight: float


@dataclass
class RunningNodes:
    """Parameters of a batch of n running nodes (or, with ``terminal``, of terminal states).

    ``footholds`` (n, 4, 3) are the contact points (metres, problem frame); with ``feet`` set,
    their xy are replaced by the foot coordinates of the state. ``inertia_inv`` (n, 3, 3) is the
    inverse world inertia of each node, ``x_ref``/``state_weights`` (n, 12) the tracking term of
    the state each node starts from (weights 0 where there is none), ``force_ref`` (n, 12).
    """

    dt: float  # seconds
    mass: float  # kg
    contacts: np.ndarray  # (n, 4) float, 1 = stance
    footholds: np.ndarray  # (n, 4, 3)
    inertia_inv: np.ndarray  # (n, 3, 3)
    x_ref: np.ndarray  # (n, 12)
    state_weights: np.ndarray  # (n, 12)
    force_ref: np.ndarray  # (n, 12) newtons
    force_weight: float
    friction_weight: float
    friction_m: np.ndarray  # (6, 3)
    friction_c: np.ndarray  # (6,)
    feet: FeetCosts | None = None
    # (n, 3) fixed lever-arm origins: the reference CoM p* of eq. 12 (the linear variant's model,
    # for cross-checks); None = the predicted CoM x[0:3] (eq. 13, 14).
    lever_origin: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of nodes in the batch."""
        return self.contacts.shape[0]

    @property
    def nx(self) -> int:
        """State dimension: 12, or 20 with the foot coordinates."""
        return STATE_DIM if self.feet is None else AUG_STATE_DIM

    def select(self, idx: slice | np.ndarray) -> RunningNodes:
        """Return the sub-batch of nodes ``idx``."""
        return RunningNodes(
            dt=self.dt,
            mass=self.mass,
            contacts=self.contacts[idx],
            footholds=self.footholds[idx],
            inertia_inv=self.inertia_inv[idx],
            x_ref=self.x_ref[idx],
            state_weights=self.state_weights[idx],
            force_ref=self.force_ref[idx],
            force_weight=self.force_weight,
            friction_weight=self.friction_weight,
            friction_m=self.friction_m,
            friction_c=self.friction_c,
            feet=self.feet,
            lever_origin=None if self.lever_origin is None else self.lever_origin[idx],
        )


class Derivatives(NamedTuple):
    """First and second derivatives of a batch of nodes (crocoddyl's names and layouts)."""

    fx: np.ndarray  # (n, nx, nx) ∂x_next/∂x
    fu: np.ndarray  # (n, nx, nu) ∂x_next/∂u
    lx: np.ndarray  # (n, nx)
    lu: np.ndarray  # (n, nu)
    lxx: np.ndarray  # (n, nx, nx)
    luu: np.ndarray  # (n, nu, nu)
    lxu: np.ndarray  # (n, nx, nu)


def _contact_points(nodes: RunningNodes, x: np.ndarray) -> np.ndarray:
    """Return the contact points (n, 4, 3): the problem's, or the state's foot xy (footsteps)."""
    if nodes.feet is None:
        return nodes.footholds
    points = nodes.footholds.copy()
    points[:, :, 0:2] = x[:, X_FEET].reshape(-1, N_LEGS, 2)
    return points


def _lever_arms(nodes: RunningNodes, x: np.ndarray) -> np.ndarray:
    """Return r_i - p (n, 4, 3), p the predicted CoM or the fixed ``lever_origin``."""
    origin = x[:, X_POS] if nodes.lever_origin is None else nodes.lever_origin
    return _contact_points(nodes, x) - origin[:, None, :]


def running_dynamics(nodes: RunningNodes, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return x_next (n, nx) of eq. 16 with lever arms r_i - x[0:3] for states x (n, nx), forces u (n, 12)."""
    f = u.reshape(-1, N_LEGS, 3) * nodes.contacts[:, :, None]
    lever = _lever_arms(nodes, x)
    torque = np.cross(lever, f).sum(axis=1)
    ang_acc = np.einsum("nij,nj->ni", nodes.inertia_inv, torque)
    lin_acc = f.sum(axis=1) / nodes.mass
    lin_acc[:, 2] -= GRAVITY
    x_next = x.copy()
    x_next[:, X_LINVEL] += nodes.dt * lin_acc
    x_next[:, X_ANGVEL] += nodes.dt * ang_acc
    x_next[:, X_POS] += nodes.dt * x_next[:, X_LINVEL]
    x_next[:, X_RPY] += nodes.dt * x_next[:, X_ANGVEL]
    return x_next


# Per foot, the state entries the kinematic terms depend on: p_x, p_y, yaw, r_x, r_y; and the
# selection matrix P (4 x 5, 20) mapping the augmented state to these local entries, foot-major.
_FOOT_LOCAL = np.array([[0, 1, YAW, STATE_DIM + 2 * i, STATE_DIM + 2 * i + 1] for i in range(N_LEGS)])
_FOOT_SELECT = np.zeros((5 * N_LEGS, AUG_STATE_DIM))
_FOOT_SELECT[np.arange(5 * N_LEGS), _FOOT_LOCAL.ravel()] = 1.0
_FOOT_SELECT_T = _FOOT_SELECT.T.copy()


def _feet_terms(feet: FeetCosts, contacts: np.ndarray, x: np.ndarray):
    """Return (e (n,4,2), q (n,4,2), t (n,4,2), g (n,4), active (n,4)) of eq. 21-22.

    e = sh - r with sh = p_xy + q, q = R(yaw) o, t = ∂q/∂yaw; g = ||e||² - d_lim²; ``active``
    marks stance feet beyond the limit.
    """
    yaw = x[:, YAW, None]  # (n, 1): broadcasts over the feet
    o = feet.shoulders_com_xy
    o_perp = np.stack([-o[:, 1], o[:, 0]], axis=-1)  # o turned by +90°
    q = rotate_xy(yaw, o)
    t = rotate_xy(yaw, o_perp)
    e = x[:, None, 0:2] + q - x[:, X_FEET].reshape(-1, N_LEGS, 2)
    g = (e * e).sum(axis=-1) - feet.d_lim**2
    active = (g > 0.0) & (contacts > 0.0)
    return e, q, t, g, active


def state_cost(nodes: RunningNodes, x: np.ndarray) -> np.ndarray:
    """Return the state part of the cost (n,): tracking (eq. 18) and, with feet, eq. 21-22."""
    err = x[:, :STATE_DIM] - nodes.x_ref
    cost = (nodes.state_weights * err * err).sum(axis=1)
    feet = nodes.feet
    if feet is not None:
        _, _, _, g, active = _feet_terms(feet, nodes.contacts, x)
        g_act = g * active
        cost += feet.kinematic_weight * (g_act * g_act).sum(axis=1)
        cost += feet.shoulder_weight * (nodes.contacts * (g + feet.d_lim**2)).sum(axis=1)
    return cost


def control_cost(nodes: RunningNodes, u: np.ndarray) -> np.ndarray:
    """Return the force part of the cost (n,): regularisation (eq. 19) and barriers (eq. 20)."""
    d = u - nodes.force_ref
    cost = nodes.force_weight * (d * d).sum(axis=1)
    resid = u.reshape(-1, N_LEGS, 3) @ nodes.friction_m.T + nodes.friction_c
    viol = np.maximum(resid, 0.0) * nodes.contacts[:, :, None]
    return cost + nodes.friction_weight * (viol * viol).sum(axis=(1, 2))


def running_cost(nodes: RunningNodes, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Return the cost (n,) of running nodes at states x (n, nx) and forces u (n, 12)."""
    return state_cost(nodes, x) + control_cost(nodes, u)


def state_cost_derivatives(
    nodes: RunningNodes, x: np.ndarray, gauss_newton: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Return (Lx (n, nx), Lxx (n, nx, nx)) of :func:`state_cost`."""
    n, nx = x.shape
    lx = np.zeros((n, nx))
    lxx = np.zeros((n, nx, nx))
    w2 = 2.0 * nodes.state_weights
    lx[:, :STATE_DIM] = w2 * (x[:, :STATE_DIM] - nodes.x_ref)
    diag = np.arange(STATE_DIM)
    lxx[:, diag, diag] = w2
    feet = nodes.feet
    if feet is None:
        return lx, lxx
    e, q, t, g, active = _feet_terms(feet, nodes.contacts, x)
    # Per foot, over its local entries (p_x, p_y, yaw, r_x, r_y): J = ∂e/∂(local) = [I, t, -I]
    # and ∇||e||² = 2 Jᵀe = 2 ĝ with ĝ = [e, e·t, -e].
    g_hat = np.empty((n, N_LEGS, 5))
    g_hat[..., 0:2] = e
    g_hat[..., 2] = (e * t).sum(axis=-1)
    g_hat[..., 3:5] = -e
    jac = np.zeros((n, N_LEGS, 2, 5))
    jac[..., 0, 0] = jac[..., 1, 1] = 1.0
    jac[..., 2] = t
    jac[..., 0, 3] = jac[..., 1, 4] = -1.0
    # cost = wk (g⁺)² + ws stance ||e||²  ->  ∇ = a ∇||e||², a = 2 wk g⁺ + ws stance;
    # ∇² = 2 wk active ∇||e||² ∇||e||²ᵀ + a ∇²||e||², ∇²||e||² = 2 JᵀJ - 2 (e·q) E_yaw,yaw.
    a = 2.0 * feet.kinematic_weight * g * active + feet.shoulder_weight * nodes.contacts
    b = 8.0 * feet.kinematic_weight * active
    grad = 2.0 * a[..., None] * g_hat
    hess = b[..., None, None] * (g_hat[..., :, None] * g_hat[..., None, :])
    hess += 2.0 * a[..., None, None] * (jac.transpose(0, 1, 3, 2) @ jac)
    if not gauss_newton:
        hess[..., 2, 2] -= 2.0 * a * (e * q).sum(axis=-1)
    # Scatter the local terms: Lx += Pᵀ grad, Lxx += Pᵀ blockdiag(hess) P.
    lx += grad.reshape(n, 5 * N_LEGS) @ _FOOT_SELECT
    block = np.zeros((n, 5 * N_LEGS, 5 * N_LEGS))
    for i in range(N_LEGS):
        block[:, 5 * i : 5 * i + 5, 5 * i : 5 * i + 5] = hess[:, i]
    lxx += _FOOT_SELECT_T @ block @ _FOOT_SELECT
    return lx, lxx


def control_cost_derivatives(nodes: RunningNodes, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (Lu (n, 12), Luu (n, 12, 12)) of :func:`control_cost`."""
    n = u.shape[0]
    fm = nodes.friction_m
    resid = u.reshape(n, N_LEGS, 3) @ fm.T + nodes.friction_c
    active = (resid > 0.0) * nodes.contacts[:, :, None]  # (n, 4, 6)
    w2 = 2.0 * nodes.friction_weight
    lu = 2.0 * nodes.force_weight * (u - nodes.force_ref)
    lu += (w2 * (resid * active) @ fm).reshape(n, FORCE_DIM)
    block = (w2 * fm.T * active[:, :, None, :]) @ fm  # (n, 4, 3, 3) = 2 w Mᵀ diag(active) M
    luu = np.zeros((n, FORCE_DIM, FORCE_DIM))
    for i in range(N_LEGS):
        luu[:, 3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = block[:, i]
    diag = np.arange(FORCE_DIM)
    luu[:, diag, diag] += 2.0 * nodes.force_weight
    return lu, luu


def running_derivatives(nodes: RunningNodes, x: np.ndarray, u: np.ndarray, gauss_newton: bool = True) -> Derivatives:
    """Return the analytic derivatives of running nodes at x (n, nx), u (n, 12)."""
    n, nx = x.shape
    dt = nodes.dt
    stance = nodes.contacts
    f = u.reshape(n, N_LEGS, 3) * stance[:, :, None]
    lever = _lever_arms(nodes, x)
    iinv = nodes.inertia_inv

    fx = np.zeros((n, nx, nx))
    diag = np.arange(nx)
    fx[:, diag, diag] = 1.0
    for pos, vel in ((X_POS, X_LINVEL), (X_RPY, X_ANGVEL)):
        fx[:, np.arange(pos.start, pos.stop), np.arange(vel.start, vel.stop)] = dt
    # torque = Σ (r_i - p) × f_i: ∂/∂p = [F]x, ∂/∂r_i = -[f_i]x.
    if nodes.lever_origin is None:
        d_ang_dp = iinv @ skew(f.sum(axis=1))
        fx[:, X_ANGVEL, X_POS] = dt * d_ang_dp
        fx[:, X_RPY, X_POS] = dt * dt * d_ang_dp
    if nodes.feet is not None:
        d_ang_dr = -(iinv[:, None] @ skew(f)[..., 0:2])  # (n, 4, 3, 2)
        d_ang_dr = d_ang_dr.transpose(0, 2, 1, 3).reshape(n, 3, FEET_XY_DIM)
        fx[:, X_ANGVEL, X_FEET] = dt * d_ang_dr
        fx[:, X_RPY, X_FEET] = dt * dt * d_ang_dr

    fu = np.zeros((n, nx, N_LEGS, 3))
    lin = (dt / nodes.mass) * stance  # (n, 4)
    for j in range(3):
        fu[:, X_LINVEL.start + j, :, j] = lin
        fu[:, X_POS.start + j, :, j] = dt * lin
    ang = (iinv[:, None] @ skew(lever)) * (dt * stance)[:, :, None, None]  # (n, 4, 3, 3)
    ang = ang.transpose(0, 2, 1, 3)  # (n, 3, 4, 3)
    fu[:, X_ANGVEL] = ang
    fu[:, X_RPY] = dt * ang
    fu = fu.reshape(n, nx, FORCE_DIM)

    lx, lxx = state_cost_derivatives(nodes, x, gauss_newton)
    lu, luu = control_cost_derivatives(nodes, u)
    return Derivatives(fx, fu, lx, lu, lxx, luu, np.zeros((n, nx, FORCE_DIM)))


@dataclass
class StepNode:
    """A step node of eq. 17 (footsteps variant): r_i <- r_i + Δr_i for the feet ``legs``.

    ``targets`` (len(legs), 2) are the heuristic touchdown points r* (only used by
    ``heuristic_weight``).
    """

    legs: tuple[int, ...]
    targets: np.ndarray
    step_weight: float
    heuristic_weight: float

    @property
    def nu(self) -> int:
        """Control dimension: 2 per landing foot."""
        return 2 * len(self.legs)

    @property
    def state_index(self) -> np.ndarray:
        """Indices (nu,) of the landing feet's coordinates in the augmented state."""
        return np.array([STATE_DIM + 2 * i + k for i in self.legs for k in range(2)])


def step_dynamics(node: StepNode, x: np.ndarray, du: np.ndarray) -> np.ndarray:
    """Return x_next (nx,) of eq. 17."""
    x_next = x.copy()
    x_next[node.state_index] += du
    return x_next


def step_cost(node: StepNode, x: np.ndarray, du: np.ndarray) -> float:
    """Return the regularisation cost of a step node."""
    moved = x[node.state_index] + du - node.targets.ravel()
    return float(node.step_weight * du @ du + node.heuristic_weight * moved @ moved)


def step_derivatives(node: StepNode, x: np.ndarray, du: np.ndarray) -> Derivatives:
    """Return the derivatives (batch of one) of a step node."""
    nx, nu = x.size, node.nu
    idx = node.state_index
    moved = x[idx] + du - node.targets.ravel()
    fx = np.eye(nx)[None]
    fu = np.zeros((1, nx, nu))
    fu[0, idx, np.arange(nu)] = 1.0
    lx = np.zeros((1, nx))
    lx[0, idx] = 2.0 * node.heuristic_weight * moved
    lu = (2.0 * node.step_weight * du + 2.0 * node.heuristic_weight * moved)[None]
    lxx = np.zeros((1, nx, nx))
    lxx[0, idx, idx] = 2.0 * node.heuristic_weight
    luu = (2.0 * (node.step_weight + node.heuristic_weight) * np.eye(nu))[None]
    lxu = np.zeros((1, nx, nu))
    lxu[0, idx, np.arange(nu)] = 2.0 * node.heuristic_weight
    return Derivatives(fx, fu, lx, lu, lxx, luu, lxu)


# --------------------------------------------------------------------------- the OCP


@dataclass
class CentroidalOCP:
    """One horizon: x0, N running nodes, step nodes inserted before some of them, a terminal state.

    ``steps[j]`` is inserted right before running node ``step_before[j]`` (1 <= it < N).
    """

    x0: np.ndarray  # (nx,)
    running: RunningNodes  # n = N
    terminal: RunningNodes  # n = 1, tracking of x_N (+ feet costs)
    steps: list[StepNode]
    step_before: list[int]

    @property
    def nx(self) -> int:
        """State dimension."""
        return self.running.nx

    def stages(self) -> list[tuple[str, int]]:
        """Return the stage sequence [("step", j) | ("run", k)] in time order."""
        out: list[tuple[str, int]] = []
        j = 0
        for k in range(self.running.n):
            while j < len(self.steps) and self.step_before[j] == k:
                out.append(("step", j))
                j += 1
            out.append(("run", k))
        return out

    def rollout(self, u_run: np.ndarray, u_step: list[np.ndarray]) -> np.ndarray:
        """Return the states (S + 1, nx) entering each stage (and the final state) for these controls."""
        xs = [self.x0]
        x = self.x0
        for kind, i in self.stages():
            if kind == "run":
                x = running_dynamics(self.running.select(slice(i, i + 1)), x[None], u_run[i : i + 1])[0]
            else:
                x = step_dynamics(self.steps[i], x, u_step[i])
            xs.append(x)
        return np.array(xs)


def build_ocp(
    problem: MPCProblem,
    config: MPCConfig,
    solver_config: NonlinearMPCConfig,
    mass: float,
    inertia_body_inv: np.ndarray,
    feet: FeetCosts | None = None,
    targets_xy: np.ndarray | None = None,
    frozen_com: bool = False,
) -> CentroidalOCP:
    """Build the OCP of a validated ``problem``.

    Node k starts from x0 (k = 0) or the state predicted for x_ref[k - 1]; its world inertia is
    turned by the yaw of that node's reference state (x0's for node 0), as in the linear variant.
    With ``feet`` (footsteps variant) the state holds the foot xy, x0's taken from
    ``problem.footholds[0]``, and a step node is inserted at every touchdown after node 0;
    ``targets_xy`` (N, 4, 2) are the step nodes' heuristic targets (default: the problem's).
    ``frozen_com`` starts the lever arms from the reference CoM of each node (eq. 12, the
    linear variant's model) instead of the predicted one.
    """
    n = config.horizon
    x0 = np.asarray(problem.x0, dtype=float)
    x_ref = np.asarray(problem.x_ref, dtype=float)
    contacts = np.asarray(problem.contacts, dtype=bool)
    footholds = np.asarray(problem.footholds, dtype=float)
    stance = contacts.astype(float)

    yaws = np.concatenate([[x0[YAW]], x_ref[:-1, YAW]])
    rot = rot_z(yaws)
    iinv = rot @ inertia_body_inv @ rot.transpose(0, 2, 1)
    node_ref = np.vstack([x0[None], x_ref[:-1]])
    weights = np.tile(np.asarray(config.state_weights, dtype=float), (n, 1))
    weights[0] = 0.0  # x_0 is fixed: its tracking term is a constant
    n_contacts = contacts.sum(axis=1)
    fz_ref = np.where(n_contacts > 0, mass * GRAVITY / np.maximum(n_contacts, 1), 0.0)
    force_ref = np.zeros((n, N_LEGS, 3))
    force_ref[:, :, 2] = fz_ref[:, None] * stance
    common = {
        "dt": config.dt,
        "mass": mass,
        "force_weight": config.force_weight,
        "friction_weight": solver_config.friction_weight,
        "friction_m": friction_rows(config.mu),
        "friction_c": friction_offset(config.fz_min, config.fz_max),
        "feet": feet,
    }
    running = RunningNodes(
        contacts=stance,
        footholds=footholds,
        inertia_inv=iinv,
        x_ref=node_ref,
        state_weights=weights,
        force_ref=force_ref.reshape(n, FORCE_DIM),
        lever_origin=node_ref[:, X_POS].copy() if frozen_com else None,
        **common,
    )
    terminal = RunningNodes(
        contacts=stance[-1:],
        footholds=footholds[-1:],
        inertia_inv=iinv[-1:],
        x_ref=x_ref[-1:],
        state_weights=np.asarray(config.state_weights, dtype=float)[None],
        force_ref=np.zeros((1, FORCE_DIM)),
        **common,
    )
    steps: list[StepNode] = []
    step_before: list[int] = []
    if feet is None:
        return CentroidalOCP(x0, running, terminal, steps, step_before)
    if not isinstance(solver_config, FootstepsMPCConfig):
        raise TypeError(f"the footsteps OCP needs a FootstepsMPCConfig, got {type(solver_config).__name__}")
    targets = footholds[:, :, 0:2] if targets_xy is None else targets_xy
    landing = contacts[1:] & ~contacts[:-1]
    for k in range(1, n):
        legs = tuple(int(i) for i in np.flatnonzero(landing[k - 1]))
        if legs:
            steps.append(
                StepNode(
                    legs=legs,
                    targets=targets[k, list(legs)].copy(),
                    step_weight=solver_config.step_weight,
                    heuristic_weight=solver_config.heuristic_weight,
                )
            )
            step_before.append(k)
    x0_aug = np.concatenate([x0, footholds[0, :, 0:2].ravel()])
    return CentroidalOCP(x0_aug, running, terminal, steps, step_before)


# --------------------------------------------------------------------------- numpy DDP


class DDPResult(NamedTuple):
    """Outcome of :meth:`BatchedDDP.solve`."""

    xs: np.ndarray  # (S + 1, nx) states entering each stage, then the final state
    u_run: np.ndarray  # (N, 12) forces of the running nodes
    u_step: list[np.ndarray]  # Δr of the step nodes
    cost: float
    converged: bool
    status: str
    iterations: int


class BatchedDDP:
    """DDP (Gauss-Newton, feasible rollouts, Armijo line search) specialised for :class:`CentroidalOCP`.

    The algorithm is crocoddyl's ``SolverDDP``: backward Riccati sweep on the quadratic model
    of the cost with linearised dynamics, Levenberg-Marquardt regularisation of Quu, and a
    nonlinear rollout with step lengths 1, 1/2, ... accepted on an Armijo test. What differs is
    only the bookkeeping: the derivatives of all running nodes come from one batched call, and
    each stage of the sweep is four array operations on an augmented matrix
    [[Quu, Qux, Qu], [Qxu, Qxx, Qx], [Quᵀ, Qxᵀ, ·]].
    """

    def __init__(self, config: NonlinearMPCConfig) -> None:
        self.config = config

    # The single-node rollout of a running node: the arithmetic of ``running_dynamics`` on
    # Python floats (≈5x faster than numpy for one 12-vector; tested equal).
    @staticmethod
    def _prepare_rollout(ocp: CentroidalOCP) -> list[tuple]:
        """Return per running node: (dt, dt/m, dt I⁻¹ (9 floats), stance legs [(3 i, contact data)])."""
        nodes = ocp.running
        stance = (nodes.contacts > 0.0).tolist()
        points = nodes.footholds.tolist()
        iinv = (nodes.dt * nodes.inertia_inv).reshape(nodes.n, 9).tolist()
        dt, dt_m = nodes.dt, nodes.dt / nodes.mass
        feet = nodes.feet is not None
        origin = None if nodes.lever_origin is None else nodes.lever_origin.tolist()
        out = []
        for k in range(nodes.n):
            if origin is not None:  # fixed lever arms r_i - p*
                legs = tuple(
                    (3 * i, *(r - o for r, o in zip(points[k][i], origin[k], strict=True)))
                    for i in range(N_LEGS)
                    if stance[k][i]
                )
            elif feet:
                legs = tuple((3 * i, STATE_DIM + 2 * i, points[k][i][2]) for i in range(N_LEGS) if stance[k][i])
            else:
                legs = tuple((3 * i, *points[k][i]) for i in range(N_LEGS) if stance[k][i])
            out.append((dt, dt_m, iinv[k], legs))
        return out

    def _total_cost(self, ocp: CentroidalOCP, xs: np.ndarray, u_run, u_step, run_idx, step_idx) -> float:
        cost = float(running_cost(ocp.running, xs[run_idx], u_run).sum())
        cost += float(state_cost(ocp.terminal, xs[-1:])[0])
        for j, node in enumerate(ocp.steps):
            cost += step_cost(node, xs[step_idx[j]], u_step[j])
        return cost

    def solve(
        self,
        ocp: CentroidalOCP,
        u_run: np.ndarray,
        u_step: list[np.ndarray],
        xs_init: np.ndarray | None = None,
    ) -> DDPResult:
        """Run at most ``max_iter`` iterations from the controls (u_run, u_step); never raises on divergence.

        ``xs_init`` (S + 1, nx), the states entering each stage, may be infeasible (crocoddyl's
        ``is_feasible=False``): the first backward sweep then accounts for the gaps
        f(x_k, u_k) - x_{k+1} and the first rollout closes them. Without it the controls are
        rolled out first (a feasible start).

        Stopping (as crocoddyl's ``SolverDDP``): after a step taken from a feasible trajectory
        whose predicted decrease was below ``stop_tol``; so each iteration is one derivative
        evaluation, one backward sweep and one (or more, when backtracking) rollouts.
        """
        cfg = self.config
        stages = ocp.stages()
        run_idx = np.array([s for s, (kind, _) in enumerate(stages) if kind == "run"])
        step_idx = [s for s, (kind, _) in enumerate(stages) if kind == "step"]
        nx = ocp.nx
        fast = self._prepare_rollout(ocp)
        if ocp.running.lever_origin is not None:
            step_running = _step_running_frozen
        elif ocp.running.feet is not None:
            step_running = _step_running_feet
        else:
            step_running = _step_running_fixed
        u_step = [np.asarray(u, dtype=float) for u in u_step]

        def rollout(xs_bar, gains, alpha, u_run, u_step):
            x = ocp.x0.copy()
            xs_new = [x]
            us_new = np.empty_like(u_run)
            steps_new: list[np.ndarray] = [np.empty(0)] * len(ocp.steps)
            xl = x.tolist()
            x_aug = np.empty(nx + 1)  # [x - x_bar, alpha]
            x_aug[nx] = alpha
            dx = x_aug[:nx]
            for s, (kind, i) in enumerate(stages):
                u = u_run[i] if kind == "run" else u_step[i]
                if gains is not None:
                    np.subtract(x, xs_bar[s], out=dx)
                    u = u - gains[s] @ x_aug
                if kind == "run":
                    us_new[i] = u
                    xl = step_running(xl, u.tolist(), fast[i])
                    x = np.array(xl)
                else:
                    steps_new[i] = u
                    x = step_dynamics(ocp.steps[i], x, u)
                    xl = x.tolist()
                xs_new.append(x)
            return np.array(xs_new), us_new, steps_new

        if xs_init is None:
            xs, u_run, u_step = rollout(None, None, 1.0, u_run, u_step)
            feasible = True
        else:
            xs = np.array(xs_init, dtype=float)
            if xs.shape != (len(stages) + 1, nx):
                raise ValueError(f"xs_init: expected shape {(len(stages) + 1, nx)}, got {xs.shape}")
            xs[0] = ocp.x0
            feasible = False
        cost = self._total_cost(ocp, xs, u_run, u_step, run_idx, step_idx)
        if not math.isfinite(cost):
            return DDPResult(xs, u_run, u_step, cost, False, "non-finite initial guess", 0)

        reg = cfg.reg_min
        iterations = 0
        status = "iteration limit"
        converged = False
        while iterations < cfg.max_iter:
            iterations += 1
            x_run = xs[run_idx]
            der = running_derivatives(ocp.running, x_run, u_run)
            gap = None if feasible else running_dynamics(ocp.running, x_run, u_run) - xs[run_idx + 1]
            run_blocks = stage_blocks(der, gap)
            step_blocks = []
            for j, node in enumerate(ocp.steps):
                x_s = xs[step_idx[j]]
                d = step_derivatives(node, x_s, u_step[j])
                gap_s = None if feasible else (step_dynamics(node, x_s, u_step[j]) - xs[step_idx[j] + 1])[None]
                step_blocks.append(stage_blocks(d, gap_s))
            lx_t, lxx_t = state_cost_derivatives(ocp.terminal, xs[-1:])
            v_term = np.zeros((nx + 1, nx + 1))
            v_term[:nx, :nx] = lxx_t[0]
            v_term[:nx, nx] = lx_t[0]
            v_term[nx, :nx] = lx_t[0]

            gains = None
            while gains is None:
                gains, expected = _backward(stages, run_blocks, step_blocks, v_term, reg)
                if gains is None:
                    reg *= cfg.reg_factor
                    if reg > cfg.reg_max:
                        return DDPResult(xs, u_run, u_step, cost, False, "regularisation limit", iterations)

            accepted = False
            alpha = 1.0
            for _ in range(cfg.line_search_steps):
                xs_try, u_try, step_try = rollout(xs, gains, alpha, u_run, u_step)
                cost_try = self._total_cost(ocp, xs_try, u_try, step_try, run_idx, step_idx)
                predicted = expected * (alpha - 0.5 * alpha * alpha)
                # From an infeasible guess the first finite rollout is taken (crocoddyl's rule):
                # the cost of a trajectory with gaps is not comparable.
                if math.isfinite(cost_try) and (
                    not feasible or cost - cost_try >= cfg.accept_ratio * predicted or expected < cfg.stop_tol
                ):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                reg *= cfg.reg_factor
                if reg > cfg.reg_max:
                    status = "line search failed"
                    break
                continue
            was_feasible = feasible
            if cost_try <= cost or not feasible:
                xs, u_run, u_step, cost = xs_try, u_try, step_try, cost_try
                feasible = True
            if alpha == 1.0:
                reg = max(cfg.reg_min, reg / cfg.reg_factor)
            if was_feasible and expected < cfg.stop_tol:
                converged, status = True, "converged"
                break
        return DDPResult(xs, u_run, u_step, cost, converged, status, iterations)


def _step_running_fixed(x: list[float], u: list[float], node: tuple) -> list[float]:
    """Return x_next of a running node with contact points from the problem (nonlinear variant)."""
    dt, dt_m, a, legs = node
    px, py, pz = x[0], x[1], x[2]
    fx_sum = fy_sum = fz_sum = tx = ty = tz = 0.0
    for j, rx, ry, rz in legs:
        lx, ly, lz = rx - px, ry - py, rz - pz
        fx, fy, fz = u[j], u[j + 1], u[j + 2]
        fx_sum += fx
        fy_sum += fy
        fz_sum += fz
        tx += ly * fz - lz * fy
        ty += lz * fx - lx * fz
        tz += lx * fy - ly * fx
    return _integrate(x, dt, dt_m, a, fx_sum, fy_sum, fz_sum, tx, ty, tz)


def _step_running_frozen(x: list[float], u: list[float], node: tuple) -> list[float]:
    """Return x_next of a running node with fixed lever arms (``lever_origin``)."""
    dt, dt_m, a, legs = node
    fx_sum = fy_sum = fz_sum = tx = ty = tz = 0.0
    for j, lx, ly, lz in legs:
        fx, fy, fz = u[j], u[j + 1], u[j + 2]
        fx_sum += fx
        fy_sum += fy
        fz_sum += fz
        tx += ly * fz - lz * fy
        ty += lz * fx - lx * fz
        tz += lx * fy - ly * fx
    return _integrate(x, dt, dt_m, a, fx_sum, fy_sum, fz_sum, tx, ty, tz)


def _step_running_feet(x: list[float], u: list[float], node: tuple) -> list[float]:
    """Return x_next of a running node with contact points from the state (footsteps variant)."""
    dt, dt_m, a, legs = node
    px, py, pz = x[0], x[1], x[2]
    fx_sum = fy_sum = fz_sum = tx = ty = tz = 0.0
    for j, xi, rz in legs:
        lx, ly, lz = x[xi] - px, x[xi + 1] - py, rz - pz
        fx, fy, fz = u[j], u[j + 1], u[j + 2]
        fx_sum += fx
        fy_sum += fy
        fz_sum += fz
        tx += ly * fz - lz * fy
        ty += lz * fx - lx * fz
        tz += lx * fy - ly * fx
    return _integrate(x, dt, dt_m, a, fx_sum, fy_sum, fz_sum, tx, ty, tz)


def _integrate(x, dt, dt_m, a, fx, fy, fz, tx, ty, tz) -> list[float]:
    """Semi-implicit Euler of eq. 16 (``a`` = dt I⁻¹ row-major), feet (if any) unchanged."""
    vx = x[6] + dt_m * fx
    vy = x[7] + dt_m * fy
    vz = x[8] + dt_m * fz - dt * GRAVITY
    wx = x[9] + a[0] * tx + a[1] * ty + a[2] * tz
    wy = x[10] + a[3] * tx + a[4] * ty + a[5] * tz
    wz = x[11] + a[6] * tx + a[7] * ty + a[8] * tz
    out = [x[0] + dt * vx, x[1] + dt * vy, x[2] + dt * vz, x[3] + dt * wx, x[4] + dt * wy, x[5] + dt * wz]
    out += (vx, vy, vz, wx, wy, wz)
    if len(x) > STATE_DIM:
        out += x[STATE_DIM:]
    return out


class StageBlocks(NamedTuple):
    """Quadratic model of a batch of stages in the layouts the backward sweep multiplies.

    With the augmented state x̃ = [δx, 1] (the 1 carries gradients and gaps): x̃_next = gx x̃ +
    gu δu, gx = [[Fx, gap], [0, 1]], gu = [[Fu], [0]]; the cost is ½ δuᵀ Luu δu + δuᵀ (hxuᵀ x̃) +
    ½ x̃ᵀ hxx x̃ with hxu = [[Lxu], [Luᵀ]] and hxx = [[Lxx, Lx], [Lxᵀ, 0]].
    """

    gu: np.ndarray  # (n, nx + 1, nu)
    gut: np.ndarray  # (n, nu, nx + 1)
    gx: np.ndarray  # (n, nx + 1, nx + 1)
    gxt: np.ndarray  # (n, nx + 1, nx + 1)
    luu: np.ndarray  # (n, nu, nu)
    hxu: np.ndarray  # (n, nx + 1, nu)
    hxx: np.ndarray  # (n, nx + 1, nx + 1)


def stage_blocks(der: Derivatives, gap: np.ndarray | None = None) -> StageBlocks:
    """Return the :class:`StageBlocks` of ``der`` and of the dynamics gaps ``gap`` (n, nx), default 0."""
    n, nx, nu = der.fu.shape
    gu = np.zeros((n, nx + 1, nu))
    gu[:, :nx] = der.fu
    gx = np.zeros((n, nx + 1, nx + 1))
    gx[:, :nx, :nx] = der.fx
    if gap is not None:
        gx[:, :nx, nx] = gap
    gx[:, nx, nx] = 1.0
    hxu = np.empty((n, nx + 1, nu))
    hxu[:, :nx] = der.lxu
    hxu[:, nx] = der.lu
    hxx = np.zeros((n, nx + 1, nx + 1))
    hxx[:, :nx, :nx] = der.lxx
    hxx[:, :nx, nx] = der.lx
    hxx[:, nx, :nx] = der.lx
    return StageBlocks(gu, gu.transpose(0, 2, 1).copy(), gx, gx.transpose(0, 2, 1).copy(), der.luu.copy(), hxu, hxx)


def _backward(stages, run: StageBlocks, steps: list[StageBlocks], v_term: np.ndarray, reg: float):
    """Return (gains per stage, predicted decrease of the full step), or (None, 0) if a Quu is not PD.

    The gain of a stage is ``sol`` (nu, nx + 1) = Quu⁻¹ [Qux, Qu]: δu = -sol [δx, α]. ``reg`` is
    added to the diagonal of every Quu (Levenberg-Marquardt); LAPACK's Cholesky solve ``dposv``
    factorises Quu and reports one that is not positive definite. Operands are laid out so
    that no call copies: Quu and [Qxu; Quᵀ] are C-ordered, handed over transposed (Fortran order).
    """
    blocks = []
    for b in [run, *steps]:
        luu = b.luu
        if reg > 0.0:
            luu = luu.copy()
            idx = np.arange(luu.shape[1])
            luu[:, idx, idx] += reg
        blocks.append((list(b.gu), list(b.gut), list(b.gx), list(b.gxt), list(luu), list(b.hxu), list(b.hxx)))
    run_b, step_b = blocks[0], blocks[1:]
    v = v_term
    gains: list = [None] * len(stages)
    expected = 0.0
    for s in range(len(stages) - 1, -1, -1):
        kind, i = stages[s]
        gu, gut, gx, gxt, luu, hxu, hxx = step_b[i] if kind == "step" else run_b
        j = 0 if kind == "step" else i
        vgu = v @ gu[j]
        quu = gut[j] @ vgu
        quu += luu[j]
        rhs_t = gxt[j] @ vgu  # [Qxu; Quᵀ] (nx + 1, nu)
        rhs_t += hxu[j]
        _, sol, info = _dposv(quu.T, rhs_t.T, overwrite_a=1)
        if info != 0:
            return None, 0.0
        expected += rhs_t[-1] @ sol[:, -1]
        gains[s] = sol
        qxx = gxt[j] @ (v @ gx[j])
        qxx += hxx[j]
        v = qxx - rhs_t @ sol
    expected = float(expected)
    if not math.isfinite(expected):
        return None, 0.0
    return gains, expected


# --------------------------------------------------------------------------- crocoddyl models


def _crocoddyl():
    try:
        import crocoddyl
    except ImportError as err:  # pragma: no cover - crocoddyl is a dependency of the package
        raise ImportError("the crocoddyl backend needs crocoddyl: pip install crocoddyl") from err
    return crocoddyl


def make_running_action_model(nodes: RunningNodes, terminal: bool = False):
    """Return a ``crocoddyl.ActionModelAbstract`` for one running (or terminal) node of ``nodes`` (n = 1)."""
    crocoddyl = _crocoddyl()

    class RunningActionModel(crocoddyl.ActionModelAbstract):
        """One running node (eq. 13/14, 16, 18-22) as a crocoddyl action model."""

        def __init__(self) -> None:
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nodes.nx), FORCE_DIM, 0)
            self.nodes = nodes
            self.is_terminal = terminal

        def calc(self, data, x, u=None):
            xb = np.asarray(x)[None]
            if u is None or self.is_terminal:
                data.cost = float(state_cost(self.nodes, xb)[0])
                data.xnext[:] = x
                return
            ub = np.asarray(u)[None]
            data.xnext[:] = running_dynamics(self.nodes, xb, ub)[0]
            data.cost = float(running_cost(self.nodes, xb, ub)[0])

        def calcDiff(self, data, x, u=None):  # noqa: N802 - crocoddyl's name
            xb = np.asarray(x)[None]
            if u is None or self.is_terminal:
                lx, lxx = state_cost_derivatives(self.nodes, xb)
                data.Lx[:] = lx[0]
                data.Lxx[:, :] = lxx[0]
                return
            der = running_derivatives(self.nodes, xb, np.asarray(u)[None])
            data.Fx[:, :] = der.fx[0]
            data.Fu[:, :] = der.fu[0]
            data.Lx[:] = der.lx[0]
            data.Lu[:] = der.lu[0]
            data.Lxx[:, :] = der.lxx[0]
            data.Luu[:, :] = der.luu[0]
            data.Lxu[:, :] = der.lxu[0]

        def createData(self):  # noqa: N802 - crocoddyl's name
            return crocoddyl.ActionDataAbstract(self)

    return RunningActionModel()


def make_step_action_model(node: StepNode, nx: int):
    """Return a ``crocoddyl.ActionModelAbstract`` for a step node (eq. 17)."""
    crocoddyl = _crocoddyl()

    class StepActionModel(crocoddyl.ActionModelAbstract):
        """A footstep node: the landing feet move by the control Δr."""

        def __init__(self) -> None:
            crocoddyl.ActionModelAbstract.__init__(self, crocoddyl.StateVector(nx), node.nu, 0)
            self.node = node

        def calc(self, data, x, u=None):
            x = np.asarray(x)
            if u is None:
                data.xnext[:] = x
                data.cost = 0.0
                return
            data.xnext[:] = step_dynamics(self.node, x, np.asarray(u))
            data.cost = step_cost(self.node, x, np.asarray(u))

        def calcDiff(self, data, x, u=None):  # noqa: N802 - crocoddyl's name
            if u is None:
                return
            der = step_derivatives(self.node, np.asarray(x), np.asarray(u))
            data.Fx[:, :] = der.fx[0]
            data.Fu[:, :] = der.fu[0]
            data.Lx[:] = der.lx[0]
            data.Lu[:] = der.lu[0]
            data.Lxx[:, :] = der.lxx[0]
            data.Luu[:, :] = der.luu[0]
            data.Lxu[:, :] = der.lxu[0]

        def createData(self):  # noqa: N802 - crocoddyl's name
            return crocoddyl.ActionDataAbstract(self)

    return StepActionModel()


def solve_with_crocoddyl(
    ocp: CentroidalOCP,
    u_run: np.ndarray,
    u_step: list[np.ndarray],
    config: NonlinearMPCConfig,
    xs_init: np.ndarray | None = None,
) -> DDPResult:
    """Solve ``ocp`` with crocoddyl's ``SolverDDP`` on the Python action models (same stopping numbers).

    ``xs_init`` as for :meth:`BatchedDDP.solve` (``is_feasible=False``); default: the rollout.
    """
    crocoddyl = _crocoddyl()
    stages = ocp.stages()
    models = []
    for kind, i in stages:
        if kind == "run":
            models.append(make_running_action_model(ocp.running.select(slice(i, i + 1))))
        else:
            models.append(make_step_action_model(ocp.steps[i], ocp.nx))
    terminal = make_running_action_model(ocp.terminal, terminal=True)
    shooting = crocoddyl.ShootingProblem(ocp.x0.copy(), models, terminal)
    solver = crocoddyl.SolverDDP(shooting)
    solver.th_stop = config.stop_tol
    solver.reg_min = config.reg_min
    solver.reg_max = config.reg_max
    solver.th_acceptStep = config.accept_ratio
    solver.alphas = [0.5**i for i in range(config.line_search_steps)]
    us0 = [u_run[i] if kind == "run" else u_step[i] for kind, i in stages]
    feasible = xs_init is None
    xs0 = list(ocp.rollout(u_run, u_step) if feasible else np.asarray(xs_init, dtype=float))
    xs0[0] = ocp.x0.copy()
    start = time.perf_counter()
    converged = bool(solver.solve(xs0, us0, config.max_iter, feasible, config.reg_min))
    logger.debug("crocoddyl SolverDDP: %d iterations in %.3f ms", solver.iter, 1e3 * (time.perf_counter() - start))
    xs = np.array(solver.xs)
    us = [np.array(u) for u in solver.us]
    run = np.array([us[s] for s, (kind, _) in enumerate(stages) if kind == "run"])
    steps = [us[s] for s, (kind, _) in enumerate(stages) if kind == "step"]
    status = "converged" if converged else "iteration limit"
    # crocoddyl counts from 0 and returns inside the iteration that converged.
    iterations = int(solver.iter) + 1 if converged else int(solver.iter)
    return DDPResult(xs, run, steps, float(solver.cost), converged, status, iterations)
