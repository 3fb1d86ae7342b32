"""Centroidal MPC variants of paper §IV (Table I), chosen by name from :data:`VARIANTS`.

Each variant implements :class:`~controllers.mpc.base.MPCVariant` and is built by
:func:`make_mpc` from a :class:`~controllers.mpc.base.CentroidalBody`.
"""

from __future__ import annotations

import importlib

from controllers.config import MPCConfig
from controllers.mpc.base import CentroidalBody, MPCVariant

# name -> (module, class); imported on use so one variant's solver is not needed by another.
VARIANTS: dict[str, tuple[str, str]] = {
    "linear": ("controllers.mpc.linear", "LinearMPC"),
    "nonlinear": ("controllers.mpc.nonlinear", "NonlinearMPC"),
    "footsteps": ("controllers.mpc.footsteps", "FootstepsMPC"),
}


def check_variant(name: str) -> str:
    """Return ``name`` if it is a known variant, else raise ValueError listing the valid ones."""
    if name not in VARIANTS:
        raise ValueError(f"unknown MPC variant {name!r}; valid: {', '.join(VARIANTS)}")
    return name


def make_mpc(
    name: str, config: MPCConfig, body: CentroidalBody, stack_backend: str | None = None, **options
) -> MPCVariant:
    """Build the MPC variant ``name`` ("linear", "nonlinear" or "footsteps") for ``body``.

    ``stack_backend``: the control stack's, "python" or "native"; a variant with solver backends
    of its own (``STACK_BACKENDS``: the DDP variants' numpy or native DDP) takes the matching one
    unless ``options`` name it. None: the variant's default. ``options`` go to the variant's
    constructor (e.g. ``backend`` for the DDP variants).
    """
    module, cls = VARIANTS[check_variant(name)]
    variant = getattr(importlib.import_module(module), cls)
    backends = getattr(variant, "STACK_BACKENDS", None)
    if stack_backend is not None and backends is not None and "backend" not in options:
        if stack_backend not in backends:
            raise ValueError(f"unknown stack backend {stack_backend!r}; valid: {', '.join(backends)}")
        options["backend"] = backends[stack_backend]
    return variant.from_body(config, body, **options)
