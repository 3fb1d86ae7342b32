// The per-solve part of the DDP variants (controllers/mpc/nonlinear.py, controllers/mpc/footsteps.py,
// paper §IV eq. 13, 14, 16-22): the OCP of one problem (build_ocp of controllers/mpc/ocp.py), the
// warm start shifted from the previous solve (forces, states, the footsteps variant's touchdowns),
// the DDP solve (ddp.hpp) and its read-out, as NonlinearMPC.solve and FootstepsMPC's hooks do them.
//
// The numbers that do not change between solves (weights, friction rows, the footsteps costs,
// the solver settings) come from a CentroidalOCP the Python class built once, so no number of
// the MPC lives here; only the per-node data (contacts, footholds, inertia, references, steps)
// is written per solve. With foothold regions (MPCProblem.regions, the foothold map; the regions
// ControlStack::solve_mpc holds) the footsteps variant's OCP has the region cost of build_ocp:
// each stance foot of each node kept in the region its problem foothold is projected into.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "ddp.hpp"
#include "ddp_models.hpp"

namespace solo {
class RegionSet;  // planning.hpp
}

namespace solo::ddp {

// What NonlinearMPC.solve returns (MPCSolution without the solve time).
struct NonlinearMPCResult {
  std::vector<double> forces, states;  // (N, 12) each, row-major; NaN after a failure
  std::vector<double> footholds;       // (N, 4, 3) contact points of the solution (the problem's after a failure)
  bool success = false;
  std::string status;
  int iterations = 0;
};

class NonlinearMPC {
 public:
  // ``prototype``: the OCP of any problem, built by the Python class (its constant numbers are
  // kept, its per-node data replaced at each solve); ``frozen_com``: NonlinearMPC.frozen_com;
  // the step nodes' weights come from the solver config (FootstepsMPCConfig) when ``footsteps``.
  // ``region_weight``: FootstepsMPCConfig.region_weight, the region cost with foothold regions.
  NonlinearMPC(CentroidalOCP prototype, const DDPConfig& config, Mat3 inertia_body_inv, bool frozen_com,
               bool footsteps, double step_weight, double heuristic_weight, double region_weight = 0.0);

  // Drop the warm start (NonlinearMPC.reset).
  void reset();
  // One solve: x0 (12), x_ref (N, 12), contacts (N, 4), footholds (N, 4, 3), row-major. Never
  // throws on a solver failure or non-finite input (status "non-finite input"). ``regions``: the
  // foothold map's regions in h, shrunk by the foothold inset (nullptr or empty: none; the
  // footsteps variant only).
  NonlinearMPCResult solve(const double* x0, const double* x_ref, const bool* contacts, const double* footholds,
                           const RegionSet* regions = nullptr);
  // solve() with the regions given as polygons: vertices (R, K, 2) row-major, padded; counts (R)
  // vertices of each; margin (metres) they are shrunk by (planning.hpp's RegionSet).
  NonlinearMPCResult solve_mapped(const double* x0, const double* x_ref, const bool* contacts, const double* footholds,
                                  const std::vector<double>& vertices, const std::vector<int>& counts, int max_vertices,
                                  double margin);
  int horizon() const { return horizon_; }

 private:
  CentroidalOCP build_ocp(const double* x0, const double* x_ref, const bool* contacts, const double* footholds,
                          const RegionSet* regions) const;
  void assign_regions(RunningNodes& run, RunningNodes& term, const bool* contacts, const RegionSet& regions) const;
  std::vector<Vec> initial_forces(const bool* contacts) const;
  void frame_shift(const double* x0, double& dx, double& dy, double& dyaw) const;
  std::vector<Vec> initial_base_states(const double* x0, const double* x_ref) const;
  std::vector<Vec> initial_steps(const CentroidalOCP& ocp, const double* x0) const;
  std::vector<Vec> initial_states(const CentroidalOCP& ocp, const std::vector<Stage>& stages, const double* x0,
                                  const double* x_ref, const std::vector<Vec>& u_step) const;
  void solution_footholds(const CentroidalOCP& ocp, const std::vector<Stage>& stages, const DDPResult& result,
                          const bool* contacts, std::vector<double>& footholds) const;
  NonlinearMPCResult failed(const std::string& status, int iterations, const double* footholds) const;

  CentroidalOCP prototype_;
  BatchedDDP ddp_;
  Mat3 inertia_body_inv_;
  bool frozen_com_, footsteps_;
  double step_weight_, heuristic_weight_, region_weight_;
  int horizon_;
  // Warm start: the last successful solve's forces and predicted states (N, 12) each, and its
  // touchdowns (node, leg) -> optimised xy (footsteps variant).
  bool has_prev_ = false;
  std::vector<Vec12> prev_forces_, prev_states_;
  std::map<std::pair<int, int>, Eigen::Vector2d> prev_touchdowns_;
  int solves_ = 0, prev_solve_ = 0;
};

}  // namespace solo::ddp
