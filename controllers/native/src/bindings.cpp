// Python bindings of the native stack: controllers.native._native (see controllers/native/__init__.py).
// Configs are read here from the Python frozen dataclasses by field name: no number of the stack
// lives in the C++ sources.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <algorithm>
#include <array>
#include <optional>

#include "estimator.hpp"
#include "osqp_api.hpp"
#include "planning.hpp"
#include "robot.hpp"
#include "stack.hpp"
#include "step_arrays.hpp"
#include "wbc.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace solo {
void bind_linear_mpc(nb::module_& m);  // linear_mpc_bindings.cpp
void bind_ddp(nb::module_& m);         // ddp_bindings.cpp
void bind_batch(nb::module_& m);       // batch.cpp
void bind_recorder_row(nb::module_& m);  // recorder_row.cpp

// An env step's arrays (ControlStack.env_step, StepPool.add): taken from Python, checked here.
EnvStep env_step_of(const Feet2& residual, const StepCommands& commands, const StepRows& rows, int truth_column,
                    const std::optional<StepNoise>& noise, bool observe, const std::optional<StepObs>& obs,
                    const StepReadout& readout) {
  if (noise.has_value() && noise->shape(1) != 33) {
    throw ValueError("env_step: expected noise rows of 33 values, got " + std::to_string(noise->shape(1)));
  }
  if (obs.has_value() && obs->shape(0) < SOLO_PLANT_OBS_SENSORS) {
    throw ValueError("env_step: obs must hold at least " + std::to_string(SOLO_PLANT_OBS_SENSORS) + " values");
  }
  EnvStep step;
  step.residual = residual;
  step.commands = commands.data();
  step.n = static_cast<int>(commands.shape(0));
  step.plant = solo_plant_step_of(rows, truth_column, noise, observe);  // inputs: ControlStack::env_step's
  step.obs = obs.has_value() ? obs->data() : nullptr;
  step.readout = readout.data();
  return step;
}

// What an env step gives Python (controllers.native.stack.EnvStepResult's order): (ticks, error kind,
// message, diverged, noise_used, warnings, regions, (torque_peak, slip_max, slip_sum, slip_count),
// (commands clipped, WBC QP failures) so far, ControlStack.info()'s values in its order, and the
// block times of the step's last tick).
nb::tuple env_step_result(const ControlStack& self, const EnvStep& step) {
  const solo_plant_report& r = step.report;
  const int applied = self.applied_solve_tick;
  nb::tuple info = nb::make_tuple(
      self.last_mpc_status, self.last_mpc_iterations, self.mpc_solves, self.mpc_failures,
      applied < 0 ? -1 : self.tick_index - applied, self.last_wbc_status, self.last_wbc_iterations, self.wbc_failures,
      self.commands_clipped, self.footstep_fallbacks,
      self.footstep_offset_sum / static_cast<double>(std::max(self.footstep_offset_count, 1)),
      self.last_mpc_solve_time);
  const BlockTimes& t = self.block_times;
  return nb::make_tuple(r.recorded, step.error, step.message, r.diverged != 0, r.noise_used, r.warnings, r.regions,
                        nb::make_tuple(r.torque_peak, r.slip_max, r.slip_sum, r.slip_count),
                        nb::make_tuple(self.commands_clipped, self.wbc.n_qp_failures), info,
                        nb::make_tuple(t.estimator, t.planner_swing, t.mpc, t.ik, t.qp, t.total));
}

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

using Vec4 = Eigen::Vector4d;
using Doubles2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Doubles3 = nb::ndarray<const double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using TruthTuple = std::optional<std::tuple<Vec3, Vec4, Vec3, Vec3>>;

Measurement measurement_of(const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v) {
  return Measurement{quat, gyro, acc, q, v};
}

std::optional<GroundTruth> truth_of(const TruthTuple& t) {
  if (!t) {
    return std::nullopt;
  }
  return GroundTruth{std::get<0>(*t), std::get<1>(*t), std::get<2>(*t), std::get<3>(*t)};
}

const GroundTruth* ptr(const std::optional<GroundTruth>& t) { return t ? &*t : nullptr; }

Contacts contacts_from_tuple(nb::handle row) {
  std::vector<int> flags = nb::cast<std::vector<int>>(row);
  if (flags.size() != N_LEGS) {
    throw ValueError("gait pattern must have shape (rows, 4)");
  }
  Contacts c;
  for (int i = 0; i < N_LEGS; ++i) {
    c[i] = flags[i] != 0;
  }
  return c;
}

std::vector<Contacts> gait_pattern(nb::handle gait_config) {
  std::vector<Contacts> pattern;
  for (nb::handle row : gait_config.attr("pattern")) {
    pattern.push_back(contacts_from_tuple(row));
  }
  return pattern;
}

EstimatorConfig estimator_config(nb::handle c, double foot_radius, double gravity) {
  return EstimatorConfig{field<double>(c, "alpha_velocity_min"),
                         field<double>(c, "alpha_height"),
                         field<int>(c, "min_contact_ticks"),
                         field<int>(c, "average_window"),
                         field<bool>(c, "ground_truth"),
                         field<bool>(c, "rolling_feet"),
                         foot_radius,
                         gravity};
}

PlannerConfig planner_config(nb::handle c, double gravity) {
  PlannerConfig p{field<double>(c, "k_feedback"), field<double>(c, "max_offset"), Feet2::Zero(), field<double>(c, "h_ref"),
                  gravity, field<double>(c.attr("foothold"), "inset")};
  auto shoulders = nb::cast<std::vector<std::array<double, 2>>>(c.attr("shoulders_xy"));
  if (shoulders.size() != N_LEGS) {
    throw ValueError("shoulders_xy: expected 4 (x, y) pairs");
  }
  for (int i = 0; i < N_LEGS; ++i) {
    p.shoulders_xy(i, 0) = shoulders[i][0];
    p.shoulders_xy(i, 1) = shoulders[i][1];
  }
  return p;
}

SwingConfig swing_config(nb::handle c) {
  return SwingConfig{field<double>(c, "apex_height"), field<double>(c, "horizontal_margin"),
                     field<double>(c, "freeze_before_touchdown")};
}

nb::tuple estimate_tuple(const EstimatedState& e) {
  // Order of the fields of controllers.estimator.EstimatedState.
  return nb::make_tuple(e.base_rpy, e.world_R_base, e.base_linvel_b, e.base_linvel_h, e.base_angvel_b, e.base_height,
                        e.base_linvel_h_avg, e.q_joints, e.v_joints);
}

Contacts contacts_of_list(const std::vector<bool>& flags) {
  if (flags.size() != N_LEGS) {
    throw ValueError("contacts: expected shape (4,)");
  }
  Contacts c;
  for (int i = 0; i < N_LEGS; ++i) {
    c[i] = flags[i];
  }
  return c;
}

using BoolRows = nb::ndarray<const bool, nb::shape<-1, N_LEGS>, nb::c_contig, nb::device::cpu>;
std::vector<Contacts> contact_rows(const BoolRows& rows) {
  std::vector<Contacts> out(rows.shape(0));
  for (std::size_t k = 0; k < rows.shape(0); ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      out[k][i] = rows(k, i);
    }
  }
  return out;
}

// The MPC problem the stack would solve now: (x0, x_ref, contact flags, footholds), horizon rows.
nb::tuple mpc_problem_tuple(const ControlStack& self) {
  const int n = self.config().horizon;
  Eigen::Matrix<double, 12, 1> x0;
  Eigen::Matrix<double, Eigen::Dynamic, 12, Eigen::RowMajor> x_ref(n, 12);
  Eigen::Matrix<double, Eigen::Dynamic, 3 * N_LEGS, Eigen::RowMajor> footholds(n, 3 * N_LEGS);
  std::vector<Contacts> contacts;
  self.mpc_problem(x0, x_ref.data(), contacts, footholds.data());
  Eigen::Matrix<bool, Eigen::Dynamic, N_LEGS, Eigen::RowMajor> flags(n, N_LEGS);
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      flags(k, i) = contacts[k][i];
    }
  }
  return nb::make_tuple(x0, x_ref, flags, footholds);
}

const Plant& plant_of(nb::capsule plant) {
  if (std::string(plant.name()) != SOLO_PLANT_CAPSULE) {
    throw ValueError("expected a " SOLO_PLANT_CAPSULE " capsule");
  }
  return *static_cast<const Plant*>(plant.data());
}

nb::tuple wbc_output_tuple(const WBCOutput& o) {
  // Order of the fields of controllers.wbc.WBCOutput.
  return nb::make_tuple(o.q_des, o.v_des, o.tau_ff, o.f_qp, o.qddot, o.qp_success, o.qp_status, o.qp_iterations,
                        o.f_comp, o.delta_qddot_base, o.delta_f, o.ik_time, o.qp_time);
}

nb::object applied_tuple(const ControlStack& self) {
  // The applied solution for snapshots: (solve_tick, odom_xy, yaw_ref, states, footholds, contacts).
  const Pending* p = self.applied();
  if (p == nullptr) {
    return nb::none();
  }
  const int n = static_cast<int>(p->contacts.size());
  Eigen::Matrix<double, Eigen::Dynamic, 12, Eigen::RowMajor> states(n, 12);
  for (int k = 0; k < n * 12 && k < static_cast<int>(p->states.size()); ++k) {
    states.data()[k] = p->states[k];
  }
  nb::object footholds = nb::none();
  if (!p->footholds.empty()) {
    Eigen::Matrix<double, Eigen::Dynamic, 3 * N_LEGS, Eigen::RowMajor> f(n, 3 * N_LEGS);
    std::copy(p->footholds.begin(), p->footholds.end(), f.data());
    footholds = nb::cast(f);
  }
  Eigen::Matrix<bool, Eigen::Dynamic, N_LEGS, Eigen::RowMajor> flags(n, N_LEGS);
  for (int k = 0; k < n; ++k) {
    for (int i = 0; i < N_LEGS; ++i) {
      flags(k, i) = p->contacts[k][i];
    }
  }
  return nb::make_tuple(p->solve_tick, p->odom_xy, p->yaw_ref, states, footholds, flags);
}

}  // namespace
}  // namespace solo

NB_MODULE(_native, m) {
  using namespace solo;
  m.doc() = "Native (C++) blocks of the control stack; use them through controllers.native.";

  // The exceptions of the Python blocks: ValueError (bad input) and ControllerError (breakdown).
  static PyObject* controller_error =
      nb::object(nb::module_::import_("controllers.errors").attr("ControllerError")).release().ptr();
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const ValueError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const ControllerError& e) {
      PyErr_SetString(controller_error, e.what());
    }
  });

  m.def(
      "load_osqp", [](const std::string& path) { return std::string(load_osqp(path).version()); }, "path"_a,
      "Resolve OSQP's C API from the osqp extension module at path; return OSQP's version.");
  bind_linear_mpc(m);
  nb::module_ ddp = m.def_submodule("ddp", "the native DDP");
  bind_ddp(ddp);
  bind_batch(m);
  bind_recorder_row(m);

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

  nb::class_<Estimator>(m, "Estimator")
      .def(
          "__init__",
          [](Estimator* self, std::shared_ptr<RobotModel> robot, nb::handle config, double foot_radius,
             double gravity, double dt, int switch_window) {
            new (self) Estimator(robot, estimator_config(config, foot_radius, gravity), dt, switch_window);
          },
          "robot"_a, "config"_a, "foot_radius"_a, "gravity"_a, "dt"_a, "switch_window"_a)
      .def(
          "reset",
          [](Estimator& self, const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v) {
            self.reset(measurement_of(quat, gyro, acc, q, v));
          },
          "imu_quat_xyzw"_a, "imu_gyro_b"_a, "imu_acc_b"_a, "q_joints"_a, "v_joints"_a)
      .def(
          "update",
          [](Estimator& self, const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v,
             const BoolArray4& contacts, const TruthTuple& truth) {
            const auto gt = truth_of(truth);
            return estimate_tuple(self.update(measurement_of(quat, gyro, acc, q, v), contacts_of(contacts), ptr(gt)));
          },
          "imu_quat_xyzw"_a, "imu_gyro_b"_a, "imu_acc_b"_a, "q_joints"_a, "v_joints"_a, "contacts"_a,
          "ground_truth"_a.none())
      .def_prop_ro("alpha_velocity", &Estimator::alpha_velocity)
      .def_prop_ro("n_kinematic_feet", &Estimator::n_kinematic_feet)
      .def_prop_ro("base_linvel_kin_b", [](const Estimator& self) -> std::optional<Vec3> {
        if (!self.has_kinematic_velocity()) {
          return std::nullopt;
        }
        return self.base_linvel_kin_b();
      });

  nb::class_<Gait>(m, "Gait")
      .def(
          "__init__", [](Gait* self, nb::handle config) { new (self) Gait(gait_pattern(config), field<double>(config, "dt")); },
          "config"_a)
      .def_rw("row", &Gait::row)
      .def("reset", &Gait::reset)
      .def("advance", &Gait::advance)
      .def("contacts_now", [](const Gait& self) { return self.contacts_now(); })
      .def(
          "phase",
          [](const Gait& self, double time_in_row) {
            Eigen::Vector4d elapsed, duration;
            self.phase(time_in_row, elapsed, duration);
            return nb::make_tuple(elapsed, duration);
          },
          "time_in_row"_a)
      .def("rows_until_touchdown", &Gait::rows_until_touchdown)
      .def_prop_ro("table",
                   [](const Gait& self) {
                     // The contact pattern (rows, 4), row 0 the table's first (as controllers.gait.Gait.table).
                     const int rows = self.n_rows();
                     Eigen::Matrix<bool, Eigen::Dynamic, N_LEGS, Eigen::RowMajor> t(rows, N_LEGS);
                     for (int k = 0; k < rows; ++k) {
                       const Contacts c = self.horizon_row(k - self.row + rows);
                       for (int i = 0; i < N_LEGS; ++i) {
                         t(k, i) = c[i];
                       }
                     }
                     return t;
                   })
      .def_prop_ro("stance_duration", &Gait::stance_duration);

  nb::class_<FootstepPlanner>(m, "FootstepPlanner")
      .def(
          "__init__",
          [](FootstepPlanner* self, nb::handle config, const Eigen::Vector4d& stance_duration, double gravity) {
            new (self) FootstepPlanner(planner_config(config, gravity), stance_duration);
          },
          "config"_a, "stance_duration"_a, "gravity"_a)
      .def(
          "heuristic_offsets",
          [](const FootstepPlanner& self, const Vec3& v_avg_h, const Vec3& v_ref, const std::optional<Feet2>& residual) {
            return self.heuristic_offsets(v_avg_h, v_ref, residual ? &*residual : nullptr);
          },
          "v_avg_h"_a, "v_ref"_a, "residual_xy"_a.none() = nb::none())
      .def(
          "touchdown_targets",
          [](const FootstepPlanner& self, const Eigen::Vector4d& t, const Vec3& v_avg_h, const Vec3& v_ref,
             const std::optional<Feet2>& residual) {
            return self.touchdown_targets(t, v_avg_h, v_ref, residual ? &*residual : nullptr);
          },
          "time_to_touchdown"_a, "v_avg_h"_a, "v_ref"_a, "residual_xy"_a.none())
      .def("shoulders_at", &FootstepPlanner::shoulders_at, "t"_a, "v_ref"_a)
      .def(
          "horizon_footholds",
          [](const FootstepPlanner& self, const BoolRows& contacts, const Feet2& stance_feet_xy, double node_dt,
             const Vec3& v_avg_h, const Vec3& v_ref, const std::optional<Feet2>& residual) {
            const std::vector<Contacts> rows = contact_rows(contacts);
            Eigen::Matrix<double, Eigen::Dynamic, 3 * N_LEGS, Eigen::RowMajor> out(rows.size(), 3 * N_LEGS);
            self.horizon_footholds(rows, stance_feet_xy, node_dt, v_avg_h, v_ref, residual ? &*residual : nullptr,
                                   out.data());
            return out;
          },
          "contacts"_a, "stance_feet_xy"_a, "node_dt"_a, "v_avg_h"_a, "v_ref"_a, "residual_xy"_a.none());

  nb::class_<SwingTrajectories>(m, "SwingTrajectories")
      .def(
          "__init__",
          [](SwingTrajectories* self, nb::handle config, double ground_z) {
            new (self) SwingTrajectories(swing_config(config), ground_z);
          },
          "config"_a, "ground_z"_a)
      .def("reset", &SwingTrajectories::reset, "feet_xy"_a)
      .def(
          "update",
          [](SwingTrajectories& self, const BoolArray4& swing, const Eigen::Vector4d& elapsed,
             const Eigen::Vector4d& duration, const Feet2& targets_xy, double dt) {
            self.update(contacts_of(swing), elapsed, duration, targets_xy, dt);
          },
          "swing"_a, "elapsed"_a, "duration"_a, "targets_xy"_a, "dt"_a)
      .def_prop_ro("pos", [](const SwingTrajectories& self) { return self.pos; })
      .def_prop_ro("vel", [](const SwingTrajectories& self) { return self.vel; })
      .def_prop_ro("acc", [](const SwingTrajectories& self) { return self.acc; });

  nb::class_<ControlStack>(m, "ControlStack")
      .def(
          "__init__",
          [](ControlStack* self, std::shared_ptr<RobotModel> robot, nb::handle p) {
            const StackConfig config{field<double>(p, "tick"),
                                     field<int>(p, "mpc_every"),
                                     field<double>(p, "lp_alpha"),
                                     field<Vec3>(p, "command_limits"),
                                     field<double>(p, "mass"),
                                     field<double>(p, "gravity"),
                                     field<double>(p, "base_height_ref"),
                                     field<Vec3>(p, "com_offset"),
                                     field<Feet2>(p, "feet_xy_init"),
                                     field<bool>(p, "optimises_footsteps"),
                                     field<double>(p, "reach_limit"),
                                     field<double>(p, "mpc_dt"),
                                     field<int>(p, "horizon")};
            const double gravity = config.gravity, foot_radius = field<double>(p, "foot_radius");
            new (self) ControlStack(robot, config, estimator_config(p.attr("estimator"), foot_radius, gravity),
                                    gait_pattern(p.attr("gait")), planner_config(p.attr("planner"), gravity),
                                    swing_config(p.attr("swing")), wbc_config(p.attr("wbc")),
                                    wbc_solver_settings(p.attr("wbc_solver")), field<VecQ>(p, "q_init"), foot_radius);
          },
          "robot"_a, "params"_a)
      .def(
          "reset",
          [](ControlStack& self, const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v) {
            self.reset(measurement_of(quat, gyro, acc, q, v));
          },
          "imu_quat_xyzw"_a, "imu_gyro_b"_a, "imu_acc_b"_a, "q_joints"_a, "v_joints"_a)
      .def("set_footstep_residual", &ControlStack::set_footstep_residual, "residual_xy"_a)
      .def(
          "tick_begin",
          [](ControlStack& self, const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v,
             const Vec3& command, const TruthTuple& truth) {
            const auto gt = truth_of(truth);
            return self.tick_begin(measurement_of(quat, gyro, acc, q, v), command, ptr(gt));
          },
          "imu_quat_xyzw"_a, "imu_gyro_b"_a, "imu_acc_b"_a, "q_joints"_a, "v_joints"_a, "command"_a,
          "ground_truth"_a.none())
      .def("tick_end",
           [](ControlStack& self) {
             const WBCOutput& o = self.tick_end();
             return nb::make_tuple(o.q_des, o.v_des, o.tau_ff);
           })
      .def(
          "tick",
          [](ControlStack& self, const Vec4& quat, const Vec3& gyro, const Vec3& acc, const Vec12& q, const Vec12& v,
             const Vec3& command, const TruthTuple& truth) {
            const auto gt = truth_of(truth);
            const WBCOutput& o = self.tick(measurement_of(quat, gyro, acc, q, v), command, ptr(gt));
            return nb::make_tuple(o.q_des, o.v_des, o.tau_ff);
          },
          "imu_quat_xyzw"_a, "imu_gyro_b"_a, "imu_acc_b"_a, "q_joints"_a, "v_joints"_a, "command"_a,
          "ground_truth"_a.none())
      .def(
          "run_ticks",
          [](ControlStack& self, nb::capsule plant, const nb::ndarray<const double, nb::shape<-1, 3>, nb::c_contig,
                                                                      nb::device::cpu>& commands) {
            bool diverged = false;
            const Plant& target = plant_of(plant);
            const double* rows = commands.data();
            const int n = static_cast<int>(commands.shape(0));
            int ticks = 0;
            {
              // The step touches no Python object (MuJoCo's warnings are collected in C++): other
              // Python threads run meanwhile.
              nb::gil_scoped_release release;
              ticks = self.run_ticks(target, rows, n, diverged);
            }
            return nb::make_tuple(ticks, diverged);
          },
          "plant"_a, "commands"_a)
      .def_ro("last_run_ticks", &ControlStack::last_run_ticks)
      .def(
          "env_step",
          [](ControlStack& self, nb::capsule plant, const Feet2& residual, const StepCommands& commands,
             const StepRows& rows, int truth_column, const std::optional<StepNoise>& noise, bool observe,
             const std::optional<StepObs>& obs, const StepReadout& readout) {
            const Plant& target = plant_of(plant);
            EnvStep step = env_step_of(residual, commands, rows, truth_column, noise, observe, obs, readout);
            {
              nb::gil_scoped_release release;  // touches no Python object (as run_ticks)
              self.env_step(target, step);
            }
            return env_step_result(self, step);
          },
          "plant"_a, "residual"_a, "commands"_a, "rows"_a, "truth_column"_a, "noise"_a.none(), "observe"_a,
          "obs"_a.none(), "readout"_a)
      .def(
          "plant_tick_begin",
          [](ControlStack& self, nb::capsule plant, const Vec3& command) {
            return self.plant_tick_begin(plant_of(plant), command);
          },
          "plant"_a, "command"_a)
      .def(
          "plant_tick_end", [](ControlStack& self, nb::capsule plant) { return self.plant_tick_end(plant_of(plant)); },
          "plant"_a)
      .def("events",
           [](const ControlStack& self) { return nb::make_tuple(self.commands_clipped, self.wbc.n_qp_failures); })
      .def(
          "mpc_problem_with",
          [](ControlStack& self, const Feet2& residual_xy) {
            // mpc_problem with the footstep residual residual_xy (a footstep expert's: zero).
            const Feet2 held = self.residual();
            self.set_footstep_residual(residual_xy);
            nb::tuple problem = mpc_problem_tuple(self);
            self.set_footstep_residual(held);
            return problem;
          },
          "residual_xy"_a)
      .def("mpc_problem", [](const ControlStack& self) { return mpc_problem_tuple(self); })
      .def(
          "push_solution",
          [](ControlStack& self, int release_tick, int solve_tick,
             const nb::ndarray<const double, nb::shape<-1, FORCE_DIM>, nb::c_contig, nb::device::cpu>& forces,
             const BoolRows& contacts, const Vec2& odom_xy, double yaw_ref, const Vec3& v_ref,
             const Feet2& heuristic_xy, const std::optional<Feet2>& footholds_xy, const Doubles2& states,
             const std::optional<Doubles2>& solution_footholds) {
            Pending p;
            p.release_tick = release_tick;
            p.solve_tick = solve_tick;
            for (std::size_t k = 0; k < forces.shape(0); ++k) {
              p.forces.emplace_back(Eigen::Map<const Vec12>(forces.data() + FORCE_DIM * k));
            }
            p.contacts = contact_rows(contacts);
            if (p.contacts.size() != p.forces.size()) {
              throw ValueError("push_solution: forces and contacts must have the same number of nodes");
            }
            p.odom_xy = odom_xy;
            p.yaw_ref = yaw_ref;
            p.v_ref = v_ref;
            p.heuristic_xy = heuristic_xy;
            p.has_footholds = footholds_xy.has_value();
            p.footholds_xy = footholds_xy ? *footholds_xy : Feet2::Zero();
            p.states.assign(states.data(), states.data() + states.size());
            if (solution_footholds) {
              p.footholds.assign(solution_footholds->data(), solution_footholds->data() + solution_footholds->size());
            }
            self.push_solution(std::move(p));
          },
          "release_tick"_a, "solve_tick"_a, "forces"_a, "contacts"_a, "odom_xy"_a, "yaw_ref"_a, "v_ref"_a,
          "heuristic_xy"_a, "footholds_xy"_a.none(), "states"_a, "solution_footholds"_a.none())
      .def("record_solve", &ControlStack::record_solve, "success"_a, "status"_a, "iterations"_a, "solve_time"_a)
      .def(
          "set_linear_mpc",
          [](ControlStack& self, LinearMPC* mpc, int latency_ticks, bool latency_measured) {
            self.set_linear_mpc(mpc, latency_ticks, latency_measured);
          },
          "mpc"_a.none(), "latency_ticks"_a, "latency_measured"_a, nb::keep_alive<1, 2>())
      .def(
          "set_ddp_mpc",
          [](ControlStack& self, ddp::NonlinearMPC* mpc, int latency_ticks, bool latency_measured) {
            self.set_ddp_mpc(mpc, latency_ticks, latency_measured);
          },
          "mpc"_a.none(), "latency_ticks"_a, "latency_measured"_a, nb::keep_alive<1, 2>())
      .def(
          "set_footstep_expert",
          [](ControlStack& self, ddp::NonlinearMPC* expert, double reach_limit) {
            self.set_footstep_expert(expert, reach_limit);
          },
          "expert"_a.none(), "reach_limit"_a, nb::keep_alive<1, 2>())
      .def("expert_decision",
           [](const ControlStack& self) -> nb::object {
             // controllers.stack.FootstepDecision's fields, or None before the first decision.
             if (!self.has_expert_decision) {
               return nb::none();
             }
             const FootstepDecision& d = self.expert_decision;
             const Eigen::Matrix<bool, N_LEGS, 1> valid = Eigen::Map<const Eigen::Matrix<bool, N_LEGS, 1>>(d.valid.data());
             return nb::make_tuple(d.residual_xy, valid, d.touchdown_xy, d.heuristic_xy, d.landing);
           })
      .def_prop_ro("solves_mpc", &ControlStack::solves_mpc)
      .def("python_mpc_due", &ControlStack::python_mpc_due)
      .def("applied", [](const ControlStack& self) { return applied_tuple(self); })
      .def("plan",
           [](const ControlStack& self) {
             // The fields of controllers.stack.CorePlan in one call (snapshots read them every logged step):
             // (tick, odom_xy, odom_yaw, contacts, heuristic_targets_o, opt_targets_o, opt_valid,
             // feet_desired_o, forces_mpc_h, forces_wbc_h or None before a tick, applied or None).
             const Contacts& now = self.gait.contacts_now();
             const Eigen::Matrix<bool, N_LEGS, 1> contacts = Eigen::Map<const Eigen::Matrix<bool, N_LEGS, 1>>(now.data());
             const Eigen::Matrix<bool, N_LEGS, 1> valid =
                 Eigen::Map<const Eigen::Matrix<bool, N_LEGS, 1>>(self.opt_valid.data());
             nb::object f_qp = nb::none();
             if (self.tick_index > 0) {
               f_qp = nb::cast(Vec12(self.wbc.output().f_qp));
             }
             return nb::make_tuple(self.tick_index, self.odom_xy, self.odom_yaw, contacts, self.heuristic_targets_o,
                                   self.opt_targets_o, valid, self.swing.pos, self.last_forces, f_qp,
                                   applied_tuple(self));
           })
      .def(
          "set_foothold_regions",
          [](ControlStack& self, const std::optional<Doubles3>& vertices, const std::vector<int>& counts) {
            if (!vertices) {
              self.clear_foothold_regions();
              return;
            }
            if (vertices->shape(2) != 2 || vertices->shape(0) != counts.size()) {
              throw ValueError("set_foothold_regions: vertices (R, K, 2) and R counts expected");
            }
            self.set_foothold_regions(std::vector<double>(vertices->data(), vertices->data() + vertices->size()), counts,
                                      static_cast<int>(vertices->shape(1)));
          },
          "vertices"_a.none(), "counts"_a)
      .def("foothold_regions",
           [](const ControlStack& self) -> nb::object {
             if (!self.has_regions) {
               return nb::none();
             }
             const int r = static_cast<int>(self.region_counts.size()), k = self.region_max_vertices;
             Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> v(r, 2 * k);
             std::copy(self.region_vertices.begin(), self.region_vertices.end(), v.data());
             return nb::make_tuple(v, self.region_counts);
           })
      .def("drop_optimised_footholds", &ControlStack::drop_optimised_footholds)
      .def_ro("tick_index", &ControlStack::tick_index)
      .def("mpc_due", &ControlStack::mpc_due)
      .def("mpc_state",
           [](const ControlStack& self) {
             // What ControlStack._mpc_problem reads: filtered inputs, gait row, odometry, feet, v_avg.
             return nb::make_tuple(self.mpc_input, self.gait.row, self.odom_xy, self.odom_yaw, self.swing.pos,
                                   self.estimator.estimate().base_linvel_h_avg);
           })
      .def("counters",
           [](const ControlStack& self) {
             // ControlStack.info()'s counters as a dict, without the rest of state() (read at every
             // env step); its keys made once.
             static const std::array<nb::handle, 14> keys = [] {
               const char* names[] = {"tick_index",    "applied_solve_tick", "mpc_status",       "mpc_iterations",
                                      "mpc_solves",    "mpc_failures",       "mpc_solve_time",   "wbc_status",
                                      "wbc_iterations", "wbc_failures",      "commands_clipped", "footstep_fallbacks",
                                      "footstep_offset_sum", "footstep_offset_count"};
               std::array<nb::handle, 14> out;
               for (std::size_t i = 0; i < out.size(); ++i) {
                 out[i] = PyUnicode_InternFromString(names[i]);  // kept for the process's lifetime
               }
               return out;
             }();
             nb::dict d;
             d[keys[0]] = self.tick_index;
             d[keys[1]] = self.applied_solve_tick;
             d[keys[2]] = self.last_mpc_status;
             d[keys[3]] = self.last_mpc_iterations;
             d[keys[4]] = self.mpc_solves;
             d[keys[5]] = self.mpc_failures;
             d[keys[6]] = self.last_mpc_solve_time;
             d[keys[7]] = self.last_wbc_status;
             d[keys[8]] = self.last_wbc_iterations;
             d[keys[9]] = self.wbc_failures;
             d[keys[10]] = self.commands_clipped;
             d[keys[11]] = self.footstep_fallbacks;
             d[keys[12]] = self.footstep_offset_sum;
             d[keys[13]] = self.footstep_offset_count;
             return d;
           })
      .def("state",
           [](const ControlStack& self) {
             nb::dict d;
             d["tick_index"] = self.tick_index;
             d["odom_xy"] = self.odom_xy;
             d["odom_yaw"] = self.odom_yaw;
             d["gait_row"] = self.gait.row;
             d["swing_pos"] = self.swing.pos;
             d["heuristic_targets_o"] = self.heuristic_targets_o;
             d["opt_targets_o"] = self.opt_targets_o;
             d["opt_valid"] = self.opt_valid;
             d["opt_solve_tick"] = self.opt_solve_tick;
             d["last_forces"] = self.last_forces;
             d["applied_solve_tick"] = self.applied_solve_tick;
             d["wbc_failures"] = self.wbc_failures;
             d["commands_clipped"] = self.commands_clipped;
             d["last_clipped_command"] = self.last_clipped_command;
             d["footstep_fallbacks"] = self.footstep_fallbacks;
             d["footstep_offset_sum"] = self.footstep_offset_sum;
             d["footstep_offset_count"] = self.footstep_offset_count;
             d["last_wbc_status"] = self.last_wbc_status;
             d["last_wbc_iterations"] = self.last_wbc_iterations;
             d["has_mpc_input"] = self.has_mpc_input;
             d["mpc_solves"] = self.mpc_solves;
             d["mpc_failures"] = self.mpc_failures;
             d["last_mpc_status"] = self.last_mpc_status;
             d["last_mpc_iterations"] = self.last_mpc_iterations;
             d["last_mpc_solve_time"] = self.last_mpc_solve_time;
             d["mpc_input"] = self.mpc_input;
             return d;
           })
      .def(
          "footstep_features",
          [](const ControlStack& self, const Vec3& command) {
            // The fields of controllers.stack.FootstepFeatures, in order.
            const FootstepFeatures f = self.footstep_features(command);
            const int rows = static_cast<int>(f.contacts_ahead.size());
            Eigen::Matrix<bool, Eigen::Dynamic, N_LEGS, Eigen::RowMajor> ahead(rows, N_LEGS);
            for (int k = 0; k < rows; ++k) {
              for (int i = 0; i < N_LEGS; ++i) {
                ahead(k, i) = f.contacts_ahead[k][i];
              }
            }
            return nb::make_tuple(f.base_linvel_h, f.base_linvel_h_avg, f.base_rpy, f.base_angvel_h, f.base_height,
                                  f.command, f.gait_phase, ahead, f.time_to_touchdown, f.heuristic_h, f.feet_h);
          },
          "command"_a)
      .def(
          "write_footstep_observation",
          [](const ControlStack& self, const Vec3& command, const Eigen::Matrix<double, 8, 1>& prev_action,
             nb::ndarray<double, nb::shape<ControlStack::FOOTSTEP_OBS_DIM>, nb::c_contig, nb::device::cpu> out) {
            return self.write_footstep_observation(command, prev_action.data(), out.data());
          },
          "command"_a, "prev_action"_a, "out"_a)
      .def("estimate", [](const ControlStack& self) { return estimate_tuple(self.estimator.estimate()); })
      .def("wbc_output", [](const ControlStack& self) { return wbc_output_tuple(self.wbc.output()); })
      .def("set_timing", &ControlStack::set_timing, "on"_a)
      .def_prop_ro("timing", &ControlStack::timing)
      .def("block_times",
           [](const ControlStack& self) {
             const BlockTimes& t = self.block_times;
             return nb::make_tuple(t.estimator, t.planner_swing, t.mpc, t.ik, t.qp, t.total);
           })
      .def_prop_ro("wbc_qp_failures", [](const ControlStack& self) { return self.wbc.n_qp_failures; })
      .def_prop_ro(
          "gait", [](ControlStack& self) -> Gait& { return self.gait; }, nb::rv_policy::reference_internal)
      .def_prop_ro(
          "swing", [](ControlStack& self) -> SwingTrajectories& { return self.swing; },
          nb::rv_policy::reference_internal);
}
