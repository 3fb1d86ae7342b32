"""The centroidal action models as crocoddyl action models, and crocoddyl's ``SolverDDP`` on them.

The second solver of the DDP variants (``solver="crocoddyl"``): subclasses of
``crocoddyl.ActionModelAbstract`` wrapping the functions of :mod:`controllers.mpc.action_models`,
solved by crocoddyl with the stopping numbers of :class:`~controllers.mpc.ddp_config.NonlinearMPCConfig`.
It reaches the same iterates and iteration counts as :class:`~controllers.mpc.ddp.BatchedDDP`
(tested to 1e-6 N) but calls Python once per node and derivative evaluation, which dominates
its solve time (``scripts/bench_mpc_variants.py --solver numpy crocoddyl`` compares them).
Crocoddyl 3.2 has no built-in C++ model of eq. 16 (its multibody models integrate a pinocchio
free flyer, not rpy with ω, and its actuation models cannot place forces at world contact
points), so the paper's C++ path is not available from here.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from controllers.mpc.action_models import (
    Derivatives,
    RunningNodes,
    StepNode,
    running_cost,
    running_derivatives,
    running_dynamics,
    state_cost,
    state_cost_derivatives,
    step_cost,
    step_derivatives,
    step_dynamics,
)
from controllers.mpc.base import FORCE_DIM
from controllers.mpc.ddp import DDPResult
from controllers.mpc.ddp_config import NonlinearMPCConfig
from controllers.mpc.ocp import CentroidalOCP

logger = logging.getLogger(__name__)


def _crocoddyl():
    try:
        import crocoddyl
    except ImportError as err:  # pragma: no cover - crocoddyl is a dependency of the package
        raise ImportError("the crocoddyl solver needs crocoddyl: pip install crocoddyl") from err
    return crocoddyl


def _store_derivatives(data, der: Derivatives) -> None:
    """Copy the derivatives of a batch of one node into crocoddyl's action data."""
    data.Fx[:, :] = der.fx[0]
    data.Fu[:, :] = der.fu[0]
    data.Lx[:] = der.lx[0]
    data.Lu[:] = der.lu[0]
    data.Lxx[:, :] = der.lxx[0]
    data.Luu[:, :] = der.luu[0]
    data.Lxu[:, :] = der.lxu[0]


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
            _store_derivatives(data, running_derivatives(self.nodes, xb, np.asarray(u)[None]))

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
            _store_derivatives(data, step_derivatives(self.node, np.asarray(x), np.asarray(u)))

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
