"""Native (C++) backend of the control stack: the Python blocks of ``controllers`` block for block.

The C++ sources (``controllers/native/src``) mirror ``estimator.py``, ``gait.py``,
``footsteps.py``, ``swing.py``, ``wbc.py`` and the per-tick part of ``stack.py`` with the same
names; the Python modules stay the readable reference and the oracle the tests hold this
backend to. The extension is built by ``pip install -e .`` (scikit-build-core, nanobind, the C++
pinocchio of the ``pin`` wheel, OSQP's C library of the ``osqp`` wheel); ``SOLO_GYM_NATIVE=0 pip
install -e .`` installs without it, and the Python backend then runs alone.

:func:`resolve_backend` picks the backend: ``"native"`` when built, else ``"python"``; the
environment variable ``SOLO_GYM_BACKEND`` (``python`` or ``native``) overrides that default.
"""

from __future__ import annotations

import importlib
import os

BACKENDS = ("python", "native")
BACKEND_ENV = "SOLO_GYM_BACKEND"

try:
    from controllers.native import _build

    BUILD_STATE, BUILD_REASON = _build.STATE, _build.REASON
except ImportError:  # a source tree that pip never built (e.g. PYTHONPATH only)
    BUILD_STATE, BUILD_REASON = "unavailable", "not built: install the project with pip install -e ."

_native = None
IMPORT_ERROR: str | None = None
OSQP_LIBRARY: str | None = None  # the osqp package's extension module, whose C API the native solvers call
OSQP_VERSION: str | None = None  # the version of that OSQP C library
if BUILD_STATE == "built":
    try:
        # pinocchio's Python package loads libpinocchio_* (the extension links them); OSQP's C API
        # is taken from the very library the osqp package runs.
        importlib.import_module("pinocchio")
        osqp_ext = importlib.import_module("osqp.ext_builtin")
        _native = importlib.import_module("controllers.native._native")
        OSQP_VERSION = _native.load_osqp(osqp_ext.__file__)
        OSQP_LIBRARY = osqp_ext.__file__
    except (ImportError, RuntimeError) as err:
        _native = None
        OSQP_LIBRARY = OSQP_VERSION = None
        IMPORT_ERROR = f"{type(err).__name__}: {err}"
else:
    IMPORT_ERROR = BUILD_REASON

AVAILABLE = _native is not None


def require_native():
    """Return the compiled module, or raise ImportError saying why the native backend is missing."""
    if _native is None:
        raise ImportError(
            f"the native backend of the control stack is not available ({IMPORT_ERROR}); "
            "rebuild it with `pip install -e .` (needs g++ and cmake) or use backend='python'"
        )
    return _native


def resolve_backend(backend: str | None) -> str:
    """Return "python" or "native" for a requested backend (None: the default, see the module docstring)."""
    if backend is None:
        backend = os.environ.get(BACKEND_ENV) or ("native" if AVAILABLE else "python")
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if backend == "native":
        require_native()
    return backend
