"""Contact schedule: a table of rows, one per MPC period, rolled as time goes on (paper §V-A: a trot)."""

from __future__ import annotations

import numpy as np

from controllers.config import N_LEGS, GaitConfig


class Gait:
    """A cyclic contact table with per-foot phase timing.

    Row r covers the ticks [r·period_ticks, (r+1)·period_ticks) of the gait cycle. The
    table is data (``GaitConfig.pattern``): trot, walk, pace or bound differ only there.
    """

    def __init__(self, config: GaitConfig) -> None:
        table = np.asarray(config.pattern, dtype=bool)
        if table.ndim != 2 or table.shape[1] != N_LEGS or table.shape[0] == 0:
            raise ValueError(f"gait pattern must have shape (rows, {N_LEGS}), got {table.shape}")
        self.config = config
        self.table = table
        self.table.setflags(write=False)
        n = table.shape[0]
        # For each row and foot: rows already spent in the current phase (before this row)
        # and total rows of the phase, on the cyclic table.
        since = np.zeros((n, N_LEGS), dtype=int)
        length = np.zeros((n, N_LEGS), dtype=int)
        for foot in range(N_LEGS):
            col = table[:, foot]
            if col.all() or not col.any():
                since[:, foot] = np.arange(n)
                length[:, foot] = 10**9  # never switches
                continue
            for r in range(n):
                back = 0
                while col[(r - back - 1) % n] == col[r]:
                    back += 1
                ahead = 0
                while col[(r + ahead + 1) % n] == col[r]:
                    ahead += 1
                since[r, foot] = back
                length[r, foot] = back + ahead + 1
        self._rows_since = since
        self._rows_length = length
        self.row = 0

    def reset(self) -> None:
        """Go back to the first row."""
        self.row = 0

    def advance(self) -> None:
        """Roll the table by one row (called once per MPC period)."""
        self.row = (self.row + 1) % self.table.shape[0]

    def contacts_now(self) -> np.ndarray:
        """Return the stance flags (4,) of the current row."""
        return self.table[self.row]

    def horizon(self, n_rows: int) -> np.ndarray:
        """Return the contact rows (n_rows, 4) starting at the current row."""
        idx = (self.row + np.arange(n_rows)) % self.table.shape[0]
        return self.table[idx]

    def phase(self, time_in_row: float) -> tuple[np.ndarray, np.ndarray]:
        """Return (elapsed, duration) of each foot's current phase (4,), seconds."""
        dt = self.config.dt
        elapsed = self._rows_since[self.row] * dt + time_in_row
        duration = self._rows_length[self.row] * dt
        return elapsed, duration

    def rows_until_touchdown(self) -> np.ndarray:
        """Return, per foot, the rows from the current one to the start of its next stance (4,).

        0 for a foot in stance now (its stance already started).
        """
        since = self._rows_since[self.row]
        length = self._rows_length[self.row]
        stance = self.contacts_now()
        return np.where(stance, 0, length - since)

    @property
    def stance_duration(self) -> np.ndarray:
        """Stance duration of each foot (4,), seconds, from the pattern."""
        return self.table.sum(axis=0) * self.config.dt
