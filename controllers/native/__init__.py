"""Native (C++) backend of the control stack: the Python blocks of ``controllers`` block for block.

The C++ sources (``controllers/native/src``) mirror ``estimator.py``, ``gait.py``,
``footsteps.py``, ``swing.py``, ``wbc.py``, the tick core of ``stack.py`` (``PythonTickCore``),
the linear MPC's QP and OSQP solve, the DDP variants' whole MPC period (OCP, warm start, DDP,
the foothold regions' cost) and the footsteps expert, with the same names, and step many envs at
once on a thread pool (``batch.cpp``); the Python
modules stay the readable reference and the oracle the tests hold this backend to. The extension
(one module, ``_native``, with the DDP as its submodule ``ddp``) is built by ``pip install -e .``
(scikit-build-core, nanobind, the C++ pinocchio of the ``pin`` wheel, OSQP's C library of the
``osqp`` wheel); ``SOLO_GYM_NATIVE=0 pip install -e .`` installs without it, and the Python
backend then runs alone. :mod:`controllers.backend` chooses between the two.

:func:`load_extension` is the one loader of this project's extension modules (this one and the
simulator's, ``solo_gym.native._plant``): ``AVAILABLE``, ``IMPORT_ERROR`` and :func:`require_native`
say whether this one loaded and why not.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from types import ModuleType

try:
    from controllers.native import _build

    BUILD_STATE, BUILD_REASON = _build.STATE, _build.REASON
except ImportError:  # a source tree that pip never built (e.g. PYTHONPATH only)
    BUILD_STATE, BUILD_REASON = "unavailable", "not built: install the project with pip install -e ."


def load_extension(
    name: str, check: Callable[[ModuleType], None] | None = None, preload: tuple[str, ...] = ()
) -> tuple[ModuleType | None, str | None]:
    """Import the compiled module ``name`` of this build; return (module, None) or (None, why not).

    ``preload``: Python packages imported first (they load the shared libraries the module links).
    ``check(module)`` may raise ImportError or RuntimeError to refuse a module that loaded (e.g.
    built against another library version). Nothing is imported when the build has no extension.
    """
    if BUILD_STATE != "built":
        return None, BUILD_REASON
    try:
        for package in preload:
            importlib.import_module(package)
        module = importlib.import_module(name)
        if check is not None:
            check(module)
    except (ImportError, RuntimeError) as err:
        return None, f"{type(err).__name__}: {err}"
    return module, None


OSQP_LIBRARY: str | None = None  # the osqp package's extension module, whose C API the native solvers call
OSQP_VERSION: str | None = None  # the version of that OSQP C library


def _load_osqp(module: ModuleType) -> None:
    # OSQP's C API is taken from the very library the osqp package runs.
    global OSQP_LIBRARY, OSQP_VERSION
    osqp_ext = importlib.import_module("osqp.ext_builtin")
    OSQP_VERSION = module.load_osqp(osqp_ext.__file__)
    OSQP_LIBRARY = osqp_ext.__file__


# pinocchio's Python package loads libpinocchio_*, which the extension links.
_native, IMPORT_ERROR = load_extension("controllers.native._native", _load_osqp, preload=("pinocchio",))
AVAILABLE = _native is not None


def require_native() -> ModuleType:
    """Return the compiled module, or raise ImportError saying why the native backend is missing."""
    if _native is None:
        raise ImportError(
            f"the native backend of the control stack is not available ({IMPORT_ERROR}); "
            "rebuild it with `pip install -e .` (needs g++ and cmake) or use backend='python'"
        )
    return _native
