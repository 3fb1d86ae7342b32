// See nonlinear_mpc.hpp. Each function names the Python function or method it mirrors.
#include "nonlinear_mpc.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "planning.hpp"

namespace solo::ddp {

namespace {

bool all_finite(const double* values, std::size_t size) {
  for (std::size_t k = 0; k < size; ++k) {
    if (!std::isfinite(values[k])) {
      return false;
    }
  }
  return true;
}

// rot_z(yaw) of controllers/geometry.py.
Mat3 rot_z(double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  Mat3 rot = Mat3::Zero();
  rot(0, 0) = c;
  rot(0, 1) = -s;
  rot(1, 0) = s;
  rot(1, 1) = c;
  rot(2, 2) = 1.0;
  return rot;
}

// FAILED_STATUSES of controllers/mpc/nonlinear.py: after these the solution is not applied.
bool failed_status(const std::string& status) {
  return status == "non-finite input" || status == "non-finite initial guess" || status == "regularisation limit";
}

}  // namespace

NonlinearMPC::NonlinearMPC(CentroidalOCP prototype, const DDPConfig& config, Mat3 inertia_body_inv, bool frozen_com,
                           bool footsteps, double step_weight, double heuristic_weight, double region_weight)
    : prototype_(std::move(prototype)),
      ddp_(config),
      inertia_body_inv_(inertia_body_inv),
      frozen_com_(frozen_com),
      footsteps_(footsteps),
      step_weight_(step_weight),
      heuristic_weight_(heuristic_weight),
      region_weight_(region_weight),
      horizon_(prototype_.running.n()) {
  if (horizon_ < 2 || prototype_.terminal.n() != 1) {
    throw std::invalid_argument("NonlinearMPC: the prototype OCP needs >= 2 running nodes and one terminal node");
  }
  if (footsteps_ != prototype_.running.feet.has_value()) {
    throw std::invalid_argument("NonlinearMPC: the prototype OCP's feet costs do not match the variant");
  }
}

void NonlinearMPC::reset() {
  has_prev_ = false;
  prev_forces_.clear();
  prev_states_.clear();
  prev_touchdowns_.clear();
  solves_ = 0;
  prev_solve_ = 0;
}

// build_ocp (controllers/mpc/ocp.py) of a validated problem.
CentroidalOCP NonlinearMPC::build_ocp(const double* x0, const double* x_ref, const bool* contacts,
                                      const double* footholds, const RegionSet* regions) const {
  const int n = horizon_;
  CentroidalOCP ocp;
  ocp.running = prototype_.running;
  ocp.terminal = prototype_.terminal;
  RunningNodes& run = ocp.running;
  RunningNodes& term = ocp.terminal;
  const double mass = run.mass;
  const double gravity = run.gravity;
  const Vec12 weights = term.state_weights[0];  // the config's state weights
  run.contacts.assign(n, Eigen::Vector4d::Zero());
  run.footholds.assign(n, Feet3::Zero());
  run.inertia_inv.assign(n, Mat3::Zero());
  run.x_ref.assign(n, Vec12::Zero());
  run.state_weights.assign(n, weights);
  run.state_weights[0].setZero();  // x_0 is fixed: its tracking term is a constant
  run.force_ref.assign(n, Vec12::Zero());
  for (int k = 0; k < n; ++k) {
    int n_contacts = 0;
    for (int i = 0; i < N_LEGS; ++i) {
      run.contacts[k](i) = contacts[N_LEGS * k + i] ? 1.0 : 0.0;
      n_contacts += contacts[N_LEGS * k + i];
    }
    run.footholds[k] = Eigen::Map<const Feet3>(footholds + 3 * N_LEGS * k);
    const double yaw = k == 0 ? x0[YAW] : x_ref[STATE_DIM * (k - 1) + YAW];
    const Mat3 rot = rot_z(yaw);
    const Mat3 turned = rot * inertia_body_inv_;
    run.inertia_inv[k] = turned * rot.transpose();
    run.x_ref[k] = Eigen::Map<const Vec12>(k == 0 ? x0 : x_ref + STATE_DIM * (k - 1));
    const double fz_ref = n_contacts > 0 ? mass * gravity / std::max(n_contacts, 1) : 0.0;
    for (int i = 0; i < N_LEGS; ++i) {
      run.force_ref[k](3 * i + 2) = fz_ref * run.contacts[k](i);
    }
  }
  if (frozen_com_) {
    std::vector<Vec3> origins(n);
    for (int k = 0; k < n; ++k) {
      origins[k] = run.x_ref[k].segment<3>(X_POS);
    }
    run.lever_origin = std::move(origins);
  } else {
    run.lever_origin.reset();
  }
  term.contacts = {run.contacts[n - 1]};
  term.footholds = {run.footholds[n - 1]};
  term.inertia_inv = {run.inertia_inv[n - 1]};
  term.x_ref = {Vec12(Eigen::Map<const Vec12>(x_ref + STATE_DIM * (n - 1)))};
  term.state_weights = {weights};
  term.force_ref = {Vec12::Zero()};
  term.lever_origin.reset();
  if (!footsteps_) {
    ocp.x0 = Eigen::Map<const Vec12>(x0);
    return ocp;
  }
  for (int k = 1; k < n; ++k) {
    StepNode node;
    for (int i = 0; i < N_LEGS; ++i) {
      if (contacts[N_LEGS * k + i] && !contacts[N_LEGS * (k - 1) + i]) {
        node.legs.push_back(i);
      }
    }
    if (node.legs.empty()) {
      continue;
    }
    node.targets.resize(static_cast<Eigen::Index>(node.legs.size()), 2);
    for (std::size_t j = 0; j < node.legs.size(); ++j) {
      node.targets(static_cast<Eigen::Index>(j), 0) = run.footholds[k](node.legs[j], 0);
      node.targets(static_cast<Eigen::Index>(j), 1) = run.footholds[k](node.legs[j], 1);
    }
    node.step_weight = step_weight_;
    node.heuristic_weight = heuristic_weight_;
    ocp.steps.push_back(std::move(node));
    ocp.step_before.push_back(k);
  }
  if (regions != nullptr && !regions->empty()) {
    assign_regions(run, term, contacts, *regions);
  }
  ocp.x0.resize(AUG_STATE_DIM);
  ocp.x0.head<STATE_DIM>() = Eigen::Map<const Vec12>(x0);
  for (int i = 0; i < N_LEGS; ++i) {
    ocp.x0(X_FEET + 2 * i) = run.footholds[0](i, 0);
    ocp.x0(X_FEET + 2 * i + 1) = run.footholds[0](i, 1);
  }
  return ocp;
}

// assigned_regions (controllers/mpc/ocp.py): the half-planes of the region each stance foot's
// foothold is projected into, per node (the same foothold all along a stance: projected once);
// swing feet and footholds no region can hold get never-active half-planes.
void NonlinearMPC::assign_regions(RunningNodes& run, RunningNodes& term, const bool* contacts,
                                  const RegionSet& regions) const {
  constexpr double never_active = 1e9;  // controllers.footholds.PAD_OFFSET
  const int n = horizon_, k_edges = regions.edges();
  run.region_edges = term.region_edges = k_edges;
  run.region_weight = term.region_weight = region_weight_;
  run.region_normals.assign(static_cast<std::size_t>(n) * N_LEGS * k_edges * 2, 0.0);
  run.region_offsets.assign(static_cast<std::size_t>(n) * N_LEGS * k_edges, never_active);
  int index[N_LEGS] = {-1, -1, -1, -1};
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      if (!contacts[N_LEGS * k + i]) {
        continue;
      }
      const bool same = k > 0 && contacts[N_LEGS * (k - 1) + i] &&
                        run.footholds[k](i, 0) == run.footholds[k - 1](i, 0) &&
                        run.footholds[k](i, 1) == run.footholds[k - 1](i, 1);
      if (!same) {
        double x = run.footholds[k](i, 0), y = run.footholds[k](i, 1);
        index[i] = regions.project(x, y);
      }
      if (index[i] < 0) {
        continue;
      }
      for (int e = 0; e < k_edges; ++e) {
        const std::size_t j = (static_cast<std::size_t>(k) * N_LEGS + i) * k_edges + e;
        run.region_normals[2 * j] = regions.normal_x(index[i], e);
        run.region_normals[2 * j + 1] = regions.normal_y(index[i], e);
        run.region_offsets[j] = regions.shrunk_offset(index[i], e);
      }
    }
  }
  const std::size_t last = static_cast<std::size_t>(n - 1) * N_LEGS * k_edges;
  term.region_normals.assign(run.region_normals.begin() + 2 * last, run.region_normals.end());
  term.region_offsets.assign(run.region_offsets.begin() + last, run.region_offsets.end());
}

// NonlinearMPC._initial_forces: the previous forces shifted by one node (last copied), else
// m g / n_c per stance foot; a stance foot without a stance force starts from the nominal one.
std::vector<Vec> NonlinearMPC::initial_forces(const bool* contacts) const {
  const int n = horizon_;
  const int shift = solves_ - prev_solve_;
  const double mass = prototype_.running.mass, gravity = prototype_.running.gravity;
  std::vector<Vec> out(n, Vec::Zero(FORCE_DIM));
  for (int k = 0; k < n; ++k) {
    int n_contacts = 0;
    for (int i = 0; i < N_LEGS; ++i) {
      n_contacts += contacts[N_LEGS * k + i];
    }
    const double nominal_z = mass * gravity / std::max(n_contacts, 1);
    const bool warm = has_prev_ && shift < n;
    const Vec12* shifted = warm ? &prev_forces_[std::min(k + shift, n - 1)] : nullptr;
    for (int i = 0; i < N_LEGS; ++i) {
      const double stance = contacts[N_LEGS * k + i] ? 1.0 : 0.0;
      const bool usable = shifted != nullptr && (*shifted)(3 * i + 2) > 0.0;
      for (int c = 0; c < 3; ++c) {
        const double f = usable ? (*shifted)(3 * i + c) : (c == 2 ? nominal_z : 0.0);
        out[k](3 * i + c) = f * stance;
      }
    }
  }
  return out;
}

// NonlinearMPC._frame_shift: (δxy, δyaw) carrying the previous solution's frame to this problem's.
void NonlinearMPC::frame_shift(const double* x0, double& dx, double& dy, double& dyaw) const {
  const int shift = solves_ - prev_solve_;
  dx = dy = dyaw = 0.0;
  if (!has_prev_ || shift > horizon_) {
    return;
  }
  const Vec12& now = prev_states_[shift - 1];
  dx = x0[0] - now(0);
  dy = x0[1] - now(1);
  dyaw = x0[YAW] - now(YAW);
}

// NonlinearMPC._initial_base_states: x_0..x_N, the last solution shifted, else the reference.
std::vector<Vec> NonlinearMPC::initial_base_states(const double* x0, const double* x_ref) const {
  const int n = horizon_;
  const int shift = solves_ - prev_solve_;
  std::vector<Vec> out(n + 1);
  out[0] = Eigen::Map<const Vec12>(x0);
  if (!has_prev_ || shift > n) {
    for (int k = 0; k < n; ++k) {
      out[k + 1] = Eigen::Map<const Vec12>(x_ref + STATE_DIM * k);
    }
    return out;
  }
  double dx, dy, dyaw;
  frame_shift(x0, dx, dy, dyaw);
  for (int k = 0; k < n; ++k) {
    Vec x = prev_states_[std::min(k + shift, n - 1)];
    x(0) += dx;
    x(1) += dy;
    x(YAW) += dyaw;
    out[k + 1] = std::move(x);
  }
  return out;
}

// FootstepsMPC._initial_steps: each step node's Δr to last solve's touchdown, else to the heuristic one.
std::vector<Vec> NonlinearMPC::initial_steps(const CentroidalOCP& ocp, const double* x0) const {
  std::vector<Vec> out;
  if (!footsteps_) {
    return out;
  }
  const int shift = solves_ - prev_solve_;
  Feet2 feet_xy;
  for (int i = 0; i < N_LEGS; ++i) {
    feet_xy(i, 0) = ocp.x0(X_FEET + 2 * i);
    feet_xy(i, 1) = ocp.x0(X_FEET + 2 * i + 1);
  }
  double dx, dy, dyaw;
  frame_shift(x0, dx, dy, dyaw);
  for (std::size_t s = 0; s < ocp.steps.size(); ++s) {
    const StepNode& node = ocp.steps[s];
    const int k = ocp.step_before[s];
    Vec du(node.nu());
    for (std::size_t j = 0; j < node.legs.size(); ++j) {
      const int leg = node.legs[j];
      double tx = node.targets(static_cast<Eigen::Index>(j), 0), ty = node.targets(static_cast<Eigen::Index>(j), 1);
      const auto prev = prev_touchdowns_.find({k + shift, leg});
      if (prev != prev_touchdowns_.end()) {
        tx = prev->second(0) + dx;
        ty = prev->second(1) + dy;
      }
      du(2 * j) = tx - feet_xy(leg, 0);
      du(2 * j + 1) = ty - feet_xy(leg, 1);
      feet_xy(leg, 0) = tx;
      feet_xy(leg, 1) = ty;
    }
    out.push_back(std::move(du));
  }
  return out;
}

// NonlinearMPC._initial_states / FootstepsMPC._initial_states: the states entering each stage.
std::vector<Vec> NonlinearMPC::initial_states(const CentroidalOCP& ocp, const std::vector<Stage>& stages,
                                              const double* x0, const double* x_ref,
                                              const std::vector<Vec>& u_step) const {
  std::vector<Vec> base = initial_base_states(x0, x_ref);
  if (!footsteps_) {
    return base;
  }
  std::vector<Vec> out(stages.size() + 1);
  Vec x = ocp.x0;
  out[0] = x;
  for (std::size_t s = 0; s < stages.size(); ++s) {
    const auto [kind, i] = stages[s];
    if (kind == StageKind::run) {
      x.head<STATE_DIM>() = base[i + 1];
    } else {
      Vec next;
      step_dynamics(ocp.steps[i], x, u_step[i], next);
      x = std::move(next);
    }
    out[s + 1] = x;
  }
  return out;
}

// FootstepsMPC._solution_footholds: stance feet at the optimised contact points of their node,
// swing feet at their next optimised touchdown in the horizon (the problem's if none).
void NonlinearMPC::solution_footholds(const CentroidalOCP& ocp, const std::vector<Stage>& stages,
                                      const DDPResult& result, const bool* contacts,
                                      std::vector<double>& footholds) const {
  if (!footsteps_) {
    return;
  }
  const int n = horizon_;
  for (std::size_t s = 0; s < stages.size(); ++s) {
    const auto [kind, k] = stages[s];
    if (kind != StageKind::run) {
      continue;
    }
    const Vec& x = result.xs[s];  // the state entering node k
    for (int i = 0; i < N_LEGS; ++i) {
      if (contacts[N_LEGS * k + i]) {
        footholds[3 * (N_LEGS * k + i)] = x(X_FEET + 2 * i);
        footholds[3 * (N_LEGS * k + i) + 1] = x(X_FEET + 2 * i + 1);
      }
    }
  }
  for (int i = 0; i < N_LEGS; ++i) {
    int next_land = n;  // node of the next touchdown at or after k (n: none)
    for (int k = n - 1; k >= 0; --k) {
      const bool stance = contacts[N_LEGS * k + i];
      if (k >= 1 && stance && !contacts[N_LEGS * (k - 1) + i]) {
        next_land = k;
      }
      if (!stance && next_land < n) {
        footholds[3 * (N_LEGS * k + i)] = footholds[3 * (N_LEGS * next_land + i)];
        footholds[3 * (N_LEGS * k + i) + 1] = footholds[3 * (N_LEGS * next_land + i) + 1];
      }
    }
  }
  (void)ocp;
}

NonlinearMPCResult NonlinearMPC::failed(const std::string& status, int iterations, const double* footholds) const {
  const int n = horizon_;
  NonlinearMPCResult r;
  r.forces.assign(static_cast<std::size_t>(n) * FORCE_DIM, std::numeric_limits<double>::quiet_NaN());
  r.states.assign(static_cast<std::size_t>(n) * STATE_DIM, std::numeric_limits<double>::quiet_NaN());
  r.footholds.assign(footholds, footholds + static_cast<std::ptrdiff_t>(n) * N_LEGS * 3);
  r.success = false;
  r.status = status;
  r.iterations = iterations;
  return r;
}

NonlinearMPCResult NonlinearMPC::solve_mapped(const double* x0, const double* x_ref, const bool* contacts,
                                              const double* footholds, const std::vector<double>& vertices,
                                              const std::vector<int>& counts, int max_vertices, double margin) {
  const RegionSet regions(vertices, counts, max_vertices, margin);
  return solve(x0, x_ref, contacts, footholds, &regions);
}

// NonlinearMPC.solve (with FootstepsMPC's hooks when footsteps_).
NonlinearMPCResult NonlinearMPC::solve(const double* x0, const double* x_ref, const bool* contacts,
                                       const double* footholds, const RegionSet* regions) {
  const int n = horizon_;
  ++solves_;
  if (!all_finite(x0, STATE_DIM) || !all_finite(x_ref, static_cast<std::size_t>(n) * STATE_DIM) ||
      !all_finite(footholds, static_cast<std::size_t>(n) * N_LEGS * 3)) {
    return failed("non-finite input", 0, footholds);
  }
  const CentroidalOCP ocp = build_ocp(x0, x_ref, contacts, footholds, footsteps_ ? regions : nullptr);
  const std::vector<Stage> stages = ocp.stages();
  std::vector<Vec> u_run = initial_forces(contacts);
  std::vector<Vec> u_step = initial_steps(ocp, x0);
  const std::vector<Vec> xs_init = initial_states(ocp, stages, x0, x_ref, u_step);
  const DDPResult result = ddp_.solve(ocp, std::move(u_run), std::move(u_step), &xs_init);

  NonlinearMPCResult r;
  r.forces.resize(static_cast<std::size_t>(n) * FORCE_DIM);
  r.states.resize(static_cast<std::size_t>(n) * STATE_DIM);
  bool finite = true;
  int k = 0;
  for (std::size_t s = 0; s < stages.size(); ++s) {
    if (stages[s].kind != StageKind::run) {
      continue;
    }
    const Vec& x = result.xs[s + 1];
    for (int c = 0; c < STATE_DIM; ++c) {
      r.states[STATE_DIM * k + c] = x(c);
      finite = finite && std::isfinite(x(c));
    }
    ++k;
  }
  for (k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      const double stance = contacts[N_LEGS * k + i] ? 1.0 : 0.0;
      for (int c = 0; c < 3; ++c) {
        const double f = result.u_run[k](3 * i + c) * stance;
        r.forces[FORCE_DIM * k + 3 * i + c] = f;
        finite = finite && std::isfinite(f);
      }
    }
  }
  if (failed_status(result.status) || !finite) {
    return failed(failed_status(result.status) ? result.status : "non-finite result", result.iterations, footholds);
  }
  r.footholds.assign(footholds, footholds + static_cast<std::ptrdiff_t>(n) * N_LEGS * 3);
  solution_footholds(ocp, stages, result, contacts, r.footholds);
  prev_forces_.resize(n);
  prev_states_.resize(n);
  for (k = 0; k < n; ++k) {
    prev_forces_[k] = Eigen::Map<const Vec12>(r.forces.data() + FORCE_DIM * k);
    prev_states_[k] = Eigen::Map<const Vec12>(r.states.data() + STATE_DIM * k);
  }
  has_prev_ = true;
  prev_solve_ = solves_;
  prev_touchdowns_.clear();
  for (std::size_t s = 0; s < ocp.steps.size(); ++s) {
    const int node = ocp.step_before[s];
    for (const int leg : ocp.steps[s].legs) {
      const std::size_t at = 3 * static_cast<std::size_t>(N_LEGS * node + leg);
      prev_touchdowns_[{node, leg}] = Eigen::Vector2d(r.footholds[at], r.footholds[at + 1]);
    }
  }
  r.success = true;
  r.status = result.status;
  r.iterations = result.iterations;
  return r;
}

}  // namespace solo::ddp
