"""The linear centroidal MPC (:class:`controllers.mpc.linear.LinearMPC`) with its per-solve part in C++.

The QP is the Python class's, set up once by it (:meth:`LinearMPC.qp_data`: sparsity pattern,
constant rows, cost, OSQP settings); ``controllers/native/src/linear_mpc.cpp`` mirrors
:meth:`LinearMPC.solve` (B entries of eq. 16 from the lever arms and yaws of each node, normal-force
bounds, cost vector, shifted warm start, ``OSQP.update`` / ``warm_start`` / ``solve`` and the
read-out) on the OSQP library the ``osqp`` package loaded, so both reach the same iterate in the
same iterations. :meth:`reset` sets the workspace up anew, as the Python class does. The Python
class stays the reference (``tests/test_native_linear_mpc.py``).
"""

from __future__ import annotations

import time

import numpy as np
import osqp

from controllers.mpc.base import FORCE_DIM, STATE_DIM, MPCProblem, MPCSolution
from controllers.mpc.linear import LinearMPC
from controllers.native import require_native

# OSQP settings the Python wrapper never sets (they keep osqp_set_default_settings' values).
_SETTINGS_SKIPPED = ("_pybind11_conduit_v1_",)


def osqp_settings(settings: dict) -> tuple[dict[str, float], float | None]:
    """Return every field of the OSQPSettings the Python wrapper's ``setup(**settings)`` builds, and its rho update.

    Resolved by the ``osqp`` package itself (defaults, renamed settings, ``solver_type``), so the
    native setup gets the very settings of the Python one; the second value is the ``rho`` that
    the wrapper passes to ``update_rho`` after setup (None if not given).
    """
    solver = osqp.OSQP()
    solver.settings = solver.ext.OSQPSettings()
    solver.ext.osqp_set_default_settings(solver.settings)
    solver.update_settings(**dict(settings))
    names = [k for k in type(solver.settings).__dict__ if not k.startswith("__") and k not in _SETTINGS_SKIPPED]
    values = {}
    for name in names:
        value = getattr(solver.settings, name)
        values[name] = float(int(value) if hasattr(value, "value") else value)  # enums as their numbers
    return values, (float(settings["rho"]) if "rho" in settings else None)


class NativeLinearMPC(LinearMPC):
    """:class:`LinearMPC` (same constructor, QP and results to rounding) solving in C++."""

    backend = "native"

    def _setup_solver(self) -> None:
        # Called by LinearMPC.__init__ (after the QP is laid out) and by reset().
        impl = self.__dict__.get("_impl")
        if impl is not None:
            impl.reset()
            return
        data = self.qp_data()
        settings, rho = osqp_settings(data.pop("settings"))
        for name in ("p_indptr", "p_indices", "a_indptr", "a_indices", "b_data_index"):
            data[name] = np.ascontiguousarray(data[name], dtype=np.int64).ravel()
        self._impl = require_native().LinearMPC(data, settings, rho)

    def reset(self) -> None:
        """Drop the warm start and set the workspace up anew: the next solve is a cold start."""
        self._impl.reset()

    @property
    def native_solver(self):
        """The C++ solver (``_native.LinearMPC``) a native tick core runs at its MPC periods."""
        return self._impl

    def solve(self, problem: MPCProblem) -> MPCSolution:
        """Solve ``problem`` as :meth:`LinearMPC.solve` does (same errors, never raises on a solver failure)."""
        start = time.perf_counter()
        n = self.horizon
        x0 = np.ascontiguousarray(problem.x0, dtype=float)
        x_ref = np.ascontiguousarray(problem.x_ref, dtype=float)
        contacts = np.ascontiguousarray(problem.contacts, dtype=bool)
        footholds = np.ascontiguousarray(problem.footholds, dtype=float)
        if (
            x0.shape != (STATE_DIM,)
            or x_ref.shape != (n, STATE_DIM)
            or contacts.shape != (n, 4)
            or footholds.shape != (n, 4, 3)
        ):
            self._check_problem(problem)  # raises the reference's error
        try:
            forces, states, success, status, iterations = self._impl.solve(x0, x_ref, contacts, footholds)
        except ValueError:  # non-finite input
            self._check_problem(problem)
            raise
        return MPCSolution(
            forces=forces.reshape(n, FORCE_DIM),
            states=states.reshape(n, STATE_DIM),
            footholds=footholds.copy(),
            success=success,
            status=status,
            iterations=iterations,
            solve_time=time.perf_counter() - start,
        )
