#include "linear_mpc.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

namespace solo {

namespace {
constexpr int B_ENTRIES_PER_FOOT = 12;  // linear velocity (3, diagonal), angular velocity (3x3, row-major)
constexpr int PYRAMID_ROWS = 4;
const double NaN = std::numeric_limits<double>::quiet_NaN();

// controllers.geometry.skew: skew(a) @ b = a x b.
Mat3 skew(const Vec3& v) {
  Mat3 s = Mat3::Zero();
  s(0, 1) = -v[2];
  s(0, 2) = v[1];
  s(1, 0) = v[2];
  s(1, 2) = -v[0];
  s(2, 0) = -v[1];
  s(2, 1) = v[0];
  return s;
}

// A 3x3 product summed in index order, as numpy's loops do for these small matrices.
Mat3 mul3(const Mat3& a, const Mat3& b) {
  Mat3 out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      out(r, c) = a(r, 0) * b(0, c) + a(r, 1) * b(1, c) + a(r, 2) * b(2, c);
    }
  }
  return out;
}
}  // namespace

LinearMPC::LinearMPC(LinearMPCLayout layout) : layout_(std::move(layout)), osqp_(osqp_api()) {
  const LinearMPCLayout& L = layout_;
  const int n = L.horizon;
  if (n < 1 || L.n_states != n * STATE_DIM || L.n_vars != 2 * L.n_states ||
      static_cast<int>(L.b_data_index.size()) != n * N_LEGS * B_ENTRIES_PER_FOOT ||
      static_cast<int>(L.q.size()) != L.n_vars || static_cast<int>(L.l.size()) != L.n_rows ||
      static_cast<int>(L.u.size()) != L.n_rows || static_cast<int>(L.a_indptr.size()) != L.n_vars + 1 ||
      static_cast<int>(L.p_indptr.size()) != L.n_vars + 1 || L.row_fz != L.n_states ||
      L.row_pyr != L.row_fz + n * N_LEGS || L.n_rows != L.row_pyr + n * N_LEGS * PYRAMID_ROWS) {
    throw ValueError("LinearMPC: inconsistent QP layout");
  }
  for (OSQPInt index : L.b_data_index) {
    if (index < 0 || index >= static_cast<OSQPInt>(L.a_data.size())) {
      throw ValueError("LinearMPC: B entry outside the constraint matrix");
    }
  }
  ax_ = L.a_data;
  q_ = L.q;
  l_ = L.l;
  u_ = L.u;
  start_x_.resize(L.n_vars);
  start_y_.resize(L.n_rows);
  setup_solver();
}

LinearMPC::~LinearMPC() { cleanup_solver(); }

void LinearMPC::cleanup_solver() {
  if (solver_ != nullptr) {
    osqp_.cleanup(solver_);
    solver_ = nullptr;
  }
}

void LinearMPC::setup_solver() {
  // LinearMPC._setup_solver: a fresh workspace from the setup data (OSQP adapts rho from solve to
  // solve, so only a fresh one makes a replayed episode bit-identical).
  cleanup_solver();
  LinearMPCLayout& L = layout_;
  std::vector<double> p_data = L.p_data, a_data = L.a_data, q = L.q, l = L.l, u = L.u;
  for (double& v : l) {
    v = std::max(v, -OSQP_INFTY);
  }
  for (double& v : u) {
    v = std::min(v, OSQP_INFTY);
  }
  OSQPCscMatrix p_mat{L.n_vars, L.n_vars, L.p_indptr.data(), L.p_indices.data(), p_data.data(),
                      static_cast<OSQPInt>(p_data.size()), -1, 0};
  OSQPCscMatrix a_mat{L.n_rows, L.n_vars, L.a_indptr.data(), L.a_indices.data(), a_data.data(),
                      static_cast<OSQPInt>(a_data.size()), -1, 0};
  OSQPSettings settings = L.settings;
  const OSQPInt status = osqp_.setup(&solver_, &p_mat, q.data(), &a_mat, l.data(), u.data(), L.n_rows, L.n_vars,
                                     &settings);
  if (status != 0) {
    solver_ = nullptr;
    throw std::runtime_error("OSQP setup of the linear MPC failed (error " + std::to_string(status) + ")");
  }
  if (L.set_rho) {
    osqp_.update_rho(solver_, L.rho);  // as the Python wrapper does after setup when rho is given
  }
}

void LinearMPC::reset() {
  warm_x_.clear();
  warm_y_.clear();
  setup_solver();
}

void LinearMPC::write_b(const double* x0, const double* x_ref, const bool* contacts, const double* footholds) {
  // LinearMPC._node_references and _b_values: node k's lever arms start from the reference state
  // it starts from (x0 for k = 0, x_ref[k - 1] after), its inertia is turned by that yaw.
  const LinearMPCLayout& L = layout_;
  const double dt = L.dt, dt_over_m = L.dt / L.mass;
  for (int k = 0; k < L.horizon; ++k) {
    const double* start = k == 0 ? x0 : x_ref + STATE_DIM * (k - 1);
    const Vec3 origin(start[0], start[1], start[2]);
    const double yaw = start[5];
    const double c = std::cos(yaw), s = std::sin(yaw);
    Mat3 rot;
    rot << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
    const Mat3 inertia_inv_world = mul3(mul3(rot, L.inertia_body_inv), rot.transpose());
    for (int i = 0; i < N_LEGS; ++i) {
      const double* f = footholds + 3 * (N_LEGS * k + i);
      const Vec3 lever_arm(f[0] - origin[0], f[1] - origin[1], f[2] - origin[2]);
      const Mat3 ang = mul3(inertia_inv_world, skew(lever_arm));
      const double mask = contacts[N_LEGS * k + i] ? 1.0 : 0.0;
      const OSQPInt* index = L.b_data_index.data() + B_ENTRIES_PER_FOOT * (N_LEGS * k + i);
      for (int j = 0; j < 3; ++j) {
        ax_[index[j]] = -(dt_over_m * mask);
      }
      for (int r = 0; r < 3; ++r) {
        for (int col = 0; col < 3; ++col) {
          ax_[index[3 + 3 * r + col]] = -(dt * ang(r, col) * mask);
        }
      }
    }
  }
}

void LinearMPC::shifted_warm_start() {
  // LinearMPC._shifted_warm_start: the previous (x, y) one node on, the last node copied; zeros
  // without one.
  const LinearMPCLayout& L = layout_;
  if (warm_x_.empty() || warm_y_.empty()) {
    std::fill(start_x_.begin(), start_x_.end(), 0.0);
    std::fill(start_y_.begin(), start_y_.end(), 0.0);
    return;
  }
  const int n = L.horizon;
  auto shift = [n](const std::vector<double>& src, std::vector<double>& dst, int lo, int hi) {
    const int per_node = (hi - lo) / n;
    std::copy(src.begin() + lo + per_node, src.begin() + hi, dst.begin() + lo);
    std::copy(src.begin() + hi - per_node, src.begin() + hi, dst.begin() + hi - per_node);
  };
  shift(warm_x_, start_x_, 0, L.n_states);
  shift(warm_x_, start_x_, L.n_states, L.n_vars);
  shift(warm_y_, start_y_, 0, L.row_fz);
  shift(warm_y_, start_y_, L.row_fz, L.row_pyr);
  shift(warm_y_, start_y_, L.row_pyr, L.n_rows);
}

LinearMPCResult LinearMPC::failed(const std::string& status, int iterations) const {
  LinearMPCResult out;
  out.forces.assign(layout_.horizon * FORCE_DIM, NaN);
  out.states.assign(layout_.horizon * STATE_DIM, NaN);
  out.success = false;
  out.status = status;
  out.iterations = iterations;
  return out;
}

LinearMPCResult LinearMPC::solve(const double* x0, const double* x_ref, const bool* contacts,
                                 const double* footholds) {
  const LinearMPCLayout& L = layout_;
  const int n = L.horizon;
  write_b(x0, x_ref, contacts, footholds);
  // LinearMPC._write_fz_bounds.
  for (int j = 0; j < n * N_LEGS; ++j) {
    const int stance = contacts[j] ? 1 : 0;
    l_[L.row_fz + j] = L.fz_lower[stance];
    u_[L.row_fz + j] = L.fz_upper[stance];
  }
  for (int r = 0; r < STATE_DIM; ++r) {
    const double dyn0 = x0[r] + L.d[r];
    l_[r] = dyn0;
    u_[r] = dyn0;
  }
  for (int k = 0; k < n; ++k) {
    for (int r = 0; r < STATE_DIM; ++r) {
      q_[STATE_DIM * k + r] = -2.0 * (x_ref[STATE_DIM * k + r] * L.state_weights[r]);
    }
    int n_contacts = 0;
    for (int i = 0; i < N_LEGS; ++i) {
      n_contacts += contacts[N_LEGS * k + i] ? 1 : 0;
    }
    const double fz_ref = n_contacts > 0 ? L.mass * L.gravity / std::max(n_contacts, 1) : 0.0;
    for (int i = 0; i < N_LEGS; ++i) {
      double* qf = q_.data() + L.n_states + FORCE_DIM * k + 3 * i;
      qf[0] = 0.0;
      qf[1] = 0.0;
      qf[2] = -2.0 * L.force_weight * fz_ref * (contacts[N_LEGS * k + i] ? 1.0 : 0.0);
    }
  }
  shifted_warm_start();

  // OSQP.update(q, l, u, Ax) (bounds clipped to ±OSQP_INFTY, vectors first), warm_start, solve.
  std::vector<double>& lower = l_;
  std::vector<double>& upper = u_;
  for (int r = 0; r < L.n_rows; ++r) {
    lower[r] = std::max(lower[r], -OSQP_INFTY);
    upper[r] = std::min(upper[r], OSQP_INFTY);
  }
  OSQPInt code = osqp_.update_data_vec(solver_, q_.data(), lower.data(), upper.data());
  if (code == 0) {
    code = osqp_.update_data_mat(solver_, nullptr, nullptr, 0, ax_.data(), nullptr, static_cast<OSQPInt>(ax_.size()));
  }
  if (code == 0) {
    code = osqp_.warm_start(solver_, start_x_.data(), start_y_.data());
  }
  if (code != 0) {
    reset();
    return failed("osqp error (" + std::to_string(code) + ",)", 0);
  }
  osqp_.solve_passing_interrupt(solver_);
  const OSQPInfo* info = solver_->info;
  const std::string status(info->status);
  const int iterations = static_cast<int>(info->iter);
  const double* z = solver_->solution->x;
  bool finite = true;
  for (int j = 0; j < L.n_vars; ++j) {
    finite = finite && std::isfinite(z[j]);
  }
  if (!finite) {
    reset();
    return failed(status, iterations);
  }
  LinearMPCResult out;
  out.success = info->status_val == OSQP_SOLVED || info->status_val == OSQP_SOLVED_INACCURATE;
  out.status = status;
  out.iterations = iterations;
  // The last iterate is the best guess for the next solve even after a failure.
  warm_x_.assign(z, z + L.n_vars);
  warm_y_.assign(solver_->solution->y, solver_->solution->y + L.n_rows);
  out.states.assign(z, z + L.n_states);
  out.forces.resize(n * FORCE_DIM);
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      const double mask = contacts[N_LEGS * k + i] ? 1.0 : 0.0;  // swing: exactly 0
      for (int c = 0; c < 3; ++c) {
        const int j = FORCE_DIM * k + 3 * i + c;
        out.forces[j] = z[L.n_states + j] * mask;
      }
    }
  }
  return out;
}

}  // namespace solo
