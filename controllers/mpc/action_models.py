"""Centroidal action models of the DDP variants (paper eq. 13, 14, 16-22): dynamics, costs, analytic derivatives.

Two kinds of nodes, as in the paper's factor graph (Fig. 6b):

- **running node** (one MPC period): state x (12,) = [CoM position, roll pitch yaw, CoM linear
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
  ``kinematic_weight`` ((||sh_i - r_i||² - reach_limit²)⁺)² (eq. 21, its d_lim) and shoulder regularisation
  ``shoulder_weight`` ||sh_i - r_i||² (eq. 22), with sh_i = p_xy + R(yaw) o_i the predicted
  shoulder projection (o_i: shoulder offset from the CoM in the base frame); on the step node an
  optional ``step_weight`` ||Δr||² and ``heuristic_weight`` ||r + Δr - r*||² (paper [18]; 0 in
  the paper, used here for cross-checks);
- footsteps variant with a foothold map: each stance foot kept in its assigned region by the
  squared hinge ``region_weight`` Σ ((n·r - c')⁺)² of the region's edges shrunk by the margin
  (:func:`controllers.footholds.region_penalty`, the same kind of penalised inequality as eq. 21;
  exact Gauss-Newton Hessian: the inequality is linear in r).

Every cost depends on either the state or the control, never both, so Lxu = 0 on running
nodes. The derivatives are analytic (tested against finite differences); the Hessians are
exact except that, with ``gauss_newton=True`` (what the solvers use), the curvature term of
the shoulder position in yaw (which can make the Hessian indefinite) is dropped so that every
Hessian is positive semi-definite. Dynamics Hessians are never used (DDP in its Gauss-Newton
form, as crocoddyl's ``SolverDDP``). The functions work on batches of nodes: the DDP of
:mod:`controllers.mpc.ddp` evaluates all running nodes in one call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.config import GRAVITY, N_LEGS
from controllers.geometry import friction_pyramid, rotate_xy, skew
from controllers.mpc.base import FORCE_DIM, STATE_DIM, X_ANGVEL, X_LINVEL, X_POS, X_RPY

FEET_XY_DIM = 2 * N_LEGS  # foot xy coordinates appended to the state of the footsteps variant
AUG_STATE_DIM = STATE_DIM + FEET_XY_DIM
X_FEET = slice(STATE_DIM, AUG_STATE_DIM)
YAW = X_RPY.start + 2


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
    reach_limit: float  # metres: the shoulder-to-foot limit (eq. 21's d_lim)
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
    # Footsteps with a foothold map: per node and foot the half-planes n·r <= c' of its assigned
    # region shrunk by the margin, normals (n, 4, K, 2) and offsets c' (n, 4, K), metres; feet
    # without a region (swing, or none could hold them) get never-active half-planes. None: no map.
    region_normals: np.ndarray | None = None
    region_offsets: np.ndarray | None = None
    region_weight: float = 0.0  # per m², on each node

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
            region_normals=None if self.region_normals is None else self.region_normals[idx],
            region_offsets=None if self.region_offsets is None else self.region_offsets[idx],
            region_weight=self.region_weight,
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

    e = sh - r with sh = p_xy + q, q = R(yaw) o, t = ∂q/∂yaw; g = ||e||² - reach_limit²; ``active``
    marks stance feet beyond the limit.
    """
    yaw = x[:, YAW, None]  # (n, 1): broadcasts over the feet
    o = feet.shoulders_com_xy
    o_perp = np.stack([-o[:, 1], o[:, 0]], axis=-1)  # o turned by +90°
    q = rotate_xy(yaw, o)
    t = rotate_xy(yaw, o_perp)
    e = x[:, None, 0:2] + q - x[:, X_FEET].reshape(-1, N_LEGS, 2)
    g = (e * e).sum(axis=-1) - feet.reach_limit**2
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
        cost += feet.shoulder_weight * (nodes.contacts * (g + feet.reach_limit**2)).sum(axis=1)
        if nodes.region_normals is not None:
            v = _region_violations(nodes, x)
            cost += nodes.region_weight * (v * v).sum(axis=(1, 2))
    return cost


# The foot coordinates' indices in the augmented state: x (4,) and y (4,) of FL FR HL HR; and
# the rows and columns (16,) of the four 2 x 2 foot blocks (foot-major, row-major in a block).
_FEET_X = STATE_DIM + 2 * np.arange(N_LEGS)
_FEET_Y = _FEET_X + 1
_FOOT_BLOCK_ROWS = np.repeat(STATE_DIM + np.arange(FEET_XY_DIM), 2)
_FOOT_BLOCK_COLS = (STATE_DIM + 2 * np.arange(N_LEGS)[:, None, None] + np.array([[0, 1], [0, 1]])).ravel()


def _region_violations(nodes: RunningNodes, x: np.ndarray) -> np.ndarray:
    """Return the violations (n·r - c')⁺ (n, 4, K) of each foot's region edges at states x (n, nx).

    :func:`controllers.footholds.region_penalty`'s hinge (margin 0: the offsets are shrunk),
    written out for the two coordinates.
    """
    normals = nodes.region_normals
    rx = x[:, _FEET_X, None]  # (n, 4, 1): broadcasts over the edges
    ry = x[:, _FEET_Y, None]
    return np.maximum(normals[..., 0] * rx + normals[..., 1] * ry - nodes.region_offsets, 0.0)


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
    if nodes.region_normals is not None:
        # Gradient 2 w Σ v⁺ n, Gauss-Newton (exact) Hessian 2 w Σ_{v > 0} n nᵀ, per foot.
        v = _region_violations(nodes, x)  # (n, 4, K)
        w2 = 2.0 * nodes.region_weight
        normals = nodes.region_normals  # (n, 4, K, 2)
        lx[:, X_FEET] += (w2 * (v[..., None, :] @ normals)).reshape(n, FEET_XY_DIM)
        active = (w2 * (v > 0.0))[..., None] * normals
        hess = active.swapaxes(-1, -2) @ normals  # (n, 4, 2, 2)
        lxx[:, _FOOT_BLOCK_ROWS, _FOOT_BLOCK_COLS] += hess.reshape(n, 4 * N_LEGS)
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
