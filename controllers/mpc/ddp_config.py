"""Solver and barrier numbers of the DDP variants (nonlinear, footsteps) that ``MPCConfig`` does not hold."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.footholds import FootholdConfig


@dataclass(frozen=True)
class NonlinearMPCConfig:
    """Solver and barrier numbers of the DDP variants that ``MPCConfig`` does not hold."""

    # Weight of the squared friction/force barriers of eq. 20, per N². Not in the paper (the
    # authors' value is unknown here). Measured on trot problems that drive fz to fz_min
    # (accelerating from -0.3 to 0.8 m/s, sideways at 0.5 m/s): the largest bound violation is
    # 0.7 mN at 10, 0.1 mN at 1e2 and below 0.05 mN from 1e3 on, with the same iteration
    # counts from 10 to 1e5 (the force regularisation of 5e-5 is so weak that the barriers win
    # easily). 1e3 keeps a margin for harder states.
    friction_weight: float = 1e3
    # DDP iterations at most (the authors' code calls crocoddyl's SolverDDP with 10; paper §V-A: Crocoddyl).
    max_iter: int = 10
    # Stop after a step whose predicted decrease (full step) was below this, cost units.
    stop_tol: float = 1e-6
    accept_ratio: float = 0.1  # Armijo: accept a step if actual >= ratio x predicted decrease (crocoddyl's)
    line_search_steps: int = 10  # step lengths 1, 1/2, ..., 2^-(n-1)
    reg_min: float = 1e-9  # Levenberg-Marquardt regularisation of Quu, bounds and factor
    reg_max: float = 1e9
    reg_factor: float = 10.0


@dataclass(frozen=True)
class FootstepsMPCConfig(NonlinearMPCConfig):
    """Numbers of the footsteps variant (paper eq. 14, 17, 21, 22)."""

    # Shoulder-to-foot limit of eq. 21 (the variant's reach_limit), metres (paper §IV-C: 80 % of the
    # leg limit; authors' code). Named as the paper names it.
    d_lim: float = 0.235
    kinematic_weight: float = 1.5  # eq. 21 (authors' code)
    # Eq. 22. The authors' code set the footstep regularisation weights to 0. Without
    # this term nothing but the dynamics places a foot inside the reach limit: the footholds are barely
    # determined (two landing feet can trade lever arms for the same torques) and, since DDP's
    # Gauss-Newton model omits the r x f curvature of eq. 14, its steps along those cheap
    # directions overshoot. Measured on rolling trot problems (tests/test_mpc_footsteps.py):
    # 0 and 0.05 let cold solves stall at the 10-iteration limit with the footholds 5-20 cm
    # off; from 0.2 up every solve converges (2-4 iterations) and the touchdowns still move
    # ≈2 cm from the heuristic on average (0.2: 1.9 cm, 0.5: 1.9 cm, 2: 2.2 cm). 0.5 keeps a
    # margin over the measured threshold.
    shoulder_weight: float = 0.5
    step_weight: float = 0.0  # ||Δr||² on the step node (authors' code: 0)
    heuristic_weight: float = 0.0  # ||r - r*||² toward the heuristic (paper [18]; 0 = heuristic-free)
    # With a foothold map: the squared hinge of each stance foot's assigned region, per m² per node
    # (controllers.footholds.FootholdConfig.region_weight).
    region_weight: float = FootholdConfig().region_weight
