"""The MPC variant table and the protocol the stack asks of a variant (paper §IV, Table I)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpc_problems import robot, standing_measurement, trot_problem  # tests/mpc_problems.py

from controllers.config import MPCConfig, PlannerConfig, StackConfig
from controllers.mpc import VARIANTS, make_mpc
from controllers.mpc.base import CentroidalBody, MPCVariant
from controllers.mpc.footsteps import FootstepsMPC, FootstepsMPCConfig
from controllers.stack import ControlStack

# What each variant optimises and how far its optimised touchdowns may reach (metres).
EXPECTED = {
    "linear": (False, math.inf),
    "nonlinear": (False, math.inf),
    "footsteps": (True, FootstepsMPCConfig().d_lim),
}


class NearFootstepsMPC(FootstepsMPC):
    """The footsteps variant under a reach limit no touchdown meets (a variant the stack has never heard of)."""

    reach_limit = 0.01  # metres


def body() -> CentroidalBody:
    rob = robot()
    return CentroidalBody(rob.mass, rob.inertia_init, rob.com_offset_init, PlannerConfig().shoulders_xy)


def test_the_table_lists_the_paper_variants_and_rejects_other_names():
    assert tuple(VARIANTS) == ("linear", "nonlinear", "footsteps")
    with pytest.raises(ValueError, match="unknown MPC variant 'pid'; valid: linear, nonlinear, footsteps"):
        make_mpc("pid", MPCConfig(), body())
    with pytest.raises(ValueError, match="unknown MPC variant 'pid'"):
        ControlStack(robot(), "pid")


@pytest.mark.parametrize("name", list(VARIANTS))
def test_every_variant_implements_the_protocol(name):
    mpc = make_mpc(name, MPCConfig(), body())
    assert isinstance(mpc, MPCVariant)
    assert (mpc.optimises_footsteps, mpc.reach_limit) == EXPECTED[name]
    assert mpc.horizon == MPCConfig().horizon
    problem = trot_problem(phase=3)
    first = mpc.solve(problem)
    assert first.success
    # Only a variant that optimises the footsteps moves the touchdowns of the horizon.
    moved = np.abs(first.footholds - problem.footholds).max()
    assert (moved > 1e-3) == mpc.optimises_footsteps
    mpc.solve(trot_problem(phase=4))  # now a warm start exists
    mpc.reset()
    again = mpc.solve(problem)  # a cold start again: the first solve, bit for bit
    np.testing.assert_array_equal(again.forces, first.forces)
    np.testing.assert_array_equal(again.footholds, first.footholds)


@pytest.mark.parametrize(("name", "fallbacks"), [("footsteps", False), ("footsteps-near", True)])
def test_the_stack_asks_the_variant_what_it_optimises_and_how_far_it_reaches(monkeypatch, name, fallbacks):
    monkeypatch.setitem(VARIANTS, "footsteps-near", (__name__, NearFootstepsMPC.__name__))
    latency = {**StackConfig().latency, "footsteps-near": StackConfig().latency["footsteps"]}
    stack = ControlStack(robot(), name, StackConfig(latency=latency))
    assert stack.optimises_footsteps
    stack.reset(standing_measurement())
    for _ in range(3 * stack.config.mpc_every):
        stack.tick(standing_measurement(), np.array([0.3, 0.0, 0.0]))
    assert stack.mpc_failures == 0
    # Every optimised touchdown is farther than 1 cm from its shoulder: the near variant's
    # swing feet fall back to the heuristic; the footsteps variant's take the optimised ones.
    assert (stack.info()["footstep_fallbacks"] > 0) == fallbacks
    assert stack.snapshot().touchdown_optimised_valid.any() != fallbacks
    with pytest.raises(ValueError, match="no solve delay for variant 'footsteps-near'"):
        ControlStack(robot(), "footsteps-near")
