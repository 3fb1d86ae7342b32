"""The Markdown shared by a campaign's reports: the file, tables, the sensors' text, the episodes that raised."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from solo_gym.campaign.cells import Records
from solo_gym.campaign.store import ERRORS_FILE, load_errors
from solo_gym.perturbations import (
    SOLO12_ACC_NOISE,
    SOLO12_ATTITUDE_NOISE,
    SOLO12_ENCODER_NOISE,
    SOLO12_ENCODER_VEL_NOISE,
    SOLO12_GYRO_NOISE,
    SOLO12_IMU_TILT,
)

REPORT_FILE = "report.md"


def _sci(value: float, digits: int) -> str:
    """Return ``value`` in scientific notation without the exponent's leading zero (1.4e-3)."""
    mantissa, exponent = f"{value:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


SENSORS_TEXT = {
    "solo12": (
        "Sensors: Solo-12's, simulated — white noise on the IMU (VN-100 datasheet: gyro "
        f"{_sci(SOLO12_GYRO_NOISE, 1)} rad/s, accelerometer {SOLO12_ACC_NOISE:.2g} m/s², attitude "
        f"{math.degrees(SOLO12_ATTITUDE_NOISE):g}°) and the encoders (one count: {_sci(SOLO12_ENCODER_NOISE, 0)} rad, "
        f"{SOLO12_ENCODER_VEL_NOISE:.2g} rad/s) at every 1 kHz tick, and an IMU mounting error of "
        f"{math.degrees(SOLO12_IMU_TILT):g}° RMS in roll and pitch, all drawn from the episode's seed; a seed also "
        "sets the initial joint jitter (±0.02 rad) and the terrain. `--sensors ideal` reads the simulator's "
        "sensors exactly."
    ),
    "ideal": (
        "Sensors: ideal (`--sensors ideal`): the stack reads the simulator's sensors exactly; seeds change "
        "only the initial joint jitter (±0.02 rad) and the terrain, and on flat ground the motions of two "
        "seeds converge, so intervals are narrow and small differences can be 'significant' without mattering."
    ),
}


def save_report(out: Path, lines: Sequence[str]) -> Path:
    """Write the report's lines to ``out/report.md``; return its path."""
    path = out / REPORT_FILE
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def errors_section(out: Path, keys: Sequence[str], records: Records) -> list[str]:
    """Return the section listing the unfinished ``keys`` that raised (their last line), or nothing."""
    errors = load_errors(out, [k for k in keys if k not in records])
    if not errors:
        return []
    lines = ["## Episodes that raised", ""]
    lines += [
        f"- {e['scenario']}/{e['case']} seed {e['spec']['seed']} {e['variant']}: "
        f"`{e['error'].strip().splitlines()[-1]}`"
        for e in errors
    ]
    return lines + ["", f"Full tracebacks in `{ERRORS_FILE}`; a rerun retries them.", ""]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] * len(header)) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines
