"""Native (C++) DDP of the nonlinear and footsteps MPC variants: :class:`controllers.mpc.ddp.BatchedDDP` in C++.

The sources (``controllers/native/src/ddp*.cpp``) mirror :mod:`controllers.mpc.action_models`
(running and step nodes of paper eq. 13, 14, 16-22, node by node) and
:class:`~controllers.mpc.ddp.BatchedDDP` (crocoddyl's ``SolverDDP`` algorithm) with the same
names, on Eigen only; the Python solver stays the reference the tests hold this one to (same
iterates, iterations and status). :class:`NativeDDP` reads the :class:`~controllers.mpc.ocp.CentroidalOCP`
the Python MPC builds and returns a :class:`~controllers.mpc.ddp.DDPResult`.
"""

from __future__ import annotations

import numpy as np

from controllers import native
from controllers.config import GRAVITY
from controllers.mpc.ddp import DDPResult
from controllers.mpc.ddp_config import NonlinearMPCConfig
from controllers.mpc.ocp import CentroidalOCP

AVAILABLE = native.AVAILABLE  # the DDP is a submodule of the one extension module
IMPORT_ERROR = native.IMPORT_ERROR


def require_ddp():
    """Return the compiled DDP module (``_native.ddp``), or raise ImportError saying why it is missing."""
    return native.require_native().ddp


class NativeDDP:
    """The DDP of :class:`~controllers.mpc.ddp.BatchedDDP` (same ``solve``), run in C++."""

    def __init__(self, config: NonlinearMPCConfig) -> None:
        self.config = config
        self._module = require_ddp()

    def solve(
        self,
        ocp: CentroidalOCP,
        u_run: np.ndarray,
        u_step: list[np.ndarray],
        xs_init: np.ndarray | None = None,
    ) -> DDPResult:
        """Run at most ``max_iter`` iterations, as :meth:`BatchedDDP.solve`; never raises on divergence."""
        xs, us, steps, cost, converged, status, iterations = self._module.solve(
            ocp, self.config, u_run, [np.asarray(u, dtype=float) for u in u_step], xs_init, GRAVITY
        )
        return DDPResult(xs, us, steps, cost, converged, status, iterations)


def stage_model(ocp: CentroidalOCP, stage: int, x: np.ndarray, u: np.ndarray, gauss_newton: bool = True) -> tuple:
    """Return (cost, x_next, fx, fu, lx, lu, lxx, luu, lxu) of stage ``stage`` (index into ``ocp.stages()``)."""
    return require_ddp().stage_model(ocp, stage, x, u, GRAVITY, gauss_newton)


def terminal_model(ocp: CentroidalOCP, x: np.ndarray) -> tuple:
    """Return (cost, lx, lxx) of the terminal state ``x`` of ``ocp``."""
    return require_ddp().terminal_model(ocp, x, GRAVITY)
