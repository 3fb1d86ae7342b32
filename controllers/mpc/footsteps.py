"""The footsteps-optimising centroidal MPC (paper §IV, eq. 14, 17, 21, 22; Fig. 5c, 6b).

The state is augmented with the 8 foot xy coordinates; running nodes keep them constant and
use them as contact points (eq. 14: lever arms r_i - p, both optimised), and a step node
inserted at every touchdown of the horizon (after node 0) moves the landing feet by its
control Δr (eq. 17). The footholds of the feet in stance at node 0 are data
(``problem.footholds[0]``); the heuristic footholds of the problem are only the initial guess
of the future ones (and the target of the optional ``heuristic_weight``, 0 by default: the
paper's variant is heuristic-free). With the foothold map (``problem.regions``) every touchdown is
kept in the region its heuristic foothold was projected into (the region penalty of
:mod:`controllers.mpc.action_models`). Costs: those of the nonlinear variant, plus the kinematic
barrier (eq. 21) and the shoulder regularisation (eq. 22) on the stance feet of every node,
around the *predicted* shoulder projections sh_i = p_xy + R(yaw) o_i, where p is the predicted
CoM and o_i = shoulder - CoM offset in the base frame (the state holds the CoM, not the base).

``MPCSolution.footholds[k, i]`` is the optimised contact point of stance foot i at node k; for a
foot in swing at node k it is its next optimised touchdown in the horizon (the problem's
foothold if it has none), so ``footholds[0]`` gives the swing feet's touchdown targets.
"""

from __future__ import annotations

import logging

import numpy as np

from controllers.config import N_LEGS, MPCConfig, PlannerConfig
from controllers.mpc.action_models import X_FEET, FeetCosts, step_dynamics
from controllers.mpc.base import CentroidalBody, MPCProblem
from controllers.mpc.ddp import DDPResult
from controllers.mpc.ddp_config import FootstepsMPCConfig
from controllers.mpc.nonlinear import NonlinearMPC, renamed_solver
from controllers.mpc.ocp import CentroidalOCP, build_ocp

logger = logging.getLogger(__name__)

__all__ = ["FootstepsMPC", "FootstepsMPCConfig"]


class FootstepsMPC(NonlinearMPC):
    """Centroidal MPC that optimises the footholds of the horizon (paper eq. 14), solved by DDP.

    Build once; call :meth:`solve` every MPC period. Warm start: forces shifted by one node as
    the nonlinear variant, and each touchdown of the horizon starts from its optimised foothold
    of the previous solve (the heuristic one for a touchdown new to the horizon).
    """

    optimises_footsteps = True

    def __init__(
        self,
        config: MPCConfig,
        mass: float,
        inertia_body: np.ndarray,
        *,
        shoulders_xy: np.ndarray | None = None,
        com_offset: np.ndarray | None = None,
        solver_config: FootstepsMPCConfig | None = None,
        solver: str | None = None,
        backend: str | None = None,
    ) -> None:
        """Set up as :class:`NonlinearMPC`, with the shoulders of the kinematic terms.

        ``shoulders_xy`` (4, 2): shoulder projections in the base frame, metres (default
        ``PlannerConfig().shoulders_xy``, the feet at q_init); ``com_offset`` (3,): CoM in the
        base frame, metres (default 0; the stack passes ``RobotModel.com_offset_init``), used to
        place the shoulders relative to the CoM the state holds.
        """
        solver_config = FootstepsMPCConfig() if solver_config is None else solver_config
        if not isinstance(solver_config, FootstepsMPCConfig):
            raise ValueError(f"solver_config must be a FootstepsMPCConfig, got {type(solver_config).__name__}")
        if solver_config.d_lim <= 0.0:
            raise ValueError(f"d_lim must be positive metres, got {solver_config.d_lim}")
        if min(solver_config.kinematic_weight, solver_config.shoulder_weight) < 0.0:
            raise ValueError("kinematic_weight and shoulder_weight must be >= 0")
        solver = renamed_solver(solver, backend, type(self).__name__)
        super().__init__(config, mass, inertia_body, solver_config=solver_config, solver=solver)
        shoulders = np.asarray(PlannerConfig().shoulders_xy if shoulders_xy is None else shoulders_xy, float)
        if shoulders.shape != (N_LEGS, 2):
            raise ValueError(f"shoulders_xy must have shape ({N_LEGS}, 2), got {shoulders.shape}")
        offset = np.zeros(3) if com_offset is None else np.asarray(com_offset, dtype=float)
        if offset.shape != (3,):
            raise ValueError(f"com_offset must have shape (3,), got {offset.shape}")
        shoulders_com = shoulders - offset[None, 0:2]
        shoulders_com.setflags(write=False)
        self.feet = FeetCosts(
            shoulders_com_xy=shoulders_com,
            reach_limit=solver_config.d_lim,
            kinematic_weight=solver_config.kinematic_weight,
            shoulder_weight=solver_config.shoulder_weight,
        )
        # Touchdowns of the last successful solve: (node, leg) -> optimised xy.
        self._prev_touchdowns: dict[tuple[int, int], np.ndarray] = {}

    @classmethod
    def from_body(cls, config: MPCConfig, body: CentroidalBody, **options) -> FootstepsMPC:
        """Build for ``body``: its mass and inertia, and its shoulders relative to its CoM (eq. 21, 22)."""
        return cls(
            config, body.mass, body.inertia, shoulders_xy=body.shoulders_xy, com_offset=body.com_offset, **options
        )

    @property
    def reach_limit(self) -> float:
        """Largest shoulder-to-touchdown distance of an optimised foothold, metres (``solver_config.d_lim``, eq. 21)."""
        return self.solver_config.d_lim

    def reset(self) -> None:
        """Drop the warm start (forces and footholds)."""
        super().reset()
        self._prev_touchdowns = {}

    # ------------------------------------------------------------------- variant hooks

    @staticmethod
    def _default_solver_config() -> FootstepsMPCConfig:
        return FootstepsMPCConfig()

    def _build_ocp(self, problem: MPCProblem) -> CentroidalOCP:
        regions = getattr(problem, "regions", None)
        if regions is not None and self.solver == "crocoddyl":
            raise ValueError(
                "the crocoddyl solver has no foothold-region cost: with foothold regions use the "
                "footsteps MPC's solver 'numpy' or 'native'"
            )
        return build_ocp(
            problem,
            self.config,
            self.solver_config,
            self.mass,
            self._inertia_body_inv,
            self.feet,
            regions=regions,
            region_weight=self.solver_config.region_weight,
        )

    def _initial_steps(self, ocp: CentroidalOCP, problem: MPCProblem) -> list[np.ndarray]:
        """Return the initial Δr of each step node: to last solve's touchdown, else to the heuristic one."""
        feet_xy = ocp.x0[X_FEET].reshape(N_LEGS, 2).copy()
        shift = self._shift
        d_xy, _ = self._frame_shift(np.asarray(problem.x0, dtype=float))
        out = []
        for node, k in zip(ocp.steps, ocp.step_before, strict=True):
            target = node.targets.copy()
            for j, leg in enumerate(node.legs):
                prev = self._prev_touchdowns.get((k + shift, leg))
                if prev is not None:
                    target[j] = prev + d_xy
            legs = list(node.legs)
            out.append((target - feet_xy[legs]).ravel())
            feet_xy[legs] = target
        return out

    def _initial_states(self, ocp: CentroidalOCP, problem: MPCProblem, u_step: list[np.ndarray]) -> np.ndarray:
        """Return the stage states (S + 1, 20): base as the nonlinear variant, feet moved by ``u_step``."""
        base = self._initial_base_states(problem)
        out = np.empty((len(ocp.stages()) + 1, ocp.nx))
        x = ocp.x0.copy()
        out[0] = x
        for s, (kind, i) in enumerate(ocp.stages()):
            if kind == "run":
                x = np.concatenate([base[i + 1], x[X_FEET]])
            else:
                x = step_dynamics(ocp.steps[i], x, u_step[i])
            out[s + 1] = x
        return out

    def _solution_footholds(self, ocp: CentroidalOCP, problem: MPCProblem, result: DDPResult) -> np.ndarray:
        """Return the contact points (N, 4, 3) of the solution (see the module docstring)."""
        footholds = np.asarray(problem.footholds, dtype=float).copy()
        contacts = np.asarray(problem.contacts, dtype=bool)
        stages = ocp.stages()
        run_state = np.array([s for s, (kind, _) in enumerate(stages) if kind == "run"])
        feet_xy = result.xs[run_state][:, X_FEET].reshape(-1, N_LEGS, 2)  # state entering node k
        footholds[:, :, 0:2] = np.where(contacts[:, :, None], feet_xy, footholds[:, :, 0:2])
        # Swing feet: their next touchdown in the horizon (node index n = none).
        n = contacts.shape[0]
        landing = np.zeros_like(contacts)
        landing[1:] = contacts[1:] & ~contacts[:-1]
        land_at = np.where(landing, np.arange(n)[:, None], n)
        next_land = np.minimum.accumulate(land_at[::-1], axis=0)[::-1]  # (N, 4)
        fill = ~contacts & (next_land < n)
        rows, legs = np.nonzero(fill)
        footholds[rows, legs, 0:2] = footholds[next_land[rows, legs], legs, 0:2]
        return footholds

    def _remember(self, ocp: CentroidalOCP, problem: MPCProblem, result: DDPResult, footholds) -> None:
        self._prev_touchdowns = {
            (k, leg): footholds[k, leg, 0:2].copy()
            for node, k in zip(ocp.steps, ocp.step_before, strict=True)
            for leg in node.legs
        }
