"""Solver and barrier numbers of the DDP variants (nonlinear, footsteps) that ``MPCConfig`` does not hold."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.footholds import FootholdConfig


@dataclass(frozen=True)
class NonlinearMPCConfig:
    """Solver and barrier numbers of the DDP variants that ``MPCConfig`` does not hold."""

    # Weight of the squared friction/force barriers of eq. 20, per N². Not in the paper: chosen
    # where the bounds' violation stops shrinking, with a margin (controllers/README.md).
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
    # Eq. 22 (the authors' code: 0). Without it nothing but the dynamics places a foot inside
    # the reach limit: the footholds are barely determined (two landing feet can trade lever
    # arms for the same torques) and, since DDP's Gauss-Newton model omits the r x f curvature of
    # eq. 14, its steps along those cheap directions overshoot; 0.5 is above the smallest weight
    # with which every solve converges, with a margin (controllers/README.md).
    shoulder_weight: float = 0.5
    step_weight: float = 0.0  # ||Δr||² on the step node (authors' code: 0)
    heuristic_weight: float = 0.0  # ||r - r*||² toward the heuristic (paper [18]; 0 = heuristic-free)
    # With a foothold map: the squared hinge of each stance foot's assigned region, per m² per node
    # (controllers.footholds.FootholdConfig.region_weight).
    region_weight: float = FootholdConfig().region_weight
