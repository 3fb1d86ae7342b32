"""Centroidal MPC variants of paper §IV (Table I) and registered ones, chosen by name from :data:`VARIANTS`.

Each variant implements :class:`~controllers.mpc.base.MPCVariant` and is built by
:func:`make_mpc` from a :class:`~controllers.mpc.base.CentroidalBody`.

Your own variant, in one line::

    controllers.mpc.register("soft-yaw", "my_package.my_module:SoftYawMPC")

or, so that every process finds it (``solo-gym`` itself, compare's worker processes, Ray tasks
on a cluster where the package is installed), as an entry point of your package's metadata::

    [project.entry-points."solo_gym.mpc_variants"]
    soft-yaw = "my_package.my_module:SoftYawMPC"

Then ``gym.make("solo_gym/Solo12-v0", controller="soft-yaw")``, ``solo-gym run --controller
soft-yaw`` and ``solo-gym compare --variants linear,soft-yaw`` run it (compare and sweep hand a
:func:`register`-ed name to their workers with each episode). A registered class declares what
the stack needs as class attributes (:func:`controllers.mpc.base.variant_declaration`:
``optimises_footsteps``, ``solve_latency``, optionally ``horizon``) and its period is solved in
Python on either stack backend (the one-call native step is the built-in variants'). Example:
:class:`controllers.mpc.examples.SteadyLinearMPC`. A registration that cannot be used raises an
error naming it (the name, its target and where it was declared) when it is asked for.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import replace
from importlib.metadata import entry_points

from controllers.config import MPCConfig, StackConfig
from controllers.mpc.base import CentroidalBody, MPCVariant, VariantDeclaration, variant_declaration

BUILTIN_VARIANTS = ("linear", "nonlinear", "footsteps")  # the paper's (Table I)
ENTRY_POINT_GROUP = "solo_gym.mpc_variants"
# name -> (module, class); imported on use so one variant's solver is not needed by another.
VARIANTS: dict[str, tuple[str, str]] = {
    "linear": ("controllers.mpc.linear", "LinearMPC"),
    "nonlinear": ("controllers.mpc.nonlinear", "NonlinearMPC"),
    "footsteps": ("controllers.mpc.footsteps", "FootstepsMPC"),
}
# A variant name is also a row label (VARIANT@NAME=VALUE, VARIANT+POLICY, comma-separated lists):
# letters, digits, "-", "_" and ".", starting with a letter.
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_.-]*")
_TARGET = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")
_origins: dict[str, str] = {}  # registered name -> where it was declared (for error messages)
_broken: dict[str, str] = {}  # entry-point name -> why it cannot be registered
_discovered = False


def register(name: str, target: str, origin: str = "controllers.mpc.register") -> None:
    """Register the MPC variant class ``target`` ("package.module:Class") under ``name``.

    The class is imported when the variant is first built (:func:`variant_class`). Registering a
    name again with the same target does nothing; ValueError for a malformed name or target, a
    built-in name, or a name already registered to another class.
    """
    _discover()
    _register(name, target, origin)


def _register(name: str, target: str, origin: str) -> None:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            f"MPC variant name must be letters, digits, '-', '_' or '.', starting with a letter, got {name!r}"
        )
    if not isinstance(target, str) or not _TARGET.fullmatch(target.strip()):
        raise ValueError(f"MPC variant {name!r} ({origin}): target must be 'package.module:Class', got {target!r}")
    module, cls = target.strip().split(":")
    if name in BUILTIN_VARIANTS:
        raise ValueError(f"MPC variant {name!r} ({origin}) is built in: choose another name for {target!r}")
    if name in VARIANTS and VARIANTS[name] != (module, cls):
        held = ":".join(VARIANTS[name])
        raise ValueError(
            f"MPC variant {name!r} is already registered to {held} ({_origins.get(name, 'earlier')}); "
            f"{origin} registers {target!r}: choose another name"
        )
    VARIANTS[name] = (module, cls)
    _origins.setdefault(name, origin)


def _discover() -> None:
    """Register the ``solo_gym.mpc_variants`` entry points of the installed packages (once per process)."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(entry, "dist", None)
        origin = f"entry point of {dist.name} {dist.version}" if dist is not None else "entry point"
        try:
            _register(entry.name, entry.value, origin)
        except ValueError as err:
            _broken[entry.name] = (
                f"the {ENTRY_POINT_GROUP} entry point {entry.name!r} = {entry.value!r} is broken: {err}"
            )


def variant_names() -> tuple[str, ...]:
    """Return the names of every variant: the built-ins, then the registered ones (broken ones too)."""
    _discover()
    return (*VARIANTS, *(name for name in _broken if name not in VARIANTS))


def check_variant(name: str) -> str:
    """Return ``name`` if it is a known variant, else raise ValueError listing the valid ones (or its breakage)."""
    _discover()
    if name in _broken and name not in VARIANTS:
        raise ValueError(_broken[name])
    if name not in VARIANTS:
        raise ValueError(f"unknown MPC variant {name!r}; valid: {', '.join(variant_names())}")
    return name


def registration(name: str) -> str | None:
    """Return "module:Class" of a registered (not built-in) variant, None for a built-in one."""
    if check_variant(name) in BUILTIN_VARIANTS:
        return None
    return ":".join(VARIANTS[name])


def variant_class(name: str) -> type:
    """Import and return the class of variant ``name``, its declarations checked.

    ImportError naming the variant, its target and where it was declared if it cannot be imported;
    TypeError if the class is no MPC variant (see :func:`~controllers.mpc.base.variant_declaration`).
    """
    module, cls = VARIANTS[check_variant(name)]
    where = f"({module}:{cls}, {_origins.get(name, 'built in')})"
    try:
        found = importlib.import_module(module)
        for part in cls.split("."):
            found = getattr(found, part)
    except ImportError as err:
        raise ImportError(f"MPC variant {name!r} cannot be imported {where}: {type(err).__name__}: {err}") from err
    except AttributeError as err:
        raise ImportError(f"MPC variant {name!r} cannot be imported {where}: {module} has no {cls}") from err
    if name not in BUILTIN_VARIANTS:
        variant_declaration(found, f"MPC variant {name!r} {where}")  # TypeError saying what is missing
    return found


def declaration(name: str) -> VariantDeclaration:
    """Return what variant ``name`` declares to the stack (built-ins: their latency is StackConfig's)."""
    cls = variant_class(name)
    if name in BUILTIN_VARIANTS:
        return VariantDeclaration(bool(getattr(cls, "optimises_footsteps", False)), None, None)
    return variant_declaration(cls, f"MPC variant {name!r}")


def variant_stack_config(name: str, config: StackConfig) -> StackConfig:
    """Return ``config`` with what a registered variant declares: its solve delay, its horizon.

    The delay is added to ``config.latency`` unless the config names the variant already (a tuned
    latency); a declared horizon replaces ``config.mpc.horizon``. Built-in variants: ``config``.
    """
    if check_variant(name) in BUILTIN_VARIANTS:
        return config
    declared = declaration(name)
    changes = {}
    if name not in config.latency:
        if declared.solve_latency is None:
            raise ValueError(
                f"StackConfig.latency has no solve delay for variant {name!r} and its class declares no "
                "solve_latency: declare solve_latency (seconds) on the class, or give StackConfig(latency=...)"
            )
        changes["latency"] = {**config.latency, name: declared.solve_latency}
    if declared.horizon is not None and declared.horizon != config.mpc.horizon:
        changes["mpc"] = replace(config.mpc, horizon=declared.horizon)
    return replace(config, **changes) if changes else config


def build_variant(name: str, config: MPCConfig, body: CentroidalBody, **options) -> MPCVariant:
    """Build the variant ``name`` with its reference solver; ``options`` go to its constructor."""
    mpc = variant_class(name).from_body(config, body, **options)
    if name not in BUILTIN_VARIANTS and getattr(mpc, "horizon", None) != config.horizon:
        raise ValueError(
            f"MPC variant {name!r} built a horizon of {getattr(mpc, 'horizon', None)!r} nodes for a config of "
            f"{config.horizon}: build it from config.horizon (or declare its horizon on the class)"
        )
    return mpc


def make_mpc(
    name: str, config: MPCConfig, body: CentroidalBody, stack_backend: str | None = None, **options
) -> MPCVariant:
    """Build the MPC variant ``name`` ("linear", "nonlinear", "footsteps" or a registered one) for ``body``.

    ``stack_backend``: None builds the reference variant (:func:`build_variant`); "python" or
    "native" the variant with that control-stack backend's solver, chosen by
    :func:`controllers.backend.make_mpc` (a registered variant: its own class on both). ``options``
    go to the variant's constructor (e.g. ``solver`` for the DDP variants: "numpy", "crocoddyl"
    or "native").
    """
    if stack_backend is None:
        return build_variant(name, config, body, **options)
    from controllers.backend import make_mpc as make_backend_mpc  # the one place that says "native"

    check_variant(name)
    return make_backend_mpc(name, config, body, stack_backend, **options)
