// The tick core of the paper's control loop (Fig. 2); mirrors controllers.stack.PythonTickCore.
//
// With a built-in MPC (set_linear_mpc: the linear variant's OSQP QP, linear_mpc.hpp;
// set_ddp_mpc: the DDP variants' OCP, warm start and solve, nonlinear_mpc.hpp) the MPC period
// is solved here too, at the first tick of each period, with the stack's latency model (fixed
// or measured), so run_ticks runs a whole env step in one call; a footstep expert with its native
// solver (set_footstep_expert) is solved there too. Without one (a Python MPC: a plug-in variant,
// or an expert without a native solver) a tick at the start of an MPC
// period is split in two calls, tick_begin (estimator, footsteps, swing) and tick_end (latency
// queue, forces, WBC, odometry), between which Python builds and solves the MPC problem from this
// object's state and queues the solution here (push_solution, record_solve).
#pragma once

#include <deque>
#include <memory>
#include <string>
#include <vector>

#include "estimator.hpp"
#include "linear_mpc.hpp"
#include "nonlinear_mpc.hpp"
#include "planning.hpp"
#include "plant.h"
#include "wbc.hpp"

namespace solo {

// What the stack needs from controllers.config.StackConfig and the Python ControlStack.
struct StackConfig {
  double tick;
  int mpc_every;
  double lp_alpha;              // first-order low-pass weight of the MPC inputs (ControlStack._lp_alpha)
  Vec3 command_limits;          // vx, vy metres/second, wz radians/second
  double mass;                  // kg
  double gravity;               // metres/second²
  double base_height_ref;       // metres
  Vec3 com_offset;              // CoM in the base frame at q_init, metres
  Feet2 feet_xy_init;           // feet in the base frame at q_init, metres
  bool optimises_footsteps;     // footsteps variant
  double reach_limit;           // metres: optimised touchdowns farther from the shoulders are not used
  double mpc_dt;                // seconds between MPC nodes
  int horizon;                  // MPC nodes
};

// controllers.stack._Pending: a finished solve waiting for its latency to elapse.
struct Pending {
  int release_tick = 0;
  int solve_tick = 0;
  std::vector<Vec12> forces;        // (N, 12) in h at the solve
  std::vector<Contacts> contacts;   // (N, 4) the contact rows the solve used
  Vec2 odom_xy;                     // reference base position in o at the solve
  double yaw_ref = 0.0;             // yaw of o→h at the solve
  Vec3 v_ref;                       // the (filtered) reference velocity the solve used
  Feet2 heuristic_xy;               // heuristic next touchdowns in h at the solve
  bool has_footholds = false;
  Feet2 footholds_xy;               // solution footholds of node 0, xy (footsteps variant)
  std::vector<double> states;       // (N, 12) predicted x_1..x_N, MPC frame (for snapshots)
  std::vector<double> footholds;    // (N, 4, 3) contact points of the solution, MPC frame (for snapshots)
};

// controllers.stack.FootstepFeatures: what a footstep policy may observe before the next tick.
struct FootstepFeatures {
  Vec3 base_linvel_h, base_linvel_h_avg, base_rpy, base_angvel_h;
  double base_height = 0.0;
  Vec3 command;                          // clipped to the command limits
  double gait_phase = 0.0;               // [0, 1)
  std::vector<Contacts> contacts_ahead;  // one gait cycle of rows, row 0 the next tick's
  Eigen::Vector4d time_to_touchdown;     // seconds
  Feet2 heuristic_h, feet_h;             // in h
};

// controllers.stack.FootstepDecision: a footstep expert's next touchdowns as residuals on the
// heuristic footholds of its problem (zero residual), made at an MPC period.
struct FootstepDecision {
  Feet2 residual_xy;        // in the base frame at landing, metres (0 where not valid)
  Contacts valid{};         // lands in the horizon, solved, finite, within reach_limit of its shoulder
  Feet2 touchdown_xy;       // the optimised touchdown (valid) or the heuristic one, in h
  Feet2 heuristic_xy;       // the problem's foothold at the landing node, in h
  Eigen::Vector4d landing;  // seconds from the solve to the touchdown (inf: none in the horizon)
};

// The simulator side of run_ticks (plain C callbacks, plant.h).
using Plant = solo_plant;

// Wall-clock seconds of the blocks of the last tick (ControlStack.block_times).
struct BlockTimes {
  double estimator = 0.0, planner_swing = 0.0, mpc = 0.0, ik = 0.0, qp = 0.0, total = 0.0;
};

// One env step's native part (ControlStack::env_step): what it runs on, and what it gives back.
// The error kinds are those of the Python translator (bindings.cpp): ValueError, ControllerError, other.
enum StepError : int { STEP_OK = 0, STEP_VALUE_ERROR = 1, STEP_CONTROLLER_ERROR = 2, STEP_OTHER_ERROR = 3 };
struct EnvStep {
  Feet2 residual;                    // the step's footstep residual (4, 2), metres
  const double* commands = nullptr;  // (n, 3) row-major, one per tick
  int n = 0;
  solo_plant_step plant{};           // the plant's log rows, noise and statistics of the step
  double* obs = nullptr;             // the observation's sensors (SOLO_PLANT_OBS_SENSORS), or null
  double* readout = nullptr;         // the state reached (SOLO_PLANT_READOUT_SIZE)
  // results
  int ticks = 0;        // ticks begun (a failed one included)
  int error = STEP_OK;  // what stopped the ticks, with its message
  std::string message;
  solo_plant_report report{};
};

class ControlStack {
 public:
  ControlStack(std::shared_ptr<const RobotModel> robot, const StackConfig& config, const EstimatorConfig& estimator,
               const std::vector<Contacts>& gait_pattern, const PlannerConfig& planner, const SwingConfig& swing,
               const WBCConfig& wbc, const WBCSolverSettings& wbc_solver, const VecQ& q_init, double foot_radius);

  void reset(const Measurement& measurement);
  void set_footstep_residual(const Feet2& residual_xy) { residual_ = residual_xy; }
  const Feet2& residual() const { return residual_; }

  // First half of a tick; returns whether Python has to solve the MPC now (the start of a period
  // without a built-in MPC).
  bool tick_begin(const Measurement& measurement, const Vec3& command, const GroundTruth* truth);
  // Second half: apply released solutions, forces, WBC, odometry. Returns the WBC output.
  const WBCOutput& tick_end();
  // tick_begin + tick_end, for ticks without a Python MPC solve (throws if one is due).
  const WBCOutput& tick(const Measurement& measurement, const Vec3& command, const GroundTruth* truth);
  // Run up to n ticks against the plant, commands (n, 3) row-major; stops before a tick that
  // needs a Python MPC solve (python_mpc_due), after a diverged actuation, or on an exception (rethrown after the
  // tick count is recorded in last_run_ticks). Returns the ticks run and whether it diverged. A
  // plant that hands foothold regions (plant.h) gives those of each MPC period at its first tick.
  int run_ticks(const Plant& plant, const double* commands, int n, bool& diverged);
  int last_run_ticks = 0;
  // The native part of an env step against a plant with step callbacks (plant.h), for a core
  // that solves its MPC itself: set the residual, open the plant's step, run the ticks, close it
  // (its report, the observation's sensors and the readout). Never throws: an error of the ticks
  // is step.error (the plant's step closed all the same); a plant that cannot open the step runs none.
  void env_step(const Plant& plant, EnvStep& step);

  // The MPC's solution to queue (from the Python stack, after tick_begin returned true).
  void push_solution(Pending pending) { pending_.push_back(std::move(pending)); }
  // The statistics of a solve made in Python (ControlStack.info()).
  void record_solve(bool success, const std::string& status, int iterations, double solve_time);
  // Solve the MPC here with ``mpc`` (kept alive by the caller; nullptr: the MPC is Python's).
  // latency_ticks: the fixed delay; latency_measured: the delay is the solve's wall clock instead.
  void set_linear_mpc(LinearMPC* mpc, int latency_ticks, bool latency_measured);
  // The same with a DDP variant's solver (replaces a linear one; nullptr: the MPC is Python's).
  void set_ddp_mpc(ddp::NonlinearMPC* mpc, int latency_ticks, bool latency_measured);
  bool solves_mpc() const { return mpc_ != nullptr || ddp_mpc_ != nullptr; }
  // A footsteps MPC solved at every period this core solves, on the problem without the footstep
  // residual (ControlStack.set_footstep_expert; kept alive by the caller; nullptr: none), its
  // touchdowns accepted within reach_limit (metres) of their shoulders. Drops the last decision.
  void set_footstep_expert(ddp::NonlinearMPC* expert, double reach_limit);
  bool has_expert_decision = false;
  FootstepDecision expert_decision;  // of the last period (ControlStack.expert_decision)
  // Whether the next tick starts an MPC period that Python has to solve (tick_begin/tick_end).
  bool python_mpc_due() const { return !solves_mpc() && mpc_due(); }
  // The solution applied now (nullptr before the first release).
  const Pending* applied() const { return has_applied ? &applied_ : nullptr; }
  // Foothold regions (convex polygons in h, counter-clockwise): vertices (R, K, 2) row-major,
  // padded; counts (R) vertices of each. Held until replaced; none after a reset. The planner
  // projects the touchdown targets and the MPC's footholds onto them (regions_).
  void set_foothold_regions(std::vector<double> vertices, std::vector<int> counts, int max_vertices);
  void clear_foothold_regions();
  bool has_regions = false;
  std::vector<double> region_vertices;
  std::vector<int> region_counts;
  int region_max_vertices = 0;
  RegionSet regions_;  // the same, prepared for the planner's projection (empty: no map)
  // A failed solve: the footsteps variant falls back to the heuristic touchdowns.
  void drop_optimised_footholds();
  bool mpc_due() const { return tick_index % config_.mpc_every == 0; }
  // MPC statistics (ControlStack.info()).
  int mpc_solves = 0, mpc_failures = 0, last_mpc_iterations = 0;
  std::string last_mpc_status = "none";
  double last_mpc_solve_time = 0.0;  // seconds, wall clock
  // ControlStack._mpc_problem after tick_begin: x0 (12), x_ref (N, 12), contacts (N), footholds
  // (N, 4, 3) in h at the ground; x_ref and footholds row-major, N = config.horizon.
  void mpc_problem(Eigen::Matrix<double, 12, 1>& x0, double* x_ref, std::vector<Contacts>& contacts,
                   double* footholds) const;
  // tick_begin / tick_end with the measurement taken from and the targets applied to a plant;
  // plant_tick_end returns whether the simulation diverged.
  bool plant_tick_begin(const Plant& plant, const Vec3& command);
  bool plant_tick_end(const Plant& plant);

  // --- state read by the Python stack (frames as in controllers/stack.py)
  int tick_index = 0;
  Vec2 odom_xy;
  double odom_yaw = 0.0;
  bool has_mpc_input = false;
  Eigen::Matrix<double, 12, 1> mpc_input;  // low-passed (height, roll, pitch, v_h(3), w_h(3), v_ref(3))
  Feet2 heuristic_targets_o, opt_targets_o;
  Contacts opt_valid{};
  int opt_solve_tick = 0;
  Vec12 last_forces;
  bool has_applied = false;
  int applied_solve_tick = -1;
  // Counters of ControlStack.info().
  int wbc_failures = 0, commands_clipped = 0, footstep_fallbacks = 0, footstep_offset_count = 0;
  double footstep_offset_sum = 0.0;
  std::string last_wbc_status = "none";
  int last_wbc_iterations = 0;
  Vec3 last_clipped_command;  // the command of the first clip (for the Python warning)
  BlockTimes block_times;
  // Whether the ticks read the clock for block_times (else they stay 0; an MPC solve is timed
  // either way, for its latency and mpc_solve_time).
  void set_timing(bool on) {
    timing_ = on;
    wbc.timing = on;
  }
  bool timing() const { return timing_; }

  Gait gait;
  FootstepPlanner planner;
  SwingTrajectories swing;
  Estimator estimator;
  WholeBodyController wbc;
  const StackConfig& config() const { return config_; }
  Feet2 touchdown_targets_h() const;
  // ControlStack.footstep_features: estimates, plan and the clipped command before the next tick.
  FootstepFeatures footstep_features(const Vec3& command) const;
  // solo_gym.footstep_obs.footstep_observation from those features, in FOOTSTEP_OBS_LAYOUT order,
  // into out[FOOTSTEP_OBS_DIM], but the gait-phase slots (sin, cos), left 0: returns the phase,
  // whose sin and cos Python computes (numpy's, which may differ from libm's in the last bit).
  static constexpr int FOOTSTEP_OBS_DIM = 56;
  double write_footstep_observation(const Vec3& command, const double* prev_action, double* out) const;

 private:
  Vec3 clip_command(const Vec3& command);
  void filter_mpc_input(const EstimatedState& est, const Vec3& v_ref);
  void release_solutions(int n);
  void take_optimised_footholds(const Pending& applied);
  Vec12 forces_now(int n, const Contacts& contacts) const;
  void solve_mpc(int n);
  void take_plant_regions(const Plant& plant);
  void decide_footsteps(const std::vector<Contacts>& contacts, const double* footholds,
                        const ddp::NonlinearMPCResult& solution);

  StackConfig config_;
  Feet2 residual_;
  std::deque<Pending> pending_;
  Pending applied_;
  Pending spare_;  // the buffers of the last solution replaced, reused by the next solve
  // The MPC problem of solve_mpc, kept from period to period: x_ref (N, 12), footholds (N, 4, 3)
  // row-major, the contact rows and their flags (N, 4) row-major.
  std::vector<double> x_ref_, footholds_;
  std::vector<Contacts> problem_contacts_;
  std::unique_ptr<bool[]> flags_;
  // Tick in progress (between tick_begin and tick_end).
  Vec3 v_ref_;
  Contacts contacts_{};
  int row_tick_ = 0;
  double t_begin_ = 0.0, t_swing_done_ = 0.0;
  bool in_tick_ = false;
  bool timing_ = true;
  double read_clock() const;  // now() when timing, else 0
  LinearMPC* mpc_ = nullptr;
  ddp::NonlinearMPC* ddp_mpc_ = nullptr;
  ddp::NonlinearMPC* expert_ = nullptr;
  double expert_reach_limit_ = 0.0;
  int latency_ticks_ = 0;
  bool latency_measured_ = false;
};

}  // namespace solo
