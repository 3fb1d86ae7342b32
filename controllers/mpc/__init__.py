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


def build_variant(name: str, config: MPCConfig, body: CentroidalBody, **options) -> MPCVariant:
    """Build the variant ``name`` with its reference solver; ``options`` go to its constructor."""
    module, cls = VARIANTS[check_variant(name)]
    variant = getattr(importlib.import_module(module), cls)
    return variant.from_body(config, body, **options)


def make_mpc(
    name: str, config: MPCConfig, body: CentroidalBody, stack_backend: str | None = None, **options
) -> MPCVariant:
    """Build the MPC variant ``name`` ("linear", "nonlinear" or "footsteps") for ``body``.

    ``stack_backend``: None builds the reference variant (:func:`build_variant`); "python" or
    "native" the variant with that control-stack backend's solver, chosen by
    :func:`controllers.backend.make_mpc`. ``options`` go to the variant's constructor (e.g.
    ``backend`` for the DDP variants: "numpy", "crocoddyl" or "native").
    """
    if stack_backend is None:
        return build_variant(name, config, body, **options)
    from controllers.backend import make_mpc as make_backend_mpc  # the one place that says "native"

    check_variant(name)
    return make_backend_mpc(name, config, body, stack_backend, **options)
