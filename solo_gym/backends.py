"""The old name of :mod:`solo_gym.executors` (where the episodes of ``compare`` and ``sweep`` run).

Kept for one version: import from :mod:`solo_gym.executors`, whose classes are named for what they
are (``LocalExecutor``, ``RayExecutor``, ...); "backend" in this package is the control stack's.
"""

from solo_gym.executors import (  # noqa: F401  (re-exported under their old names)
    EXECUTORS as BACKEND_NAMES,
)
from solo_gym.executors import (
    MAX_ATTEMPTS,
    RAY_INSTALL_HINT,
    available_cores,
    import_ray,
)
from solo_gym.executors import Executor as Backend
from solo_gym.executors import ExecutorUnavailable as BackendUnavailable
from solo_gym.executors import LocalExecutor as LocalBackend
from solo_gym.executors import RayExecutor as RayBackend
from solo_gym.executors import make_executor as make_backend

__all__ = [
    "BACKEND_NAMES",
    "MAX_ATTEMPTS",
    "RAY_INSTALL_HINT",
    "Backend",
    "BackendUnavailable",
    "LocalBackend",
    "RayBackend",
    "available_cores",
    "import_ray",
    "make_backend",
]
