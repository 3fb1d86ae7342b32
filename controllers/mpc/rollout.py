"""The rollout of one running node on Python floats: the arithmetic of ``running_dynamics`` (eq. 16), node by node.

The DDP's forward pass steps one node at a time, where numpy's per-call overhead dominates a
12-vector; these functions do the same floating-point operations on Python floats (tested
equal to :func:`controllers.mpc.action_models.running_dynamics`). :func:`prepare_rollout`
turns a horizon into per-node tuples once per solve; :func:`running_step` picks the function
for the horizon's kind of lever arms.
"""

from __future__ import annotations

from collections.abc import Callable

from controllers.config import GRAVITY, N_LEGS
from controllers.mpc.base import STATE_DIM
from controllers.mpc.ocp import CentroidalOCP

Node = tuple  # (dt, dt/m, dt I⁻¹ row-major (9 floats), stance legs)
RunningStep = Callable[[list[float], list[float], Node], list[float]]


def prepare_rollout(ocp: CentroidalOCP) -> list[Node]:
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


def running_step(ocp: CentroidalOCP) -> RunningStep:
    """Return the single-node step function for the lever arms of ``ocp``'s running nodes."""
    if ocp.running.lever_origin is not None:
        return step_running_frozen
    if ocp.running.feet is not None:
        return step_running_feet
    return step_running_fixed


def step_running_fixed(x: list[float], u: list[float], node: Node) -> list[float]:
    """Return x_next of a running node with contact points from the problem (nonlinear variant)."""
    return _step_fixed_points(x, u, node, x[0], x[1], x[2])


def step_running_frozen(x: list[float], u: list[float], node: Node) -> list[float]:
    """Return x_next of a running node with fixed lever arms (``lever_origin``, eq. 12): points minus 0."""
    return _step_fixed_points(x, u, node, 0.0, 0.0, 0.0)


def _step_fixed_points(x: list[float], u: list[float], node: Node, px: float, py: float, pz: float) -> list[float]:
    """Return x_next with the lever arms r_i - p of the node's fixed points r_i (written out: the hot path)."""
    dt, dt_m, a, legs = node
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


def step_running_feet(x: list[float], u: list[float], node: Node) -> list[float]:
    """Return x_next of a running node with contact points xy from the state (footsteps variant)."""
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
