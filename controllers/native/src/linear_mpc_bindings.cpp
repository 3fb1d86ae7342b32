// Python bindings of the native linear MPC (controllers.native._native.LinearMPC, used through
// controllers/native/linear_mpc.py). The QP comes from LinearMPC.qp_data(), the OSQP settings
// as resolved by the osqp package (every field by name).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "linear_mpc.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
namespace {

using Doubles = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using Int64s = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Bools = nb::ndarray<const bool, nb::c_contig, nb::device::cpu>;

std::vector<double> doubles(const nb::dict& data, const char* name) {
  const Doubles a = nb::cast<Doubles>(data[name]);
  return std::vector<double>(a.data(), a.data() + a.size());
}

std::vector<OSQPInt> ints(const nb::dict& data, const char* name) {
  const Int64s a = nb::cast<Int64s>(data[name]);
  std::vector<OSQPInt> out(a.size());
  for (size_t k = 0; k < a.size(); ++k) {
    out[k] = static_cast<OSQPInt>(a(k));
  }
  return out;
}

template <typename T>
T number(const nb::dict& data, const char* name) {
  return nb::cast<T>(data[name]);
}

// Every field of OSQPSettings the Python wrapper exposes, by name (values as floats).
void apply_settings(const nb::dict& values, OSQPSettings& s) {
  int matched = 0;
  auto set_int = [&](const char* name, OSQPInt& field) {
    if (values.contains(name)) {
      field = static_cast<OSQPInt>(nb::cast<double>(values[name]));
      ++matched;
    }
  };
  auto set_float = [&](const char* name, OSQPFloat& field) {
    if (values.contains(name)) {
      field = nb::cast<double>(values[name]);
      ++matched;
    }
  };
  set_int("device", s.device);
  if (values.contains("linsys_solver")) {
    s.linsys_solver = static_cast<osqp_linsys_solver_type>(static_cast<int>(nb::cast<double>(values["linsys_solver"])));
    ++matched;
  }
  set_int("allocate_solution", s.allocate_solution);
  set_int("verbose", s.verbose);
  set_int("profiler_level", s.profiler_level);
  set_int("warm_starting", s.warm_starting);
  set_int("scaling", s.scaling);
  set_int("polishing", s.polishing);
  set_float("rho", s.rho);
  set_int("rho_is_vec", s.rho_is_vec);
  set_float("sigma", s.sigma);
  set_float("alpha", s.alpha);
  set_int("cg_max_iter", s.cg_max_iter);
  set_int("cg_tol_reduction", s.cg_tol_reduction);
  set_float("cg_tol_fraction", s.cg_tol_fraction);
  if (values.contains("cg_precond")) {
    s.cg_precond = static_cast<osqp_precond_type>(static_cast<int>(nb::cast<double>(values["cg_precond"])));
    ++matched;
  }
  set_int("adaptive_rho", s.adaptive_rho);
  set_int("adaptive_rho_interval", s.adaptive_rho_interval);
  set_float("adaptive_rho_fraction", s.adaptive_rho_fraction);
  set_float("adaptive_rho_tolerance", s.adaptive_rho_tolerance);
  set_int("max_iter", s.max_iter);
  set_float("eps_abs", s.eps_abs);
  set_float("eps_rel", s.eps_rel);
  set_float("eps_prim_inf", s.eps_prim_inf);
  set_float("eps_dual_inf", s.eps_dual_inf);
  set_int("scaled_termination", s.scaled_termination);
  set_int("check_termination", s.check_termination);
  set_int("check_dualgap", s.check_dualgap);
  set_float("time_limit", s.time_limit);
  set_float("delta", s.delta);
  set_int("polish_refine_iter", s.polish_refine_iter);
  if (matched != static_cast<int>(values.size())) {
    throw ValueError("LinearMPC: OSQP settings this build does not know: " + std::to_string(values.size() - matched) +
                     " of " + std::to_string(values.size()));
  }
}

LinearMPCLayout layout_of(const nb::dict& data, const nb::dict& settings, std::optional<double> rho) {
  LinearMPCLayout L;
  L.horizon = number<int>(data, "horizon");
  L.dt = number<double>(data, "dt");
  L.mass = number<double>(data, "mass");
  L.gravity = number<double>(data, "gravity");
  L.force_weight = number<double>(data, "force_weight");
  const std::vector<double> inertia_inv = doubles(data, "inertia_body_inv");
  const std::vector<double> weights = doubles(data, "state_weights"), d = doubles(data, "d");
  const std::vector<double> fz_lower = doubles(data, "fz_lower"), fz_upper = doubles(data, "fz_upper");
  if (inertia_inv.size() != 9 || weights.size() != 12 || d.size() != 12 || fz_lower.size() != 2 ||
      fz_upper.size() != 2) {
    throw ValueError("LinearMPC: malformed QP data");
  }
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      L.inertia_body_inv(r, c) = inertia_inv[3 * r + c];
    }
  }
  for (int k = 0; k < 12; ++k) {
    L.state_weights[k] = weights[k];
    L.d[k] = d[k];
  }
  for (int k = 0; k < 2; ++k) {
    L.fz_lower[k] = fz_lower[k];
    L.fz_upper[k] = fz_upper[k];
  }
  L.row_fz = number<int>(data, "row_fz");
  L.row_pyr = number<int>(data, "row_pyr");
  L.n_rows = number<int>(data, "n_rows");
  L.n_states = number<int>(data, "n_states");
  L.n_vars = number<int>(data, "n_vars");
  L.p_indptr = ints(data, "p_indptr");
  L.p_indices = ints(data, "p_indices");
  L.p_data = doubles(data, "p_data");
  L.a_indptr = ints(data, "a_indptr");
  L.a_indices = ints(data, "a_indices");
  L.a_data = doubles(data, "a_data");
  L.q = doubles(data, "q");
  L.l = doubles(data, "l");
  L.u = doubles(data, "u");
  L.b_data_index = ints(data, "b_data_index");
  osqp_api().set_default_settings(&L.settings);
  apply_settings(settings, L.settings);
  L.set_rho = rho.has_value();
  L.rho = rho.value_or(0.0);
  return L;
}

template <typename T>
const T* checked(const nb::ndarray<const T, nb::c_contig, nb::device::cpu>& a, size_t size, const char* name) {
  if (a.size() != size) {
    throw ValueError(std::string("LinearMPC.solve: ") + name + " has " + std::to_string(a.size()) +
                     " entries, expected " + std::to_string(size));
  }
  return a.data();
}

nb::ndarray<nb::numpy, double> to_numpy(std::vector<double>&& values) {
  auto* owned = new std::vector<double>(std::move(values));
  nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
  return nb::ndarray<nb::numpy, double>(owned->data(), {owned->size()}, owner);
}

}  // namespace

void bind_linear_mpc(nb::module_& m) {
  nb::class_<LinearMPC>(m, "LinearMPC")
      .def(nb::new_([](const nb::dict& data, const nb::dict& settings, std::optional<double> rho) {
             return new LinearMPC(layout_of(data, settings, rho));
           }),
           "qp_data"_a, "settings"_a, "rho"_a.none())
      .def("reset", &LinearMPC::reset)
      .def(
          "solve",
          [](LinearMPC& self, const Doubles& x0, const Doubles& x_ref, const Bools& contacts, const Doubles& footholds) {
            const size_t n = static_cast<size_t>(self.horizon());
            const double* x0_p = checked(x0, 12, "x0");
            const double* x_ref_p = checked(x_ref, 12 * n, "x_ref");
            const bool* contacts_p = checked(contacts, 4 * n, "contacts");
            const double* footholds_p = checked(footholds, 12 * n, "footholds");
            for (const Doubles* a : {&x0, &x_ref, &footholds}) {
              for (size_t k = 0; k < a->size(); ++k) {
                if (!std::isfinite(a->data()[k])) {
                  throw ValueError("LinearMPC.solve: non-finite input");
                }
              }
            }
            LinearMPCResult r = self.solve(x0_p, x_ref_p, contacts_p, footholds_p);
            return nb::make_tuple(to_numpy(std::move(r.forces)), to_numpy(std::move(r.states)), r.success, r.status,
                                  r.iterations);
          },
          "x0"_a, "x_ref"_a, "contacts"_a, "footholds"_a,
          "One solve (LinearMPC.solve): (forces (N*12), states (N*12), success, status, iterations).");
}

}  // namespace solo
