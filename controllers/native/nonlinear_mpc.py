"""The DDP variants with their per-solve part in C++.

:class:`NativeNonlinearMPC` and :class:`NativeFootstepsMPC` are
:class:`~controllers.mpc.nonlinear.NonlinearMPC` and :class:`~controllers.mpc.footsteps.FootstepsMPC`
(same constructors, results to rounding).

``controllers/native/src/nonlinear_mpc.cpp`` mirrors :meth:`NonlinearMPC.solve` and the footsteps
variant's hooks: the OCP of the problem (:func:`controllers.mpc.ocp.build_ocp`, the footsteps
variant's region cost with the problem's foothold regions included), the warm start
shifted from the previous solve (forces, states, touchdowns), the C++ DDP
(:class:`controllers.native.ddp.NativeDDP`'s solver) and the read-out, with the same statuses
and failures. The numbers that do not change between solves come from an OCP the Python class
builds once (:meth:`_prototype`), so they are the reference's. A native tick core runs this
solver at its MPC periods (the whole env step in one native call); :meth:`solve` runs the same
solver from Python, on the same warm start. The Python classes stay the reference
(``tests/test_native_stack.py``).
"""

from __future__ import annotations

import time

import numpy as np

from controllers.config import GRAVITY, N_LEGS
from controllers.mpc.base import FORCE_DIM, STATE_DIM, MPCProblem, MPCSolution
from controllers.mpc.footsteps import FootstepsMPC
from controllers.mpc.nonlinear import NonlinearMPC
from controllers.native import require_native


class _NativeSolve:
    """What both native DDP variants add to their reference class (a mixin before it in the MRO)."""

    backend = "native"

    def _start_native(self) -> None:
        ocp = self._build_ocp(_standing_problem(self.horizon))
        self._impl = require_native().ddp.NonlinearMPC(
            ocp,
            self.solver_config,
            np.ascontiguousarray(self._inertia_body_inv, dtype=float),
            bool(getattr(self, "frozen_com", False)),
            bool(self.optimises_footsteps),
            GRAVITY,
        )

    @property
    def native_solver(self):
        """The C++ solver (``_native.ddp.NonlinearMPC``) a native tick core runs at its MPC periods."""
        return self._impl

    def reset(self) -> None:
        """Drop the warm start: the next solve is a cold start."""
        super().reset()
        self._impl.reset()

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Solve ``problem`` as the reference class does (same errors; never raises on a solver failure)."""
        start = time.perf_counter()
        self._check_problem(problem)
        n = self.horizon
        regions = getattr(problem, "regions", None) if self.optimises_footsteps else None
        mapped = () if regions is None else (regions.vertices, regions.counts, regions.margin)
        forces, states, footholds, success, status, iterations = self._impl.solve(
            np.ascontiguousarray(problem.x0, dtype=float),
            np.ascontiguousarray(problem.x_ref, dtype=float),
            np.ascontiguousarray(problem.contacts, dtype=bool),
            np.ascontiguousarray(problem.footholds, dtype=float),
            *mapped,
        )
        return MPCSolution(
            forces=forces.reshape(n, FORCE_DIM),
            states=states.reshape(n, STATE_DIM),
            footholds=footholds.reshape(n, N_LEGS, 3),
            success=bool(success),
            status=str(status),
            iterations=int(iterations),
            solve_time=time.perf_counter() - start,
        )


class NativeNonlinearMPC(_NativeSolve, NonlinearMPC):
    """:class:`NonlinearMPC` (same constructor, results to rounding) solving each period in C++."""

    def __init__(self, *args, **kwargs) -> None:
        if "backend" not in kwargs:  # the old spelling of solver=, passed on to its warning
            kwargs.setdefault("solver", "native")
        super().__init__(*args, **kwargs)
        self._start_native()


class NativeFootstepsMPC(_NativeSolve, FootstepsMPC):
    """:class:`FootstepsMPC` (same constructor, results to rounding) solving each period in C++."""

    def __init__(self, *args, **kwargs) -> None:
        if "backend" not in kwargs:  # the old spelling of solver=, passed on to its warning
            kwargs.setdefault("solver", "native")
        super().__init__(*args, **kwargs)
        self._start_native()


def _standing_problem(horizon: int) -> MPCProblem:
    """Any valid problem: its OCP carries the constant numbers the C++ solver keeps (the rest is replaced)."""
    footholds = np.zeros((horizon, N_LEGS, 3))
    footholds[:, :, 0] = [0.2, 0.2, -0.2, -0.2]
    footholds[:, :, 1] = [0.15, -0.15, 0.15, -0.15]
    x0 = np.zeros(STATE_DIM)
    x0[2] = 0.24
    return MPCProblem(
        x0=x0, x_ref=np.tile(x0, (horizon, 1)), contacts=np.ones((horizon, N_LEGS), dtype=bool), footholds=footholds
    )
