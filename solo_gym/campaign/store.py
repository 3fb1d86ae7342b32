"""Store a campaign in its output folder: ``results.jsonl``, ``errors.jsonl`` and ``series/*.npz``.

Lines are appended and flushed as each episode ends, so an interrupted run loses nothing; a line
torn by an interrupted write is skipped on reading. A record names its time series by a path
relative to the output folder; :func:`load_series` follows only paths that stay inside it.
"""

from __future__ import annotations

import json
import logging
import os
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

RESULTS_FILE = "results.jsonl"
ERRORS_FILE = "errors.jsonl"
SERIES_DIR = "series"
FORMAT_VERSION = 1


class SeriesError(ValueError):
    """A record's time series cannot be used: outside the output folder, missing or unreadable."""


def _read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """Yield the JSON objects of the lines of ``path`` (none if it does not exist); skip broken lines."""
    if not path.exists():
        return
    with path.open(encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            line = line.strip()
            if not line:
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                logger.warning("%s line %d is not valid JSON (an interrupted write?): ignored", path, number)
                continue
            if isinstance(record, dict):
                yield record
            else:
                logger.warning("%s line %d is not a JSON object: ignored", path, number)


def load_records(out: Path) -> dict[str, dict[str, Any]]:
    """Return the finished episodes of ``out/results.jsonl`` by key (a torn last line is skipped)."""
    return {
        record["key"]: record
        for record in _read_jsonl(out / RESULTS_FILE)
        if record.get("version") == FORMAT_VERSION and "key" in record and "metrics" in record
    }


def load_errors(out: Path, keys: Iterable[str]) -> list[dict[str, Any]]:
    """Return the latest error record of each of ``keys`` in ``out/errors.jsonl``."""
    wanted = set(keys)
    errors = {r["key"]: r for r in _read_jsonl(out / ERRORS_FILE) if r.get("key") in wanted}
    return list(errors.values())


def append_line(path: Path, record: Mapping[str, Any]) -> None:
    """Append ``record`` as one JSON line to ``path`` and flush it to disk."""
    text = json.dumps(record, sort_keys=True) + "\n"
    if path.exists() and path.stat().st_size > 0:
        with path.open("rb") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":  # a line torn by an interrupted write: start a new one
                text = "\n" + text
    with path.open("a", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def save_result(out: Path, record: Mapping[str, Any]) -> None:
    """Append a finished episode to ``results.jsonl``; its ``series_arrays`` (if any) go to ``series/KEY.npz``."""
    series = record.get("series_arrays")
    line = {k: v for k, v in record.items() if k != "series_arrays"}
    line["series"] = save_series(out, record["key"], series) if series is not None else None
    line["version"] = FORMAT_VERSION
    append_line(out / RESULTS_FILE, line)


def save_error(out: Path, record: Mapping[str, Any]) -> None:
    """Append an episode that raised to ``errors.jsonl`` (a rerun retries it)."""
    append_line(out / ERRORS_FILE, {k: v for k, v in record.items() if k != "series_arrays"})


def save_series(out: Path, key: str, series: Mapping[str, np.ndarray]) -> str:
    """Write the time series of episode ``key`` (float32) and return its path relative to ``out``."""
    folder = out / SERIES_DIR
    folder.mkdir(exist_ok=True)
    name = f"{SERIES_DIR}/{key}.npz"
    tmp = out / f"{name}.tmp.npz"
    np.savez_compressed(tmp, **{k: np.asarray(v, dtype=np.float32) for k, v in series.items()})
    os.replace(tmp, out / name)
    return name


def series_path(out: Path, record: Mapping[str, Any]) -> Path | None:
    """Return the file of a record's time series inside ``out``, or None if the record has none.

    Raises SeriesError if the record names anything but a relative path that stays inside ``out``
    (an absolute path, ``..``, or a link out of the folder are not followed).
    """
    name = record.get("series")
    if name is None or name == "":
        return None
    where = f"{out / RESULTS_FILE}: episode {record.get('key')!r} names the time series {name!r}"
    if not isinstance(name, str):
        raise SeriesError(f"{where}; expected a path relative to the output folder, like '{SERIES_DIR}/KEY.npz'")
    path = out / name
    if Path(name).is_absolute() or not path.resolve().is_relative_to(out.resolve()):
        raise SeriesError(f"{where}, outside the output folder {out}: not followed")
    return path


def load_series(
    out: Path, record: Mapping[str, Any], required: Mapping[str, int] | None = None
) -> dict[str, np.ndarray] | None:
    """Return the time series of a record (float64 arrays by name), or None if it has none.

    ``required`` maps array names to their number of columns (1: shape (T,), else (T, columns)),
    all of one length T ≥ 1. Raises SeriesError naming the file if it lies outside ``out``, is
    missing, is not a readable npz archive, or lacks a required array.
    """
    path = series_path(out, record)
    if path is None:
        return None
    what = f"time series {path} (episode {record.get('key')!r})"
    if not path.is_file():
        raise SeriesError(f"{what} is missing (or not a file)")
    series = _read_npz(path, what)
    _check_arrays(what, series, required or {})
    return series


# What np.load raises on a damaged archive (truncated, bit rot), and how the files begin.
_UNREADABLE = (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error)
_ZIP_MAGIC = b"PK\x03\x04"
_NPY_MAGIC = b"\x93NUMPY"


def _read_npz(path: Path, what: str) -> dict[str, np.ndarray]:
    with path.open("rb") as f:
        magic = f.read(len(_NPY_MAGIC))
    if magic.startswith(_NPY_MAGIC):
        raise SeriesError(f"{what} holds one array (.npy); expected an npz archive of named arrays")
    if not magic.startswith(_ZIP_MAGIC):
        raise SeriesError(f"{what} is not a readable npz archive: it does not start as a zip file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k].astype(float) for k in data.files}
    except _UNREADABLE as err:
        raise SeriesError(f"{what} is not a readable npz archive: {type(err).__name__}: {err}") from err


def _check_arrays(what: str, series: Mapping[str, np.ndarray], required: Mapping[str, int]) -> None:
    missing = [n for n in required if n not in series]
    if missing:
        raise SeriesError(f"{what} lacks the arrays {', '.join(missing)}")
    first = next(iter(required), None)
    steps = series[first].shape[0] if first is not None and series[first].ndim else 0
    for name, columns in required.items():
        shape = series[name].shape
        if steps == 0 or shape != ((steps,) if columns == 1 else (steps, columns)):
            want = "(T,)" if columns == 1 else f"(T, {columns})"
            raise SeriesError(f"{what}: array {name!r} has shape {shape}; expected {want}, one row per step (T ≥ 1)")


def load_all_series(
    out: Path, records: Mapping[str, Mapping[str, Any]], keys: Iterable[str], required: Mapping[str, int] | None = None
) -> tuple[dict[str, dict[str, np.ndarray]], list[str]]:
    """Return the time series of the finished ``keys`` that have one, and a message per unusable file.

    Each message is also logged as a warning; the episodes' metrics stay usable without their series.
    """
    series, problems = {}, []
    for key in dict.fromkeys(keys):
        if key not in records:
            continue
        try:
            arrays = load_series(out, records[key], required)
        except SeriesError as err:
            logger.warning("%s", err)
            problems.append(str(err))
            continue
        if arrays is not None:
            series[key] = arrays
    return series, problems
