"""The optimal control problem of the DDP variants: one horizon of running and step nodes (paper Fig. 6b)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.config import GRAVITY, N_LEGS, MPCConfig
from controllers.footholds import PAD_OFFSET, RegionSet
from controllers.geometry import rot_z
from controllers.mpc.action_models import (
    YAW,
    FeetCosts,
    RunningNodes,
    StepNode,
    friction_offset,
    friction_rows,
    running_dynamics,
    step_dynamics,
)
from controllers.mpc.base import FORCE_DIM, X_POS, MPCProblem
from controllers.mpc.ddp_config import FootstepsMPCConfig, NonlinearMPCConfig


@dataclass
class CentroidalOCP:
    """One horizon: x0, N running nodes, step nodes inserted before some of them, a terminal state.

    ``steps[j]`` is inserted right before running node ``step_before[j]`` (1 <= it < N).
    """

    x0: np.ndarray  # (nx,)
    running: RunningNodes  # n = N
    terminal: RunningNodes  # n = 1, tracking of x_N (+ feet costs)
    steps: list[StepNode]
    step_before: list[int]

    @property
    def nx(self) -> int:
        """State dimension."""
        return self.running.nx

    def stages(self) -> list[tuple[str, int]]:
        """Return the stage sequence [("step", j) | ("run", k)] in time order."""
        out: list[tuple[str, int]] = []
        j = 0
        for k in range(self.running.n):
            while j < len(self.steps) and self.step_before[j] == k:
                out.append(("step", j))
                j += 1
            out.append(("run", k))
        return out

    def rollout(self, u_run: np.ndarray, u_step: list[np.ndarray]) -> np.ndarray:
        """Return the states (S + 1, nx) entering each stage (and the final state) for these controls."""
        xs = [self.x0]
        x = self.x0
        for kind, i in self.stages():
            if kind == "run":
                x = running_dynamics(self.running.select(slice(i, i + 1)), x[None], u_run[i : i + 1])[0]
            else:
                x = step_dynamics(self.steps[i], x, u_step[i])
            xs.append(x)
        return np.array(xs)


def build_ocp(
    problem: MPCProblem,
    config: MPCConfig,
    solver_config: NonlinearMPCConfig,
    mass: float,
    inertia_body_inv: np.ndarray,
    feet: FeetCosts | None = None,
    targets_xy: np.ndarray | None = None,
    frozen_com: bool = False,
    regions: RegionSet | None = None,
    region_weight: float = 0.0,
) -> CentroidalOCP:
    """Build the OCP of a validated ``problem``.

    Node k starts from x0 (k = 0) or the state predicted for x_ref[k - 1]; its world inertia is
    turned by the yaw of that node's reference state (x0's for node 0), as in the linear variant.
    With ``feet`` (footsteps variant) the state holds the foot xy, x0's taken from
    ``problem.footholds[0]``, and a step node is inserted at every touchdown after node 0;
    ``targets_xy`` (N, 4, 2) are the step nodes' heuristic targets (default: the problem's).
    ``frozen_com`` starts the lever arms from the reference CoM of each node (eq. 12, the
    linear variant's model) instead of the predicted one. With ``feet`` and ``regions`` (the
    foothold map), each stance foot of each node is assigned the region its problem foothold is
    projected into and kept in it by the region penalty (``region_weight``, per m²).
    """
    n = config.horizon
    x0 = np.asarray(problem.x0, dtype=float)
    x_ref = np.asarray(problem.x_ref, dtype=float)
    contacts = np.asarray(problem.contacts, dtype=bool)
    footholds = np.asarray(problem.footholds, dtype=float)
    stance = contacts.astype(float)

    yaws = np.concatenate([[x0[YAW]], x_ref[:-1, YAW]])
    rot = rot_z(yaws)
    iinv = rot @ inertia_body_inv @ rot.transpose(0, 2, 1)
    node_ref = np.vstack([x0[None], x_ref[:-1]])
    weights = np.tile(np.asarray(config.state_weights, dtype=float), (n, 1))
    weights[0] = 0.0  # x_0 is fixed: its tracking term is a constant
    n_contacts = contacts.sum(axis=1)
    fz_ref = np.where(n_contacts > 0, mass * GRAVITY / np.maximum(n_contacts, 1), 0.0)
    force_ref = np.zeros((n, N_LEGS, 3))
    force_ref[:, :, 2] = fz_ref[:, None] * stance
    common = {
        "dt": config.dt,
        "mass": mass,
        "force_weight": config.force_weight,
        "friction_weight": solver_config.friction_weight,
        "friction_m": friction_rows(config.mu),
        "friction_c": friction_offset(config.fz_min, config.fz_max),
        "feet": feet,
    }
    running = RunningNodes(
        contacts=stance,
        footholds=footholds,
        inertia_inv=iinv,
        x_ref=node_ref,
        state_weights=weights,
        force_ref=force_ref.reshape(n, FORCE_DIM),
        lever_origin=node_ref[:, X_POS].copy() if frozen_com else None,
        **common,
    )
    terminal = RunningNodes(
        contacts=stance[-1:],
        footholds=footholds[-1:],
        inertia_inv=iinv[-1:],
        x_ref=x_ref[-1:],
        state_weights=np.asarray(config.state_weights, dtype=float)[None],
        force_ref=np.zeros((1, FORCE_DIM)),
        **common,
    )
    steps: list[StepNode] = []
    step_before: list[int] = []
    if feet is None:
        return CentroidalOCP(x0, running, terminal, steps, step_before)
    if not isinstance(solver_config, FootstepsMPCConfig):
        raise TypeError(f"the footsteps OCP needs a FootstepsMPCConfig, got {type(solver_config).__name__}")
    targets = footholds[:, :, 0:2] if targets_xy is None else targets_xy
    landing = contacts[1:] & ~contacts[:-1]
    for k in range(1, n):
        legs = tuple(int(i) for i in np.flatnonzero(landing[k - 1]))
        if legs:
            steps.append(
                StepNode(
                    legs=legs,
                    targets=targets[k, list(legs)].copy(),
                    step_weight=solver_config.step_weight,
                    heuristic_weight=solver_config.heuristic_weight,
                )
            )
            step_before.append(k)
    if regions is not None:
        normals, offsets = assigned_regions(regions, footholds[:, :, 0:2], contacts)
        for nodes, rows in ((running, slice(None)), (terminal, slice(-1, None))):
            nodes.region_normals, nodes.region_offsets = normals[rows], offsets[rows]
            nodes.region_weight = float(region_weight)
    x0_aug = np.concatenate([x0, footholds[0, :, 0:2].ravel()])
    return CentroidalOCP(x0_aug, running, terminal, steps, step_before)


def assigned_regions(
    regions: RegionSet, footholds_xy: np.ndarray, contacts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return the half-planes (N, 4, K, 2), (N, 4, K) of the region assigned to each stance foot of each node.

    The region a foothold (N, 4, 2) is projected into (:meth:`RegionSet.project`), shrunk by the
    margin; swing feet and footholds no region can hold get never-active half-planes. A foot
    kept in stance on the same foothold keeps its node's region (projected once per stance).
    """
    contacts = np.asarray(contacts, dtype=bool)
    footholds_xy = np.asarray(footholds_xy, dtype=float)
    same = np.zeros_like(contacts)
    same[1:] = contacts[1:] & contacts[:-1] & (footholds_xy[1:] == footholds_xy[:-1]).all(axis=-1)
    new = contacts & ~same  # (N, 4): the stance nodes whose foothold is projected
    nodes = np.arange(len(contacts))[:, None]
    first = np.maximum.accumulate(np.where(new, nodes, 0), axis=0)  # (N, 4): the node it was projected at
    index = np.full(contacts.shape, -1)
    index[new] = regions.project(footholds_xy[new])[1]
    index = index[first, np.arange(contacts.shape[1])]
    assigned = contacts & (index >= 0)
    normals, offsets = regions.shrunk
    out_n = np.zeros((*index.shape, normals.shape[1], 2))
    out_c = np.full((*index.shape, normals.shape[1]), PAD_OFFSET)
    out_n[assigned] = normals[index[assigned]]
    out_c[assigned] = offsets[index[assigned]]
    return out_n, out_c
