// The Rerun recorder's rows (solo_gym/recorder.py): what a logged env step reads of the stack,
// written straight into a row of the recorder's preallocated float64 buffer, one call per read
// and no Python object per field. The column order is the recorder's PLAN_COLUMNS and
// HEURISTIC_COLUMNS (frames as in controllers.stack.StackSnapshot); tests/test_recorder.py holds
// these rows to the ones the recorder writes from the stack's plan() in Python.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <string>

#include "stack.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
namespace {

using Rows = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

double* row_of(Rows& rows, size_t i, size_t width) {
  if (i >= rows.shape(0) || rows.shape(1) < width) {
    throw nb::value_error(("recorder row " + std::to_string(i) + " of width " + std::to_string(width) +
                           " expected, the buffer is " + std::to_string(rows.shape(0)) + " x " +
                           std::to_string(rows.shape(1)))
                              .c_str());
  }
  return rows.data() + i * rows.shape(1);
}

template <typename M>
double* put(double* out, const M& m) {
  for (Eigen::Index r = 0; r < m.rows(); ++r) {
    for (Eigen::Index c = 0; c < m.cols(); ++c) {
      *out++ = m(r, c);
    }
  }
  return out;
}

double* put(double* out, const Contacts& flags) {
  for (bool f : flags) {
    *out++ = f ? 1.0 : 0.0;
  }
  return out;
}

}  // namespace

void bind_recorder_row(nb::module_& m) {
  m.def(
      "recorder_plan_row",
      [](const ControlStack& s, Rows rows, size_t i, int horizon) {
        // PLAN_COLUMNS: tick, odom (x, y, yaw), contacts (4), heuristic_o (4, 2), optimised_o (4, 2),
        // optimised_valid (4), feet_o (4, 3), forces_mpc (12), forces_wbc (12; the MPC's before a
        // first tick), solve_tick (-1: none), solve_odom (x, y, yaw), mpc_iterations,
        // mpc_solve_time, mpc_failures, predicted (N, 3), solution_footholds (N, 4, 3).
        const size_t width = 71 + 15 * static_cast<size_t>(horizon);
        double* out = row_of(rows, i, width);
        *out++ = s.tick_index;
        *out++ = s.odom_xy.x();
        *out++ = s.odom_xy.y();
        *out++ = s.odom_yaw;
        out = put(out, s.gait.contacts_now());
        out = put(out, s.heuristic_targets_o);
        out = put(out, s.opt_targets_o);
        out = put(out, s.opt_valid);
        out = put(out, s.swing.pos);
        out = put(out, s.last_forces);
        out = put(out, s.tick_index > 0 ? Vec12(s.wbc.output().f_qp) : s.last_forces);
        const Pending* p = s.applied();
        const bool has = p != nullptr && p->solve_tick >= 0;
        *out++ = has ? p->solve_tick : -1;
        *out++ = has ? p->odom_xy.x() : 0.0;
        *out++ = has ? p->odom_xy.y() : 0.0;
        *out++ = has ? p->yaw_ref : 0.0;
        *out++ = s.last_mpc_iterations;
        *out++ = s.last_mpc_solve_time;
        *out++ = s.mpc_failures;
        if (has) {
          const size_t n = p->contacts.size();
          if (static_cast<int>(n) != horizon || p->states.size() < 12 * n || p->footholds.size() != 12 * n) {
            throw nb::value_error(("recorder_plan_row: a solution of " + std::to_string(horizon) +
                                   " nodes with footholds expected, got " + std::to_string(n))
                                      .c_str());
          }
          for (size_t k = 0; k < n; ++k) {
            for (int j = 0; j < 3; ++j) {
              *out++ = p->states[12 * k + j];  // the CoM of x_{k+1}
            }
          }
          std::copy(p->footholds.begin(), p->footholds.end(), out);
        }
        return s.last_mpc_status;
      },
      "stack"_a, "rows"_a, "i"_a, "horizon"_a);
  m.def(
      "recorder_heuristic_row",
      [](const ControlStack& s, const Vec3& command, Rows rows, size_t i) {
        // HEURISTIC_COLUMNS: heuristic_base (4, 2) in h, time_to_touchdown (4), turn_rate (the clipped wz).
        const FootstepFeatures f = s.footstep_features(command);
        double* out = row_of(rows, i, 13);
        out = put(out, f.heuristic_h);
        out = put(out, f.time_to_touchdown);
        *out = f.command.z();
      },
      "stack"_a, "command"_a, "rows"_a, "i"_a);
}

}  // namespace solo
