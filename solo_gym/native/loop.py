"""The ticks of one env step on the native stack in native calls, with MuJoCo stepped from C++.

:meth:`Solo12Env._step_controller` runs the step (commands, footstep residual, the stack's input
log, timing, info) for both backends; this module replaces only its per-tick loop
(:meth:`Solo12Env._run_ticks`) when the stack reads the sensors as simulated. The first tick of an
MPC period (the MPC is solved in Python) runs through :meth:`NativeControlStack.plant_tick`, the
other ticks of the period in one :meth:`NativeControlStack.run_ticks` call against the plant
(:class:`solo_gym.native.MujocoPlant`). The plant writes each reading it hands to the stack into
the env's :class:`~solo_gym.stack_replay.StackInputLog`, so a copied env replays these ticks as
it replays Python ones. Pushes act through the base's applied force, which the env sets for the
whole step. Sensor noise (:class:`~solo_gym.perturbations.SensorNoiseHook`) is drawn in Python for
the whole step, the same stream as tick by tick, and added to each reading by the plant; the env's
tick statistics (:mod:`solo_gym.tick_stats`) are taken by the plant in C++ at every reading.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import ControllerError
from solo_gym import native


def run_ticks(env, commands: np.ndarray) -> tuple[int, str | None]:
    """Run the ticks of ``env``'s step under ``commands`` (ticks_per_step, 3); return as ``Solo12Env._run_ticks``.

    Stops after a tick whose stack raised :class:`ControllerError` (returned as the reason) or
    whose physics diverged; the ticks run count the failed one.
    """
    stack, log = env.stack, env._stack_log
    plant = native.MujocoPlant(env.physics, env.substeps_per_tick)
    rows, truth_column = log.open_rows()
    plant.record(rows, truth_column)
    error = None
    k, n = 0, len(commands)
    noise = env._noise_hook
    if noise is not None:
        plant.add_noise(noise.draw(n))
    stats = env._tick_stats
    if stats is not None:
        plant.observe(stats)
    try:
        while k < n:
            if stack.mpc_due():  # the MPC (in Python) between the two halves of the tick
                k += 1
                if stack.plant_tick(plant.capsule, commands[k - 1]):
                    break
            else:
                ran, diverged = stack.run_ticks(plant.capsule, commands[k:])
                k += ran
                if diverged:
                    break
    except ControllerError as err:
        error = f"{type(err).__name__}: {err}"
    ticks_run = plant.recorded  # one reading per tick begun, the failed one included
    log.set_recorded(ticks_run)
    if stats is not None:
        stats.add(*plant.tick_stats())
    if noise is not None:
        if plant.noise_used != ticks_run:
            raise RuntimeError(f"internal error: {plant.noise_used} noisy readings in {ticks_run} ticks")
        noise.used(ticks_run, n)  # a step cut short leaves the stream after its last tick
    return ticks_run, error
