"""One env step of the controller mode on the native stack: the 20 ticks of an MPC period in two calls.

Mirrors ``Solo12Env._step_controller`` (same commands per tick, same error handling, same
divergence check): the first tick of the period (it needs the MPC, solved in Python) runs through
:meth:`NativeControlStack.tick` with the physics stepped from Python; the other ticks run in one
native call, :meth:`NativeControlStack.run_ticks`, with MuJoCo stepped from C++
(:class:`solo_gym.native.MujocoPlant`). Without the plant module it falls back to the per-tick
loop (native ticks, physics from Python).
"""

from __future__ import annotations

import time

import numpy as np

from controllers.config import N_LEGS
from controllers.errors import ControllerError
from solo_gym import native
from solo_gym.conversions import ground_truth_from_physics

# What ends an episode as "controller_error" in Solo12Env._step_controller (keep the two alike);
# the native blocks raise ControllerError where the stack itself breaks down.
_TICK_ERRORS = (ValueError, np.linalg.LinAlgError, FloatingPointError, ControllerError)


def tick_commands(env) -> np.ndarray:
    """Return the reference (ticks_per_step, 3) of each tick of the coming step (as _step_controller)."""
    n = env.ticks_per_step
    if env._tick_commands is not None:
        first = env._step_count * n
        index = np.minimum(np.arange(first, first + n), len(env._tick_commands) - 1)
        return env._tick_commands[index]
    return np.tile(np.asarray(env._command_now(), dtype=float), (n, 1))


def step_controller(env, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
    """Run the whole stack for one MPC period on the native backend; return the Gymnasium 5-tuple."""
    stack, physics = env.stack, env.physics
    stack.set_footstep_residual(action.reshape(N_LEGS, 2) * env.footstep_scale)
    commands = tick_commands(env)
    truth_mode = stack.config.estimator.ground_truth
    # A plant counts divergence from now on: build it only on a healthy simulation.
    plant = native.MujocoPlant(physics, env.substeps_per_tick) if native.AVAILABLE and not physics.diverged() else None
    start = time.perf_counter() if env.timing else 0.0
    error = None
    k, n = 0, len(commands)
    try:
        while k < n:
            if plant is None:
                truth = ground_truth_from_physics(physics) if truth_mode else None
                out = stack.tick(env._measure(), commands[k], truth)
                physics.step_pd(out.q_des, out.v_des, out.tau_ff, n_substeps=env.substeps_per_tick)
                k += 1
                if physics.diverged():
                    break
            elif stack.mpc_due():  # the MPC (in Python) between the two halves of the tick
                k += 1
                if stack.plant_tick(plant.capsule, commands[k - 1]):
                    break
            else:
                ran, diverged = stack.run_ticks(plant.capsule, commands[k:])
                k += ran
                if diverged:
                    break
    except _TICK_ERRORS as err:
        # Non-finite state (e.g. after a diverging simulation): end the episode cleanly.
        error = f"{type(err).__name__}: {err}"
    if env.timing:
        env._physics_time = time.perf_counter() - start
    extra = stack.info()
    if env.timing:
        extra["mpc_solve_time"] = stack.last_mpc_solve_time
        extra["tick_time"] = stack.block_times()
    if error is not None:
        return env._finish_step(action, extra, controller_error=error)
    return env._finish_step(action, extra)
