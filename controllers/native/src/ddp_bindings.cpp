// Python bindings of the native DDP: controllers.native._ddp (see controllers/native/ddp.py).
// The OCP is read from the Python CentroidalOCP (controllers/mpc/ocp.py) and the solver numbers
// from NonlinearMPCConfig by field name: no number of the MPC lives in the C++ sources.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <stdexcept>
#include <string>

#include "ddp.hpp"
#include "ddp_models.hpp"
#include "nonlinear_mpc.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo::ddp {
namespace {

using Array = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <typename T>
T field(nb::handle obj, const char* name) {
  return nb::cast<T>(obj.attr(name));
}

// A C-contiguous float64 view of obj with `size` entries (a converted copy when needed).
Array flat(nb::handle obj, std::size_t size, const char* name) {
  Array a;
  if (!nb::try_cast<Array>(obj, a) || a.size() != size) {
    throw std::invalid_argument(std::string(name) + ": expected " + std::to_string(size) + " float64 values");
  }
  return a;
}

template <typename Fixed>
std::vector<Fixed> rows_of(nb::handle obj, int n, const char* name) {
  constexpr int size = Fixed::SizeAtCompileTime;
  Array a = flat(obj, static_cast<std::size_t>(n) * size, name);
  std::vector<Fixed> out(n);
  for (int k = 0; k < n; ++k) {
    // Row-major per node: a (3, 3) block is read row by row.
    for (int r = 0; r < Fixed::RowsAtCompileTime; ++r) {
      for (int c = 0; c < Fixed::ColsAtCompileTime; ++c) {
        out[k](r, c) = a.data()[k * size + r * Fixed::ColsAtCompileTime + c];
      }
    }
  }
  return out;
}

RunningNodes running_nodes(nb::handle py, double gravity) {
  RunningNodes nodes;
  const int n = nb::cast<int>(py.attr("n"));
  nodes.dt = field<double>(py, "dt");
  nodes.mass = field<double>(py, "mass");
  nodes.gravity = gravity;
  nodes.contacts = rows_of<Eigen::Vector4d>(py.attr("contacts"), n, "contacts");
  nodes.footholds = rows_of<Feet3>(py.attr("footholds"), n, "footholds");
  nodes.inertia_inv = rows_of<Mat3>(py.attr("inertia_inv"), n, "inertia_inv");
  nodes.x_ref = rows_of<Vec12>(py.attr("x_ref"), n, "x_ref");
  nodes.state_weights = rows_of<Vec12>(py.attr("state_weights"), n, "state_weights");
  nodes.force_ref = rows_of<Vec12>(py.attr("force_ref"), n, "force_ref");
  nodes.force_weight = field<double>(py, "force_weight");
  nodes.friction_weight = field<double>(py, "friction_weight");
  nodes.friction_m = rows_of<FrictionM>(py.attr("friction_m"), 1, "friction_m")[0];
  nodes.friction_c = rows_of<Vec6>(py.attr("friction_c"), 1, "friction_c")[0];
  nb::object feet = py.attr("feet");
  if (!feet.is_none()) {
    FeetCosts f;
    f.shoulders_com_xy = rows_of<Feet2>(feet.attr("shoulders_com_xy"), 1, "shoulders_com_xy")[0];
    f.reach_limit = field<double>(feet, "reach_limit");
    f.kinematic_weight = field<double>(feet, "kinematic_weight");
    f.shoulder_weight = field<double>(feet, "shoulder_weight");
    nodes.feet = f;
  }
  nb::object origin = py.attr("lever_origin");
  if (!origin.is_none()) {
    nodes.lever_origin = rows_of<Vec3>(origin, n, "lever_origin");
  }
  nb::object region_offsets = py.attr("region_offsets");
  if (!region_offsets.is_none()) {
    const int k = nb::cast<int>(region_offsets.attr("shape")[2]);
    const std::size_t size = static_cast<std::size_t>(n) * N_LEGS * k;
    Array c = flat(region_offsets, size, "region_offsets");
    Array normals = flat(py.attr("region_normals"), 2 * size, "region_normals");
    nodes.region_edges = k;
    nodes.region_offsets.assign(c.data(), c.data() + size);
    nodes.region_normals.assign(normals.data(), normals.data() + 2 * size);
    nodes.region_weight = field<double>(py, "region_weight");
  }
  return nodes;
}

CentroidalOCP centroidal_ocp(nb::handle py, double gravity) {
  CentroidalOCP ocp;
  ocp.running = running_nodes(py.attr("running"), gravity);
  ocp.terminal = running_nodes(py.attr("terminal"), gravity);
  Array x0 = flat(py.attr("x0"), static_cast<std::size_t>(ocp.running.nx()), "x0");
  ocp.x0 = Eigen::Map<const Vec>(x0.data(), ocp.running.nx());
  for (nb::handle step : py.attr("steps")) {
    StepNode node;
    node.legs = nb::cast<std::vector<int>>(step.attr("legs"));
    const int n_legs = static_cast<int>(node.legs.size());
    Array t = flat(step.attr("targets"), 2 * node.legs.size(), "targets");
    node.targets = Eigen::Map<const RowMat>(t.data(), n_legs, 2);
    node.step_weight = field<double>(step, "step_weight");
    node.heuristic_weight = field<double>(step, "heuristic_weight");
    ocp.steps.push_back(std::move(node));
  }
  ocp.step_before = nb::cast<std::vector<int>>(py.attr("step_before"));
  if (ocp.step_before.size() != ocp.steps.size()) {
    throw std::invalid_argument("step_before: expected one entry per step node");
  }
  return ocp;
}

DDPConfig ddp_config(nb::handle c) {
  return DDPConfig{field<int>(c, "max_iter"),          field<double>(c, "stop_tol"), field<double>(c, "accept_ratio"),
                   field<int>(c, "line_search_steps"), field<double>(c, "reg_min"),  field<double>(c, "reg_max"),
                   field<double>(c, "reg_factor")};
}

std::vector<Vec> vectors_of(const RowMat& m) {
  std::vector<Vec> out(m.rows());
  for (Eigen::Index k = 0; k < m.rows(); ++k) {
    out[k] = m.row(k).transpose();
  }
  return out;
}

RowMat matrix_of(const std::vector<Vec>& vs, Eigen::Index cols) {
  RowMat m(static_cast<Eigen::Index>(vs.size()), cols);
  for (std::size_t k = 0; k < vs.size(); ++k) {
    m.row(static_cast<Eigen::Index>(k)) = vs[k].transpose();
  }
  return m;
}

const char* SOLVE_DOC =
    "Solve the CentroidalOCP ocp from the controls (u_run (N, 12), u_step: list of Δr) and the "
    "optional infeasible initial states xs_init (S + 1, nx) with the numbers of config "
    "(NonlinearMPCConfig); return (xs, u_run, u_step, cost, converged, status, iterations).";

const char* STAGE_DOC =
    "Return (cost, x_next, fx, fu, lx, lu, lxx, luu, lxu) of stage `stage` (an index into "
    "ocp.stages()) of the CentroidalOCP ocp at state x and control u.";

}  // namespace
}  // namespace solo::ddp

namespace solo {
// The submodule controllers.native._native.ddp (bound from bindings.cpp: one extension module).
void bind_ddp(nb::module_& m) {
  using namespace solo::ddp;
  m.doc() = "Native (C++) DDP of the centroidal MPC variants; use it through controllers.native.ddp.";

  m.def(
      "solve",
      [](nb::handle ocp_py, nb::handle config, const RowMat& u_run, const std::vector<Vec>& u_step,
         std::optional<RowMat> xs_init, double gravity) {
        const CentroidalOCP ocp = centroidal_ocp(ocp_py, gravity);
        const int nx = ocp.nx();
        const std::vector<Stage> stages = ocp.stages();
        if (u_run.rows() != ocp.running.n() || u_run.cols() != FORCE_DIM) {
          throw std::invalid_argument("u_run: expected shape (" + std::to_string(ocp.running.n()) + ", 12)");
        }
        if (u_step.size() != ocp.steps.size()) {
          throw std::invalid_argument("u_step: expected one Δr per step node");
        }
        for (std::size_t j = 0; j < u_step.size(); ++j) {
          if (u_step[j].size() != ocp.steps[j].nu()) {
            throw std::invalid_argument("u_step[" + std::to_string(j) + "]: expected " +
                                        std::to_string(ocp.steps[j].nu()) + " values");
          }
        }
        std::vector<Vec> xs;
        if (xs_init) {
          if (xs_init->rows() != static_cast<Eigen::Index>(stages.size()) + 1 || xs_init->cols() != nx) {
            throw std::invalid_argument("xs_init: expected shape (" + std::to_string(stages.size() + 1) + ", " +
                                        std::to_string(nx) + ")");
          }
          xs = vectors_of(*xs_init);
        }
        const BatchedDDP solver(ddp_config(config));
        std::vector<Vec> u0 = vectors_of(u_run);
        DDPResult r;
        {
          nb::gil_scoped_release release;
          r = solver.solve(ocp, std::move(u0), u_step, xs_init ? &xs : nullptr);
        }
        return nb::make_tuple(matrix_of(r.xs, nx), matrix_of(r.u_run, FORCE_DIM), r.u_step, r.cost, r.converged,
                              r.status, r.iterations);
      },
      "ocp"_a, "config"_a, "u_run"_a, "u_step"_a, "xs_init"_a.none(), "gravity"_a, SOLVE_DOC);

  m.def(
      "stage_model",
      [](nb::handle ocp_py, int stage, const Vec& x, const Vec& u, double gravity, bool gauss_newton) {
        const CentroidalOCP ocp = centroidal_ocp(ocp_py, gravity);
        const std::vector<Stage> stages = ocp.stages();
        if (stage < 0 || stage >= static_cast<int>(stages.size())) {
          throw std::invalid_argument("stage: expected an index into ocp.stages()");
        }
        if (x.size() != ocp.nx()) {
          throw std::invalid_argument("x: expected " + std::to_string(ocp.nx()) + " values");
        }
        const auto [kind, i] = stages[stage];
        Derivatives d;
        Vec x_next;
        double cost;
        const int nu = kind == StageKind::run ? FORCE_DIM : ocp.steps[i].nu();
        if (u.size() != nu) {
          throw std::invalid_argument("u: expected " + std::to_string(nu) + " values");
        }
        if (kind == StageKind::run) {
          cost = running_cost(ocp.running, i, x, u);
          running_dynamics(ocp.running, i, x, u, x_next);
          running_derivatives(ocp.running, i, x, u, d, gauss_newton);
        } else {
          cost = step_cost(ocp.steps[i], x, u);
          step_dynamics(ocp.steps[i], x, u, x_next);
          step_derivatives(ocp.steps[i], x, u, d);
        }
        return nb::make_tuple(cost, x_next, RowMat(d.fx), RowMat(d.fu), d.lx, d.lu, RowMat(d.lxx), RowMat(d.luu),
                              RowMat(d.lxu));
      },
      "ocp"_a, "stage"_a, "x"_a, "u"_a, "gravity"_a, "gauss_newton"_a = true, STAGE_DOC);

  m.def(
      "terminal_model",
      [](nb::handle ocp_py, const Vec& x, double gravity) {
        const CentroidalOCP ocp = centroidal_ocp(ocp_py, gravity);
        if (x.size() != ocp.nx()) {
          throw std::invalid_argument("x: expected " + std::to_string(ocp.nx()) + " values");
        }
        Vec lx;
        Mat lxx;
        state_cost_derivatives(ocp.terminal, 0, x, lx, lxx);
        return nb::make_tuple(state_cost(ocp.terminal, 0, x), lx, RowMat(lxx));
      },
      "ocp"_a, "x"_a, "gravity"_a, "Return (cost, lx, lxx) of the terminal state x of the CentroidalOCP ocp.");

  using Doubles = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
  using Bools = nb::ndarray<const bool, nb::c_contig, nb::device::cpu>;
  nb::class_<NonlinearMPC>(m, "NonlinearMPC")
      .def(nb::new_([](nb::handle prototype, nb::handle config, const Mat3& inertia_body_inv, bool frozen_com,
                       bool footsteps, double gravity) {
             const CentroidalOCP ocp = centroidal_ocp(prototype, gravity);
             const double step_weight = footsteps ? field<double>(config, "step_weight") : 0.0;
             const double heuristic_weight = footsteps ? field<double>(config, "heuristic_weight") : 0.0;
             const double region_weight = footsteps ? field<double>(config, "region_weight") : 0.0;
             return new NonlinearMPC(ocp, ddp_config(config), inertia_body_inv, frozen_com, footsteps, step_weight,
                                     heuristic_weight, region_weight);
           }),
           "prototype"_a, "config"_a, "inertia_body_inv"_a, "frozen_com"_a, "footsteps"_a, "gravity"_a,
           "The per-solve part of NonlinearMPC / FootstepsMPC: the constant numbers from the CentroidalOCP "
           "prototype the Python class built, the solver's from config (NonlinearMPCConfig).")
      .def("reset", &NonlinearMPC::reset)
      .def(
          "solve",
          [](NonlinearMPC& self, const Doubles& x0, const Doubles& x_ref, const Bools& contacts, const Doubles& footholds,
             const std::optional<Doubles>& vertices, const std::vector<int>& counts, double margin) {
            const std::size_t n = static_cast<std::size_t>(self.horizon());
            if (x0.size() != 12 || x_ref.size() != 12 * n || contacts.size() != 4 * n || footholds.size() != 12 * n) {
              throw std::invalid_argument("NonlinearMPC.solve: expected x0 (12), x_ref (N, 12), contacts (N, 4), "
                                          "footholds (N, 4, 3) for N = " + std::to_string(n));
            }
            std::vector<double> region_vertices;
            int max_vertices = 0;
            if (vertices) {
              if (vertices->ndim() != 3 || vertices->shape(2) != 2 || vertices->shape(0) != counts.size()) {
                throw std::invalid_argument("NonlinearMPC.solve: regions expected as vertices (R, K, 2) and R counts");
              }
              max_vertices = static_cast<int>(vertices->shape(1));
              for (const int c : counts) {
                if (c < 3 || c > max_vertices) {
                  throw std::invalid_argument("NonlinearMPC.solve: each region needs 3 to K vertices");
                }
              }
              region_vertices.assign(vertices->data(), vertices->data() + vertices->size());
            }
            NonlinearMPCResult r;
            {
              nb::gil_scoped_release release;
              r = vertices ? self.solve_mapped(x0.data(), x_ref.data(), contacts.data(), footholds.data(),
                                               region_vertices, counts, max_vertices, margin)
                           : self.solve(x0.data(), x_ref.data(), contacts.data(), footholds.data());
            }
            auto array = [](std::vector<double>&& values) {
              auto* owned = new std::vector<double>(std::move(values));
              nb::capsule owner(owned, [](void* p) noexcept { delete static_cast<std::vector<double>*>(p); });
              return nb::ndarray<nb::numpy, double>(owned->data(), {owned->size()}, owner);
            };
            return nb::make_tuple(array(std::move(r.forces)), array(std::move(r.states)), array(std::move(r.footholds)),
                                  r.success, r.status, r.iterations);
          },
          "x0"_a, "x_ref"_a, "contacts"_a, "footholds"_a, "vertices"_a.none() = nb::none(),
          "counts"_a = std::vector<int>(), "margin"_a = 0.0,
          "One solve (NonlinearMPC.solve): (forces (N*12), states (N*12), footholds (N*4*3), success, status, "
          "iterations). Foothold regions (footsteps variant): vertices (R, K, 2) padded, R vertex counts, the "
          "margin they are shrunk by (metres).");
}
}  // namespace solo
