"""The plant a control stack runs against during one env step: MuJoCo read and stepped per tick.

:meth:`controllers.stack.ControlStack.run_ticks` drives either plant through one interface:
``measure()`` gives a tick's reading (:class:`~controllers.interface.Measurement`, and the
ground truth in the estimator's ground-truth mode), ``actuate(output)`` applies the tick's PD
commands for one control tick and says whether the simulation diverged, and ``finish()`` closes
the step (the stack's input log, tick statistics, sensor noise stream) and returns the ticks begun.

- :class:`PythonPlant`: MuJoCo stepped from Python, each reading through the env's
  ``sensor_noise`` and ``measurement_hook``; the reference, and the only plant of a
  ``measurement_hook`` (a Python call per tick).
- :class:`solo_gym.native.MujocoPlant`: MuJoCo stepped from C++ inside the native stack's calls
  (the readings, the noise, the tick statistics and the log taken there); it has a ``capsule``.

:func:`make_plant` picks one. Both give the same episodes exactly (``tests/test_native_stack.py``).
"""

from __future__ import annotations

from collections.abc import Callable

from controllers.interface import GroundTruth, Measurement, StackOutput
from solo_gym.conversions import ground_truth_from_physics
from solo_gym.stack_replay import StackInputLog


class PythonPlant:
    """MuJoCo stepped from Python, one reading per tick (see the module docstring)."""

    capsule = None  # no native plant: the stack ticks from Python

    def __init__(
        self,
        physics,
        substeps_per_tick: int,
        read: Callable[[], Measurement],
        log: StackInputLog,
        ground_truth: bool,
    ) -> None:
        self.physics = physics
        self.substeps_per_tick = int(substeps_per_tick)
        self._read = read  # the env's reading: tick statistics, sensor noise, measurement hook
        self._log = log
        self._ground_truth = bool(ground_truth)
        self.readings = 0

    def measure(self) -> tuple[Measurement, GroundTruth | None]:
        """Return this tick's reading and ground truth (None unless asked for); log them."""
        measurement = self._read()  # a hook's exception is the caller's
        truth = ground_truth_from_physics(self.physics) if self._ground_truth else None
        self._log.record(self.readings, measurement, truth)  # failed or not, a replay runs the tick again
        self.readings += 1
        return measurement, truth

    def actuate(self, out: StackOutput) -> bool:
        """Step the physics one control tick under the motor PD; return whether it diverged."""
        self.physics.step_pd(out.q_des, out.v_des, out.tau_ff, n_substeps=self.substeps_per_tick)
        return self.physics.diverged()

    def finish(self) -> int:
        """Return the ticks begun (their readings logged)."""
        return self.readings


def make_plant(
    backend: str,
    physics,
    substeps_per_tick: int,
    n_ticks: int,
    read: Callable[[], Measurement],
    log: StackInputLog,
    ground_truth: bool,
    noise_hook=None,
    tick_stats=None,
    per_tick_hook: bool = False,
):
    """Return the plant of one env step of ``n_ticks`` ticks.

    The native plant on the native backend (when built) unless ``per_tick_hook`` (a
    ``measurement_hook``, Python per tick) or the simulation has already diverged; else the
    Python plant, whose readings come from ``read`` (which applies ``noise_hook`` and
    ``tick_stats`` itself).
    """
    if backend == "native" and not per_tick_hook and not physics.diverged():
        from solo_gym import native

        if native.AVAILABLE:
            return native.MujocoPlant.for_step(physics, substeps_per_tick, n_ticks, log, noise_hook, tick_stats)
    return PythonPlant(physics, substeps_per_tick, read, log, ground_truth)
