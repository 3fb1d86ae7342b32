"""The inputs the control stack got since its reset, so that a fresh stack can be brought to its state.

The stack holds OSQP workspaces, which do not pickle. A pickled or copied env rebuilds its stack
and feeds it the logged inputs again — the reset reading, then every tick's reading, command,
footstep residual, the foothold regions set before a tick and (in the estimator's ground-truth
mode) simulator state. The stack is
deterministic in its fixed-latency mode, so the rebuilt one continues exactly as the original
would; with ``latency="measured"`` its solve delays are measured again during the replay.
"""

from __future__ import annotations

import numpy as np

from controllers.config import N_LEGS
from controllers.errors import ControllerError
from controllers.interface import (
    GROUND_TRUTH_SIZES,
    MEASUREMENT_SIZE,
    MEASUREMENT_SIZES,
    GroundTruth,
    Measurement,
    field_slices,
)
from solo_gym.commands import COMMAND_DIM

# Columns of one logged tick: the Measurement's fields (the native plant's measurement row, 34),
# the command (vx, vy m/s, wz rad/s), the residual (metres, xy per foot), then in the
# estimator's ground-truth mode the GroundTruth's fields (the plant's truth row, 13).
_MEASUREMENT = field_slices(MEASUREMENT_SIZES)
_COMMAND, _RESIDUAL = field_slices((COMMAND_DIM, 2 * N_LEGS), MEASUREMENT_SIZE)
_WIDTH = _RESIDUAL.stop  # 45
_TRUTH = field_slices(GROUND_TRUTH_SIZES, _WIDTH)
_WIDTH_TRUTH = _TRUTH[-1].stop  # 58


def _pack(row: np.ndarray, values: tuple, columns: tuple[slice, ...]) -> None:
    for column, value in zip(columns, values, strict=True):
        row[column] = value


def _unpack(row: np.ndarray, columns: tuple[slice, ...]) -> list[np.ndarray]:
    return [row[column].copy() for column in columns]


class StackInputLog:
    """What one stack got since its last reset, tick by tick (float64, exact)."""

    def __init__(self, ground_truth: bool) -> None:
        self._width = _WIDTH_TRUTH if ground_truth else _WIDTH
        self._reset_row = np.zeros(_MEASUREMENT[-1].stop)
        self._steps: list[np.ndarray] = []  # one (ticks, width) block per env step
        self._rows: list[int] = []  # ticks actually run in each block
        self._regions: dict[tuple[int, int], tuple | None] = {}  # (step, tick in it) -> foothold regions set before it

    def start(self, measurement: Measurement) -> None:
        """Forget everything: the stack was reset with ``measurement``."""
        _pack(self._reset_row, measurement, _MEASUREMENT)
        self._steps.clear()
        self._rows.clear()
        self._regions.clear()

    def begin_step(self, n_ticks: int, residual_xy: np.ndarray | None, commands: np.ndarray | None) -> None:
        """Open the block of one env step: residual (4, 2) m, the commands (n_ticks, 3) or one held (3,).

        None for both: the native plant writes them into :meth:`open_rows` as the step's one
        native call opens it (``solo_gym.native``; the columns of ``plant.h``, these).
        """
        block = np.zeros((n_ticks, self._width))
        if commands is not None:
            block[:, _COMMAND] = commands
            block[:, _RESIDUAL] = residual_xy.reshape(-1)
        self._steps.append(block)
        self._rows.append(0)

    def set_foothold_regions(self, k: int, regions: tuple | np.ndarray | None) -> None:
        """Log the foothold regions set before tick ``k`` of the open step, as the stack holds them.

        ``regions``: ``ControlStack.held_foothold_regions`` (read-only: one (R, K, 2) array or
        polygons (k_i, 2)), or None.
        """
        self._regions[len(self._steps) - 1, int(k)] = regions

    def record(self, k: int, measurement: Measurement, truth: GroundTruth | None) -> None:
        """Log tick ``k`` of the open step (call it once the stack has run the tick, even if it failed)."""
        row = self._steps[-1][k]
        _pack(row, measurement, _MEASUREMENT)
        if truth is not None:
            _pack(row, truth, _TRUTH)
        self._rows[-1] = k + 1

    def open_rows(self) -> tuple[np.ndarray, int]:
        """Return the open step's block (ticks, width) and the first ground-truth column (-1: not logged).

        For a writer that fills the readings in itself, tick after tick (the native plant,
        :class:`solo_gym.native.MujocoPlant`); :meth:`set_recorded` then says how many it wrote.
        """
        return self._steps[-1], (_TRUTH[0].start if self._width == _WIDTH_TRUTH else -1)

    def set_recorded(self, n_ticks: int) -> None:
        """Mark the first ``n_ticks`` rows of the open step as logged (written through :meth:`open_rows`)."""
        self._rows[-1] = int(n_ticks)

    def replay(self, stack) -> None:
        """Reset ``stack`` and run it through every logged tick (a tick that failed fails again)."""
        stack.reset(Measurement(*_unpack(self._reset_row, _MEASUREMENT)))
        truth_logged = self._width == _WIDTH_TRUTH
        regions = self._regions
        for step, (block, n) in enumerate(zip(self._steps, self._rows, strict=True)):
            stack.set_footstep_residual(block[0, _RESIDUAL].reshape(N_LEGS, 2))  # once per env step, as the env
            for k, row in enumerate(block[:n]):
                if regions and (step, k) in regions:
                    stack.set_foothold_regions(regions[step, k])
                truth = GroundTruth(*_unpack(row, _TRUTH)) if truth_logged else None
                try:
                    stack.tick(Measurement(*_unpack(row, _MEASUREMENT)), row[_COMMAND].copy(), truth)
                except ControllerError:
                    pass  # the original tick failed the same way and ended its step there
