"""The parameters a sweep can vary, and grids of their values from ``--param`` or a TOML file.

A :class:`Grid` is a named cartesian product of parameter values; each combination is a *cell*.
Values are given as a list (``payload=0,0.5,1``) or an inclusive range ``start:stop:step``
(``push_force=20:40:5``). A TOML file holds either one grid at its top level or several named
ones under ``[grid.NAME]`` (one-factor-at-a-time sweeps in one run)::

    [grid.payload]
    payload = [0, 1, 2]          # kg
    [grid.push]
    push_phase = "0:6:2"
    push_force = {start = 20, stop = 40, step = 10}

Every check runs here, before any episode: unknown parameters, empty ranges, non-numeric values
or bounds, values outside a parameter's domain, and grids of more than :data:`MAX_CELLS` cells
(unless confirmed) raise ValueError saying what was expected and what came.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import product
from typing import Any

from solo_gym.episodes import GAIT_PHASES, MAX_MAP_ERROR

MAX_CELLS = 100_000  # cells of all grids together above which a sweep needs confirming (--yes)
MAX_RANGE_VALUES = 10_000  # values one range may expand to
DEFAULT_GRID = "grid"  # name of a grid given by --param or at the top level of a file
# A grid's name starts the names of its plot files in --out: a plain file name, no folders.
GRID_NAME = re.compile(r"[A-Za-z0-9_.-]+")


@dataclass(frozen=True)
class Parameter:
    """One episode or controller parameter a sweep can vary."""

    name: str
    unit: str  # "" for a plain number
    description: str
    low: float | None = None  # smallest allowed value (None: unbounded)
    high: float | None = None
    low_open: bool = False  # low itself excluded
    integer: bool = False
    # +1: larger values are harder (the breaking point is the largest survived), -1: smaller are
    # harder, 0: neither (no breaking point, only maps).
    harder: int = 0

    def check(self, value: Any) -> float:
        """Return ``value`` as a float, or raise ValueError if it is not one of this parameter's values."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{self.name}: expected a finite number{self._unit_text}, got {value!r}")
        value = float(value)
        if self.integer and value != int(value):
            raise ValueError(f"{self.name}: expected a whole number, got {value:g}")
        too_low = self.low is not None and (value <= self.low if self.low_open else value < self.low)
        if too_low or (self.high is not None and value > self.high):
            raise ValueError(f"{self.name}: expected a value in {self.domain}, got {value:g}")
        return value

    @property
    def _unit_text(self) -> str:
        return f" ({self.unit})" if self.unit else ""

    @property
    def domain(self) -> str:
        """Return the allowed values as text, e.g. "(0, inf)"."""
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return (
            f"{'(' if self.low_open or self.low is None else '['}{low}, {high}{']' if self.high is not None else ')'}"
        )

    @property
    def label(self) -> str:
        """Return the axis label, e.g. "payload (kg)"."""
        return f"{self.name}{self._unit_text}"


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter("payload", "kg", "point mass at the base origin, unknown to the controller", low=0.0, harder=+1),
        Parameter("payload_x", "m", "forward offset of the payload from the base origin", low=-0.3, high=0.3),
        Parameter("friction", "", "floor sliding friction", low=0.0, low_open=True, high=10.0, harder=-1),
        Parameter("roughness", "m", "highest bump of a seeded bumpy ground (0: flat)", low=0.0, high=0.1, harder=+1),
        Parameter("push_force", "N", "lateral-by-default push on the base, 0.1 s (0: none)", low=0.0, harder=+1),
        Parameter(
            "push_direction", "deg", "push direction in the yaw frame (0 forward, 90 left)", low=-360.0, high=360.0
        ),
        Parameter(
            "push_phase", "", "gait phase of the push onset (0..7)", low=0.0, high=GAIT_PHASES - 1.0, integer=True
        ),
        Parameter("latency", "s", "MPC solve delay, every variant", low=0.0, high=1.0, harder=+1),
        Parameter(
            "speed",
            "m/s",
            "forward speed of the walk's plateau (walk, stones, gaps)",
            low=0.0,
            high=5.0,
            low_open=True,
            harder=+1,
        ),
        Parameter("k_feedback", "s", "Raibert feedback gain k of paper eq. 11 (paper: 0.03 s)", low=0.0, high=1.0),
        # Fields (stones, gaps scenarios): the field's parameters (solo_gym.terrain checks what can be laid
        # out) and the foothold map's error.
        Parameter(
            "gap", "m", "gaps: width of each gap; stones: free space between stones", low=0.0, low_open=True, harder=+1
        ),
        Parameter("spacing", "m", "gaps: from one gap to the next", low=0.0, low_open=True),
        Parameter("stone_size", "m", "stones: side of a square top", low=0.0, low_open=True, harder=-1),
        Parameter("jitter", "m", "stones: largest offset of a stone in x and in y", low=0.0, harder=+1),
        Parameter(
            "map_error",
            "m",
            "shift of the foothold map, in a direction drawn from the seed (rows with the map)",
            low=0.0,
            high=MAX_MAP_ERROR,
            harder=+1,
        ),
    )
}
PARAMETER_NAMES = tuple(PARAMETERS)


def parameter(name: str) -> Parameter:
    """Return the parameter ``name``, or raise ValueError listing the valid ones."""
    if name not in PARAMETERS:
        raise ValueError(f"unknown sweep parameter {name!r}; valid: {', '.join(PARAMETER_NAMES)}")
    return PARAMETERS[name]


@dataclass(frozen=True)
class Grid:
    """A named cartesian product of parameter values (axes in the given order)."""

    name: str
    axes: tuple[tuple[str, tuple[float, ...]], ...]  # (parameter, values) per axis

    @property
    def names(self) -> tuple[str, ...]:
        """Return the parameter of each axis."""
        return tuple(name for name, _ in self.axes)

    @property
    def n_cells(self) -> int:
        """Return the number of cells (1 without axes: the scenario as it is)."""
        return math.prod(len(values) for _, values in self.axes)

    def cells(self) -> Iterator[dict[str, float]]:
        """Yield each cell as {parameter: value}, the last axis varying fastest."""
        for values in product(*(values for _, values in self.axes)):
            yield dict(zip(self.names, values, strict=True))

    def values(self, name: str) -> tuple[float, ...]:
        """Return the values of axis ``name``."""
        return dict(self.axes)[name]


def check_grid_name(name: Any, where: str = "grid") -> str:
    """Return ``name`` if it is a plain grid name (letters, digits, ``_ . -``; not ``.`` or ``..``).

    Raises ValueError otherwise: the name starts the names of the grid's plot files.
    """
    if not isinstance(name, str) or not GRID_NAME.fullmatch(name) or name in (".", ".."):
        raise ValueError(
            f"{where}: a grid name must be a plain name of letters, digits, '_', '.' or '-' "
            f"(it names the grid's plot files in the output folder), got {name!r}"
        )
    return name


def cell_name(cell: Mapping[str, float]) -> str:
    """Return the case name of a cell, e.g. "payload=1.5,push_force=30" ("baseline" without axes)."""
    return ",".join(f"{k}={v:g}" for k, v in cell.items()) or "baseline"


# --- values -------------------------------------------------------------------------------------
def _number(text: Any, name: str, what: str) -> float:
    if isinstance(text, bool):
        raise ValueError(f"{name}: {what} must be a number, got {text!r}")
    if isinstance(text, (int, float)):
        return float(text)
    try:
        return float(str(text).strip())
    except ValueError:
        raise ValueError(f"{name}: {what} must be a number, got {text!r}") from None


def expand_range(name: str, start: Any, stop: Any, step: Any = None, num: Any = None) -> list[float]:
    """Return start, start+step, ... up to stop inclusive (or ``num`` evenly spaced values).

    At most :data:`MAX_RANGE_VALUES` values, checked before any is made.
    """
    a, b = _number(start, name, "range start"), _number(stop, name, "range stop")
    if (step is None) == (num is None):
        raise ValueError(f"{name}: a range needs exactly one of step or num, e.g. {name}=0:2:0.5")
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(b - a)):
        raise ValueError(f"{name}: a range needs finite bounds (their difference too), got start {a:g}, stop {b:g}")
    if num is not None:
        count = _number(num, name, "num")
        if not math.isfinite(count) or count != int(count) or count < 1:
            raise ValueError(f"{name}: num must be a whole number >= 1, got {num!r}")
        if count > MAX_RANGE_VALUES:
            raise ValueError(f"{name}: a range of num = {count:g} values; at most {MAX_RANGE_VALUES}")
        count = int(count)
        if count == 1:
            return [a]
        return [a + (b - a) * i / (count - 1) for i in range(count)]
    d = _number(step, name, "range step")
    if not (d > 0 and math.isfinite(d)):
        raise ValueError(f"{name}: a range needs finite bounds and a step > 0, got {start}:{stop}:{step}")
    if b < a:
        raise ValueError(f"{name}: empty range {a:g}:{b:g}:{d:g} (stop below start)")
    steps = (b - a) / d  # inf for a tiny step: too many values, like any count over the limit
    count = int(math.floor(steps + 1e-9)) + 1 if steps < MAX_RANGE_VALUES else None
    if count is None or count > MAX_RANGE_VALUES:
        if not math.isfinite(steps):
            many = "infinitely many"
        else:
            many = f"{math.floor(steps + 1e-9) + 1}" if steps < 1e12 else f"about {steps:.3g}"
        raise ValueError(f"{name}: the range {a:g}:{b:g}:{d:g} has {many} values; at most {MAX_RANGE_VALUES}")
    return [round(a + i * d, 12) for i in range(count)]


def parse_values(name: str, spec: Any) -> tuple[float, ...]:
    """Return the checked values of parameter ``name`` from text ("v1,v2" or "start:stop:step"), a number,
    a list of numbers, or a table {start, stop, step | num}."""
    param = parameter(name)
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"start", "stop", "step", "num"}
        if unknown or "start" not in spec or "stop" not in spec:
            raise ValueError(f"{name}: a range table has start, stop and step (or num), got {dict(spec)!r}")
        raw: list[Any] = expand_range(name, spec["start"], spec["stop"], spec.get("step"), spec.get("num"))
    elif isinstance(spec, str):
        text = spec.strip()
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError(f"{name}: a range is start:stop:step, got {text!r}")
            raw = expand_range(name, *parts)
        else:
            raw = [v for v in (p.strip() for p in text.split(",")) if v]
    elif isinstance(spec, (list, tuple)):
        raw = list(spec)
    else:
        raw = [spec]
    if not raw:
        raise ValueError(f"{name}: no values given; expected e.g. {name}=v1,v2 or {name}=start:stop:step")
    values = [param.check(_number(v, name, "a value")) for v in raw]
    return tuple(dict.fromkeys(values))  # a value given twice is one cell


def parse_param(text: str) -> tuple[str, tuple[float, ...]]:
    """Return (name, values) of a ``--param NAME=v1,v2,...`` (or ``NAME=start:stop:step``) argument."""
    name, sep, values = str(text).partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--param expects NAME=v1,v2,... or NAME=start:stop:step, got {text!r}")
    return name, parse_values(name, values)


def _axes(items: Sequence[tuple[str, tuple[float, ...]]], where: str) -> tuple[tuple[str, tuple[float, ...]], ...]:
    names = [name for name, _ in items]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"{where}: parameter(s) {', '.join(repeated)} given more than once")
    return tuple(items)


def load_grid_file(path: str | os.PathLike) -> list[Grid]:
    """Return the grids of a TOML file (one at the top level, or several under ``[grid.NAME]``)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ImportError as err:
            raise ValueError("reading a TOML grid needs Python >= 3.11 (or the tomli package)") from err
    where = f"grid file {os.fspath(path)!r}"
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as err:
        raise ValueError(f"{where} cannot be read: {err.strerror or err}") from err
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{where} is not valid TOML: {err}") from err
    tables = data.pop("grid", None)
    grids = []
    if data:
        grids.append(Grid(DEFAULT_GRID, _file_axes(data, where)))
    if tables is not None:
        if not isinstance(tables, Mapping) or not all(isinstance(t, Mapping) for t in tables.values()):
            raise ValueError(f"{where}: [grid.NAME] sections must be tables of parameters")
        for name, table in tables.items():
            check_grid_name(name, where)
            if name == DEFAULT_GRID and grids:
                raise ValueError(f"{where}: a grid named {DEFAULT_GRID!r} clashes with the top-level parameters")
            grids.append(Grid(name, _file_axes(table, f"{where} [grid.{name}]")))
    if not grids:
        raise ValueError(f"{where} defines no parameters; expected e.g. payload = [0, 1, 2]")
    return grids


def _file_axes(table: Mapping[str, Any], where: str) -> tuple[tuple[str, tuple[float, ...]], ...]:
    items = []
    for name, spec in table.items():
        try:
            items.append((name, parse_values(name, spec)))
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None
    if not items:
        raise ValueError(f"{where}: no parameters")
    return _axes(items, where)


def build_grids(
    params: Sequence[str] = (), grid_file: str | os.PathLike | None = None, confirmed: bool = False
) -> list[Grid]:
    """Return the grids of a sweep: those of ``grid_file``, each crossed with the ``--param`` axes.

    A ``--param`` naming an axis of the file replaces its values. Without a file the ``--param``
    axes make one grid. Raises ValueError for a bad spec, or more than MAX_CELLS cells unless
    ``confirmed``.
    """
    extra = _axes([parse_param(p) for p in params], "--param")
    if grid_file is not None:
        grids = [
            Grid(
                g.name,
                tuple((n, dict(extra).get(n, v)) for n, v in g.axes) + tuple(a for a in extra if a[0] not in g.names),
            )
            for g in load_grid_file(grid_file)
        ]
    elif extra:
        grids = [Grid(DEFAULT_GRID, extra)]
    else:
        raise ValueError("a sweep needs parameters: --param NAME=v1,v2,... or --grid FILE.toml")
    total = sum(g.n_cells for g in grids)
    if total > MAX_CELLS and not confirmed:
        raise ValueError(f"the sweep has {total} cells (over {MAX_CELLS}); pass --yes to run it anyway")
    return grids
