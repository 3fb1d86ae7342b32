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
  Derivatives der;
  Vec gap;
  Mat sol;  // the gain Quu^-1 [Qux, Qu] (nu, nx + 1) of the last sweep

  void set(int nx, bool feasible) {
    nu = static_cast<int>(der.fu.cols());
    gx_minus_i.clear();
    gu.clear();
    gx_minus_i.reserve(static_cast<std::size_t>(nx) * (nx + 1));
    gu.reserve(static_cast<std::size_t>(nx) * nu);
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
  }
};

// The backward sweep (_backward of controllers/mpc/ddp.py) on matrices of N1 = nx + 1 rows, fixed
// at compile time for the two variants (13, 21) so that Eigen keeps them on the stack.
template <int N1>
class Sweep {
 public:
  using MatV = Eigen::Matrix<double, N1, N1>;
  using MatXU = Eigen::Matrix<double, N1, Eigen::Dynamic, 0, N1, FORCE_DIM>;
  using MatUX = Eigen::Matrix<double, Eigen::Dynamic, N1, 0, FORCE_DIM, N1>;
  using MatUU = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, FORCE_DIM, FORCE_DIM>;

  // Return false if a Quu (regularised by reg) is not positive definite or the predicted
  // decrease is not finite; else set each stage's gain and expected = sum Qu' Quu^-1 Qu.
  bool run(std::vector<StageBlocks>& blocks, const Mat& v_term, double reg, double& expected) {
    const int n1 = static_cast<int>(v_term.rows());
    const int nx = n1 - 1;
    v_ = v_term;
    expected = 0.0;
    for (int s = static_cast<int>(blocks.size()) - 1; s >= 0; --s) {
      StageBlocks& b = blocks[s];
      const Derivatives& d = b.der;
      vgu_.setZero(n1, b.nu);  // V gu
      for (const Entry& e : b.gu) {
        vgu_.col(e.col) += e.value * v_.col(e.row);
      }
      quu_ = d.luu;  // gu' V gu + Luu + reg I
      for (const Entry& e : b.gu) {
        quu_.row(e.col) += e.value * vgu_.row(e.row);
      }
      quu_.diagonal().array() += reg;
      rhs_t_ = vgu_;  // [Qxu; Qu'] = gx' V gu + hxu, hxu = [[Lxu], [Lu']]
      rhs_t_.topRows(nx) += d.lxu;
      rhs_t_.row(nx) += d.lu.transpose();
      for (const Entry& e : b.gx_minus_i) {
        rhs_t_.row(e.col) += e.value * vgu_.row(e.row);
      }
      llt_.compute(quu_);
      if (llt_.info() != Eigen::Success || !llt_.matrixLLT().diagonal().allFinite()) {
        return false;
      }
      sol_ = rhs_t_.transpose();
      llt_.solveInPlace(sol_);
      expected += rhs_t_.row(nx).dot(sol_.col(nx));
      b.sol = sol_;
      vgx_ = v_;  // V gx
      for (const Entry& e : b.gx_minus_i) {
        vgx_.col(e.col) += e.value * v_.col(e.row);
      }
      v_ = vgx_;  // gx' V gx + hxx - [Qxu; Qu'] sol, hxx = [[Lxx, Lx], [Lx', 0]]
      for (const Entry& e : b.gx_minus_i) {
        v_.row(e.col) += e.value * vgx_.row(e.row);
      }
      v_.topLeftCorner(nx, nx) += d.lxx;
      v_.col(nx).head(nx) += d.lx;
      v_.row(nx).head(nx) += d.lx.transpose();
      v_.noalias() -= rhs_t_.lazyProduct(sol_);  // small: no packing for a blocked product
    }
    return std::isfinite(expected);
  }

 private:
  MatV v_, vgx_;
  MatXU vgu_, rhs_t_;
  MatUU quu_;
  MatUX sol_;
  Eigen::LLT<MatUU> llt_;
};

bool backward(std::vector<StageBlocks>& blocks, const Mat& v_term, double reg, double& expected) {
  switch (v_term.rows()) {
    case STATE_DIM + 1:
      return Sweep<STATE_DIM + 1>().run(blocks, v_term, reg, expected);
    case AUG_STATE_DIM + 1:
      return Sweep<AUG_STATE_DIM + 1>().run(blocks, v_term, reg, expected);
    default:
      return Sweep<Eigen::Dynamic>().run(blocks, v_term, reg, expected);
  }
}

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
  Mat v_term;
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
    while (!backward(blocks, v_term, reg, expected)) {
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
