"""The output folder of a comparison: JSONL records, and time series that are confined to the folder.

A record's ``series`` names a file relative to the output folder. Anything else (an absolute
path, ``..``, a link out of the folder) is not followed; a missing or damaged file gives a
message naming it, in the log and in the report, never a traceback.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from solo_gym.cli import main
from solo_gym.compare import RESULTS_FILE, SeriesError, load_records, load_series
from solo_gym.compare.plots import PLOTTED_ARRAYS
from solo_gym.compare.store import ERRORS_FILE, append_line, load_errors, save_series

STEPS = 5


def series_arrays(steps: int = STEPS) -> dict[str, np.ndarray]:
    return {name: np.zeros((steps,) if cols == 1 else (steps, cols)) for name, cols in PLOTTED_ARRAYS.items()}


def record(key: str, series) -> dict:
    return {"key": key, "metrics": {}, "series": series}


def test_a_saved_series_loads_back(tmp_path):
    arrays = series_arrays()
    arrays["time"] = np.arange(STEPS) * 0.02
    name = save_series(tmp_path, "k", arrays)
    assert name == "series/k.npz"
    loaded = load_series(tmp_path, record("k", name), PLOTTED_ARRAYS)
    np.testing.assert_allclose(loaded["time"], arrays["time"], rtol=1e-6)
    assert load_series(tmp_path, record("k", None)) is None


@pytest.mark.parametrize("where", ["absolute", "dotdot", "link"])
def test_a_series_outside_the_output_folder_is_not_followed(tmp_path, where):
    out = tmp_path / "out"
    out.mkdir()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    target = outside / save_series(outside, "k", series_arrays())  # a valid file: still not read
    if where == "absolute":
        name = str(target)
    elif where == "dotdot":
        name = "../elsewhere/series/k.npz"
    else:
        (out / "series").mkdir()
        (out / "series" / "k.npz").symlink_to(target)
        name = "series/k.npz"
    with pytest.raises(SeriesError, match="outside the output folder") as err:
        load_series(out, record("k", name), PLOTTED_ARRAYS)
    assert name in str(err.value) and "'k'" in str(err.value)


def test_a_series_that_is_not_a_path_is_refused(tmp_path):
    with pytest.raises(SeriesError, match=r"names the time series 3; expected a path relative to the output folder"):
        load_series(tmp_path, record("k", 3))


def test_a_missing_or_damaged_series_names_the_file(tmp_path):
    name = save_series(tmp_path, "k", series_arrays())
    path = tmp_path / name
    good = path.read_bytes()

    path.unlink()
    with pytest.raises(SeriesError, match=rf"time series {re.escape(str(path))} \(episode 'k'\) is missing"):
        load_series(tmp_path, record("k", name))

    path.write_bytes(good[: len(good) // 2])  # an interrupted copy
    with pytest.raises(SeriesError, match=rf"{re.escape(str(path))} .* is not a readable npz archive: BadZipFile"):
        load_series(tmp_path, record("k", name))

    path.write_text("not an archive")
    with pytest.raises(SeriesError, match="is not a readable npz archive: it does not start as a zip file"):
        load_series(tmp_path, record("k", name))

    with path.open("wb") as f:
        np.save(f, np.zeros(3))  # one bare array
    with pytest.raises(SeriesError, match=r"holds one array \(.npy\); expected an npz archive"):
        load_series(tmp_path, record("k", name))

    arrays = series_arrays()
    del arrays["velocity"]
    save_series(tmp_path, "k", arrays)
    with pytest.raises(SeriesError, match=rf"{re.escape(str(path))} .* lacks the arrays velocity"):
        load_series(tmp_path, record("k", name), PLOTTED_ARRAYS)

    arrays = series_arrays()
    arrays["command"] = np.zeros((STEPS + 1, 3))
    save_series(tmp_path, "k", arrays)
    with pytest.raises(SeriesError, match=r"array 'command' has shape \(6, 3\); expected \(T, 3\)"):
        load_series(tmp_path, record("k", name), PLOTTED_ARRAYS)


def test_jsonl_lines_torn_or_not_objects_are_skipped(tmp_path, caplog):
    path = tmp_path / RESULTS_FILE
    append_line(path, {"key": "a", "metrics": {}, "version": 1})
    with path.open("a") as f:
        f.write('[1, 2]\n{"key": "b", "metr')  # a list, then a line torn by an interrupted write
    append_line(path, {"key": "c", "metrics": {}, "version": 1})  # starts a new line after the torn one
    with caplog.at_level(logging.WARNING):
        assert sorted(load_records(tmp_path)) == ["a", "c"]
    assert "line 2 is not a JSON object" in caplog.text and "line 3 is not valid JSON" in caplog.text

    append_line(tmp_path / ERRORS_FILE, {"key": "x", "error": "first"})
    append_line(tmp_path / ERRORS_FILE, {"key": "x", "error": "second"})
    append_line(tmp_path / ERRORS_FILE, {"key": "y", "error": "other"})
    assert [e["error"] for e in load_errors(tmp_path, ["x"])] == ["second"]


# --- through the command: a report despite a bad results.jsonl -----------------------------------
ARGV = ["compare", "--scenario", "straight", "--variants", "linear", "--seeds", "1", "--duration", "0.4"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """An output folder with one finished episode and its time series."""
    out = tmp_path_factory.mktemp("finished")
    assert main([*ARGV, "--out", str(out)]) == 0
    return out


def rewrite_series(out: Path, name: str) -> None:
    lines = [json.loads(line) for line in (out / RESULTS_FILE).read_text().splitlines()]
    for line in lines:
        line["series"] = name
    (out / RESULTS_FILE).write_text("".join(json.dumps(line) + "\n" for line in lines))


@pytest.mark.parametrize("damage", ["outside", "corrupt"])
def test_the_report_of_a_bad_series_names_it(finished_run, tmp_path, capsys, caplog, damage):
    out = tmp_path / "out"
    shutil.copytree(finished_run, out)
    (name,) = [r["series"] for r in load_records(out).values()]
    if damage == "outside":
        shutil.copy(out / name, tmp_path / "stolen.npz")  # readable, but outside the folder
        bad, message = "../stolen.npz", "outside the output folder"
        rewrite_series(out, bad)
    else:
        bad, message = name, "is not a readable npz archive"
        (out / name).write_bytes(b"PK\x03\x04 not really a zip")
    for png in out.glob("*.png"):
        png.unlink()
    with caplog.at_level(logging.WARNING):
        code = main([*ARGV, "--out", str(out)])
    assert code == 0  # no episode runs again, the report is written
    assert "0 episodes run, 1 already done" in capsys.readouterr().out
    report = (out / "report.md").read_text()
    section = report.split("## Time series not used")[1].split("##")[0]
    assert bad in section and message in section
    assert bad in caplog.text and message in caplog.text
    # The metrics are still reported; the plots that needed the series are not drawn.
    assert "| linear | 1/1 | 0 |" in report
    assert not (out / "velocity_straight.png").exists()
