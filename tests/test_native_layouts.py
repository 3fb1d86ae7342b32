"""The layouts the Python and the C++ sides share, each defined once per side and equal across them.

Reads the C++ sources as text (no build needed): the plant header's flat measurement and truth rows
against :mod:`controllers.interface`, the stack's sizes (``common.hpp``) against the Python ones.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from controllers.config import FORCE_DIM, N_JOINTS, N_LEGS
from controllers.interface import (
    GROUND_TRUTH_SIZE,
    GROUND_TRUTH_SIZES,
    MEASUREMENT_SIZE,
    MEASUREMENT_SIZES,
    GroundTruth,
    Measurement,
)
from controllers.mpc.base import STATE_DIM

SRC = Path(__file__).resolve().parents[1] / "controllers" / "native" / "src"


def _macro(text: str, name: str) -> tuple[int, list[int]]:
    """Return the value of ``#define name N /* a 4, b 3, ... */`` and the sizes its comment lists."""
    match = re.search(rf"^#define {name} (\d+)\s*/\*(.*?)\*/", text, re.MULTILINE)
    assert match, f"{name} not defined in plant.h"
    return int(match.group(1)), [int(n) for n in re.findall(r"\b(\d+)\b", match.group(2))]


def test_the_plant_rows_follow_the_python_layouts():
    plant = (SRC / "plant.h").read_text()
    size, parts = _macro(plant, "SOLO_PLANT_MEASUREMENT_SIZE")
    assert (size, tuple(parts)) == (MEASUREMENT_SIZE, MEASUREMENT_SIZES)
    size, parts = _macro(plant, "SOLO_PLANT_TRUTH_SIZE")
    assert (size, tuple(parts)) == (GROUND_TRUTH_SIZE, GROUND_TRUTH_SIZES)
    assert len(MEASUREMENT_SIZES) == len(Measurement._fields) and len(GROUND_TRUTH_SIZES) == len(GroundTruth._fields)


@pytest.mark.parametrize(
    ("name", "value"), [("N_LEGS", N_LEGS), ("N_JOINTS", N_JOINTS), ("FORCE_DIM", FORCE_DIM), ("STATE_DIM", STATE_DIM)]
)
def test_each_cpp_size_is_defined_once_and_equals_the_python_one(name, value):
    definitions = [
        (path.name, m.group(1))
        for path in sorted(SRC.glob("*.[ch]*"))
        for m in re.finditer(rf"\bconstexpr int {name} = ([^;]+);", path.read_text())
    ]
    assert [where for where, _ in definitions] == ["common.hpp"], definitions
    factor, of = re.fullmatch(r"(\d+)(?: \* (\w+))?", definitions[0][1]).groups()  # "12" or "3 * N_LEGS"
    assert int(factor) * ({"N_LEGS": N_LEGS}[of] if of else 1) == value


def test_the_native_plant_adds_the_noise_row_of_the_python_hook():
    # The plant's NOISE_DIM is a sum of the same fields, in the same order as NOISE_SIZES.
    from solo_gym.perturbations import NOISE_SIZES, SensorNoiseHook

    source = (Path(__file__).resolve().parents[1] / "solo_gym" / "native" / "src" / "mujoco_plant.cpp").read_text()
    match = re.search(r"constexpr int NOISE_DIM = ([^;]+);", source)
    assert match, "NOISE_DIM not defined in mujoco_plant.cpp"
    terms = [t.strip() for t in match.group(1).split("+")]
    sizes = tuple(N_JOINTS if t == "N_JOINTS" else int(t) for t in terms)
    assert sizes == NOISE_SIZES and sum(sizes) == SensorNoiseHook.NOISE_DIM == 33
