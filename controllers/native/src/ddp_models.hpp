// Centroidal action models of the DDP variants: C++ mirror of controllers/mpc/action_models.py and
// of the CentroidalOCP of controllers/mpc/ocp.py (paper eq. 13, 14, 16-22), one node at a time.
// Names follow the Python module: running nodes (one MPC period, control = 12 forces), step nodes
// (eq. 17, control = Δr of the landing feet), the terminal state; costs without a 1/2 factor.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <utility>
#include <vector>

#include "common.hpp"  // N_LEGS, STATE_DIM, FORCE_DIM and the fixed-size Eigen types

namespace solo::ddp {

constexpr int FEET_XY_DIM = 2 * N_LEGS;
constexpr int AUG_STATE_DIM = STATE_DIM + FEET_XY_DIM;
constexpr int X_POS = 0;
constexpr int X_RPY = 3;
constexpr int X_LINVEL = 6;
constexpr int X_ANGVEL = 9;
constexpr int YAW = X_RPY + 2;
constexpr int X_FEET = STATE_DIM;

using Vec = Eigen::VectorXd;  // Vec3, Vec6, Vec12, Mat3, Feet2, Feet3: common.hpp's
using Mat = Eigen::MatrixXd;
using FrictionM = Eigen::Matrix<double, 6, 3, Eigen::RowMajor>;

// Kinematic barrier and shoulder regularisation of the footsteps variant (eq. 21, 22).
struct FeetCosts {
  Feet2 shoulders_com_xy;  // shoulder offsets from the CoM in the base frame, metres
  double reach_limit = 0.0;  // metres (eq. 21's d_lim)
  double kinematic_weight = 0.0;
  double shoulder_weight = 0.0;
};

// Parameters of n running nodes (or, as the terminal, of one terminal state): RunningNodes.
struct RunningNodes {
  double dt = 0.0;
  double mass = 0.0;
  double gravity = 0.0;
  std::vector<Eigen::Vector4d> contacts;  // 1 = stance
  std::vector<Feet3> footholds;
  std::vector<Mat3> inertia_inv;
  std::vector<Vec12> x_ref;
  std::vector<Vec12> state_weights;
  std::vector<Vec12> force_ref;
  double force_weight = 0.0;
  double friction_weight = 0.0;
  FrictionM friction_m = FrictionM::Zero();
  Vec6 friction_c = Vec6::Zero();
  std::optional<FeetCosts> feet;
  std::optional<std::vector<Vec3>> lever_origin;  // fixed lever-arm origins (eq. 12), else the predicted CoM
  // Footsteps with a foothold map (RunningNodes.region_normals/offsets/weight): per node, foot and
  // edge k of its assigned region shrunk by the margin, n·r <= c'; region_edges = 0: no map.
  int region_edges = 0;
  std::vector<double> region_normals;  // (n, 4, K, 2) row-major
  std::vector<double> region_offsets;  // (n, 4, K)
  double region_weight = 0.0;

  int n() const { return static_cast<int>(contacts.size()); }
  int nx() const { return feet ? AUG_STATE_DIM : STATE_DIM; }
};

// A step node of eq. 17: r_i <- r_i + Δr_i for the feet `legs`.
struct StepNode {
  std::vector<int> legs;
  Eigen::MatrixXd targets;  // (len(legs), 2) heuristic touchdowns
  double step_weight = 0.0;
  double heuristic_weight = 0.0;

  int nu() const { return 2 * static_cast<int>(legs.size()); }
  int state_index(int j) const { return STATE_DIM + 2 * legs[j / 2] + j % 2; }
};

// First and second derivatives of one node (crocoddyl's names).
struct Derivatives {
  Mat fx, fu;
  Vec lx, lu;
  Mat lxx, luu, lxu;
  void resize(int nx, int nu);
};

enum class StageKind { run, step };
struct Stage {
  StageKind kind;
  int index;
};

// One horizon: x0, N running nodes, step nodes inserted before some of them, a terminal state.
struct CentroidalOCP {
  Vec x0;
  RunningNodes running;
  RunningNodes terminal;
  std::vector<StepNode> steps;
  std::vector<int> step_before;

  int nx() const { return running.nx(); }
  std::vector<Stage> stages() const;
};

// Running nodes: dynamics (eq. 16, the arithmetic of controllers/mpc/rollout.py), costs, derivatives.
void running_dynamics(const RunningNodes& nodes, int k, const Vec& x, const Vec& u, Vec& x_next);
double state_cost(const RunningNodes& nodes, int k, const Vec& x);
double control_cost(const RunningNodes& nodes, int k, const Vec& u);
double running_cost(const RunningNodes& nodes, int k, const Vec& x, const Vec& u);
void state_cost_derivatives(const RunningNodes& nodes, int k, const Vec& x, Vec& lx, Mat& lxx,
                            bool gauss_newton = true);
void control_cost_derivatives(const RunningNodes& nodes, int k, const Vec& u, Vec& lu, Mat& luu);
void running_derivatives(const RunningNodes& nodes, int k, const Vec& x, const Vec& u, Derivatives& d,
                         bool gauss_newton = true);

// Step nodes (eq. 17).
void step_dynamics(const StepNode& node, const Vec& x, const Vec& du, Vec& x_next);
double step_cost(const StepNode& node, const Vec& x, const Vec& du);
void step_derivatives(const StepNode& node, const Vec& x, const Vec& du, Derivatives& d);

}  // namespace solo::ddp
