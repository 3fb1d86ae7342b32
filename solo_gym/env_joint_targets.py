"""The env without a controller: an action is 12 joint targets (:class:`JointTargetEnv`).

``Solo12Env()`` (``gym.make(ENV_ID)``) is this env. An action is 12 joint-position offsets in
[-1, 1] (values outside are clipped), times ``action_scale`` (default 0.5 rad), added to the
nominal stance q_init (HAA, HFE, KFE) = (0, 0.764, -1.407) rad per leg and tracked by the
motor-board PD at every physics step: tau = clip(kp (q_des - q) + kd (0 - v), ±2.7 Nm).

Default gains are kp = 6 Nm/rad, kd = 0.3 Nm s/rad, stiffer than the paper's kp = 3: without
the whole-body controller's feed-forward torques the robot cannot stand on kp = 3 (it sags to
~0.13 m), with kp = 6 it stands at ~0.241 m (``tests/test_env.py`` checks both); the authors'
put-on-floor phase used kp = 6 too (quadruped-reactive-walking).
"""

from __future__ import annotations

import time

import numpy as np

from controllers.config import N_JOINTS
from solo_gym.env import Solo12Env
from solo_gym.plant import Readout

# Motor PD gains of this mode, Nm/rad and Nm s/rad. Stiffer than the paper's kp = 3 (PDConfig),
# which needs the WBC's feed-forward torques to stand.
JOINT_TARGET_KP = 6.0
JOINT_TARGET_KD = 0.3


class JointTargetEnv(Solo12Env):
    """Solo-12 under joint-position actions tracked by the motor PD (no controller).

    Action: Box(-1, 1, (12,)), joint offsets from q_init times ``action_scale`` rad.
    Observation: the default layout (46). Built by :class:`Solo12Env` (arguments there).
    """

    _action_meaning = "joint offsets in [-1, 1]"

    def _setup_mode(self, stack_config, backend) -> tuple[float, float, int, None]:
        """Return the PD gains of this mode, the action's size and no control tick."""
        if self.controller is not None:
            raise ValueError(
                f"JointTargetEnv takes no controller, got {self.controller!r}: Solo12Env(controller=...) is its env"
            )
        return JOINT_TARGET_KP, JOINT_TARGET_KD, N_JOINTS, None

    def _act(self, action: np.ndarray) -> None:
        """Simulate the step's physics under the PD towards the action's joint targets."""
        start = time.perf_counter() if self.timing else 0.0
        self.physics.step_pd(
            self.q_init + self.action_scale * action, self._zeros, self._zeros, n_substeps=self.n_substeps
        )
        if self.timing:
            self._physics_time = time.perf_counter() - start

    def _next_command(self, state: Readout, requested: np.ndarray, applied: np.ndarray) -> np.ndarray:
        self._commands.count_clipped(requested, applied)  # the command observed is the one to follow
        return applied
