"""The paper's control stack for Solo-12 (Léziart et al., RA-L 2022).

Nothing here imports MuJoCo or ``solo_gym``: the stack takes a measured state and a
velocity command and returns joint targets and feed-forward torques.

Modules: ``config`` (every number, the control period), ``interface`` (Measurement,
GroundTruth, StackOutput), ``errors`` (ControllerError), ``geometry`` (yaw, rotations, skew,
friction pyramid), ``robot`` (the pinocchio model), ``estimator``, ``gait``, ``footsteps``
(eq. 11), ``swing``, ``mpc`` (the variant table and protocol; ``linear`` on OSQP; ``nonlinear``
and ``footsteps`` on ``action_models`` + ``ocp`` solved by ``ddp`` or ``crocoddyl_models``),
``wbc`` (eq. 1-9) and ``stack`` (the 1 kHz loop).
"""
