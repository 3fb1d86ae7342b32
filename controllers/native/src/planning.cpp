#include "planning.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace solo {

// ------------------------------------------------------------------ gait.py
Gait::Gait(const std::vector<Contacts>& pattern, double dt) : table_(pattern), dt_(dt) {
  if (table_.empty()) {
    throw ValueError("gait pattern must have shape (rows, 4), got (0, 4)");
  }
  const int n = n_rows();
  rows_since_.assign(n, Eigen::Vector4i::Zero());
  rows_length_.assign(n, Eigen::Vector4i::Zero());
  // For each row and foot: rows already spent in the current phase (before this row) and total
  // rows of the phase, on the cyclic table.
  for (int foot = 0; foot < N_LEGS; ++foot) {
    bool all = true, any = false;
    for (int r = 0; r < n; ++r) {
      all = all && table_[r][foot];
      any = any || table_[r][foot];
    }
    for (int r = 0; r < n; ++r) {
      if (all || !any) {
        rows_since_[r][foot] = r;
        rows_length_[r][foot] = 1000000000;  // never switches
        continue;
      }
      const bool state = table_[r][foot];
      int back = 0;
      while (table_[((r - back - 1) % n + n) % n][foot] == state) {
        ++back;
      }
      int ahead = 0;
      while (table_[(r + ahead + 1) % n][foot] == state) {
        ++ahead;
      }
      rows_since_[r][foot] = back;
      rows_length_[r][foot] = back + ahead + 1;
    }
  }
}

void Gait::phase(double time_in_row, Eigen::Vector4d& elapsed, Eigen::Vector4d& duration) const {
  for (int i = 0; i < N_LEGS; ++i) {
    elapsed[i] = rows_since_[row][i] * dt_ + time_in_row;
    duration[i] = rows_length_[row][i] * dt_;
  }
}

Eigen::Vector4i Gait::rows_until_touchdown() const {
  Eigen::Vector4i out;
  for (int i = 0; i < N_LEGS; ++i) {
    out[i] = contacts_now()[i] ? 0 : rows_length_[row][i] - rows_since_[row][i];
  }
  return out;
}

Eigen::Vector4d Gait::stance_duration() const {
  Eigen::Vector4d out;
  for (int i = 0; i < N_LEGS; ++i) {
    int rows = 0;
    for (const Contacts& c : table_) {
      rows += c[i];
    }
    out[i] = rows * dt_;
  }
  return out;
}

// ------------------------------------------------------------------ footholds.py
namespace {
constexpr double FEASIBLE_TOL = 1e-12;  // metres (controllers.footholds._FEASIBLE_TOL)
constexpr double PAD_OFFSET = 1e9;      // metres, offset of the padding half-planes (never active)
}  // namespace

RegionSet::RegionSet(const std::vector<double>& vertices, const std::vector<int>& counts, int max_vertices,
                     double margin)
    : n_regions_(static_cast<int>(counts.size())), k_(max_vertices) {
  const int r_n = n_regions_, k = k_;
  nx_.assign(r_n * k, 0.0);
  ny_.assign(r_n * k, 0.0);
  c_.assign(r_n * k, PAD_OFFSET - margin);
  for (int r = 0; r < r_n; ++r) {
    const double* v = vertices.data() + 2 * k * r;
    const int m = counts[r];
    for (int e = 0; e < m; ++e) {
      // Edge e from vertex e to e + 1, turned by -90°: the outward normal of a counter-clockwise polygon.
      const int f = (e + 1) % m;
      const double ex = v[2 * f] - v[2 * e], ey = v[2 * f + 1] - v[2 * e + 1];
      const double norm = std::sqrt(ey * ey + ex * ex);
      const double nx = ey / norm, ny = -ex / norm;
      nx_[r * k + e] = nx;
      ny_[r * k + e] = ny;
      c_[r * k + e] = (nx * v[2 * e] + ny * v[2 * e + 1]) - margin;
    }
  }
  // Meeting points of every pair of edge lines (i < j), kept where they lie in the shrunk region.
  n_pairs_ = k * (k - 1) / 2;
  corner_x_.assign(r_n * n_pairs_, std::nan(""));
  corner_y_.assign(r_n * n_pairs_, std::nan(""));
  for (int r = 0; r < r_n; ++r) {
    const double* nx = nx_.data() + r * k;
    const double* ny = ny_.data() + r * k;
    const double* c = c_.data() + r * k;
    int pair = 0;
    for (int i = 0; i < k; ++i) {
      for (int j = i + 1; j < k; ++j, ++pair) {
        const double det = nx[i] * ny[j] - ny[i] * nx[j];
        if (!(std::fabs(det) > 1e-12)) {
          continue;
        }
        const double x = (c[i] * ny[j] - c[j] * ny[i]) / det;
        const double y = (nx[i] * c[j] - nx[j] * c[i]) / det;
        bool feasible = true;
        for (int e = 0; e < k && feasible; ++e) {
          feasible = (x * nx[e] + y * ny[e]) - c[e] <= FEASIBLE_TOL;
        }
        if (feasible) {
          corner_x_[r * n_pairs_ + pair] = x;
          corner_y_[r * n_pairs_ + pair] = y;
        }
      }
    }
  }
}

int RegionSet::project(double& x, double& y) const {
  const int k = k_;
  int best_region = -1;
  double best_d = std::numeric_limits<double>::infinity(), best_x = x, best_y = y;
  for (int r = 0; r < n_regions_ && best_d > 0.0; ++r) {
    const double* nx = nx_.data() + r * k;
    const double* ny = ny_.data() + r * k;
    const double* c = c_.data() + r * k;
    bool inside = true;
    for (int e = 0; e < k; ++e) {
      inside = inside && (nx[e] * x + ny[e] * y) - c[e] <= 0.0;
    }
    double d = std::numeric_limits<double>::infinity(), qx = x, qy = y;
    if (inside) {
      d = 0.0;
    } else {
      // Projections onto each shrunk edge line, then the meeting points: the first nearest feasible one.
      for (int e = 0; e < k; ++e) {
        const double slack = (nx[e] * x + ny[e] * y) - c[e];
        const double px = x - slack * nx[e], py = y - slack * ny[e];
        bool feasible = true;
        for (int f = 0; f < k && feasible; ++f) {
          feasible = (px * nx[f] + py * ny[f]) - c[f] <= FEASIBLE_TOL;
        }
        if (!feasible) {
          continue;
        }
        const double dx = px - x, dy = py - y, dd = dx * dx + dy * dy;
        if (dd < d) {
          d = dd;
          qx = px;
          qy = py;
        }
      }
      for (int p = 0; p < n_pairs_; ++p) {
        const double px = corner_x_[r * n_pairs_ + p], py = corner_y_[r * n_pairs_ + p];
        if (std::isnan(px)) {
          continue;
        }
        const double dx = px - x, dy = py - y, dd = dx * dx + dy * dy;
        if (dd < d) {
          d = dd;
          qx = px;
          qy = py;
        }
      }
    }
    if (d < best_d) {
      best_d = d;
      best_region = r;
      best_x = qx;
      best_y = qy;
    }
  }
  if (best_region >= 0) {
    x = best_x;
    y = best_y;
  }
  return best_region;
}

// ------------------------------------------------------------------ footsteps.py
void base_displacement(const Vec3& v_ref, double t, double& dx, double& dy, double& yaw) {
  // The reference velocity is constant in the moving base frame, so the base follows an arc.
  const double vx = v_ref[0], vy = v_ref[1], wz = v_ref[2];
  yaw = wz * t;
  if (std::fabs(wz) < 1e-9) {
    dx = vx * t;
    dy = vy * t;
  } else {
    const double s = std::sin(yaw), c = std::cos(yaw);
    dx = (vx * s + vy * (c - 1.0)) / wz;
    dy = (vy * s - vx * (c - 1.0)) / wz;
  }
}

FootstepPlanner::FootstepPlanner(const PlannerConfig& config, const Eigen::Vector4d& stance_duration)
    : config_(config), stance_duration_(stance_duration), centrifugal_gain_(0.5 * std::sqrt(config.h_ref / config.gravity)) {}

Feet2 FootstepPlanner::heuristic_offsets(const Vec3& v_avg_h, const Vec3& v_ref, const Feet2* residual_xy) const {
  const double vx = v_avg_h[0], vy = v_avg_h[1];
  const double ex = vx - v_ref[0], ey = vy - v_ref[1];
  const double wz = v_ref[2];
  // v × ω_ref with ω_ref = (0, 0, wz): (vy wz, -vx wz).
  const double cx = vy * wz, cy = -vx * wz;
  const double k = config_.k_feedback, lim = config_.max_offset;
  Feet2 offsets;
  for (int i = 0; i < N_LEGS; ++i) {
    const double half = 0.5 * stance_duration_[i];
    double ox = half * vx + k * ex + centrifugal_gain_ * cx;
    double oy = half * vy + k * ey + centrifugal_gain_ * cy;
    if (residual_xy != nullptr) {
      ox += (*residual_xy)(i, 0);
      oy += (*residual_xy)(i, 1);
    }
    offsets(i, 0) = std::min(std::max(ox, -lim), lim);
    offsets(i, 1) = std::min(std::max(oy, -lim), lim);
  }
  return offsets;
}

void FootstepPlanner::target_at(int i, double t, const Feet2& offsets, const Vec3& v_ref, double& x, double& y) const {
  // Base pose at t, then + R(yaw)(shoulder + offset).
  double dx, dy, yaw;
  base_displacement(v_ref, t, dx, dy, yaw);
  const double lx = config_.shoulders_xy(i, 0) + offsets(i, 0);
  const double ly = config_.shoulders_xy(i, 1) + offsets(i, 1);
  const double c = std::cos(yaw), s = std::sin(yaw);
  x = dx + c * lx - s * ly;
  y = dy + s * lx + c * ly;
}

Feet2 FootstepPlanner::targets_at(const Eigen::Vector4d& t, const Feet2& offsets, const Vec3& v_ref) const {
  Feet2 out;
  for (int i = 0; i < N_LEGS; ++i) {
    target_at(i, t[i], offsets, v_ref, out(i, 0), out(i, 1));
  }
  return out;
}

Feet2 FootstepPlanner::touchdown_targets(const Eigen::Vector4d& time_to_touchdown, const Vec3& v_avg_h,
                                         const Vec3& v_ref, const Feet2* residual_xy, const RegionSet* regions) const {
  const Feet2 offsets = heuristic_offsets(v_avg_h, v_ref, residual_xy);
  Feet2 targets = targets_at(time_to_touchdown, offsets, v_ref);
  if (regions != nullptr && !regions->empty()) {
    for (int i = 0; i < N_LEGS; ++i) {
      regions->project(targets(i, 0), targets(i, 1));
    }
  }
  return targets;
}

Feet2 FootstepPlanner::shoulders_at(const Eigen::Vector4d& t, const Vec3& v_ref) const {
  return targets_at(t, Feet2::Zero(), v_ref);
}

void FootstepPlanner::horizon_footholds(const std::vector<Contacts>& contacts, const Feet2& stance_feet_xy,
                                        double node_dt, const Vec3& v_avg_h, const Vec3& v_ref,
                                        const Feet2* residual_xy, double* out, const RegionSet* regions) const {
  const Feet2 offsets = heuristic_offsets(v_avg_h, v_ref, residual_xy);
  const int n = static_cast<int>(contacts.size());
  const bool project = regions != nullptr && !regions->empty();
  // A foot stands where it is until its first touchdown in the horizon, then at the target of
  // its latest touchdown (node k lands at k * node_dt): each target is computed once, at its node.
  Feet2 xy = stance_feet_xy;
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      if (k > 0 && contacts[k][i] && !contacts[k - 1][i]) {
        target_at(i, k * node_dt, offsets, v_ref, xy(i, 0), xy(i, 1));
        if (project) {
          regions->project(xy(i, 0), xy(i, 1));
        }
      }
      double* point = out + 3 * (N_LEGS * k + i);
      point[0] = xy(i, 0);
      point[1] = xy(i, 1);
      point[2] = 0.0;
    }
  }
}

void reference_states(const Vec3& v_ref, int n_nodes, double dt, const Vec3& com_offset, double com_height,
                      double* out) {
  // The base moved by v_ref along its arc, the CoM offset (body xy) turned by the reference yaw.
  for (int k = 0; k < n_nodes; ++k) {
    double dx, dy, yaw;
    base_displacement(v_ref, dt * (k + 1), dx, dy, yaw);
    const double c = std::cos(yaw), s = std::sin(yaw);
    double* x = out + STATE_DIM * k;
    std::fill(x, x + STATE_DIM, 0.0);
    x[0] = dx + c * com_offset[0] - s * com_offset[1];
    x[1] = dy + s * com_offset[0] + c * com_offset[1];
    x[2] = com_height;
    x[5] = yaw;
    x[6] = c * v_ref[0] - s * v_ref[1];
    x[7] = s * v_ref[0] + c * v_ref[1];
    x[11] = v_ref[2];
  }
}

// ------------------------------------------------------------------ swing.py
Quintic quintic_coefficients(double p0, double v0, double a0, double pf, double tau) {
  // p(s) = Σ c_k s^k going from (p0, v0, a0) to (pf, 0, 0) in tau seconds.
  const double d = pf - p0;
  const double tau2 = tau * tau;
  const double tau3 = tau2 * tau;
  const double c3 = (20.0 * d - 12.0 * v0 * tau - 3.0 * a0 * tau2) / (2.0 * tau3);
  const double c4 = (-30.0 * d + 16.0 * v0 * tau + 3.0 * a0 * tau2) / (2.0 * tau3 * tau);
  const double c5 = (12.0 * d - 6.0 * v0 * tau - a0 * tau2) / (2.0 * tau3 * tau2);
  return {p0, v0, 0.5 * a0, c3, c4, c5};
}

void quintic_eval(const Quintic& c, double s, double& p, double& v, double& a) {
  p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
  v = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
  a = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
}

void bump(double t, double duration, double height, double& z, double& dz, double& ddz) {
  // h·t³(T−t)³/(T/2)⁶: apex h at T/2, zero velocity and acceleration at both ends.
  const double k = height / std::pow(0.5 * duration, 6.0);
  const double u = t, w = duration - t;
  z = k * std::pow(u, 3.0) * std::pow(w, 3.0);
  dz = k * (3.0 * std::pow(u, 2.0) * std::pow(w, 3.0) - 3.0 * std::pow(u, 3.0) * std::pow(w, 2.0));
  ddz = k * (6.0 * u * std::pow(w, 3.0) - 18.0 * std::pow(u, 2.0) * std::pow(w, 2.0) + 6.0 * std::pow(u, 3.0) * w);
}

SwingTrajectories::SwingTrajectories(const SwingConfig& config, double ground_z) : config_(config), ground_z_(ground_z) {
  pos.setZero();
  vel.setZero();
  acc.setZero();
}

void SwingTrajectories::reset(const Feet2& feet_xy) {
  pos.leftCols<2>() = feet_xy;
  pos.col(2).setConstant(ground_z_);
  vel.setZero();
  acc.setZero();
  coeffs_.fill(std::nullopt);
  coeff_t0_.fill(0.0);
}

void SwingTrajectories::update(const Contacts& swing, const Eigen::Vector4d& elapsed, const Eigen::Vector4d& duration,
                               const Feet2& targets_xy, double dt) {
  const double margin = config_.horizontal_margin, freeze = config_.freeze_before_touchdown;
  const double apex = config_.apex_height;
  for (int i = 0; i < N_LEGS; ++i) {
    if (!swing[i]) {
      pos(i, 2) = ground_z_;
      vel.row(i).setZero();
      acc.row(i).setZero();
      continue;
    }
    const double t = elapsed[i], period = duration[i];
    const double t_end = period - margin;
    const double prev_t = t - dt;
    if (prev_t >= margin && period - prev_t > freeze && t_end - prev_t > 1e-9) {
      // Re-plan from the desired state of the previous tick (continuity of p, v, a).
      const double tau = t_end - prev_t;
      coeffs_[i] = std::array<Quintic, 2>{quintic_coefficients(pos(i, 0), vel(i, 0), acc(i, 0), targets_xy(i, 0), tau),
                                          quintic_coefficients(pos(i, 1), vel(i, 1), acc(i, 1), targets_xy(i, 1), tau)};
      coeff_t0_[i] = prev_t;
    }
    if (t > margin && coeffs_[i].has_value()) {
      const double s = std::min(t, t_end) - coeff_t0_[i];
      quintic_eval((*coeffs_[i])[0], s, pos(i, 0), vel(i, 0), acc(i, 0));
      quintic_eval((*coeffs_[i])[1], s, pos(i, 1), vel(i, 1), acc(i, 1));
      if (t >= t_end) {
        vel(i, 0) = vel(i, 1) = acc(i, 0) = acc(i, 1) = 0.0;
      }
    } else {
      vel(i, 0) = vel(i, 1) = acc(i, 0) = acc(i, 1) = 0.0;
    }
    double z;
    bump(std::min(std::max(t, 0.0), period), period, apex, z, vel(i, 2), acc(i, 2));
    pos(i, 2) = ground_z_ + z;
  }
}

}  // namespace solo
