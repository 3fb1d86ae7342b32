"""A DDP for the centroidal OCP (crocoddyl's ``SolverDDP`` algorithm, batched in numpy).

Warm start (the authors' code): controls shifted by one node and the previous
predicted states shifted likewise as an *infeasible* initial guess (``is_feasible=False`` in
crocoddyl): measured, starting instead from the rollout of the shifted controls lets the first
solves after a start hit the 10-iteration limit (the rollout of poor forces tumbles and
linearises badly), while the state warm start converges in 2-3 iterations from the second
solve on. ``scripts/bench_mpc_variants.py`` times it against crocoddyl's own solver.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from controllers.mpc.action_models import (
    Derivatives,
    running_cost,
    running_derivatives,
    running_dynamics,
    state_cost,
    state_cost_derivatives,
    step_cost,
    step_derivatives,
    step_dynamics,
)
from controllers.mpc.ddp_config import NonlinearMPCConfig
from controllers.mpc.ocp import CentroidalOCP
from controllers.mpc.rollout import prepare_rollout, running_step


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
        fast = prepare_rollout(ocp)
        step_running = running_step(ocp)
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
