// The per-solve part of the linear centroidal MPC (controllers/mpc/linear.py, paper §IV eq. 12,
// 16, 18-20): the numbers of one solve written into the fixed-pattern OSQP workspace, the shifted
// warm start, the solve and its read-out, as LinearMPC.solve does them.
//
// The QP's layout (sparsity pattern, the CSC positions of the B entries, the constant rows, the
// cost and the OSQP settings) is the Python LinearMPC's, handed over once at construction, so
// both backends solve the same problem with the same solver binary (osqp_api.hpp).
#pragma once

#include <string>
#include <vector>

#include "common.hpp"
#include "osqp_api.hpp"

namespace solo {

// The QP of one LinearMPC, as set up by the Python class (its ``_setup_args`` and index arrays).
struct LinearMPCLayout {
  int horizon = 0;
  double dt = 0.0, mass = 0.0, gravity = 0.0, force_weight = 0.0;
  Mat3 inertia_body_inv;
  Vec12 state_weights, d;          // cost weights of x; dynamics offset of every node (gravity)
  double fz_lower[2] = {0, 0}, fz_upper[2] = {0, 0};  // normal-force bounds: [swing, stance]
  int row_fz = 0, row_pyr = 0, n_rows = 0, n_states = 0, n_vars = 0;
  // Setup data: P (upper-triangular CSC), q, A (CSC), l, u of the initial workspace.
  std::vector<OSQPInt> p_indptr, p_indices, a_indptr, a_indices;
  std::vector<double> p_data, q, a_data, l, u;
  std::vector<OSQPInt> b_data_index;  // (N, 4, 12): where each B entry lives in A's data
  OSQPSettings settings{};
  bool set_rho = false;  // the settings name rho: OSQP's rho is updated after setup, as in Python
  double rho = 0.0;
};

// What LinearMPC.solve returns (MPCSolution without the footholds, which are the problem's).
struct LinearMPCResult {
  std::vector<double> forces, states;  // (N, 12) each, row-major; NaN after a failure without an iterate
  bool success = false;
  std::string status;
  int iterations = 0;
};

class LinearMPC {
 public:
  explicit LinearMPC(LinearMPCLayout layout);
  ~LinearMPC();
  LinearMPC(const LinearMPC&) = delete;
  LinearMPC& operator=(const LinearMPC&) = delete;

  // Drop the warm start and set the workspace up anew (LinearMPC.reset).
  void reset();
  // One solve: x0 (12), x_ref (N, 12), contacts (N, 4), footholds (N, 4, 3), row-major. The
  // inputs are finite (the caller checks). Never throws on a solver failure.
  LinearMPCResult solve(const double* x0, const double* x_ref, const bool* contacts, const double* footholds);
  int horizon() const { return layout_.horizon; }

 private:
  void setup_solver();
  void cleanup_solver();
  void write_b(const double* x0, const double* x_ref, const bool* contacts, const double* footholds);
  void shifted_warm_start();
  LinearMPCResult failed(const std::string& status, int iterations) const;

  LinearMPCLayout layout_;
  const OsqpApi& osqp_;
  OSQPSolver* solver_ = nullptr;
  std::vector<double> ax_, q_, l_, u_;        // the data of the next update
  std::vector<double> warm_x_, warm_y_;       // last iterate (empty: none)
  std::vector<double> start_x_, start_y_;     // the shifted warm start of this solve
};

}  // namespace solo
