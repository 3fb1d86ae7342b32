#include "estimator.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <utility>

namespace solo {

namespace {
constexpr double TWO_PI = 2.0 * M_PI;
}

Mat3 rotation_from_quat(const char* name, const Eigen::Vector4d& quat) {
  const double x = quat[0], y = quat[1], z = quat[2], w = quat[3];
  const double norm_sq = x * x + y * y + z * z + w * w;
  if (!(norm_sq > 1e-12)) {  // also catches NaN
    throw ValueError(std::string(name) + ": expected a non-zero finite quaternion (x y z w)");
  }
  return Eigen::Quaterniond(w, x, y, z).normalized().toRotationMatrix();
}

double fsum(const double* values, int n, int stride) {
  // Shewchuk's exact partial sums, rounded once at the end (the algorithm of Python's math.fsum).
  std::vector<double> partials;
  for (int k = 0; k < n; ++k) {
    double x = values[k * stride];
    std::size_t i = 0;
    for (double y : partials) {
      if (std::fabs(x) < std::fabs(y)) {
        std::swap(x, y);
      }
      const double hi = x + y;
      const double lo = y - (hi - x);
      if (lo != 0.0) {
        partials[i++] = lo;
      }
      x = hi;
    }
    partials.resize(i);
    partials.push_back(x);
  }
  double hi = 0.0;
  std::size_t m = partials.size();
  if (m > 0) {
    hi = partials[--m];
    double lo = 0.0;
    while (m > 0) {
      const double x = hi;
      const double y = partials[--m];
      hi = x + y;
      const double yr = hi - x;
      lo = y - yr;
      if (lo != 0.0) {
        break;
      }
    }
    // Round half to even across the remaining partials, as math.fsum does.
    if (m > 0 && ((lo < 0.0 && partials[m - 1] < 0.0) || (lo > 0.0 && partials[m - 1] > 0.0))) {
      const double y = lo * 2.0;
      const double x = hi + y;
      const double yr = x - hi;
      if (y == yr) {
        hi = x;
      }
    }
  }
  return hi;
}

Estimator::Estimator(std::shared_ptr<const RobotModel> robot, const EstimatorConfig& config, double dt,
                     int switch_window)
    : robot_(std::move(robot)), config_(config), dt_(dt), switch_window_(switch_window), data_(robot_) {
  if (!(0.0 < config.alpha_velocity_min && config.alpha_velocity_min <= 1.0)) {
    throw ValueError("alpha_velocity_min: expected in (0, 1], got " + std::to_string(config.alpha_velocity_min));
  }
  if (!(0.0 <= config.alpha_height && config.alpha_height < 1.0)) {
    throw ValueError("alpha_height: expected in [0, 1), got " + std::to_string(config.alpha_height));
  }
  if (config.min_contact_ticks < 1) {
    throw ValueError("min_contact_ticks: expected >= 1, got " + std::to_string(config.min_contact_ticks));
  }
  if (config.average_window < 1) {
    throw ValueError("average_window: expected >= 1, got " + std::to_string(config.average_window));
  }
  if (!(dt > 0.0)) {
    throw ValueError("dt: expected > 0 seconds, got " + std::to_string(dt));
  }
  if (switch_window < 0) {
    throw ValueError("switch_window: expected >= 0 ticks, got " + std::to_string(switch_window));
  }
  // Kinematics buffers: base at the origin, identity orientation, zero linear velocity.
  q_fk_.setZero();
  q_fk_[6] = 1.0;  // pin.neutral: quaternion x y z w = (0, 0, 0, 1)
  v_fk_.setZero();
  window_ = config.average_window;
  clear();
}

void Estimator::clear() {
  is_reset_ = false;
  yaw_offset_ = 0.0;
  vel_world_.setZero();
  height_ = 0.0;
  contact_ticks_.fill(0);
  has_prev_contacts_ = false;
  ticks_since_switch_ = 0;
  alpha_ = 1.0;
  n_kin_feet_ = 0;
  has_vel_kin_ = false;
  vel_kin_b_.setZero();
  ring_.assign(window_, Vec3::Zero());
  ring_index_ = 0;
  ring_count_ = 0;
  ring_sum_.setZero();
}

// ----------------------------------------------------------------------------------------
void Estimator::reset(const Measurement& measurement) {
  clear();
  const Mat3 rotation_imu = rotation_from_quat("imu_quat_xyzw", measurement.imu_quat_xyzw);
  const Vec3 rpy = matrix_to_rpy(rotation_imu);
  yaw_offset_ = rpy[2];
  q_fk_.tail<N_JOINTS>() = measurement.q_joints;
  data_.forward_kinematics(q_fk_);
  const Vec3 rz = rpy_to_matrix(rpy[0], rpy[1], 0.0).row(2).transpose();
  double sum = 0.0;
  for (int i = 0; i < N_LEGS; ++i) {
    sum += config_.foot_radius - rz.dot(data_.update_foot_placement(i));
  }
  height_ = sum / N_LEGS;
  is_reset_ = true;
}

const EstimatedState& Estimator::update(const Measurement& measurement, const Contacts& contacts,
                                        const GroundTruth* ground_truth) {
  if (!is_reset_) {
    throw std::runtime_error("Estimator.update called before reset(measurement)");
  }
  if (config_.ground_truth) {
    if (ground_truth == nullptr) {
      throw ValueError(
          "ground_truth: expected (base_pos_world, base_quat_xyzw, base_linvel_world, base_angvel_b) since "
          "config.ground_truth is set, got None");
    }
    // Validated before the counters change: a bad call changes nothing.
    rotation_from_quat("ground_truth.base_quat_xyzw", ground_truth->base_quat_xyzw);
    const std::pair<const char*, bool> finite[] = {
        {"base_pos_world", ground_truth->base_pos_world.allFinite()},
        {"base_quat_xyzw", ground_truth->base_quat_xyzw.allFinite()},
        {"base_linvel_world", ground_truth->base_linvel_world.allFinite()},
        {"base_angvel_b", ground_truth->base_angvel_b.allFinite()}};
    for (const auto& [name, ok] : finite) {
      if (!ok) {
        throw ValueError(std::string("ground_truth.") + name + ": expected finite values");
      }
    }
    update_contact_counters(contacts);
    return format_truth(*ground_truth, measurement);
  }

  const Mat3 rotation_imu = rotation_from_quat("imu_quat_xyzw", measurement.imu_quat_xyzw);
  update_contact_counters(contacts);  // after validation: a bad call changes nothing
  Vec3 rpy = matrix_to_rpy(rotation_imu);
  const double roll = rpy[0], pitch = rpy[1], yaw_imu = rpy[2];
  const double yaw = std::remainder(yaw_imu - yaw_offset_, TWO_PI);
  rpy[2] = yaw;
  const Mat3 rotation = rpy_to_matrix(roll, pitch, yaw);
  const double r00 = rotation(0, 0), r01 = rotation(0, 1), r02 = rotation(0, 2);
  const double r10 = rotation(1, 0), r11 = rotation(1, 1), r12 = rotation(1, 2);
  const double r20 = rotation(2, 0), r21 = rotation(2, 1), r22 = rotation(2, 2);

  // Leg kinematics of the counting feet, base at the origin (module docstring of estimator.py).
  const int min_ticks = config_.min_contact_ticks;
  int n_feet = 0;
  for (int i = 0; i < N_LEGS; ++i) {
    n_feet += contact_ticks_[i] >= min_ticks;
  }
  n_kin_feet_ = n_feet;
  double kx = 0.0, ky = 0.0, kz = 0.0;
  if (n_feet) {
    q_fk_.tail<N_JOINTS>() = measurement.q_joints;
    v_fk_.segment<3>(3) = measurement.imu_gyro_b;
    v_fk_.tail<N_JOINTS>() = measurement.v_joints;
    data_.forward_kinematics(q_fk_, v_fk_);
    double sx = 0.0, sy = 0.0, sz = 0.0, sh = 0.0;
    // The foot sphere rolls on the ground: the point at rest is its lowest point, not its
    // centre (the FOOT frame): v_rest = v_centre + ω_foot × (−radius ẑ_world).
    const double radius = config_.rolling_feet ? config_.foot_radius : 0.0;
    const double zx = -radius * r20, zy = -radius * r21, zz = -radius * r22;
    Vec3 linear, angular;
    for (int i = 0; i < N_LEGS; ++i) {
      if (contact_ticks_[i] < min_ticks) {
        continue;
      }
      data_.foot_velocity_lwa(i, linear, angular);
      double vx = linear[0], vy = linear[1], vz = linear[2];
      const double wx = angular[0], wy = angular[1], wz = angular[2];
      vx += wy * zz - wz * zy;
      vy += wz * zx - wx * zz;
      vz += wx * zy - wy * zx;
      const Vec3 p = data_.update_foot_placement(i);
      sx += vx;
      sy += vy;
      sz += vz;
      sh += r20 * p[0] + r21 * p[1] + r22 * p[2];
    }
    const double inv = -1.0 / n_feet;
    kx = sx * inv;
    ky = sy * inv;
    kz = sz * inv;  // v_kin_b, metres/second
    vel_kin_b_ = Vec3(kx, ky, kz);
    has_vel_kin_ = true;
    const double alpha_h = config_.alpha_height;
    height_ = alpha_h * height_ + (1.0 - alpha_h) * (config_.foot_radius + sh * inv);
  } else {
    has_vel_kin_ = false;
  }

  // Velocity complementary filter in the world frame.
  const double fx = measurement.imu_acc_b[0], fy = measurement.imu_acc_b[1], fz = measurement.imu_acc_b[2];
  const double dt = dt_;
  double vwx = vel_world_[0], vwy = vel_world_[1], vwz = vel_world_[2];
  vwx += (r00 * fx + r01 * fy + r02 * fz) * dt;
  vwy += (r10 * fx + r11 * fy + r12 * fz) * dt;
  vwz += (r20 * fx + r21 * fy + r22 * fz - config_.gravity) * dt;
  double alpha = 1.0;
  if (n_feet && ticks_since_switch_ >= switch_window_) {
    alpha = config_.alpha_velocity_min;
    const double beta = 1.0 - alpha;
    vwx = alpha * vwx + beta * (r00 * kx + r01 * ky + r02 * kz);
    vwy = alpha * vwy + beta * (r10 * kx + r11 * ky + r12 * kz);
    vwz = alpha * vwz + beta * (r20 * kx + r21 * ky + r22 * kz);
  }
  if (!std::isfinite(vwx + vwy + vwz + height_)) {
    // ValueError if a reading was not finite, else a breakdown of the filter itself.
    const std::pair<const char*, bool> finite[] = {{"imu_quat_xyzw", measurement.imu_quat_xyzw.allFinite()},
                                                   {"imu_gyro_b", measurement.imu_gyro_b.allFinite()},
                                                   {"imu_acc_b", measurement.imu_acc_b.allFinite()},
                                                   {"q_joints", measurement.q_joints.allFinite()},
                                                   {"v_joints", measurement.v_joints.allFinite()}};
    for (const auto& [name, ok] : finite) {
      if (!ok) {
        throw ValueError(std::string("measurement.") + name + ": expected finite values");
      }
    }
    throw ControllerError("estimator state is not finite after a finite measurement");
  }
  alpha_ = alpha;
  vel_world_ = Vec3(vwx, vwy, vwz);

  est_.base_rpy = rpy;
  est_.world_R_base = rotation;
  est_.base_linvel_b = Vec3(r00 * vwx + r10 * vwy + r20 * vwz, r01 * vwx + r11 * vwy + r21 * vwz,
                            r02 * vwx + r12 * vwy + r22 * vwz);
  const double c = std::cos(yaw), s = std::sin(yaw);
  const Vec3 vh(c * vwx + s * vwy, -s * vwx + c * vwy, vwz);
  est_.base_linvel_h = vh;
  est_.base_angvel_b = measurement.imu_gyro_b;
  est_.base_height = height_;
  est_.base_linvel_h_avg = push_average(vh);
  est_.q_joints = measurement.q_joints;
  est_.v_joints = measurement.v_joints;
  return est_;
}

// ----------------------------------------------------------------------------------------
void Estimator::update_contact_counters(const Contacts& contacts) {
  for (int i = 0; i < N_LEGS; ++i) {
    contact_ticks_[i] = contacts[i] ? contact_ticks_[i] + 1 : 0;
  }
  if (!has_prev_contacts_ || contacts != prev_contacts_) {  // the reset counts as one
    ticks_since_switch_ = 0;
  } else {
    ++ticks_since_switch_;
  }
  prev_contacts_ = contacts;
  has_prev_contacts_ = true;
}

Vec3 Estimator::push_average(const Vec3& sample) {
  int index = ring_index_;
  const Vec3 old = ring_[index];
  ring_[index] = sample;
  for (int k = 0; k < 3; ++k) {
    ring_sum_[k] += sample[k] - old[k];
  }
  ++index;
  if (index == window_) {
    index = 0;
    // Exact re-sum once per window so rounding errors cannot pile up.
    for (int k = 0; k < 3; ++k) {
      ring_sum_[k] = fsum(ring_[0].data() + k, window_, 3);
    }
  }
  ring_index_ = index;
  if (ring_count_ < window_) {
    ++ring_count_;
  }
  const double inv = 1.0 / ring_count_;
  return Vec3(ring_sum_[0] * inv, ring_sum_[1] * inv, ring_sum_[2] * inv);
}

const EstimatedState& Estimator::format_truth(const GroundTruth& truth, const Measurement& measurement) {
  const Mat3 rotation_true = rotation_from_quat("ground_truth.base_quat_xyzw", truth.base_quat_xyzw);
  Vec3 rpy = matrix_to_rpy(rotation_true);
  const double yaw = std::remainder(rpy[2] - yaw_offset_, TWO_PI);
  rpy[2] = yaw;
  const Mat3 rotation = rpy_to_matrix(rpy[0], rpy[1], rpy[2]);
  const Vec3 base_linvel_b = rotation_true.transpose() * truth.base_linvel_world;
  // Velocity in h: only the yaw-free part of the orientation matters, R_h = R_z(yaw).
  const double c = std::cos(yaw), s = std::sin(yaw);
  const Vec3 vw = rotation * base_linvel_b;
  const Vec3 vh(c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], vw[2]);
  alpha_ = 1.0;
  has_vel_kin_ = false;
  est_.base_rpy = rpy;
  est_.world_R_base = rotation;
  est_.base_linvel_b = base_linvel_b;
  est_.base_linvel_h = vh;
  est_.base_angvel_b = truth.base_angvel_b;
  est_.base_height = truth.base_pos_world[2];
  est_.base_linvel_h_avg = push_average(vh);
  est_.q_joints = measurement.q_joints;
  est_.v_joints = measurement.v_joints;
  return est_;
}

}  // namespace solo
