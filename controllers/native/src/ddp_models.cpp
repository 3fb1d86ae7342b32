// See ddp_models.hpp: controllers/mpc/action_models.py node by node, same formulas, same order.
#include "ddp_models.hpp"

#include <cmath>

namespace solo::ddp {
namespace {

// skew(a) b = a x b (controllers.geometry.skew).
Mat3 skew(const Vec3& v) {
  Mat3 s;
  s << 0.0, -v(2), v(1), v(2), 0.0, -v(0), -v(1), v(0), 0.0;
  return s;
}

// Contact point i of node k: the problem's, or with feet the state's xy (eq. 14).
Vec3 contact_point(const RunningNodes& nodes, int k, const Vec& x, int i) {
  Vec3 p = nodes.footholds[k].row(i).transpose();
  if (nodes.feet) {
    p(0) = x(X_FEET + 2 * i);
    p(1) = x(X_FEET + 2 * i + 1);
  }
  return p;
}

// r_i - p, p the predicted CoM x[0:3] or the fixed lever origin.
Vec3 lever_arm(const RunningNodes& nodes, int k, const Vec& x, int i) {
  const Vec3 origin = nodes.lever_origin ? (*nodes.lever_origin)[k] : Vec3(x.segment<3>(X_POS));
  return contact_point(nodes, k, x, i) - origin;
}

// Per foot of eq. 21-22 (_feet_terms): e = sh - r, q = R(yaw) o, t = dq/dyaw, g = |e|^2 - reach_limit^2.
struct FootTerms {
  Eigen::Vector2d e, q, t;
  double g;
  bool active;
};

FootTerms foot_terms(const FeetCosts& feet, double contact, const Vec& x, int i) {
  const double yaw = x(YAW);
  const double c = std::cos(yaw);
  const double s = std::sin(yaw);
  const double ox = feet.shoulders_com_xy(i, 0);
  const double oy = feet.shoulders_com_xy(i, 1);
  FootTerms f;
  f.q << c * ox - s * oy, s * ox + c * oy;
  f.t << c * -oy - s * ox, s * -oy + c * ox;  // R(yaw) (-o_y, o_x)
  f.e(0) = x(0) + f.q(0) - x(X_FEET + 2 * i);
  f.e(1) = x(1) + f.q(1) - x(X_FEET + 2 * i + 1);
  f.g = (f.e(0) * f.e(0) + f.e(1) * f.e(1)) - feet.reach_limit * feet.reach_limit;
  f.active = f.g > 0.0 && contact > 0.0;
  return f;
}

}  // namespace

void Derivatives::resize(int nx, int nu) {
  fx.setZero(nx, nx);
  fu.setZero(nx, nu);
  lx.setZero(nx);
  lu.setZero(nu);
  lxx.setZero(nx, nx);
  luu.setZero(nu, nu);
  lxu.setZero(nx, nu);
}

std::vector<Stage> CentroidalOCP::stages() const {
  std::vector<Stage> out;
  std::size_t j = 0;
  for (int k = 0; k < running.n(); ++k) {
    while (j < steps.size() && step_before[j] == k) {
      out.push_back({StageKind::step, static_cast<int>(j)});
      ++j;
    }
    out.push_back({StageKind::run, k});
  }
  return out;
}

void running_dynamics(const RunningNodes& nodes, int k, const Vec& x, const Vec& u, Vec& x_next) {
  const double dt = nodes.dt;
  const double dt_m = dt / nodes.mass;
  double fx_sum = 0.0, fy_sum = 0.0, fz_sum = 0.0, tx = 0.0, ty = 0.0, tz = 0.0;
  for (int i = 0; i < N_LEGS; ++i) {
    if (!(nodes.contacts[k](i) > 0.0)) {
      continue;
    }
    const Vec3 l = lever_arm(nodes, k, x, i);
    const double fx = u(3 * i), fy = u(3 * i + 1), fz = u(3 * i + 2);
    fx_sum += fx;
    fy_sum += fy;
    fz_sum += fz;
    tx += l(1) * fz - l(2) * fy;
    ty += l(2) * fx - l(0) * fz;
    tz += l(0) * fy - l(1) * fx;
  }
  const Mat3 a = dt * nodes.inertia_inv[k];  // dt I^-1, as rollout.py's node tuple
  x_next = x;
  const double vx = x(6) + dt_m * fx_sum;
  const double vy = x(7) + dt_m * fy_sum;
  const double vz = x(8) + dt_m * fz_sum - dt * nodes.gravity;
  const double wx = x(9) + a(0, 0) * tx + a(0, 1) * ty + a(0, 2) * tz;
  const double wy = x(10) + a(1, 0) * tx + a(1, 1) * ty + a(1, 2) * tz;
  const double wz = x(11) + a(2, 0) * tx + a(2, 1) * ty + a(2, 2) * tz;
  x_next(0) = x(0) + dt * vx;
  x_next(1) = x(1) + dt * vy;
  x_next(2) = x(2) + dt * vz;
  x_next(3) = x(3) + dt * wx;
  x_next(4) = x(4) + dt * wy;
  x_next(5) = x(5) + dt * wz;
  x_next(6) = vx;
  x_next(7) = vy;
  x_next(8) = vz;
  x_next(9) = wx;
  x_next(10) = wy;
  x_next(11) = wz;
}

double state_cost(const RunningNodes& nodes, int k, const Vec& x) {
  double cost = 0.0;
  for (int j = 0; j < STATE_DIM; ++j) {
    const double err = x(j) - nodes.x_ref[k](j);
    cost += nodes.state_weights[k](j) * err * err;
  }
  if (!nodes.feet) {
    return cost;
  }
  const FeetCosts& feet = *nodes.feet;
  double barrier = 0.0, shoulder = 0.0;
  for (int i = 0; i < N_LEGS; ++i) {
    const double contact = nodes.contacts[k](i);
    const FootTerms f = foot_terms(feet, contact, x, i);
    const double g_act = f.active ? f.g : 0.0;
    barrier += g_act * g_act;
    shoulder += contact * (f.g + feet.reach_limit * feet.reach_limit);
  }
  cost += feet.kinematic_weight * barrier;
  cost += feet.shoulder_weight * shoulder;
  if (nodes.region_edges > 0) {
    // _region_terms: w Σ ((n·r - c')⁺)² per foot (controllers.footholds.region_penalty, margin 0).
    const int K = nodes.region_edges;
    double region = 0.0;
    for (int i = 0; i < N_LEGS; ++i) {
      const double rx = x(X_FEET + 2 * i), ry = x(X_FEET + 2 * i + 1);
      double sum = 0.0;
      for (int e = 0; e < K; ++e) {
        const int j = (k * N_LEGS + i) * K + e;
        const double v = std::max((nodes.region_normals[2 * j] * rx + nodes.region_normals[2 * j + 1] * ry) -
                                      nodes.region_offsets[j] + 0.0,
                                  0.0);
        sum += v * v;
      }
      region += nodes.region_weight * sum;
    }
    cost += region;
  }
  return cost;
}

double control_cost(const RunningNodes& nodes, int k, const Vec& u) {
  double reg = 0.0;
  for (int j = 0; j < FORCE_DIM; ++j) {
    const double d = u(j) - nodes.force_ref[k](j);
    reg += d * d;
  }
  double barrier = 0.0;
  for (int i = 0; i < N_LEGS; ++i) {
    const double contact = nodes.contacts[k](i);
    for (int r = 0; r < 6; ++r) {
      const double resid = nodes.friction_m.row(r).dot(u.segment<3>(3 * i)) + nodes.friction_c(r);
      const double viol = std::max(resid, 0.0) * contact;
      barrier += viol * viol;
    }
  }
  return nodes.force_weight * reg + nodes.friction_weight * barrier;
}

double running_cost(const RunningNodes& nodes, int k, const Vec& x, const Vec& u) {
  return state_cost(nodes, k, x) + control_cost(nodes, k, u);
}

void state_cost_derivatives(const RunningNodes& nodes, int k, const Vec& x, Vec& lx, Mat& lxx, bool gauss_newton) {
  const int nx = static_cast<int>(x.size());
  lx.setZero(nx);
  lxx.setZero(nx, nx);
  for (int j = 0; j < STATE_DIM; ++j) {
    const double w2 = 2.0 * nodes.state_weights[k](j);
    lx(j) = w2 * (x(j) - nodes.x_ref[k](j));
    lxx(j, j) = w2;
  }
  if (!nodes.feet) {
    return;
  }
  const FeetCosts& feet = *nodes.feet;
  for (int i = 0; i < N_LEGS; ++i) {
    const double contact = nodes.contacts[k](i);
    const FootTerms f = foot_terms(feet, contact, x, i);
    // Local entries (p_x, p_y, yaw, r_x, r_y): J = de/d(local) = [I, t, -I], grad |e|^2 = 2 g_hat.
    Eigen::Matrix<double, 5, 1> g_hat;
    g_hat << f.e(0), f.e(1), f.e(0) * f.t(0) + f.e(1) * f.t(1), -f.e(0), -f.e(1);
    Eigen::Matrix<double, 2, 5> jac;
    jac << 1.0, 0.0, f.t(0), -1.0, 0.0, 0.0, 1.0, f.t(1), 0.0, -1.0;
    const double act = f.active ? 1.0 : 0.0;
    const double a = 2.0 * feet.kinematic_weight * f.g * act + feet.shoulder_weight * contact;
    const double b = 8.0 * feet.kinematic_weight * act;
    const Eigen::Matrix<double, 5, 1> grad = 2.0 * a * g_hat;
    Eigen::Matrix<double, 5, 5> hess = b * (g_hat * g_hat.transpose());
    hess += 2.0 * a * (jac.transpose() * jac);
    if (!gauss_newton) {
      hess(2, 2) -= 2.0 * a * (f.e(0) * f.q(0) + f.e(1) * f.q(1));
    }
    const int local[5] = {0, 1, YAW, X_FEET + 2 * i, X_FEET + 2 * i + 1};
    for (int r = 0; r < 5; ++r) {
      lx(local[r]) += grad(r);
      for (int c = 0; c < 5; ++c) {
        lxx(local[r], local[c]) += hess(r, c);
      }
    }
  }
  if (nodes.region_edges > 0) {
    // Region penalty: gradient 2 w Σ v⁺ n, Gauss-Newton (exact) Hessian 2 w Σ_{v > 0} n nᵀ.
    const int K = nodes.region_edges;
    const double w2 = 2.0 * nodes.region_weight;
    for (int i = 0; i < N_LEGS; ++i) {
      const int ix = X_FEET + 2 * i, iy = ix + 1;
      const double rx = x(ix), ry = x(iy);
      double gx = 0.0, gy = 0.0, hxx = 0.0, hxy = 0.0, hyy = 0.0;
      for (int e = 0; e < K; ++e) {
        const int j = (k * N_LEGS + i) * K + e;
        const double nx = nodes.region_normals[2 * j], ny = nodes.region_normals[2 * j + 1];
        const double v = std::max((nx * rx + ny * ry) - nodes.region_offsets[j] + 0.0, 0.0);
        gx += v * nx;
        gy += v * ny;
        if (v > 0.0) {
          hxx += nx * nx;
          hxy += nx * ny;
          hyy += ny * ny;
        }
      }
      lx(ix) += w2 * gx;
      lx(iy) += w2 * gy;
      lxx(ix, ix) += w2 * hxx;
      lxx(ix, iy) += w2 * hxy;
      lxx(iy, ix) += w2 * hxy;
      lxx(iy, iy) += w2 * hyy;
    }
  }
}

void control_cost_derivatives(const RunningNodes& nodes, int k, const Vec& u, Vec& lu, Mat& luu) {
  lu.resize(FORCE_DIM);
  luu.setZero(FORCE_DIM, FORCE_DIM);
  const double w2 = 2.0 * nodes.friction_weight;
  const FrictionM& fm = nodes.friction_m;
  for (int j = 0; j < FORCE_DIM; ++j) {
    lu(j) = 2.0 * nodes.force_weight * (u(j) - nodes.force_ref[k](j));
  }
  for (int i = 0; i < N_LEGS; ++i) {
    const double contact = nodes.contacts[k](i);
    Vec6 wa;  // w2 * active per row
    Vec6 wr;  // w2 * resid * active per row
    for (int r = 0; r < 6; ++r) {
      const double resid = fm.row(r).dot(u.segment<3>(3 * i)) + nodes.friction_c(r);
      const double active = (resid > 0.0 ? 1.0 : 0.0) * contact;
      wa(r) = w2 * active;
      wr(r) = w2 * (resid * active);
    }
    lu.segment<3>(3 * i) += fm.transpose() * wr;
    luu.block<3, 3>(3 * i, 3 * i) = fm.transpose() * wa.asDiagonal() * fm;
  }
  luu.diagonal().array() += 2.0 * nodes.force_weight;
}

void running_derivatives(const RunningNodes& nodes, int k, const Vec& x, const Vec& u, Derivatives& d,
                         bool gauss_newton) {
  const int nx = static_cast<int>(x.size());
  const double dt = nodes.dt;
  const Mat3& iinv = nodes.inertia_inv[k];
  d.fx.setIdentity(nx, nx);
  for (int j = 0; j < 3; ++j) {
    d.fx(X_POS + j, X_LINVEL + j) = dt;
    d.fx(X_RPY + j, X_ANGVEL + j) = dt;
  }
  Vec3 f_sum = Vec3::Zero();
  Vec3 f[N_LEGS];
  for (int i = 0; i < N_LEGS; ++i) {
    f[i] = u.segment<3>(3 * i) * nodes.contacts[k](i);
    f_sum += f[i];
  }
  // torque = sum (r_i - p) x f_i: d/dp = [F]x, d/dr_i = -[f_i]x.
  if (!nodes.lever_origin) {
    const Mat3 d_ang_dp = iinv * skew(f_sum);
    d.fx.block<3, 3>(X_ANGVEL, X_POS) = dt * d_ang_dp;
    d.fx.block<3, 3>(X_RPY, X_POS) = dt * dt * d_ang_dp;
  }
  if (nodes.feet) {
    for (int i = 0; i < N_LEGS; ++i) {
      const Eigen::Matrix<double, 3, 2> d_ang_dr = -(iinv * skew(f[i])).leftCols<2>();
      d.fx.block<3, 2>(X_ANGVEL, X_FEET + 2 * i) = dt * d_ang_dr;
      d.fx.block<3, 2>(X_RPY, X_FEET + 2 * i) = dt * dt * d_ang_dr;
    }
  }
  d.fu.setZero(nx, FORCE_DIM);
  for (int i = 0; i < N_LEGS; ++i) {
    const double stance = nodes.contacts[k](i);
    const double lin = (dt / nodes.mass) * stance;
    for (int j = 0; j < 3; ++j) {
      d.fu(X_LINVEL + j, 3 * i + j) = lin;
      d.fu(X_POS + j, 3 * i + j) = dt * lin;
    }
    const Mat3 ang = (iinv * skew(lever_arm(nodes, k, x, i))) * (dt * stance);
    d.fu.block<3, 3>(X_ANGVEL, 3 * i) = ang;
    d.fu.block<3, 3>(X_RPY, 3 * i) = dt * ang;
  }
  state_cost_derivatives(nodes, k, x, d.lx, d.lxx, gauss_newton);
  control_cost_derivatives(nodes, k, u, d.lu, d.luu);
  d.lxu.setZero(nx, FORCE_DIM);
}

void step_dynamics(const StepNode& node, const Vec& x, const Vec& du, Vec& x_next) {
  x_next = x;
  for (int j = 0; j < node.nu(); ++j) {
    x_next(node.state_index(j)) += du(j);
  }
}

double step_cost(const StepNode& node, const Vec& x, const Vec& du) {
  double reg = 0.0, moved2 = 0.0;
  for (int j = 0; j < node.nu(); ++j) {
    const double moved = x(node.state_index(j)) + du(j) - node.targets(j / 2, j % 2);
    reg += du(j) * du(j);
    moved2 += moved * moved;
  }
  return node.step_weight * reg + node.heuristic_weight * moved2;
}

void step_derivatives(const StepNode& node, const Vec& x, const Vec& du, Derivatives& d) {
  const int nx = static_cast<int>(x.size());
  const int nu = node.nu();
  d.resize(nx, nu);
  d.fx.setIdentity();
  const double wh2 = 2.0 * node.heuristic_weight;
  for (int j = 0; j < nu; ++j) {
    const int s = node.state_index(j);
    const double moved = x(s) + du(j) - node.targets(j / 2, j % 2);
    d.fu(s, j) = 1.0;
    d.lx(s) = wh2 * moved;
    d.lu(j) = 2.0 * node.step_weight * du(j) + wh2 * moved;
    d.lxx(s, s) = wh2;
    d.luu(j, j) = 2.0 * (node.step_weight + node.heuristic_weight);
    d.lxu(s, j) = wh2;
  }
}

}  // namespace solo::ddp
