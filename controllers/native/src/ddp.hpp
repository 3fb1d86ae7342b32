// DDP for the centroidal OCP: C++ mirror of BatchedDDP (controllers/mpc/ddp.py), crocoddyl's
// SolverDDP algorithm (Gauss-Newton backward Riccati sweep on the augmented state [dx, 1],
// Levenberg-Marquardt regularisation of Quu, nonlinear rollouts with an Armijo line search,
// infeasible warm start). Same iteration rules, statuses and numbers as the Python solver.
#pragma once

#include <string>
#include <vector>

#include "ddp_models.hpp"

namespace solo::ddp {

// NonlinearMPCConfig's solver numbers, read from it by attribute name (ddp_bindings.cpp's
// ddp_config): the Python config holds their values, none are repeated here.
struct DDPConfig {
  int max_iter;
  double stop_tol;
  double accept_ratio;
  int line_search_steps;
  double reg_min;
  double reg_max;
  double reg_factor;
};

// Outcome of BatchedDDP::solve (DDPResult).
struct DDPResult {
  std::vector<Vec> xs;      // S + 1 states entering each stage, then the final state
  std::vector<Vec> u_run;   // N forces of the running nodes
  std::vector<Vec> u_step;  // Δr of the step nodes
  double cost = 0.0;
  bool converged = false;
  std::string status;
  int iterations = 0;
};

class BatchedDDP {
 public:
  explicit BatchedDDP(const DDPConfig& config) : config_(config) {}

  // Run at most max_iter iterations from (u_run, u_step); xs_init (S + 1 states) may be
  // infeasible, empty = roll the controls out first. Never throws on divergence.
  DDPResult solve(const CentroidalOCP& ocp, std::vector<Vec> u_run, std::vector<Vec> u_step,
                  const std::vector<Vec>* xs_init) const;

 private:
  DDPConfig config_;
};

// Total cost of a trajectory (BatchedDDP._total_cost).
double total_cost(const CentroidalOCP& ocp, const std::vector<Stage>& stages, const std::vector<Vec>& xs,
                  const std::vector<Vec>& u_run, const std::vector<Vec>& u_step);

}  // namespace solo::ddp
