"""The one place that chooses between the reference (Python) and the native (C++) implementations.

:class:`controllers.stack.ControlStack` is backend-neutral; it asks this module for its tick
core (:func:`make_core`: :class:`controllers.stack.PythonTickCore` or
:class:`controllers.native.stack.NativeTickCore`) and its MPC solver (:func:`make_mpc`: the
variant of :mod:`controllers.mpc` with the reference solver, or the same variant solving in C++).
No other module of ``controllers`` imports :mod:`controllers.native`; the native modules import
the reference ones they mirror, never the other way.

:func:`resolve_backend` picks the backend: ``"native"`` when the extension is built, else
``"python"``; the environment variable ``SOLO_GYM_BACKEND`` (``python`` or ``native``) overrides
that default.
"""

from __future__ import annotations

import os
import warnings

from controllers.config import MPCConfig, StackConfig
from controllers.mpc import BUILTIN_VARIANTS, build_variant
from controllers.mpc.base import CentroidalBody, MPCVariant
from controllers.robot import RobotModel

BACKENDS = ("python", "native")
BACKEND_ENV = "SOLO_GYM_BACKEND"


def native_available() -> bool:
    """Whether the native extension is built and loads (see :mod:`controllers.native`)."""
    from controllers import native

    return native.AVAILABLE


def backend_from_env() -> str | None:
    """Return the backend the environment variable ``SOLO_GYM_BACKEND`` names (None: unset or empty).

    Raises ValueError naming the variable and the valid values for any other value.
    """
    value = os.environ.get(BACKEND_ENV)
    if not value:
        return None
    if value not in BACKENDS:
        raise ValueError(
            f"the environment variable {BACKEND_ENV}={value!r} names no control-stack backend; valid: "
            f"{', '.join(BACKENDS)} (or unset it: native when built, else python)"
        )
    return value


def resolve_backend(backend: str | None) -> str:
    """Return "python" or "native" for a requested backend (None: the default, see the module docstring).

    Raises ValueError for an unknown name and ImportError (saying why) for "native" when the
    extension is not available.
    """
    if backend is None:
        backend = backend_from_env() or ("native" if native_available() else "python")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if backend == "native":
        from controllers import native

        native.require_native()
    return backend


def make_core(
    backend: str,
    robot: RobotModel,
    config: StackConfig,
    optimises_footsteps: bool,
    reach_limit: float,
):
    """Return the tick core of ``backend`` (estimator, gait, footsteps, swing, latency queue, WBC)."""
    if backend == "native":
        from controllers.native.stack import NativeTickCore

        return NativeTickCore(robot, config, optimises_footsteps, reach_limit)
    from controllers.stack import PythonTickCore

    return PythonTickCore(robot, config, optimises_footsteps, reach_limit)


def make_mpc(variant: str, config: MPCConfig, body: CentroidalBody, backend: str, **options) -> MPCVariant:
    """Return the MPC variant ``variant`` solving with ``backend``'s solver.

    "python": the reference solvers (OSQP through its Python wrapper, the numpy DDP);
    "native": the same QP and DDP in C++ (:class:`controllers.native.linear_mpc.NativeLinearMPC`,
    :class:`controllers.native.nonlinear_mpc.NativeNonlinearMPC` and ``NativeFootstepsMPC``, whose
    whole period a native tick core runs; a DDP variant given another ``solver`` option keeps
    its Python period). A registered variant (:func:`controllers.mpc.register`) is its own class
    on both: the native tick core then leaves its period to the stack's Python period.
    ``options`` go to the variant's constructor.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if variant not in BUILTIN_VARIANTS:  # a registered variant: its own class, its period in Python
        return build_variant(variant, config, body, **options)
    if backend == "native" and variant == "linear":
        from controllers.native.linear_mpc import NativeLinearMPC

        return NativeLinearMPC(config, body.mass, body.inertia, **options)
    if backend == "native" and variant in ("nonlinear", "footsteps") and options.get("solver", "native") == "native":
        from controllers.native.nonlinear_mpc import NativeFootstepsMPC, NativeNonlinearMPC

        cls = NativeNonlinearMPC if variant == "nonlinear" else NativeFootstepsMPC
        return cls.from_body(config, body, **options)
    if variant in ("nonlinear", "footsteps") and "solver" not in options:
        options["solver"] = "native" if backend == "native" else "numpy"
    return build_variant(variant, config, body, **options)


def make_ddp(solver_config):
    """Return the C++ DDP (:class:`controllers.native.ddp.NativeDDP`) for a DDP variant's ``solver="native"``."""
    from controllers.native.ddp import NativeDDP

    return NativeDDP(solver_config)


def default_ddp_solver() -> str:
    """Return the DDP of ``solver=None``: "native" when the default stack backend is, else "numpy"."""
    return "native" if resolve_backend(None) == "native" else "numpy"


def default_ddp_backend() -> str:
    """Deprecated spelling of :func:`default_ddp_solver` (kept for one version)."""
    warnings.warn("default_ddp_backend() is deprecated: use default_ddp_solver()", DeprecationWarning, stacklevel=2)
    return default_ddp_solver()
