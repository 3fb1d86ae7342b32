"""What the native-backend tests share: the skip rule and the comparison of the two backends."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from controllers import native
from controllers.robot import RobotModel

# Per-block agreement of the native and Python blocks on the same inputs: both run the same
# algorithm in double precision and differ only by rounding (BLAS vs Eigen summation order), so
# each field is compared relative to its own scale (its largest entry, at least 1).
TOLERANCE = 1e-10


def require_native_or_skip() -> None:
    """Skip when the build switched the extension off (and say so); fail when it should be there."""
    if native.BUILD_STATE == "off":
        pytest.skip(f"native backend not built: {native.BUILD_REASON}", allow_module_level=True)
    native.require_native()


@functools.cache
def robot() -> RobotModel:
    return RobotModel.load()


def assert_close(native_value, python_value, name: str = "", tolerance: float = TOLERANCE) -> None:
    """Assert max |native - python| <= tolerance * max(1, max |python|)."""
    want = np.asarray(python_value, dtype=float)
    got = np.asarray(native_value, dtype=float)
    assert got.shape == want.shape, f"{name}: shape {got.shape} != {want.shape}"
    scale = max(1.0, float(np.max(np.abs(want), initial=0.0)))
    error = float(np.max(np.abs(got - want), initial=0.0))
    assert error <= tolerance * scale, f"{name}: max difference {error:.3g} > {tolerance:g} x scale {scale:.3g}"


def assert_same_arrays(python, native_out, fields: tuple[str, ...], tolerance: float = TOLERANCE) -> None:
    """Assert each named field of two results agrees to rounding (see :func:`assert_close`)."""
    for name in fields:
        assert_close(getattr(native_out, name), getattr(python, name), name, tolerance)


def step_alike(vec, singles, steps: int, rng) -> int:
    """Step ``vec`` and the single envs with the same actions; assert equal results; return the resets seen."""
    n = vec.num_envs
    autoreset = [False] * n
    resets = 0
    for k in range(steps):
        actions = rng.uniform(-1.0, 1.0, vec.action_space.shape)
        obs, rewards, terminated, truncated, _ = vec.step(actions)
        for i, env in enumerate(singles):
            if autoreset[i]:
                single_obs, _ = env.reset()
                single = (0.0, False, False)
                resets += 1
            else:
                single_obs, *single, _ = env.step(actions[i])
            autoreset[i] = single[1] or single[2]
            # Bit for bit: each env runs the same C++ code on its own state, whatever the thread.
            assert np.array_equal(single_obs, obs[i]), (k, i)
            assert (single[0], single[1], single[2]) == (rewards[i], terminated[i], truncated[i]), (k, i)
    return resets
