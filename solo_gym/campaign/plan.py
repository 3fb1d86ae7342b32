"""The job plan of a campaign: its planned episodes, the rows beside the MPC variants, the checks before a run.

A campaign (a comparison, :mod:`solo_gym.compare`, or a sweep, :mod:`solo_gym.sweep`) is a list of
:class:`PlannedEpisode`: a scenario case, a seed and a row. Rows are MPC variants, tuned rows (a
variant with changed stack settings, :class:`TunedRow`) and footstep-policy rows (:class:`PolicyRow`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from controllers.mpc import variant_names
from solo_gym.episodes import EpisodeSpec

# Stack settings a tuned row may change (EpisodeSpec fields): gains and delays in seconds, and
# switches (0 or 1). foothold_map=1 hands the stack the field's foothold map on the scenarios
# with a field (stones, gaps); on other ground there is nothing to map and the row runs as its base.
TUNABLE = ("k_feedback", "latency", "foothold_map")
SWITCHES = ("foothold_map",)


@dataclass(frozen=True)
class PolicyRow:
    """A learned footstep policy run as a row of the comparison, on its base variant's stack."""

    label: str  # e.g. "linear+bc_footsteps": the record's variant, never an MPC variant's name
    base: str  # the MPC variant it was trained on (``solo_gym.policy.load_policy(path).controller``)
    path: str  # the policy.zip, or the directory holding one
    kind: str = ""  # how it was trained, e.g. "ppo, a correction of a dagger policy" (the report says it)


def policy_kind(policy) -> str:
    """Return how ``policy`` (a :class:`solo_gym.policy.Policy`) was trained, and what it corrects, in words."""
    kinds = []
    while policy is not None:
        kinds.append(str(policy.meta.get("kind", "unknown")))
        policy = policy.base
    return ", a correction of ".join(f"a {k} policy" if i else k for i, k in enumerate(kinds))


def policy_label(path: str | os.PathLike, base: str) -> str:
    """Return "<base>+<name>", the name being the policy's directory (or its file's stem)."""
    path = Path(path)
    name = path.name if path.is_dir() else (path.parent.name if path.stem == "policy" else path.stem)
    return f"{base}+{name or path.stem}"


def policy_rows(paths: Sequence[str | os.PathLike]) -> list[PolicyRow]:
    """Load each footstep policy and return its row; ValueError if one cannot run in a comparison.

    A policy must load (:func:`solo_gym.policy.load_policy`), observe the footstep observation of the env
    (:mod:`solo_gym.footstep_obs`) and have a label unlike every other row's.
    """
    from solo_gym.footstep_obs import FOOTSTEP_OBS_DIM
    from solo_gym.policy import load_policy

    rows: list[PolicyRow] = []
    for path in paths:
        try:
            policy = load_policy(path)
        except (OSError, ValueError, KeyError) as err:
            raise ValueError(f"--policy {str(path)!r}: {err}") from err
        if policy.controller not in variant_names():
            raise ValueError(
                f"--policy {str(path)!r} was trained on the base {policy.controller!r}; "
                f"expected one of {', '.join(variant_names())}"
            )
        if policy.obs_dim != FOOTSTEP_OBS_DIM:
            raise ValueError(
                f"--policy {str(path)!r} expects {policy.obs_dim} observation values; the env's footstep "
                f"observation has {FOOTSTEP_OBS_DIM}: it was trained on another observation"
            )
        row = PolicyRow(policy_label(path, policy.controller), policy.controller, str(path), policy_kind(policy))
        if any(r.label == row.label for r in rows):
            raise ValueError(f"two policies have the row label {row.label!r}: rename one of the folders or files")
        rows.append(row)
    return rows


@dataclass(frozen=True)
class TunedRow:
    """An MPC variant with changed stack settings, run as a row of the comparison.

    ``overrides`` are (name, value) pairs of :data:`TUNABLE` EpisodeSpec fields, e.g.
    (("k_feedback", 0.16),): the heuristic gain of eq. 11 at 0.16 s instead of 0.03 s. They replace
    the scenario's own value (a tuned latency replaces the latency scenario's grid).
    """

    label: str  # e.g. "linear@k_feedback=0.16"
    base: str  # the MPC variant
    overrides: tuple[tuple[str, float], ...]


def tuned_row(text: str) -> TunedRow:
    """Parse "VARIANT@NAME=VALUE[,NAME=VALUE...]" (NAME in TUNABLE, a switch 0 or 1) into a row.

    Raises ValueError saying what is wrong.
    """
    base, sep, rest = text.strip().partition("@")
    expected = f"expected VARIANT@NAME=VALUE[,NAME=VALUE...] with NAME one of {', '.join(TUNABLE)}"
    if not sep or base not in variant_names() or not rest:
        raise ValueError(f"--tuned {text!r}: {expected} and VARIANT one of {', '.join(variant_names())}")
    overrides: dict[str, float] = {}
    for item in rest.split(","):
        name, eq, value = item.strip().partition("=")
        if not eq or name not in TUNABLE:
            raise ValueError(f"--tuned {text!r}: unknown setting {name!r}; {expected}")
        if name in SWITCHES:
            if value.strip() not in ("0", "1"):
                raise ValueError(f"--tuned {text!r}: {name} is a switch, 0 or 1, got {value!r}")
            overrides[name] = float(value)
            continue
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"--tuned {text!r}: {name} must be a number (seconds), got {value!r}") from None
        try:  # the spec's own check: finite, >= 0
            EpisodeSpec(**{name: number})
        except (TypeError, ValueError) as err:
            raise ValueError(f"--tuned {text!r}: {err}") from None
        overrides[name] = number
    label = f"{base}@" + ",".join(f"{k}={v:g}" for k, v in overrides.items())
    return TunedRow(label, base, tuple(overrides.items()))


def describe_override(name: str, value: float) -> str:
    """Return a tuned setting in words for the report, e.g. "k_feedback = 0.16 s", "the foothold map"."""
    if name == "foothold_map":
        return "the foothold map (on fields)" if value else "no foothold map"
    return f"{name} = {value:g} s"


def tuned_spec(spec: EpisodeSpec, overrides: Sequence[tuple[str, float]]) -> EpisodeSpec:
    """Return ``spec`` with a tuned row's settings: numbers as given, foothold_map=1 where the ground has a field."""
    changes: dict[str, object] = {}
    for name, value in overrides:
        if name in SWITCHES:
            if value and spec.terrain.layout() is not None:
                changes[name] = True
        else:
            changes[name] = value
    return replace(spec, **changes)


@dataclass(frozen=True)
class PlannedEpisode:
    """One planned episode: a scenario case, a seed and a variant."""

    scenario: str
    case: str
    seed: int
    spec: EpisodeSpec
    variant: str  # an MPC variant, or the label of a tuned or policy row
    policy: PolicyRow | None = None
    base_variant: str | None = None  # the MPC variant a tuned or policy row runs on (None: ``variant``)

    @property
    def key(self) -> str:
        """Key of the result (spec + variant): cases with one spec share it."""
        return self.spec.key(self.variant)


def parse_names(text: str | Sequence[str], valid: Sequence[str], what: str, allow_all: bool = False) -> list[str]:
    """Return the comma-separated names in ``text``, checked against ``valid`` ("all": every one)."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else [str(n).strip() for n in text]
    names = [n for n in names if n]
    if allow_all and names == ["all"]:
        return list(valid)
    if not names:
        raise ValueError(f"no {what} given; expected a comma-separated list of: {', '.join(valid)}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        extra = " or 'all'" if allow_all else ""
        raise ValueError(f"unknown {what} {', '.join(map(repr, unknown))}; valid: {', '.join(valid)}{extra}")
    return list(dict.fromkeys(names))  # unique, in the given order


def check_variant_available(variant: str) -> str | None:
    """Return None if ``variant`` can be built, else a message saying why not (naming it)."""
    from controllers.mpc import variant_class

    try:
        variant_class(variant)
    except (ValueError, ImportError, TypeError, SyntaxError) as err:  # unknown, broken or no MPC variant
        return str(err)
    try:
        import gymnasium as gym

        import solo_gym

        gym.make(solo_gym.ENV_ID, controller=variant, episode_duration=0.1).close()
    except Exception as err:  # any construction failure makes the variant unavailable: say why
        return f"variant {variant!r} cannot be built: {type(err).__name__}: {err}"
    return None


def check_output_dir(out: str | os.PathLike) -> Path:
    """Create ``out`` if needed and check that files can be written there; return it.

    Raises ValueError saying what went wrong (a file in the way, no permission, ...).
    """
    path = Path(out)
    probe = path / ".write-test"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe.write_text("ok", encoding="utf-8")
        probe.unlink()
    except OSError as err:
        raise ValueError(f"--out must be a writable directory, got {str(path)!r}: {err.strerror or err}") from err
    return path
