// State estimator: complementary filters fusing the IMU and leg kinematics; mirrors
// controllers/estimator.py block for block (see that module for frames and the filter scheme).
#pragma once

#include <memory>
#include <vector>

#include "common.hpp"
#include "robot.hpp"

namespace solo {

// controllers.config.EstimatorConfig (+ the robot's foot radius, controllers.robot.FOOT_RADIUS).
struct EstimatorConfig {
  double alpha_velocity_min, alpha_height;
  int min_contact_ticks, average_window;
  bool ground_truth, rolling_feet;
  double foot_radius;  // metres
  double gravity;      // metres/second², controllers.config.GRAVITY
};

// controllers.estimator.Measurement
struct Measurement {
  Eigen::Vector4d imu_quat_xyzw;
  Vec3 imu_gyro_b, imu_acc_b;
  Vec12 q_joints, v_joints;
};

// controllers.estimator.GroundTruth
struct GroundTruth {
  Vec3 base_pos_world;
  Eigen::Vector4d base_quat_xyzw;
  Vec3 base_linvel_world, base_angvel_b;
};

// controllers.estimator.EstimatedState
struct EstimatedState {
  Vec3 base_rpy;
  Mat3 world_R_base;
  Vec3 base_linvel_b, base_linvel_h, base_angvel_b;
  double base_height = 0.0;
  Vec3 base_linvel_h_avg;
  Vec12 q_joints, v_joints;
};

class Estimator {
 public:
  Estimator(std::shared_ptr<const RobotModel> robot, const EstimatorConfig& config, double dt, int switch_window);

  void reset(const Measurement& measurement);
  // ground_truth: required (and returned formatted) in ground-truth mode, ignored otherwise.
  const EstimatedState& update(const Measurement& measurement, const Contacts& contacts,
                               const GroundTruth* ground_truth);

  double alpha_velocity() const { return alpha_; }
  int n_kinematic_feet() const { return n_kin_feet_; }
  bool has_kinematic_velocity() const { return has_vel_kin_; }
  const Vec3& base_linvel_kin_b() const { return vel_kin_b_; }
  const EstimatedState& estimate() const { return est_; }
  const EstimatorConfig& config() const { return config_; }

 private:
  void clear();
  void update_contact_counters(const Contacts& contacts);
  Vec3 push_average(const Vec3& sample);
  const EstimatedState& format_truth(const GroundTruth& truth, const Measurement& measurement);

  std::shared_ptr<const RobotModel> robot_;
  EstimatorConfig config_;
  double dt_;
  int switch_window_;
  RobotData data_;
  VecQ q_fk_;  // base at the origin, identity orientation
  VecV v_fk_;  // zero base linear velocity
  int window_;

  bool is_reset_ = false;
  double yaw_offset_ = 0.0;
  Vec3 vel_world_;
  double height_ = 0.0;
  std::array<int, N_LEGS> contact_ticks_{};
  bool has_prev_contacts_ = false;
  Contacts prev_contacts_{};
  int ticks_since_switch_ = 0;
  double alpha_ = 1.0;
  int n_kin_feet_ = 0;
  bool has_vel_kin_ = false;
  Vec3 vel_kin_b_;
  std::vector<Vec3> ring_;
  int ring_index_ = 0;
  int ring_count_ = 0;
  Vec3 ring_sum_;
  EstimatedState est_;
};

// Rotation (3, 3) of a quaternion x y z w, normalised; ValueError for a zero or non-finite one.
Mat3 rotation_from_quat(const char* name, const Eigen::Vector4d& quat_xyzw);
// math.fsum: the correctly rounded sum of values[0], values[stride], ... (n values).
double fsum(const double* values, int n, int stride);

}  // namespace solo
