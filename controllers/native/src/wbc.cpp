#include "wbc.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>
#include <chrono>
#include <cmath>
#include <utility>

namespace solo {

namespace {

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The (5, 3) rows of one foot's pyramid: ±fx - μ fz ≤ 0, ±fy - μ fz ≤ 0, fz.
Eigen::Matrix<double, CONE_ROWS_PER_FOOT, 3> pyramid(double mu) {
  Eigen::Matrix<double, CONE_ROWS_PER_FOOT, 3> k;
  k << 1.0, 0.0, -mu, -1.0, 0.0, -mu, 0.0, 1.0, -mu, 0.0, -1.0, -mu, 0.0, 0.0, 1.0;
  return k;
}

// Solve a x = b for a symmetric positive-definite a (the Python _spd_solve, LAPACK dposv). The
// damping makes a positive definite for finite data: a failure is a breakdown, with no fallback.
template <typename MatA, typename MatB>
MatB spd_solve(const MatA& a, const MatB& b, const char* what) {
  Eigen::LLT<MatA> llt(a);
  if (llt.info() != Eigen::Success) {
    throw ControllerError(std::string("WBC ") + what + ": Cholesky solve failed, matrix not finite");
  }
  return llt.solve(b);
}

// For a non-finite IK right-hand side: ValueError naming a non-finite input, else ControllerError.
template <typename... Named>
[[noreturn]] void raise_non_finite(const Named&... inputs) {
  std::string bad;
  ((bad.empty() && !inputs.second.allFinite() ? (bad = inputs.first, 0) : 0), ...);
  if (!bad.empty()) {
    throw ValueError("non-finite input to WholeBodyController.compute: " + bad);
  }
  throw ControllerError("WBC: the IK right-hand side is not finite for finite inputs (the pinocchio terms overflowed)");
}

}  // namespace

WholeBodyController::WholeBodyController(std::shared_ptr<const RobotModel> robot, const WBCConfig& config,
                                         const WBCSolverSettings& solver, const VecQ& q_init)
    : robot_(std::move(robot)),
      config_(config),
      settings_(solver),
      data_(robot_),
      data_gravity_(robot_),
      osqp_(osqp_api()) {
  const WBCConfig& cfg = config_;
  if (!(cfg.kp >= 0.0 && cfg.kd >= 0.0 && cfg.damping > 0.0 && cfg.q1 > 0.0 && cfg.q2 > 0.0 && cfg.mu >= 0.0 &&
        cfg.fz_max > 0.0)) {
    throw ValueError("WBCConfig out of range: need kp, kd, mu >= 0 and damping, q1, q2, fz_max > 0");
  }
  // IK configuration: base at the origin, joints = the commanded state.
  q_ = q_init;
  v_.setZero();
  J_.setZero();
  drift_.setZero();
  err_.setZero();
  xd_des_.setZero();
  xdd_des_.setZero();
  feet_pos_.setZero();
  rot_.setIdentity();

  // QP constant data.
  cone_.setZero();
  const auto k = pyramid(cfg.mu);
  for (int i = 0; i < N_LEGS; ++i) {
    cone_.block<CONE_ROWS_PER_FOOT, 3>(CONE_ROWS_PER_FOOT * i, 3 * i) = k;
    cone_l_.segment<CONE_ROWS_PER_FOOT>(CONE_ROWS_PER_FOOT * i) << -OSQP_INFTY, -OSQP_INFTY, -OSQP_INFTY,
        -OSQP_INFTY, 0.0;
    cone_u_.segment<CONE_ROWS_PER_FOOT>(CONE_ROWS_PER_FOOT * i) << 0.0, 0.0, 0.0, 0.0, cfg.fz_max;
  }
  cone_check_ << cone_, -cone_;
  build_qp_pattern();
  reset(q_init.tail<N_JOINTS>());
}

WholeBodyController::~WholeBodyController() { cleanup_solver(); }

// ------------------------------------------------------------------ set-up
void WholeBodyController::build_qp_pattern() {
  // Entries sorted by column, then row (CSC order): dynamics rows in every column, pyramid rows
  // where the pyramid has a non-zero in the force columns.
  a_indices_.clear();
  a_indptr_.assign(1, 0);
  ax_.clear();
  a_dyn_pos_.setConstant(-1);
  for (int col = 0; col < QP_N_VAR; ++col) {
    for (int row = 0; row < QP_N_ROWS; ++row) {
      double value = 0.0;
      bool present = row < 6;
      if (row >= 6 && col >= 6) {
        value = cone_(row - 6, col - 6);
        present = value != 0.0;
      }
      if (!present) {
        continue;
      }
      if (row < 6) {
        a_dyn_pos_(row, col) = static_cast<int>(ax_.size());
      }
      a_indices_.push_back(row);
      ax_.push_back(value);
    }
    a_indptr_.push_back(static_cast<OSQPInt>(a_indices_.size()));
  }
  const WBCConfig& cfg = config_;
  p_indices_.clear();
  p_indptr_.clear();
  px_.clear();
  for (int i = 0; i < QP_N_VAR; ++i) {
    p_indptr_.push_back(i);
    p_indices_.push_back(i);
    px_.push_back(i < 6 ? cfg.q1 : cfg.q2);
  }
  p_indptr_.push_back(QP_N_VAR);
}

void WholeBodyController::cleanup_solver() {
  if (solver_ != nullptr) {
    osqp_.cleanup(solver_);
    solver_ = nullptr;
  }
}

void WholeBodyController::setup_solver() {
  cleanup_solver();
  std::vector<double> ax = ax_;
  // A placeholder problem with a non-singular base block; the first tick overwrites it.
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) {
      ax[a_dyn_pos_(r, c)] = r == c ? 1.0 : 0.0;
    }
  }
  Eigen::Matrix<double, QP_N_ROWS, 1> lower, upper;
  lower << Vec6::Zero(), cone_l_;
  upper << Vec6::Zero(), cone_u_;
  lower = lower.cwiseMax(-OSQP_INFTY);
  upper = upper.cwiseMin(OSQP_INFTY);
  Eigen::Matrix<double, QP_N_VAR, 1> q_lin = Eigen::Matrix<double, QP_N_VAR, 1>::Zero();

  OSQPCscMatrix p_mat{QP_N_VAR, QP_N_VAR, p_indptr_.data(), p_indices_.data(), px_.data(),
                      static_cast<OSQPInt>(px_.size()), -1, 0};
  OSQPCscMatrix a_mat{QP_N_ROWS, QP_N_VAR, a_indptr_.data(), a_indices_.data(), ax.data(),
                      static_cast<OSQPInt>(ax.size()), -1, 0};
  OSQPSettings settings;
  osqp_.set_default_settings(&settings);
  const WBCSolverSettings& s = settings_;
  settings.eps_abs = s.eps_abs;
  settings.eps_rel = s.eps_rel;
  settings.max_iter = s.max_iter;
  settings.check_termination = s.check_termination;
  settings.adaptive_rho_interval = s.adaptive_rho_interval;
  settings.rho = s.rho;
  settings.polishing = 0;
  settings.warm_starting = 1;
  settings.verbose = 0;
  OSQPInt status = osqp_.setup(&solver_, &p_mat, q_lin.data(), &a_mat, lower.data(), upper.data(), QP_N_ROWS,
                               QP_N_VAR, &settings);
  if (status != 0) {
    solver_ = nullptr;
    throw std::runtime_error("OSQP setup of the WBC QP failed (error " + std::to_string(status) + ")");
  }
  // As the Python wrapper does after setup when rho is given.
  osqp_.update_rho(solver_, s.rho);
}

void WholeBodyController::reset(const Vec12& q_joints) {
  if (!q_joints.allFinite()) {
    throw ValueError("q_joints must be finite");
  }
  q_.head<3>().setZero();
  q_.segment<4>(3) << 0.0, 0.0, 0.0, 1.0;
  q_.tail<N_JOINTS>() = q_joints;
  v_.setZero();
  setup_solver();
}

// ------------------------------------------------------------------ kinematics
void WholeBodyController::set_base(double roll, double pitch) {
  // R(roll, pitch, 0) = R_y(pitch) R_x(roll).
  const double cr = std::cos(roll), sr = std::sin(roll);
  const double cp = std::cos(pitch), sp = std::sin(pitch);
  rot_ << cp, sp * sr, sp * cr, 0.0, cr, -sr, -sp, cp * sr, cp * cr;
  const double chr = std::cos(0.5 * roll), shr = std::sin(0.5 * roll);
  const double chp = std::cos(0.5 * pitch), shp = std::sin(0.5 * pitch);
  q_.segment<4>(3) << chp * shr, shp * chr, -shp * shr, chp * chr;  // xyzw
}

void WholeBodyController::update_terms() {
  data_.compute_all_terms(q_, v_);
  J_.block<3, 3>(0, 0) = rot_;
  J_.block<3, 3>(3, 3) = rot_;
  // d/dt (R v_b) = R (ω_b × v_b) at zero base acceleration; d/dt (R ω_b) = R ω̇_b: no drift.
  const double vx = v_[0], vy = v_[1], vz = v_[2], wx = v_[3], wy = v_[4], wz = v_[5];
  drift_.head<3>() = rot_ * Vec3(wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx);
  Mat3V rows;
  for (int i = 0; i < N_LEGS; ++i) {
    data_.foot_jacobian_lwa(i, rows);  // also refreshes the foot placement
    J_.block<3, NV>(TASK_FEET + 3 * i, 0) = rows;
    feet_pos_.row(i) = data_.foot_translation(i).transpose();
    drift_.segment<3>(TASK_FEET + 3 * i) = data_.foot_classical_acceleration_lwa(i);
  }
}

TaskKinematics WholeBodyController::task_kinematics(const VecQ& q, const VecV& v) {
  const VecQ saved_q = q_;
  const VecV saved_v = v_;
  q_ = q;
  v_ = v;
  const Eigen::Quaterniond quat(q[6], q[3], q[4], q[5]);
  rot_ = quat.normalized().toRotationMatrix();
  update_terms();
  TaskKinematics out{feet_pos_, J_, drift_};
  q_ = saved_q;
  v_ = saved_v;
  return out;
}

const WholeBodyController::ContactTables& WholeBodyController::tables(const Contacts& contacts) {
  unsigned key = 0;
  for (int i = 0; i < N_LEGS; ++i) {
    key |= (contacts[i] ? 1u : 0u) << i;
  }
  auto found = contact_tables_.find(key);
  if (found != contact_tables_.end()) {
    return found->second;
  }
  ContactTables t;
  for (int i = 0; i < N_LEGS; ++i) {
    t.mask.segment<3>(3 * i).setConstant(contacts[i] ? 1.0 : 0.0);
  }
  t.cone_l = cone_l_;
  t.cone_u = cone_u_;
  for (int i = 0; i < N_LEGS; ++i) {
    t.cone_u[CONE_ROWS_PER_FOOT * i + CONE_ROWS_PER_FOOT - 1] *= contacts[i] ? 1.0 : 0.0;  // fz ≤ 0 when swinging
  }
  // Pyramid test as one product: [K; -K] f <= [u; -l].
  t.check_bound << t.cone_u, -t.cone_l;
  t.check_bound.array() += settings_.cone_tolerance;
  return contact_tables_.emplace(key, t).first->second;
}

// ------------------------------------------------------------------ tick
const WBCOutput& WholeBodyController::compute(const Vec3& base_rpy, const Vec3& base_linvel_b,
                                              const Vec3& base_angvel_b, const Contacts& contacts,
                                              const Feet3& feet_pos_h, const Feet3& feet_vel_h,
                                              const Feet3& feet_acc_h, const Vec3& base_vel_ref,
                                              const Vec12& f_mpc) {
  const double t_start = timing ? now() : 0.0;
  const WBCConfig& cfg = config_;

  // ---- IK (eq. 1-5) on the commanded state, base from the estimate.
  set_base(base_rpy[0], base_rpy[1]);
  v_.head<3>() = base_linvel_b;
  v_.segment<3>(3) = base_angvel_b;
  update_terms();
  const double vx_ref = base_vel_ref[0], vy_ref = base_vel_ref[1], wz_ref = base_vel_ref[2];
  // x_des - x; the base linear entries stay 0 (no position task).
  err_.segment<3>(3) = -log3(rot_);  // log3(R_des Rᵀ) with R_des = I
  for (int i = 0; i < N_LEGS; ++i) {
    err_.segment<3>(TASK_FEET + 3 * i) = (feet_pos_h.row(i) - feet_pos_.row(i)).transpose();
    xd_des_.segment<3>(TASK_FEET + 3 * i) = feet_vel_h.row(i).transpose();
    xdd_des_.segment<3>(TASK_FEET + 3 * i) = feet_acc_h.row(i).transpose();
  }
  xd_des_[0] = vx_ref;
  xd_des_[1] = vy_ref;
  xd_des_[5] = wz_ref;
  // The reference velocity is constant in h, which turns at wz: ẍ = ω_ref × v_ref.
  xdd_des_[0] = -wz_ref * vy_ref;
  xdd_des_[1] = wz_ref * vx_ref;
  Eigen::Matrix<double, N_TASKS, 3> rhs;
  rhs.col(0) = err_;
  rhs.col(1) = xd_des_;
  const VecTask jv = J_ * v_;
  rhs.col(2) = ((cfg.kp * err_ + cfg.kd * (xd_des_ - jv)) + xdd_des_) - drift_;
  if (!(rhs.allFinite() && f_mpc.allFinite())) {
    using In = std::pair<const char*, Eigen::MatrixXd>;
    raise_non_finite(In{"base_rpy[:2]", base_rpy.head<2>()}, In{"base_linvel_b", base_linvel_b},
                     In{"base_angvel_b", base_angvel_b}, In{"feet_pos_h", feet_pos_h}, In{"feet_vel_h", feet_vel_h},
                     In{"feet_acc_h", feet_acc_h}, In{"base_vel_ref", base_vel_ref}, In{"f_mpc", f_mpc});
  }
  // Damped pseudo-inverse Jᵀ(JJᵀ + λI)⁻¹, the three right-hand sides in one factorisation.
  Eigen::Matrix<double, N_TASKS, N_TASKS> gram = J_ * J_.transpose();
  gram.diagonal().array() += cfg.damping;
  const Eigen::Matrix<double, NV, 3> sol = J_.transpose() * spd_solve(gram, rhs, "damped pseudo-inverse of the IK");
  const VecV qdd_ik = sol.col(2);
  const double t_ik = timing ? now() : 0.0;

  // ---- Compensation (eq. 9) and QP (eq. 6-8), dynamics at the commanded state.
  const MatV& mass = data_.mass_matrix();
  const VecV& nle = data_.nonlinear_effects();
  const ContactTables& tab = tables(contacts);
  const Vec12& mask = tab.mask;
  // J_c,u, zero rows for swing feet.
  const Eigen::Matrix<double, FORCE_DIM, 6> jcb = mask.asDiagonal() * J_.block<FORCE_DIM, 6>(TASK_FEET, 0);
  const Mat6 jtj = jcb.transpose() * jcb;
  Vec12 f0 = f_mpc.cwiseProduct(mask);
  Vec12 f_comp = Vec12::Zero();
  if (cfg.compensation) {
    const VecV& gravity = data_gravity_.generalized_gravity(q_);
    const Vec6 b_comp = nle.head<6>() - gravity.head<6>() + mass.block<6, N_JOINTS>(0, 6) * qdd_ik.tail<N_JOINTS>();
    Mat6 damped = jtj;
    damped.diagonal().array() += cfg.damping;
    f_comp = jcb * spd_solve(damped, b_comp, "compensation (eq. 9)");
    f0 += f_comp;
  }
  // Underactuated rows: Y δq̈_base - J_c,uᵀ δf = J_c,uᵀ f0 - M_u-rows q̈_IK - h_u.
  const Vec6 b_eq = jcb.transpose() * f0 - mass.topRows<6>() * qdd_ik - nle.head<6>();
  solve_qp(mass.topLeftCorner<6, 6>(), jcb, jtj, b_eq, f0, tab);
  const Vec12 f_total = f0 + delta_f_;

  // ---- Final accelerations, feed-forward torques, commanded state (eq. 2, 3).
  VecV qddot = qdd_ik;
  qddot.head<6>() += dqdd_base_;
  out_.tau_ff = mass.bottomRows<N_JOINTS>() * qddot + nle.tail<N_JOINTS>() -
                J_.block<FORCE_DIM, N_JOINTS>(TASK_FEET, 6).transpose() * f_total;
  if (!out_.tau_ff.allFinite()) {
    throw ControllerError("WBC feed-forward torques are not finite");
  }
  q_.tail<N_JOINTS>() += sol.col(0).tail<N_JOINTS>();
  v_.tail<N_JOINTS>() = sol.col(1).tail<N_JOINTS>();
  const double t_end = timing ? now() : 0.0;
  out_.q_des = q_.tail<N_JOINTS>();
  out_.v_des = v_.tail<N_JOINTS>();
  out_.f_qp = f_total;
  out_.qddot = qddot;
  out_.qp_success = qp_success_;
  out_.qp_status = qp_status_;
  out_.qp_iterations = qp_iterations_;
  out_.f_comp = f_comp;
  out_.delta_qddot_base = dqdd_base_;
  out_.delta_f = delta_f_;
  out_.ik_time = t_ik - t_start;
  out_.qp_time = t_end - t_ik;
  return out_;
}

// ------------------------------------------------------------------ QP
void WholeBodyController::solve_qp(const Mat6& y_base, const Eigen::Matrix<double, FORCE_DIM, 6>& jcb,
                                   const Mat6& jtj, const Vec6& b_eq, const Vec12& f0, const ContactTables& tab) {
  const WBCConfig& cfg = config_;
  if (settings_.closed_form_when_inactive) {
    // min δq̈ᵀQ1δq̈ + δfᵀQ2δf s.t. [Y, -J_c,uᵀ] z = b: z = P⁻¹Aᵀ(AP⁻¹Aᵀ)⁻¹b, P = diag(Q1, Q2).
    const Mat6 schur = (y_base * y_base) * (1.0 / cfg.q1) + jtj * (1.0 / cfg.q2);
    Eigen::LLT<Mat6> llt(schur);
    if (llt.info() == Eigen::Success) {
      const Vec6 lam = llt.solve(b_eq);
      const Vec12 delta_f = (jcb * lam) * (-1.0 / cfg.q2);
      const Vec12 f = f0 + delta_f;
      if (!((cone_check_ * f).array() > tab.check_bound.array()).any()) {
        dqdd_base_ = (y_base * lam) * (1.0 / cfg.q1);
        delta_f_ = delta_f;
        qp_success_ = true;
        qp_status_ = "solved";
        qp_iterations_ = 0;
        return;
      }
    }
  }

  // OSQP: update the changing entries of A and the bounds in place, then solve.
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) {
      ax_[a_dyn_pos_(r, c)] = y_base(r, c);
    }
    for (int c = 0; c < FORCE_DIM; ++c) {
      ax_[a_dyn_pos_(r, 6 + c)] = -jcb(c, r);
    }
  }
  l_.head<6>() = b_eq;
  u_.head<6>() = b_eq;
  const Eigen::Matrix<double, CONE_ROWS_PER_FOOT * N_LEGS, 1> cone_f0 = cone_ * f0;
  l_.tail<CONE_ROWS_PER_FOOT * N_LEGS>() = tab.cone_l - cone_f0;
  u_.tail<CONE_ROWS_PER_FOOT * N_LEGS>() = tab.cone_u - cone_f0;
  // As the Python wrapper's update(): clip the bounds to ±OSQP_INFTY, vectors first, then A.
  const Eigen::Matrix<double, QP_N_ROWS, 1> lower = l_.cwiseMax(-OSQP_INFTY);
  const Eigen::Matrix<double, QP_N_ROWS, 1> upper = u_.cwiseMin(OSQP_INFTY);
  osqp_.update_data_vec(solver_, nullptr, lower.data(), upper.data());
  osqp_.update_data_mat(solver_, nullptr, nullptr, 0, ax_.data(), nullptr, static_cast<OSQPInt>(ax_.size()));
  osqp_.solve_passing_interrupt(solver_);
  const OSQPInfo* info = solver_->info;
  const std::string status(info->status);
  const int iterations = static_cast<int>(info->iter);
  if (info->status_val == OSQP_SOLVED || info->status_val == OSQP_SOLVED_INACCURATE) {
    const Eigen::Map<const Eigen::Matrix<double, QP_N_VAR, 1>> x(solver_->solution->x);
    dqdd_base_ = x.head<6>();
    delta_f_ = x.tail<FORCE_DIM>().cwiseProduct(tab.mask);
    qp_success_ = true;
    qp_status_ = status;
    qp_iterations_ = iterations;
    return;
  }
  fallback(f0, tab.mask, status, iterations);
}

void WholeBodyController::fallback(const Vec12& f0, const Vec12& mask, const std::string& status, int iterations) {
  // After a failed QP: δq̈_base = 0, f0 clipped into the pyramid; cold-start OSQP.
  ++n_qp_failures;
  Eigen::Matrix<double, QP_N_VAR, 1> x0 = Eigen::Matrix<double, QP_N_VAR, 1>::Zero();
  Eigen::Matrix<double, QP_N_ROWS, 1> y0 = Eigen::Matrix<double, QP_N_ROWS, 1>::Zero();
  osqp_.warm_start(solver_, x0.data(), y0.data());
  Vec12 clipped;
  for (int i = 0; i < N_LEGS; ++i) {
    const double fz = std::min(std::max(f0[3 * i + 2], 0.0), config_.fz_max);
    const double limit = config_.mu * fz;
    clipped[3 * i] = std::min(std::max(f0[3 * i], -limit), limit);
    clipped[3 * i + 1] = std::min(std::max(f0[3 * i + 1], -limit), limit);
    clipped[3 * i + 2] = fz;
  }
  dqdd_base_.setZero();
  delta_f_ = clipped.cwiseProduct(mask) - f0;
  qp_success_ = false;
  qp_status_ = status;
  qp_iterations_ = iterations;
}

}  // namespace solo
