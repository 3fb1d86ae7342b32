// Python bindings of the native stack: controllers.native._native (see controllers/native/__init__.py).
// Configs are read here from the Python frozen dataclasses by field name: no number of the stack
// lives in the C++ sources.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include "osqp_api.hpp"
#include "robot.hpp"
#include "wbc.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
namespace {

template <typename T>
T field(nb::handle config, const char* name) {
  return nb::cast<T>(config.attr(name));
}

WBCConfig wbc_config(nb::handle c) {
  return WBCConfig{field<double>(c, "kp"),     field<double>(c, "kd"), field<double>(c, "damping"),
                   field<double>(c, "q1"),     field<double>(c, "q2"), field<double>(c, "mu"),
                   field<double>(c, "fz_max"), field<bool>(c, "compensation")};
}

WBCSolverSettings wbc_solver_settings(nb::handle s) {
  return WBCSolverSettings{field<double>(s, "eps_abs"),
                           field<double>(s, "eps_rel"),
                           field<int>(s, "max_iter"),
                           field<int>(s, "check_termination"),
                           field<int>(s, "adaptive_rho_interval"),
                           field<double>(s, "rho"),
                           field<bool>(s, "closed_form_when_inactive"),
                           field<double>(s, "cone_tolerance")};
}

// Stance flags from a (4,) bool array (numpy bools are not Python bools).
using BoolArray4 = nb::ndarray<const bool, nb::shape<N_LEGS>, nb::device::cpu>;
Contacts contacts_of(const BoolArray4& a) {
  Contacts c;
  for (int i = 0; i < N_LEGS; ++i) {
    c[i] = a(i);
  }
  return c;
}

nb::tuple wbc_output_tuple(const WBCOutput& o) {
  // Order of the fields of controllers.wbc.WBCOutput.
  return nb::make_tuple(o.q_des, o.v_des, o.tau_ff, o.f_qp, o.qddot, o.qp_success, o.qp_status, o.qp_iterations,
                        o.f_comp, o.delta_qddot_base, o.delta_f, o.ik_time, o.qp_time);
}

}  // namespace
}  // namespace solo

NB_MODULE(_native, m) {
  using namespace solo;
  m.doc() = "Native (C++) blocks of the control stack; use them through controllers.native.";

  nb::exception<LinAlgError>(m, "NativeLinAlgError");  // re-raised as numpy.linalg.LinAlgError by the wrapper
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const ValueError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });

  m.def(
      "load_osqp", [](const std::string& path) { return std::string(load_osqp(path).version()); }, "path"_a,
      "Resolve OSQP's C API from the osqp extension module at path; return OSQP's version.");

  nb::class_<RobotModel>(m, "RobotModel")
      .def(nb::new_([](const std::string& urdf_path, const std::vector<std::string>& foot_frames,
                       const std::vector<std::string>& joint_names) {
             return std::make_shared<RobotModel>(urdf_path, foot_frames, joint_names);
           }),
           "urdf_path"_a, "foot_frames"_a, "joint_names"_a)
      .def_prop_ro("foot_frame_ids", &RobotModel::foot_frame_ids)
      .def_prop_ro("total_mass", &RobotModel::total_mass);

  nb::class_<WholeBodyController>(m, "WholeBodyController")
      .def(
          "__init__",
          [](WholeBodyController* self, std::shared_ptr<RobotModel> robot, nb::handle config, nb::handle solver,
             const VecQ& q_init) {
            new (self) WholeBodyController(robot, wbc_config(config), wbc_solver_settings(solver), q_init);
          },
          "robot"_a, "config"_a, "solver"_a, "q_init"_a)
      .def("reset", &WholeBodyController::reset, "q_joints"_a)
      .def(
          "compute",
          [](WholeBodyController& self, const Vec3& base_rpy, const Vec3& base_linvel_b, const Vec3& base_angvel_b,
             const BoolArray4& contacts, const Feet3& feet_pos_h, const Feet3& feet_vel_h, const Feet3& feet_acc_h,
             const Vec3& base_vel_ref, const Vec12& f_mpc) {
            return wbc_output_tuple(self.compute(base_rpy, base_linvel_b, base_angvel_b, contacts_of(contacts), feet_pos_h,
                                                 feet_vel_h, feet_acc_h, base_vel_ref, f_mpc));
          },
          "base_rpy"_a, "base_linvel_b"_a, "base_angvel_b"_a, "contacts"_a, "feet_pos_h"_a, "feet_vel_h"_a,
          "feet_acc_h"_a, "base_vel_ref"_a, "f_mpc"_a)
      .def(
          "task_kinematics",
          [](WholeBodyController& self, const VecQ& q, const VecV& v) {
            TaskKinematics k = self.task_kinematics(q, v);
            return nb::make_tuple(k.feet_pos, k.jacobian, k.drift);
          },
          "q"_a, "v"_a)
      .def_prop_ro("q_cmd", &WholeBodyController::q_cmd)
      .def_prop_ro("v_cmd", &WholeBodyController::v_cmd)
      .def_ro("n_qp_failures", &WholeBodyController::n_qp_failures);
}
