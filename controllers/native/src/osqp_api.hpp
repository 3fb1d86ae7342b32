// OSQP's C API, taken from the very library the Python `osqp` package loaded (its extension module
// exports the C functions): the native WBC then runs the same solver binary, with the same data
// and settings, as the Python WBC, so both take the same iterations to the same iterate.
#pragma once

#include <csignal>
#include <string>

// Declarations only (headers of the osqp wheel, osqp/codegen/codegen_src/inc/public).
#include "osqp_api_constants.h"
#include "osqp_api_functions.h"
#include "osqp_api_types.h"

namespace solo {

struct OsqpApi {
  decltype(&osqp_set_default_settings) set_default_settings = nullptr;
  decltype(&osqp_setup) setup = nullptr;
  decltype(&osqp_solve) solve = nullptr;
  decltype(&osqp_cleanup) cleanup = nullptr;
  decltype(&osqp_update_data_vec) update_data_vec = nullptr;
  decltype(&osqp_update_data_mat) update_data_mat = nullptr;
  decltype(&osqp_update_rho) update_rho = nullptr;
  decltype(&osqp_warm_start) warm_start = nullptr;
  decltype(&osqp_version) version = nullptr;

  bool loaded() const { return setup != nullptr; }

  // osqp_solve, with Ctrl-C handed on: OSQP catches SIGINT during a solve (its status then says
  // "interrupted") and puts the previous handler back after it; raising the signal again lets
  // Python's handler see it, so Ctrl-C stops the program instead of ending as one failed solve.
  OSQPInt solve_passing_interrupt(OSQPSolver* solver) const {
    const OSQPInt code = solve(solver);
    if (solver->info != nullptr && solver->info->status_val == OSQP_SIGINT) {
      std::raise(SIGINT);
    }
    return code;
  }
};

// Resolve the API from the shared object at `path` (osqp.ext_builtin.__file__, already loaded by
// Python); throws std::runtime_error naming the missing symbol. Later calls return the same table.
const OsqpApi& load_osqp(const std::string& path);
// The table loaded so far; throws std::runtime_error if load_osqp was never called.
const OsqpApi& osqp_api();

}  // namespace solo
