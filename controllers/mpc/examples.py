"""An example of a registered MPC variant: the linear MPC with other weights.

Register it under a name of your choice and run it like the built-in variants::

    import controllers.mpc
    controllers.mpc.register("linear-steady", "controllers.mpc.examples:SteadyLinearMPC")
    env = gym.make("solo_gym/Solo12-v0", controller="linear-steady")

or declare it in your package's metadata (``solo_gym.mpc_variants`` entry points, see
:mod:`controllers.mpc`). Its period is solved in Python (OSQP's Python wrapper) on either stack
backend; the stack reads its solve delay and whether it optimises footsteps from the class.
"""

from __future__ import annotations

from dataclasses import replace

from controllers.config import MPCConfig
from controllers.mpc.base import CentroidalBody
from controllers.mpc.linear import LinearMPC


class SteadyLinearMPC(LinearMPC):
    """The linear MPC (paper eq. 12) tracking the horizontal velocity 2.5 times harder.

    The paper's state weights (§V-A) with the vx, vy weights at 0.5 instead of 0.2: the forces
    work harder against a velocity error (a push, a slope), at the price of less regular ones.
    """

    solve_latency = 0.002  # seconds: the linear variant's (paper §V-A)
    optimises_footsteps = False  # the footholds are data (the heuristic of eq. 11)
    # x y z roll pitch yaw vx vy vz wx wy wz, as MPCConfig.state_weights.
    STATE_WEIGHTS = (2.0, 2.0, 10.0, 0.25, 0.25, 10.0, 0.5, 0.5, 0.2, 0.0, 0.0, 0.3)

    @classmethod
    def from_body(cls, config: MPCConfig, body: CentroidalBody, **options) -> SteadyLinearMPC:
        """Build for ``body`` with the stack's MPC config, its state weights replaced."""
        return super().from_body(replace(config, state_weights=cls.STATE_WEIGHTS), body, **options)
