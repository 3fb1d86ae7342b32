// The pinocchio model of Solo-12 and the few pinocchio calls the stack makes (controllers/robot.py,
// the pinocchio parts of controllers/wbc.py and controllers/estimator.py). Only
// robot_pinocchio.cpp includes pinocchio: every other file sees these plain Eigen interfaces.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "common.hpp"

namespace solo {

// The model, built once from the URDF the Python RobotModel loads (immutable).
class RobotModel {
 public:
  // foot_frames: FOOT frame names, leg order FL FR HL HR; joint_names: the expected joint order.
  RobotModel(const std::string& urdf_path, const std::vector<std::string>& foot_frames,
             const std::vector<std::string>& joint_names);
  ~RobotModel();
  RobotModel(const RobotModel&) = delete;
  RobotModel& operator=(const RobotModel&) = delete;

  const std::array<int, N_LEGS>& foot_frame_ids() const { return foot_ids_; }
  double total_mass() const;

  struct Impl;
  const Impl& impl() const { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
  std::array<int, N_LEGS> foot_ids_{};
};

// One pinocchio Data (mutable buffers) of a model, with the calls of the Python blocks.
class RobotData {
 public:
  explicit RobotData(std::shared_ptr<const RobotModel> model);
  ~RobotData();
  RobotData(const RobotData&) = delete;
  RobotData& operator=(const RobotData&) = delete;

  // --- WBC (pin.computeAllTerms and what reads it)
  // crba + nonLinearEffects + computeJointJacobians + forwardKinematics(q, v, a = 0).
  void compute_all_terms(const VecQ& q, const VecV& v);
  const MatV& mass_matrix() const { return mass_; }  // symmetric, as pin.computeAllTerms in Python
  const VecV& nonlinear_effects() const { return nle_; }
  // pin.getFrameJacobian(model, data, foot, LOCAL_WORLD_ALIGNED)[:3]; refreshes the foot placement.
  void foot_jacobian_lwa(int leg, Mat3V& out);
  Vec3 foot_translation(int leg) const;  // data.oMf[foot].translation
  // pin.getFrameClassicalAcceleration(model, data, foot, LOCAL_WORLD_ALIGNED).linear
  Vec3 foot_classical_acceleration_lwa(int leg) const;
  // pin.computeGeneralizedGravity(model, data, q)
  const VecV& generalized_gravity(const VecQ& q);

  // --- estimator
  void forward_kinematics(const VecQ& q);                  // pin.forwardKinematics(model, data, q)
  void forward_kinematics(const VecQ& q, const VecV& v);   // pin.forwardKinematics(model, data, q, v)
  // pin.getFrameVelocity(model, data, foot, LOCAL_WORLD_ALIGNED): (linear, angular)
  void foot_velocity_lwa(int leg, Vec3& linear, Vec3& angular) const;
  Vec3 update_foot_placement(int leg);  // pin.updateFramePlacement(model, data, foot).translation

  struct Impl;

 private:
  std::shared_ptr<const RobotModel> model_;
  std::unique_ptr<Impl> impl_;
  MatV mass_;
  VecV nle_;
  VecV gravity_;
};

// Rotations exactly as pinocchio computes them (pin.rpy.rpyToMatrix / matrixToRpy, pin.log3).
Mat3 rpy_to_matrix(double roll, double pitch, double yaw);
Vec3 matrix_to_rpy(const Mat3& rotation);
Vec3 log3(const Mat3& rotation);

}  // namespace solo
