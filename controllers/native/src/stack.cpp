#include "stack.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <memory>
#include <string>
#include <utility>

namespace solo {

namespace {

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// _rot2(yaw) = [[c, -s], [s, c]]: h axes -> o axes.
struct Rot2 {
  explicit Rot2(double yaw) : c(std::cos(yaw)), s(std::sin(yaw)) {}
  double c, s;
  // rot @ (x, y)
  void apply(double x, double y, double& ox, double& oy) const {
    ox = c * x - s * y;
    oy = s * x + c * y;
  }
  // (x, y) @ rot = rotᵀ (x, y)
  void apply_transpose(double x, double y, double& ox, double& oy) const {
    ox = x * c + y * s;
    oy = -x * s + y * c;
  }
};

double nan_to_num(double x) {
  if (std::isnan(x)) {
    return 0.0;
  }
  if (std::isinf(x)) {
    return x > 0 ? std::numeric_limits<double>::max() : std::numeric_limits<double>::lowest();
  }
  return x;
}

}  // namespace

ControlStack::ControlStack(std::shared_ptr<const RobotModel> robot, const StackConfig& config,
                           const EstimatorConfig& estimator_config, const std::vector<Contacts>& gait_pattern,
                           const PlannerConfig& planner_config, const SwingConfig& swing_config,
                           const WBCConfig& wbc_config, const WBCSolverSettings& wbc_solver, const VecQ& q_init,
                           double foot_radius)
    : gait(gait_pattern, config.mpc_every * config.tick),
      planner(planner_config, Gait(gait_pattern, config.mpc_every * config.tick).stance_duration()),
      swing(swing_config, foot_radius),
      estimator(robot, estimator_config, config.tick, config.mpc_every),
      wbc(robot, wbc_config, wbc_solver, q_init),
      config_(config),
      x_ref_(STATE_DIM * static_cast<std::size_t>(config.horizon)),
      footholds_(3 * N_LEGS * static_cast<std::size_t>(config.horizon)),
      problem_contacts_(config.horizon),
      flags_(new bool[N_LEGS * static_cast<std::size_t>(config.horizon)]) {
  odom_xy.setZero();
  mpc_input.setZero();
  residual_.setZero();
  heuristic_targets_o = config_.feet_xy_init;
  opt_targets_o.setZero();
  last_forces.setZero();
  last_clipped_command.setZero();
  v_ref_.setZero();
}

// ------------------------------------------------------------------ episode
void ControlStack::reset(const Measurement& measurement) {
  tick_index = 0;
  estimator.reset(measurement);
  gait.reset();
  wbc.reset(measurement.q_joints);
  odom_xy.setZero();
  odom_yaw = 0.0;
  swing.reset(config_.feet_xy_init);
  pending_.clear();
  has_applied = false;
  applied_solve_tick = -1;
  has_mpc_input = false;
  residual_.setZero();
  wbc_failures = commands_clipped = footstep_fallbacks = footstep_offset_count = 0;
  footstep_offset_sum = 0.0;
  last_wbc_status = "none";
  last_wbc_iterations = 0;
  heuristic_targets_o = config_.feet_xy_init;
  last_forces.setZero();
  for (int i = 0; i < N_LEGS; ++i) {
    last_forces[3 * i + 2] = config_.mass * config_.gravity / N_LEGS;
  }
  opt_targets_o.setZero();
  opt_valid.fill(false);
  opt_solve_tick = 0;
  block_times = BlockTimes();
  in_tick_ = false;
  mpc_solves = mpc_failures = last_mpc_iterations = 0;
  last_mpc_status = "none";
  last_mpc_solve_time = 0.0;
  clear_foothold_regions();
}

void ControlStack::set_linear_mpc(LinearMPC* mpc, int latency_ticks, bool latency_measured) {
  if (mpc != nullptr && mpc->horizon() != config_.horizon) {
    throw ValueError("set_linear_mpc: the MPC's horizon differs from the stack's");
  }
  mpc_ = mpc;
  ddp_mpc_ = nullptr;
  latency_ticks_ = latency_ticks;
  latency_measured_ = latency_measured;
}

void ControlStack::set_ddp_mpc(ddp::NonlinearMPC* mpc, int latency_ticks, bool latency_measured) {
  if (mpc != nullptr && mpc->horizon() != config_.horizon) {
    throw ValueError("set_ddp_mpc: the MPC's horizon differs from the stack's");
  }
  ddp_mpc_ = mpc;
  mpc_ = nullptr;
  latency_ticks_ = latency_ticks;
  latency_measured_ = latency_measured;
}

void ControlStack::set_footstep_expert(ddp::NonlinearMPC* expert, double reach_limit) {
  if (expert != nullptr && expert->horizon() != config_.horizon) {
    throw ValueError("set_footstep_expert: the expert's horizon differs from the stack's");
  }
  expert_ = expert;
  expert_reach_limit_ = reach_limit;
  has_expert_decision = false;
}

void ControlStack::record_solve(bool success, const std::string& status, int iterations, double solve_time) {
  ++mpc_solves;
  mpc_failures += !success;
  last_mpc_status = status;
  last_mpc_iterations = iterations;
  last_mpc_solve_time = solve_time;
}

void ControlStack::set_foothold_regions(std::vector<double> vertices, std::vector<int> counts, int max_vertices) {
  if (vertices.size() != counts.size() * static_cast<std::size_t>(max_vertices) * 2) {
    throw ValueError("foothold regions: vertices must have shape (R, K, 2) for R counts");
  }
  for (int c : counts) {
    if (c < 3 || c > max_vertices) {
      throw ValueError("foothold regions: each polygon needs 3 to K vertices");
    }
  }
  region_vertices = std::move(vertices);
  region_counts = std::move(counts);
  region_max_vertices = max_vertices;
  has_regions = true;
  regions_ = RegionSet(region_vertices, region_counts, region_max_vertices, planner.config().foothold_inset);
}

void ControlStack::clear_foothold_regions() {
  has_regions = false;
  region_vertices.clear();
  region_counts.clear();
  region_max_vertices = 0;
  regions_ = RegionSet();
}

Vec3 ControlStack::clip_command(const Vec3& command) {
  const Vec3& limits = config_.command_limits;
  bool inside = true;
  for (int k = 0; k < 3; ++k) {
    inside = inside && -limits[k] <= command[k] && command[k] <= limits[k];
  }
  if (inside) {
    return command;
  }
  Vec3 clipped;
  bool equal = true;
  for (int k = 0; k < 3; ++k) {
    clipped[k] = std::min(std::max(command[k], -limits[k]), limits[k]);
    equal = equal && clipped[k] == command[k];
  }
  if (!equal) {
    if (commands_clipped == 0) {
      last_clipped_command = command;
    }
    ++commands_clipped;
  }
  return clipped;
}

// ------------------------------------------------------------------ tick
double ControlStack::read_clock() const { return timing_ ? now() : 0.0; }

bool ControlStack::tick_begin(const Measurement& measurement, const Vec3& command, const GroundTruth* truth) {
  const StackConfig& cfg = config_;
  const int n = tick_index;
  t_begin_ = read_clock();
  const Vec3 v_ref = clip_command(command);
  const int row_tick = n % cfg.mpc_every;
  if (row_tick == 0 && n > 0) {
    gait.advance();
  }
  const Contacts contacts = gait.contacts_now();
  const EstimatedState& est = estimator.update(measurement, contacts, truth);
  filter_mpc_input(est, v_ref);
  const double t1 = read_clock();

  // Feet: touchdown targets (heuristic + residual), then the swing trajectories in o.
  Eigen::Vector4d elapsed, duration;
  gait.phase((row_tick + 1) * cfg.tick, elapsed, duration);
  Contacts in_swing;
  for (int i = 0; i < N_LEGS; ++i) {
    in_swing[i] = !contacts[i];
  }
  const Rot2 rot(odom_yaw);
  if (row_tick == 0) {
    // Once per MPC period, like the MPC's footholds (see controllers/stack.py).
    Eigen::Vector4d time_to_touchdown;
    for (int i = 0; i < N_LEGS; ++i) {
      time_to_touchdown[i] = in_swing[i] ? duration[i] - elapsed[i] + cfg.tick : 0.0;
    }
    const Feet2 targets_h = planner.touchdown_targets(time_to_touchdown, est.base_linvel_h_avg, v_ref, &residual_, &regions_);
    for (int i = 0; i < N_LEGS; ++i) {
      double x, y;
      rot.apply(targets_h(i, 0), targets_h(i, 1), x, y);
      heuristic_targets_o(i, 0) = odom_xy[0] + x;
      heuristic_targets_o(i, 1) = odom_xy[1] + y;
    }
  }
  Feet2 targets_o = heuristic_targets_o;
  if (cfg.optimises_footsteps) {
    // The optimised touchdown of the latest solve made during this very swing.
    for (int i = 0; i < N_LEGS; ++i) {
      if (in_swing[i] && opt_valid[i] && (n - opt_solve_tick) < elapsed[i] / cfg.tick) {
        double x, y;
        rot.apply(residual_(i, 0), residual_(i, 1), x, y);
        targets_o(i, 0) = opt_targets_o(i, 0) + x;
        targets_o(i, 1) = opt_targets_o(i, 1) + y;
      }
    }
  }
  swing.update(in_swing, elapsed, duration, targets_o, cfg.tick);
  t_swing_done_ = read_clock();
  block_times.estimator = t1 - t_begin_;
  block_times.planner_swing = t_swing_done_ - t1;

  v_ref_ = v_ref;
  contacts_ = contacts;
  row_tick_ = row_tick;
  in_tick_ = true;
  return row_tick == 0 && !solves_mpc();
}

const WBCOutput& ControlStack::tick_end() {
  if (!in_tick_) {
    throw std::runtime_error("ControlStack.tick_end called without tick_begin");
  }
  in_tick_ = false;
  const StackConfig& cfg = config_;
  const int n = tick_index;
  if (row_tick_ == 0 && solves_mpc()) {
    solve_mpc(n);
  }
  release_solutions(n);
  const Vec12 f_mpc = forces_now(n, contacts_);
  const double t3 = read_clock();

  // Desired feet in h from the swing state in o (ControlStack._feet_in_h).
  const Rot2 rot(odom_yaw);
  Feet3 feet_pos_h, feet_vel_h, feet_acc_h;
  for (int i = 0; i < N_LEGS; ++i) {
    rot.apply_transpose(swing.pos(i, 0) - odom_xy[0], swing.pos(i, 1) - odom_xy[1], feet_pos_h(i, 0),
                        feet_pos_h(i, 1));
    feet_pos_h(i, 2) = swing.pos(i, 2) - cfg.base_height_ref;
    rot.apply_transpose(swing.vel(i, 0), swing.vel(i, 1), feet_vel_h(i, 0), feet_vel_h(i, 1));
    feet_vel_h(i, 2) = swing.vel(i, 2);
    rot.apply_transpose(swing.acc(i, 0), swing.acc(i, 1), feet_acc_h(i, 0), feet_acc_h(i, 1));
    feet_acc_h(i, 2) = swing.acc(i, 2);
  }
  const EstimatedState& est = estimator.estimate();
  const WBCOutput& out = wbc.compute(est.base_rpy, est.base_linvel_b, est.base_angvel_b, contacts_, feet_pos_h,
                                     feet_vel_h, feet_acc_h, v_ref_, f_mpc);
  if (!out.qp_success) {
    ++wbc_failures;
  }
  last_wbc_status = out.qp_status;
  last_wbc_iterations = out.qp_iterations;
  last_forces = f_mpc;

  // The reference moves the robot in o (paper §III-A).
  double dx, dy;
  rot.apply(v_ref_[0], v_ref_[1], dx, dy);
  odom_xy[0] += dx * cfg.tick;
  odom_xy[1] += dy * cfg.tick;
  odom_yaw += v_ref_[2] * cfg.tick;
  tick_index = n + 1;
  const double t4 = read_clock();
  // The MPC block runs from the end of the swing update (an MPC solve in Python included).
  block_times.mpc = t3 - t_swing_done_;
  block_times.ik = out.ik_time;
  block_times.qp = out.qp_time;
  block_times.total = t4 - t_begin_;
  return out;
}

const WBCOutput& ControlStack::tick(const Measurement& measurement, const Vec3& command, const GroundTruth* truth) {
  if (python_mpc_due()) {
    throw std::runtime_error("ControlStack.tick: an MPC solve is due at this tick; use tick_begin/tick_end");
  }
  tick_begin(measurement, command, truth);
  return tick_end();
}

namespace {

// The plant's sensors in the stack's types (layouts of plant.h).
void measure(const Plant& plant, bool with_truth, Measurement& measurement, GroundTruth& truth) {
  double meas[SOLO_PLANT_MEASUREMENT_SIZE];
  double truth_values[SOLO_PLANT_TRUTH_SIZE];
  plant.measure(plant.self, meas, with_truth ? truth_values : nullptr);
  measurement.imu_quat_xyzw = Eigen::Map<const Eigen::Vector4d>(meas);
  measurement.imu_gyro_b = Eigen::Map<const Vec3>(meas + 4);
  measurement.imu_acc_b = Eigen::Map<const Vec3>(meas + 7);
  measurement.q_joints = Eigen::Map<const Vec12>(meas + 10);
  measurement.v_joints = Eigen::Map<const Vec12>(meas + 22);
  if (with_truth) {
    truth.base_pos_world = Eigen::Map<const Vec3>(truth_values);
    truth.base_quat_xyzw = Eigen::Map<const Eigen::Vector4d>(truth_values + 3);
    truth.base_linvel_world = Eigen::Map<const Vec3>(truth_values + 7);
    truth.base_angvel_b = Eigen::Map<const Vec3>(truth_values + 10);
  }
}

bool actuate(const Plant& plant, const WBCOutput& out) {
  return plant.actuate(plant.self, out.q_des.data(), out.v_des.data(), out.tau_ff.data()) != 0;
}

}  // namespace

int ControlStack::run_ticks(const Plant& plant, const double* commands, int n, bool& diverged) {
  const bool with_truth = estimator.config().ground_truth;
  Measurement measurement;
  GroundTruth truth;
  diverged = false;
  last_run_ticks = 0;
  for (int k = 0; k < n; ++k) {
    if (python_mpc_due()) {
      break;
    }
    if (mpc_due()) {
      take_plant_regions(plant);
    }
    measure(plant, with_truth, measurement, truth);
    const WBCOutput& out =
        tick(measurement, Eigen::Map<const Vec3>(commands + 3 * k), with_truth ? &truth : nullptr);
    last_run_ticks = k + 1;
    if (actuate(plant, out)) {
      diverged = true;
      break;
    }
  }
  return last_run_ticks;
}

void ControlStack::env_step(const Plant& plant, EnvStep& step) {
  step.ticks = 0;
  step.error = STEP_OK;
  step.message.clear();
  step.report = solo_plant_report{};
  const char* why = "the plant has no step callbacks";
  if (!solves_mpc()) {
    step.error = STEP_VALUE_ERROR;
    step.message = "env_step: the core does not solve its MPC (the period is Python's)";
    return;
  }
  step.plant.commands = step.commands;  // logged by the plant as the step opens
  step.plant.n_commands = step.n;
  step.plant.residual = step.residual.data();  // row-major (4, 2)
  if (plant.begin_step == nullptr || plant.end_step == nullptr || plant.begin_step(plant.self, &step.plant, &why) != 0) {
    step.error = STEP_VALUE_ERROR;
    step.message = std::string("env_step: the plant cannot open the step: ") + why;
    return;
  }
  set_footstep_residual(step.residual);
  bool diverged = false;  // the plant's report says it too
  try {
    step.ticks = run_ticks(plant, step.commands, step.n, diverged);
  } catch (const ValueError& e) {
    step.ticks = last_run_ticks;
    step.error = STEP_VALUE_ERROR;
    step.message = e.what();
  } catch (const ControllerError& e) {
    step.ticks = last_run_ticks;
    step.error = STEP_CONTROLLER_ERROR;
    step.message = e.what();
  } catch (const std::exception& e) {
    step.ticks = last_run_ticks;
    step.error = STEP_OTHER_ERROR;
    step.message = e.what();
  } catch (...) {
    step.ticks = last_run_ticks;
    step.error = STEP_OTHER_ERROR;
    step.message = "unknown C++ exception";
  }
  plant.end_step(plant.self, &step.report, step.obs, step.readout);
}

bool ControlStack::plant_tick_begin(const Plant& plant, const Vec3& command) {
  const bool with_truth = estimator.config().ground_truth;
  Measurement measurement;
  GroundTruth truth;
  if (mpc_due()) {
    take_plant_regions(plant);
  }
  measure(plant, with_truth, measurement, truth);
  return tick_begin(measurement, command, with_truth ? &truth : nullptr);
}

// The regions the plant hands for the MPC period starting now (none: the held ones stay), held as
// set_foothold_regions holds the caller's.
void ControlStack::take_plant_regions(const Plant& plant) {
  if (plant.foothold_regions == nullptr) {
    return;
  }
  const double* vertices = nullptr;
  const int m = plant.foothold_regions(plant.self, &vertices);
  if (m < 0) {
    throw ValueError("foothold regions: the plant could not build them (the base pose is not finite)");
  }
  constexpr int K = SOLO_PLANT_REGION_VERTICES;
  set_foothold_regions(std::vector<double>(vertices, vertices + static_cast<std::ptrdiff_t>(m) * K * 2),
                       std::vector<int>(static_cast<std::size_t>(m), K), K);
}

bool ControlStack::plant_tick_end(const Plant& plant) { return actuate(plant, tick_end()); }

void ControlStack::mpc_problem(Eigen::Matrix<double, 12, 1>& x0, double* x_ref, std::vector<Contacts>& contacts,
                               double* footholds) const {
  const StackConfig& cfg = config_;
  const int n_nodes = cfg.horizon;
  const double height = mpc_input[0], roll = mpc_input[1], pitch = mpc_input[2];
  const Vec3 v_h = mpc_input.segment<3>(3), w_h = mpc_input.segment<3>(6), v_ref = mpc_input.segment<3>(9);
  const Mat3 h_R_base = rpy_to_matrix(roll, pitch, 0.0);
  const Vec3 com_h = h_R_base * cfg.com_offset;
  x0 << com_h[0], com_h[1], height + com_h[2], roll, pitch, 0.0, v_h, w_h;
  reference_states(v_ref, n_nodes, cfg.mpc_dt, cfg.com_offset, cfg.base_height_ref + cfg.com_offset[2], x_ref);
  contacts.resize(n_nodes);
  for (int k = 0; k < n_nodes; ++k) {
    contacts[k] = gait.horizon_row(k);
  }
  const Rot2 rot(odom_yaw);
  Feet2 feet_xy_h;
  for (int i = 0; i < N_LEGS; ++i) {
    rot.apply_transpose(swing.pos(i, 0) - odom_xy[0], swing.pos(i, 1) - odom_xy[1], feet_xy_h(i, 0), feet_xy_h(i, 1));
  }
  planner.horizon_footholds(contacts, feet_xy_h, cfg.mpc_dt, estimator.estimate().base_linvel_h_avg, v_ref, &residual_,
                            footholds, &regions_);
}

void ControlStack::solve_mpc(int n) {
  // ControlStack._solve_mpc with the built-in MPC: the problem, the solve, the latency model.
  // The problem's buffers are kept from period to period (no allocation before the solve).
  const int n_nodes = config_.horizon;
  Eigen::Matrix<double, 12, 1> x0;
  std::vector<double>& x_ref = x_ref_;
  std::vector<double>& footholds = footholds_;
  std::vector<Contacts>& contacts = problem_contacts_;
  mpc_problem(x0, x_ref.data(), contacts, footholds.data());
  if (mpc_ != nullptr) {
    // LinearMPC._check_problem: non-finite input is the caller's error (the estimator keeps it
    // finite). The DDP variants report it as a failed solve instead (NonlinearMPC.solve).
    auto check_finite = [](const char* name, const double* values, std::size_t size) {
      std::size_t bad = 0;
      for (std::size_t k = 0; k < size; ++k) {
        bad += !std::isfinite(values[k]);
      }
      if (bad > 0) {
        throw ValueError(std::string("MPCProblem.") + name + ": expected finite values, got " + std::to_string(bad) +
                         " NaN or inf entries");
      }
    };
    check_finite("x0", x0.data(), 12);
    check_finite("x_ref", x_ref.data(), x_ref.size());
    check_finite("footholds", footholds.data(), footholds.size());
  }
  bool* flags = flags_.get();  // (N, 4) row-major
  for (int k = 0; k < n_nodes; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      flags[N_LEGS * k + i] = contacts[k][i];
    }
  }
  const double start = now();
  std::vector<double> forces, states, solution_footholds;
  bool success;
  std::string status;
  int iterations;
  if (mpc_ != nullptr) {
    LinearMPCResult result = mpc_->solve(x0.data(), x_ref.data(), flags, footholds.data());
    forces = std::move(result.forces);
    states = std::move(result.states);
    success = result.success;
    status = std::move(result.status);
    iterations = result.iterations;
  } else {
    ddp::NonlinearMPCResult result = ddp_mpc_->solve(x0.data(), x_ref.data(), flags, footholds.data(), &regions_);
    forces = std::move(result.forces);
    states = std::move(result.states);
    solution_footholds = std::move(result.footholds);
    success = result.success;
    status = std::move(result.status);
    iterations = result.iterations;
  }
  const double wall = now() - start;
  // The linear variant's footholds are the problem's.
  const std::vector<double>& sol_footholds = mpc_ != nullptr ? footholds : solution_footholds;
  record_solve(success, status, iterations, wall);
  if (expert_ != nullptr) {
    // ControlStack._expert_decision: the stack's own footsteps MPC without a residual gives its
    // solution; else the expert solves the problem without the residual.
    if (expert_ == ddp_mpc_ && residual_.isZero(0.0)) {
      ddp::NonlinearMPCResult own;
      own.success = success;
      own.footholds = sol_footholds;
      decide_footsteps(contacts, footholds.data(), own);
    } else {
      const Feet2 held = residual_;
      residual_.setZero();
      std::vector<double> h_ref(12 * n_nodes), h_footholds(3 * N_LEGS * n_nodes);
      Eigen::Matrix<double, 12, 1> h_x0;
      std::vector<Contacts> h_contacts;
      mpc_problem(h_x0, h_ref.data(), h_contacts, h_footholds.data());
      residual_ = held;
      const ddp::NonlinearMPCResult decision =
          expert_->solve(h_x0.data(), h_ref.data(), flags, h_footholds.data(), &regions_);
      decide_footsteps(h_contacts, h_footholds.data(), decision);
    }
  }
  if (!success) {
    // Keep applying the previous solution; the footsteps variant falls back to the heuristic.
    drop_optimised_footholds();
    return;
  }
  const int delay = latency_measured_ ? std::max(1, static_cast<int>(std::ceil(wall / config_.tick))) : latency_ticks_;
  Pending p = std::move(spare_);  // every field is set below; its vectors keep their capacity
  p.release_tick = n + delay;
  p.solve_tick = n;
  p.forces.resize(n_nodes);
  for (int k = 0; k < n_nodes; ++k) {
    p.forces[k] = Eigen::Map<const Vec12>(forces.data() + FORCE_DIM * k);
  }
  p.contacts.assign(contacts.begin(), contacts.end());
  p.odom_xy = odom_xy;
  p.yaw_ref = odom_yaw;
  p.v_ref = mpc_input.segment<3>(9);
  for (int i = 0; i < N_LEGS; ++i) {
    int first = 0;  // argmax: the first stance node (0 when none)
    for (int k = 0; k < n_nodes; ++k) {
      if (contacts[k][i]) {
        first = k;
        break;
      }
    }
    p.heuristic_xy(i, 0) = footholds[3 * N_LEGS * first + 3 * i];
    p.heuristic_xy(i, 1) = footholds[3 * N_LEGS * first + 3 * i + 1];
    p.footholds_xy(i, 0) = sol_footholds[3 * i];
    p.footholds_xy(i, 1) = sol_footholds[3 * i + 1];
  }
  p.has_footholds = true;
  p.states = std::move(states);
  if (mpc_ != nullptr) {
    p.footholds.assign(footholds.begin(), footholds.end());
  } else {
    p.footholds = std::move(solution_footholds);
  }
  pending_.push_back(std::move(p));
}

// ControlStack.footstep_decision: the next touchdown of each foot landing in the horizon, as a
// residual on the problem's heuristic foothold if the solve gave a reachable one.
void ControlStack::decide_footsteps(const std::vector<Contacts>& contacts, const double* footholds,
                                    const ddp::NonlinearMPCResult& solution) {
  const int n_nodes = static_cast<int>(contacts.size());
  const Vec3 v_ref = mpc_input.segment<3>(9);
  FootstepDecision& d = expert_decision;
  Eigen::Vector4i node;
  Contacts has{};
  Eigen::Vector4d at;  // landing time, 0 where none (for the shoulders)
  for (int i = 0; i < N_LEGS; ++i) {
    node[i] = 0;
    for (int k = 1; k < n_nodes; ++k) {
      if (contacts[k][i] && !contacts[k - 1][i]) {
        node[i] = k;
        has[i] = true;
        break;
      }
    }
    d.landing[i] = has[i] ? node[i] * config_.mpc_dt : std::numeric_limits<double>::infinity();
    at[i] = has[i] ? d.landing[i] : 0.0;
  }
  const Feet2 shoulders = planner.shoulders_at(at, v_ref);
  for (int i = 0; i < N_LEGS; ++i) {
    const std::size_t j = 3 * static_cast<std::size_t>(N_LEGS * node[i] + i);
    d.heuristic_xy(i, 0) = footholds[j];
    d.heuristic_xy(i, 1) = footholds[j + 1];
    const double ox = solution.footholds[j], oy = solution.footholds[j + 1];
    const double ex = nan_to_num(ox) - shoulders(i, 0), ey = nan_to_num(oy) - shoulders(i, 1);
    d.valid[i] = has[i] && solution.success && std::isfinite(ox) && std::isfinite(oy) &&
                 std::sqrt(ex * ex + ey * ey) <= expert_reach_limit_;
    d.touchdown_xy(i, 0) = d.valid[i] ? nan_to_num(ox) : d.heuristic_xy(i, 0);
    d.touchdown_xy(i, 1) = d.valid[i] ? nan_to_num(oy) : d.heuristic_xy(i, 1);
    d.residual_xy(i, 0) = d.residual_xy(i, 1) = 0.0;
    if (d.valid[i]) {
      // Targets are shoulder + offset turned by the reference yaw at landing (eq. 11).
      const Rot2 rot(v_ref[2] * d.landing[i]);
      rot.apply_transpose(d.touchdown_xy(i, 0) - d.heuristic_xy(i, 0), d.touchdown_xy(i, 1) - d.heuristic_xy(i, 1),
                          d.residual_xy(i, 0), d.residual_xy(i, 1));
    }
  }
  has_expert_decision = true;
}

// ------------------------------------------------------------------ pieces
void ControlStack::filter_mpc_input(const EstimatedState& est, const Vec3& v_ref) {
  // First-order low-pass of the MPC inputs.
  const Mat3 h_R_base = rpy_to_matrix(est.base_rpy[0], est.base_rpy[1], 0.0);
  Eigen::Matrix<double, 12, 1> sample;
  sample << est.base_height, est.base_rpy[0], est.base_rpy[1], est.base_linvel_h, h_R_base * est.base_angvel_b, v_ref;
  if (!has_mpc_input) {
    mpc_input = sample;
    has_mpc_input = true;
  } else {
    mpc_input += config_.lp_alpha * (sample - mpc_input);
  }
}

void ControlStack::release_solutions(int n) {
  // Apply every pending solution whose latency has elapsed, in order.
  while (!pending_.empty() && pending_.front().release_tick <= n) {
    std::swap(applied_, pending_.front());
    spare_ = std::move(pending_.front());  // the replaced solution: its buffers serve the next solve
    pending_.pop_front();
    has_applied = true;
    applied_solve_tick = applied_.solve_tick;
    if (config_.optimises_footsteps) {
      take_optimised_footholds(applied_);
    }
  }
}

void ControlStack::take_optimised_footholds(const Pending& applied) {
  // Keep the solve's next touchdowns of the swing feet, if reachable (else the heuristic).
  Eigen::Vector4d lands;  // when each swing foot lands
  for (int i = 0; i < N_LEGS; ++i) {
    int first = 0;  // argmax: the first stance node (0 when none)
    for (int k = 0; k < static_cast<int>(applied.contacts.size()); ++k) {
      if (applied.contacts[k][i]) {
        first = k;
        break;
      }
    }
    lands[i] = first * config_.mpc_dt;
  }
  const Feet2 shoulders = planner.shoulders_at(lands, applied.v_ref);
  const Rot2 rot(applied.yaw_ref);
  for (int i = 0; i < N_LEGS; ++i) {
    const bool in_swing = !applied.contacts[0][i];
    const double fx = applied.footholds_xy(i, 0), fy = applied.footholds_xy(i, 1);
    const double ex = nan_to_num(fx) - shoulders(i, 0), ey = nan_to_num(fy) - shoulders(i, 1);
    const bool reachable = std::isfinite(fx) && std::isfinite(fy) && std::sqrt(ex * ex + ey * ey) <= config_.reach_limit;
    footstep_fallbacks += in_swing && !reachable;
    opt_valid[i] = in_swing && reachable;
    if (opt_valid[i]) {
      const double mx = fx - applied.heuristic_xy(i, 0), my = fy - applied.heuristic_xy(i, 1);
      footstep_offset_sum += std::sqrt(mx * mx + my * my);
      ++footstep_offset_count;
    }
    double x, y;
    rot.apply(nan_to_num(fx), nan_to_num(fy), x, y);
    opt_targets_o(i, 0) = applied.odom_xy[0] + x;
    opt_targets_o(i, 1) = applied.odom_xy[1] + y;
  }
  opt_solve_tick = applied.solve_tick;
}

void ControlStack::drop_optimised_footholds() {
  int valid = 0;
  for (bool v : opt_valid) {
    valid += v;
  }
  if (config_.optimises_footsteps && valid > 0) {
    footstep_fallbacks += valid;
    opt_valid.fill(false);
  }
}

Vec12 ControlStack::forces_now(int n, const Contacts& contacts) const {
  // Forces (12,) in h for this tick: the node of the applied solution matching now.
  if (has_applied) {
    const int node = (n - applied_.solve_tick) / config_.mpc_every;
    if (node < static_cast<int>(applied_.contacts.size()) && applied_.contacts[node] == contacts) {
      const Vec12& f = applied_.forces[node];
      const Rot2 rot(applied_.yaw_ref - odom_yaw);
      Vec12 out = f;
      for (int i = 0; i < N_LEGS; ++i) {
        rot.apply(f[3 * i], f[3 * i + 1], out[3 * i], out[3 * i + 1]);
      }
      return out;
    }
  }
  int n_contacts = 0;
  for (bool c : contacts) {
    n_contacts += c;
  }
  const double fz = config_.mass * config_.gravity / std::max(n_contacts, 1);
  Vec12 f = Vec12::Zero();
  for (int i = 0; i < N_LEGS; ++i) {
    if (contacts[i]) {
      f[3 * i + 2] = fz;
    }
  }
  return f;
}

Feet2 ControlStack::touchdown_targets_h() const {
  const Rot2 rot(odom_yaw);
  Feet2 out;
  for (int i = 0; i < N_LEGS; ++i) {
    rot.apply_transpose(heuristic_targets_o(i, 0) - odom_xy[0], heuristic_targets_o(i, 1) - odom_xy[1], out(i, 0),
                        out(i, 1));
  }
  return out;
}

FootstepFeatures ControlStack::footstep_features(const Vec3& command) const {
  const StackConfig& cfg = config_;
  const int n = tick_index, n_rows = gait.n_rows();
  // The next tick starts a new gait row when it starts an MPC period (tick_begin advances it).
  const int shift = (n > 0 && n % cfg.mpc_every == 0) ? 1 : 0;
  const double time_in_row = (n % cfg.mpc_every) * cfg.tick;
  FootstepFeatures f;
  f.contacts_ahead.reserve(n_rows);
  for (int k = 0; k < n_rows; ++k) {
    f.contacts_ahead.push_back(gait.horizon_row(k + shift));
  }
  for (int i = 0; i < N_LEGS; ++i) {
    int rows_to_land = 2 * n_rows;  // a foot that never lands within two cycles
    for (int k = 1; k <= 2 * n_rows; ++k) {
      if (gait.horizon_row(k + shift)[i] && !gait.horizon_row(k - 1 + shift)[i]) {
        rows_to_land = k;
        break;
      }
    }
    f.time_to_touchdown[i] = rows_to_land * gait.dt() - time_in_row;
  }
  for (int j = 0; j < 3; ++j) {
    f.command[j] = std::clamp(command[j], -cfg.command_limits[j], cfg.command_limits[j]);
  }
  if (n == 0) {  // standing still at reset
    f.base_linvel_h.setZero();
    f.base_linvel_h_avg.setZero();
    f.base_rpy.setZero();
    f.base_angvel_h.setZero();
    f.base_height = cfg.base_height_ref;
  } else {
    const EstimatedState& est = estimator.estimate();
    f.base_linvel_h = est.base_linvel_h;
    f.base_linvel_h_avg = est.base_linvel_h_avg;
    f.base_rpy = est.base_rpy;
    f.base_angvel_h = rpy_to_matrix(est.base_rpy[0], est.base_rpy[1], 0.0) * est.base_angvel_b;
    f.base_height = est.base_height;
  }
  f.gait_phase = std::fmod((((gait.row + shift) % n_rows) + time_in_row / gait.dt()) / n_rows, 1.0);
  f.heuristic_h = planner.touchdown_targets(f.time_to_touchdown, f.base_linvel_h_avg, f.command, nullptr);
  const Rot2 rot(odom_yaw);
  for (int i = 0; i < N_LEGS; ++i) {
    rot.apply_transpose(swing.pos(i, 0) - odom_xy[0], swing.pos(i, 1) - odom_xy[1], f.feet_h(i, 0), f.feet_h(i, 1));
  }
  return f;
}

double ControlStack::write_footstep_observation(const Vec3& command, const double* prev_action, double* out) const {
  constexpr int rows_ahead[] = {0, 4, 8};  // footstep_obs.CONTACT_ROWS_AHEAD
  const FootstepFeatures f = footstep_features(command);
  if (static_cast<int>(f.contacts_ahead.size()) <= rows_ahead[2]) {
    throw ValueError("footstep observation: the contacts of gait rows 0, 4 and 8 ahead need more than 8 rows, the "
                     "gait has " +
                     std::to_string(f.contacts_ahead.size()));
  }
  const Feet2& shoulders = planner.config().shoulders_xy;
  double* o = out;
  const auto put = [&o](const double* values, int n) {
    o = std::copy(values, values + n, o);
  };
  put(f.base_linvel_h.data(), 3);
  put(f.base_linvel_h_avg.data(), 2);
  put(f.base_rpy.data(), 2);  // roll, pitch
  put(f.base_angvel_h.data(), 3);
  *o++ = f.base_height - config_.base_height_ref;
  put(f.command.data(), 3);
  *o++ = 0.0;  // sin(2π phase), cos(2π phase): Python's
  *o++ = 0.0;
  for (int k : rows_ahead) {
    for (int i = 0; i < N_LEGS; ++i) {
      *o++ = f.contacts_ahead[k][i] ? 1.0 : 0.0;
    }
  }
  put(f.time_to_touchdown.data(), N_LEGS);
  for (const Feet2* xy : {&f.heuristic_h, &f.feet_h}) {  // (4, 2) row by row, minus the shoulders
    for (int i = 0; i < N_LEGS; ++i) {
      for (int c = 0; c < 2; ++c) {
        *o++ = (*xy)(i, c) - shoulders(i, c);
      }
    }
  }
  put(prev_action, 8);
  return f.gait_phase;
}

}  // namespace solo
