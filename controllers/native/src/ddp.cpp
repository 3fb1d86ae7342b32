// See ddp.hpp: BatchedDDP.solve of controllers/mpc/ddp.py, stage by stage.
#include "ddp.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace solo::ddp {
namespace {

// Quadratic model of one stage in the augmented layouts of StageBlocks (controllers/mpc/ddp.py):
// x~ = [dx, 1]: x~_next = gx x~ + gu du, gx = [[Fx, gap], [0, 1]], gu = [[Fu], [0]]; the cost is
// 1/2 du' Luu du + du' (hxu' x~) + 1/2 x~' hxx x~, hxu = [[Lxu], [Lu']], hxx = [[Lxx, Lx], [Lx', 0]].
// gx - I and gu are mostly zeros (Fx = I + the dt and lever-arm blocks of eq. 16): they are kept
// as lists of their nonzero entries, and the products of the sweep skip the zeros.
struct Entry {
  int row, col;
  double value;
};

struct StageBlocks {
  std::vector<Entry> gx_minus_i, gu;
  int nu = 0;
  Mat luu, hxu, hxx;
  Derivatives der;
  Vec gap;
  // Backward-sweep work space and the gain sol = Quu^-1 [Qux, Qu] (nu, nx + 1).
  Mat vgu, quu, rhs_t, vgx, qxx, sol;
  Eigen::LLT<Mat> llt;

  void set(int nx, bool feasible) {
    nu = static_cast<int>(der.fu.cols());
    gx_minus_i.clear();
    gu.clear();
    for (int c = 0; c < nx; ++c) {
      for (int r = 0; r < nx; ++r) {
        const double v = der.fx(r, c) - (r == c ? 1.0 : 0.0);
        if (v != 0.0) {
          gx_minus_i.push_back({r, c, v});
        }
      }
    }
    if (!feasible) {
      for (int r = 0; r < nx; ++r) {
        if (gap(r) != 0.0) {
          gx_minus_i.push_back({r, nx, gap(r)});
        }
      }
    }
    for (int c = 0; c < nu; ++c) {
      for (int r = 0; r < nx; ++r) {
        if (der.fu(r, c) != 0.0) {
          gu.push_back({r, c, der.fu(r, c)});
        }
      }
    }
    hxu.resize(nx + 1, nu);
    hxu.topRows(nx) = der.lxu;
    hxu.row(nx) = der.lu.transpose();
    hxx.setZero(nx + 1, nx + 1);
    hxx.topLeftCorner(nx, nx) = der.lxx;
    hxx.col(nx).head(nx) = der.lx;
    hxx.row(nx).head(nx) = der.lx.transpose();
    luu = der.luu;
  }

  // One stage of the backward sweep from the value model v (nx + 1)^2 into v_next; false if Quu
  // (regularised by reg) is not positive definite. Adds Qu' Quu^-1 Qu to expected.
  bool backward(const Mat& v, double reg, Mat& v_next, double& expected) {
    const Eigen::Index n1 = v.rows();
    vgu.setZero(n1, nu);  // V gu
    for (const Entry& e : gu) {
      vgu.col(e.col) += e.value * v.col(e.row);
    }
    quu = luu;  // gu' V gu + Luu + reg I
    for (const Entry& e : gu) {
      quu.row(e.col) += e.value * vgu.row(e.row);
    }
    quu.diagonal().array() += reg;
    rhs_t = vgu + hxu;  // [Qxu; Qu'] = gx' V gu + hxu
    for (const Entry& e : gx_minus_i) {
      rhs_t.row(e.col) += e.value * vgu.row(e.row);
    }
    llt.compute(quu);
    if (llt.info() != Eigen::Success || !llt.matrixLLT().diagonal().allFinite()) {
      return false;
    }
    sol = rhs_t.transpose();
    llt.solveInPlace(sol);
    expected += rhs_t.row(n1 - 1).dot(sol.col(n1 - 1));
    vgx = v;  // V gx
    for (const Entry& e : gx_minus_i) {
      vgx.col(e.col) += e.value * v.col(e.row);
    }
    v_next = vgx + hxx;  // gx' V gx + hxx - [Qxu; Qu'] sol
    for (const Entry& e : gx_minus_i) {
      v_next.row(e.col) += e.value * vgx.row(e.row);
    }
    v_next.noalias() -= rhs_t * sol;
    return true;
  }
};

}  // namespace

double total_cost(const CentroidalOCP& ocp, const std::vector<Stage>& stages, const std::vector<Vec>& xs,
                  const std::vector<Vec>& u_run, const std::vector<Vec>& u_step) {
  double run = 0.0;
  for (std::size_t s = 0; s < stages.size(); ++s) {
    if (stages[s].kind == StageKind::run) {
      run += running_cost(ocp.running, stages[s].index, xs[s], u_run[stages[s].index]);
    }
  }
  double cost = run + state_cost(ocp.terminal, 0, xs.back());
  for (std::size_t s = 0; s < stages.size(); ++s) {
    if (stages[s].kind == StageKind::step) {
      cost += step_cost(ocp.steps[stages[s].index], xs[s], u_step[stages[s].index]);
    }
  }
  return cost;
}

DDPResult BatchedDDP::solve(const CentroidalOCP& ocp, std::vector<Vec> u_run, std::vector<Vec> u_step,
                            const std::vector<Vec>* xs_init) const {
  const DDPConfig& cfg = config_;
  const std::vector<Stage> stages = ocp.stages();
  const int n_stages = static_cast<int>(stages.size());
  const int nx = ocp.nx();

  // Forward pass: u = u_bar - sol [x - x_bar, alpha] (no gains: the controls as they are).
  const auto rollout = [&](const std::vector<Vec>* xs_bar, const std::vector<StageBlocks>* blocks, double alpha,
                           const std::vector<Vec>& u_bar_run, const std::vector<Vec>& u_bar_step,
                           std::vector<Vec>& xs_new, std::vector<Vec>& us_new, std::vector<Vec>& steps_new) {
    xs_new.resize(n_stages + 1);
    us_new.resize(u_bar_run.size());
    steps_new.resize(u_bar_step.size());
    xs_new[0] = ocp.x0;
    Vec x_aug(nx + 1);
    x_aug(nx) = alpha;
    Vec u;
    for (int s = 0; s < n_stages; ++s) {
      const auto [kind, i] = stages[s];
      const Vec& x = xs_new[s];
      u = kind == StageKind::run ? u_bar_run[i] : u_bar_step[i];
      if (blocks != nullptr) {
        x_aug.head(nx) = x - (*xs_bar)[s];
        u.noalias() -= (*blocks)[s].sol * x_aug;
      }
      if (kind == StageKind::run) {
        us_new[i] = u;
        running_dynamics(ocp.running, i, x, u, xs_new[s + 1]);
      } else {
        steps_new[i] = u;
        step_dynamics(ocp.steps[i], x, u, xs_new[s + 1]);
      }
    }
  };

  std::vector<Vec> xs;
  bool feasible;
  if (xs_init == nullptr) {
    std::vector<Vec> u0 = u_run, s0 = u_step;
    rollout(nullptr, nullptr, 1.0, u0, s0, xs, u_run, u_step);
    feasible = true;
  } else {
    xs = *xs_init;
    xs[0] = ocp.x0;
    feasible = false;
  }
  double cost = total_cost(ocp, stages, xs, u_run, u_step);
  DDPResult result;
  const auto finish = [&](bool converged, const std::string& status, int iterations) {
    result.xs = std::move(xs);
    result.u_run = std::move(u_run);
    result.u_step = std::move(u_step);
    result.cost = cost;
    result.converged = converged;
    result.status = status;
    result.iterations = iterations;
    return std::move(result);
  };
  if (!std::isfinite(cost)) {
    return finish(false, "non-finite initial guess", 0);
  }

  std::vector<StageBlocks> blocks(n_stages);
  Mat v_term, v, v_next;
  Vec lx_t;
  Mat lxx_t;
  Vec x_next;
  std::vector<Vec> xs_try, u_try, step_try;
  double reg = cfg.reg_min;
  int iterations = 0;
  std::string status = "iteration limit";
  bool converged = false;
  while (iterations < cfg.max_iter) {
    ++iterations;
    for (int s = 0; s < n_stages; ++s) {
      const auto [kind, i] = stages[s];
      StageBlocks& b = blocks[s];
      if (kind == StageKind::run) {
        running_derivatives(ocp.running, i, xs[s], u_run[i], b.der);
      } else {
        step_derivatives(ocp.steps[i], xs[s], u_step[i], b.der);
      }
      if (!feasible) {
        if (kind == StageKind::run) {
          running_dynamics(ocp.running, i, xs[s], u_run[i], x_next);
        } else {
          step_dynamics(ocp.steps[i], xs[s], u_step[i], x_next);
        }
        b.gap = x_next - xs[s + 1];
      }
      b.set(nx, feasible);
    }
    state_cost_derivatives(ocp.terminal, 0, xs.back(), lx_t, lxx_t);
    v_term.setZero(nx + 1, nx + 1);
    v_term.topLeftCorner(nx, nx) = lxx_t;
    v_term.col(nx).head(nx) = lx_t;
    v_term.row(nx).head(nx) = lx_t.transpose();

    // Backward sweep; on a Quu that is not positive definite raise the regularisation and retry.
    double expected = 0.0;
    for (;;) {
      bool ok = true;
      expected = 0.0;
      v = v_term;
      for (int s = n_stages - 1; s >= 0; --s) {
        if (!blocks[s].backward(v, reg, v_next, expected)) {
          ok = false;
          break;
        }
        v.swap(v_next);
      }
      if (ok && std::isfinite(expected)) {
        break;
      }
      reg *= cfg.reg_factor;
      if (reg > cfg.reg_max) {
        return finish(false, "regularisation limit", iterations);
      }
    }

    bool accepted = false;
    double alpha = 1.0;
    double cost_try = 0.0;
    for (int ls = 0; ls < cfg.line_search_steps; ++ls) {
      rollout(&xs, &blocks, alpha, u_run, u_step, xs_try, u_try, step_try);
      cost_try = total_cost(ocp, stages, xs_try, u_try, step_try);
      const double predicted = expected * (alpha - 0.5 * alpha * alpha);
      // From an infeasible guess the first finite rollout is taken (crocoddyl's rule).
      if (std::isfinite(cost_try) &&
          (!feasible || cost - cost_try >= cfg.accept_ratio * predicted || expected < cfg.stop_tol)) {
        accepted = true;
        break;
      }
      alpha *= 0.5;
    }
    if (!accepted) {
      reg *= cfg.reg_factor;
      if (reg > cfg.reg_max) {
        status = "line search failed";
        break;
      }
      continue;
    }
    const bool was_feasible = feasible;
    if (cost_try <= cost || !feasible) {
      xs.swap(xs_try);
      u_run.swap(u_try);
      u_step.swap(step_try);
      cost = cost_try;
      feasible = true;
    }
    if (alpha == 1.0) {
      reg = std::max(cfg.reg_min, reg / cfg.reg_factor);
    }
    if (was_feasible && expected < cfg.stop_tol) {
      converged = true;
      status = "converged";
      break;
    }
  }
  return finish(converged, status, iterations);
}

}  // namespace solo::ddp
