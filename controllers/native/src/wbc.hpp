// Whole-body control: IK (paper eq. 1-5) and the force QP (eq. 6-9); mirrors controllers/wbc.py
// block for block (same names, same order of operations). See that module for the scheme.
#pragma once

#include <map>
#include <memory>
#include <string>

#include "common.hpp"
#include "osqp_api.hpp"
#include "robot.hpp"

namespace solo {

// controllers.config.WBCConfig
struct WBCConfig {
  double kp, kd, damping, q1, q2, mu, fz_max;
  bool compensation;
};

// controllers.wbc.WBCSolverSettings
struct WBCSolverSettings {
  double eps_abs, eps_rel;
  int max_iter, check_termination, adaptive_rho_interval;
  double rho;
  bool closed_form_when_inactive;
  double cone_tolerance;
};

constexpr int N_TASKS = 6 + FORCE_DIM;
constexpr int QP_N_VAR = 6 + FORCE_DIM;
constexpr int CONE_ROWS_PER_FOOT = 5;
constexpr int QP_N_ROWS = 6 + CONE_ROWS_PER_FOOT * N_LEGS;
constexpr int TASK_FEET = 6;  // first row of the feet tasks

using MatTask = Eigen::Matrix<double, N_TASKS, NV>;
using VecTask = Eigen::Matrix<double, N_TASKS, 1>;

// controllers.wbc.WBCOutput
struct WBCOutput {
  Vec12 q_des, v_des, tau_ff, f_qp;
  VecV qddot;
  bool qp_success = true;
  std::string qp_status = "none";
  int qp_iterations = 0;
  Vec12 f_comp, delta_f;
  Vec6 delta_qddot_base;
  double ik_time = 0.0, qp_time = 0.0;  // seconds, wall clock
};

// controllers.wbc.TaskKinematics
struct TaskKinematics {
  Feet3 feet_pos;
  MatTask jacobian;
  VecTask drift;
};

class WholeBodyController {
 public:
  WholeBodyController(std::shared_ptr<const RobotModel> robot, const WBCConfig& config,
                      const WBCSolverSettings& solver, const VecQ& q_init);
  ~WholeBodyController();
  WholeBodyController(const WholeBodyController&) = delete;
  WholeBodyController& operator=(const WholeBodyController&) = delete;

  void reset(const Vec12& q_joints);
  // One tick; the commanded state advances to the output's q_des, v_des. Inputs as the Python
  // compute (frames and units there); contacts are the stance flags.
  const WBCOutput& compute(const Vec3& base_rpy, const Vec3& base_linvel_b, const Vec3& base_angvel_b,
                           const Contacts& contacts, const Feet3& feet_pos_h, const Feet3& feet_vel_h,
                           const Feet3& feet_acc_h, const Vec3& base_vel_ref, const Vec12& f_mpc);
  TaskKinematics task_kinematics(const VecQ& q, const VecV& v);

  Vec12 q_cmd() const { return q_.tail<N_JOINTS>(); }
  Vec12 v_cmd() const { return v_.tail<N_JOINTS>(); }
  int n_qp_failures = 0;
  // Whether compute() reads the clock for the output's ik_time and qp_time (else they are 0).
  bool timing = true;
  const WBCConfig& config() const { return config_; }
  const WBCOutput& output() const { return out_; }

 private:
  struct ContactTables {
    Vec12 mask;
    Eigen::Matrix<double, CONE_ROWS_PER_FOOT * N_LEGS, 1> cone_l, cone_u;
    Eigen::Matrix<double, 2 * CONE_ROWS_PER_FOOT * N_LEGS, 1> check_bound;
  };

  void build_qp_pattern();
  void setup_solver();
  void cleanup_solver();
  void set_base(double roll, double pitch);
  void update_terms();
  const ContactTables& tables(const Contacts& contacts);
  void solve_qp(const Mat6& y_base, const Eigen::Matrix<double, FORCE_DIM, 6>& jcb, const Mat6& jtj,
                const Vec6& b_eq, const Vec12& f0, const ContactTables& tables);
  void fallback(const Vec12& f0, const Vec12& mask, const std::string& status, int iterations);

  std::shared_ptr<const RobotModel> robot_;
  WBCConfig config_;
  WBCSolverSettings settings_;
  RobotData data_, data_gravity_;
  const OsqpApi& osqp_;

  VecQ q_;
  VecV v_;
  MatTask J_;
  VecTask drift_, err_, xd_des_, xdd_des_;
  Feet3 feet_pos_;
  Mat3 rot_;

  // QP constant data.
  Eigen::Matrix<double, CONE_ROWS_PER_FOOT * N_LEGS, FORCE_DIM> cone_;
  Eigen::Matrix<double, CONE_ROWS_PER_FOOT * N_LEGS, 1> cone_l_, cone_u_;
  Eigen::Matrix<double, 2 * CONE_ROWS_PER_FOOT * N_LEGS, FORCE_DIM> cone_check_;
  std::map<unsigned, ContactTables> contact_tables_;
  // CSC pattern of A (QP_N_ROWS x QP_N_VAR) and the positions of its dynamics rows in ax_.
  std::vector<OSQPInt> a_indices_, a_indptr_;
  Eigen::Matrix<int, 6, QP_N_VAR> a_dyn_pos_;
  std::vector<double> ax_;
  std::vector<OSQPInt> p_indices_, p_indptr_;
  std::vector<double> px_;
  Eigen::Matrix<double, QP_N_ROWS, 1> l_, u_;
  OSQPSolver* solver_ = nullptr;

  // Results of the QP of the current tick.
  Vec6 dqdd_base_;
  Vec12 delta_f_;
  bool qp_success_ = true;
  std::string qp_status_;
  int qp_iterations_ = 0;

  WBCOutput out_;
};

}  // namespace solo
