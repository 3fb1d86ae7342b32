// Shared sizes, Eigen types and errors of the native stack (mirrors controllers/config.py and
// controllers/robot.py conventions: pinocchio q (19) = [base pos, quat xyzw, joints],
// v (18) = [base linear (base frame), base angular (base frame), joints]).
#pragma once

#include <Eigen/Core>
#include <array>
#include <stdexcept>
#include <string>

namespace solo {

constexpr int N_LEGS = 4;
constexpr int N_JOINTS = 12;
constexpr int NQ = 7 + N_JOINTS;
constexpr int NV = 6 + N_JOINTS;
constexpr int FORCE_DIM = 3 * N_LEGS;  // the forces of one MPC node
// The centroidal state of the MPC: [CoM position, roll pitch yaw, CoM linear velocity, angular velocity].
constexpr int STATE_DIM = 12;

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Vec12 = Eigen::Matrix<double, 12, 1>;
using VecQ = Eigen::Matrix<double, NQ, 1>;
using VecV = Eigen::Matrix<double, NV, 1>;
using Mat3 = Eigen::Matrix3d;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using MatV = Eigen::Matrix<double, NV, NV>;
using Mat3V = Eigen::Matrix<double, 3, NV>;
// Row-major (4, 3) / (4, 2) arrays: the memory layout of the numpy arrays of the Python blocks.
using Feet3 = Eigen::Matrix<double, N_LEGS, 3, Eigen::RowMajor>;
using Feet2 = Eigen::Matrix<double, N_LEGS, 2, Eigen::RowMajor>;
using Contacts = std::array<bool, N_LEGS>;

// A bad input (shape, non-finite value): ValueError in Python, as in the Python blocks.
struct ValueError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// A numerical breakdown of the stack from finite inputs (controllers.errors.ControllerError in
// Python): a failed Cholesky solve, a non-finite filter state or torque. No fallback exists.
struct ControllerError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

}  // namespace solo
