// The one translation unit that includes pinocchio (it is the slow one to compile). Calls go
// through Eigen::VectorXd so that they use the instantiations compiled into libpinocchio_default.
#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/math/rpy.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/parsers/urdf.hpp>
#include <pinocchio/spatial/explog.hpp>

#include "robot.hpp"

namespace solo {

namespace {
constexpr auto LWA = pinocchio::LOCAL_WORLD_ALIGNED;
}

struct RobotModel::Impl {
  pinocchio::Model model;
  std::array<pinocchio::FrameIndex, N_LEGS> foot_frames{};
};

RobotModel::RobotModel(const std::string& urdf_path, const std::vector<std::string>& foot_frames,
                       const std::vector<std::string>& joint_names)
    : impl_(std::make_unique<Impl>()) {
  pinocchio::Model& model = impl_->model;
  pinocchio::urdf::buildModel(urdf_path, pinocchio::JointModelFreeFlyer(), model);
  if (model.nq != NQ || model.nv != NV) {
    throw ValueError("unexpected model size nq=" + std::to_string(model.nq) + " nv=" + std::to_string(model.nv) +
                     ", expected nq=" + std::to_string(NQ) + " nv=" + std::to_string(NV));
  }
  // names[0] is "universe", names[1] the free flyer.
  std::vector<std::string> names(model.names.begin() + 2, model.names.end());
  if (names != joint_names) {
    throw ValueError("unexpected joint order in the URDF " + urdf_path);
  }
  if (foot_frames.size() != N_LEGS) {
    throw ValueError("expected " + std::to_string(N_LEGS) + " foot frames, got " + std::to_string(foot_frames.size()));
  }
  for (int i = 0; i < N_LEGS; ++i) {
    if (!model.existFrame(foot_frames[i])) {
      throw ValueError("foot frame " + foot_frames[i] + " not in the URDF " + urdf_path);
    }
    impl_->foot_frames[i] = model.getFrameId(foot_frames[i]);
    foot_ids_[i] = static_cast<int>(impl_->foot_frames[i]);
  }
}

RobotModel::~RobotModel() = default;

double RobotModel::total_mass() const { return pinocchio::computeTotalMass(impl_->model); }

struct RobotData::Impl {
  explicit Impl(const pinocchio::Model& m) : data(m), q(m.nq), v(m.nv), jacobian(6, m.nv) {}
  pinocchio::Data data;
  Eigen::VectorXd q, v;
  pinocchio::Data::Matrix6x jacobian;
};

RobotData::RobotData(std::shared_ptr<const RobotModel> model)
    : model_(std::move(model)), impl_(std::make_unique<Impl>(model_->impl().model)) {
  mass_.setZero();
  nle_.setZero();
  gravity_.setZero();
}

RobotData::~RobotData() = default;

void RobotData::compute_all_terms(const VecQ& q, const VecV& v) {
  const pinocchio::Model& model = model_->impl().model;
  impl_->q = q;
  impl_->v = v;
  pinocchio::computeAllTerms(model, impl_->data, impl_->q, impl_->v);
  // pinocchio fills the upper triangle; the Python binding returns the symmetric matrix.
  mass_ = impl_->data.M;
  mass_.triangularView<Eigen::StrictlyLower>() = mass_.transpose();
  nle_ = impl_->data.nle;
}

void RobotData::foot_jacobian_lwa(int leg, Mat3V& out) {
  const pinocchio::Model& model = model_->impl().model;
  impl_->jacobian.setZero();
  pinocchio::getFrameJacobian(model, impl_->data, model_->impl().foot_frames[leg], LWA, impl_->jacobian);
  out = impl_->jacobian.topRows<3>();
}

Vec3 RobotData::foot_translation(int leg) const {
  return impl_->data.oMf[model_->impl().foot_frames[leg]].translation();
}

Vec3 RobotData::foot_classical_acceleration_lwa(int leg) const {
  const pinocchio::Model& model = model_->impl().model;
  return pinocchio::getFrameClassicalAcceleration(model, impl_->data, model_->impl().foot_frames[leg], LWA).linear();
}

const VecV& RobotData::generalized_gravity(const VecQ& q) {
  const pinocchio::Model& model = model_->impl().model;
  impl_->q = q;
  gravity_ = pinocchio::computeGeneralizedGravity(model, impl_->data, impl_->q);
  return gravity_;
}

void RobotData::forward_kinematics(const VecQ& q) {
  impl_->q = q;
  pinocchio::forwardKinematics(model_->impl().model, impl_->data, impl_->q);
}

void RobotData::forward_kinematics(const VecQ& q, const VecV& v) {
  impl_->q = q;
  impl_->v = v;
  pinocchio::forwardKinematics(model_->impl().model, impl_->data, impl_->q, impl_->v);
}

void RobotData::foot_velocity_lwa(int leg, Vec3& linear, Vec3& angular) const {
  const pinocchio::Model& model = model_->impl().model;
  const pinocchio::Motion motion =
      pinocchio::getFrameVelocity(model, impl_->data, model_->impl().foot_frames[leg], LWA);
  linear = motion.linear();
  angular = motion.angular();
}

Vec3 RobotData::update_foot_placement(int leg) {
  const pinocchio::Model& model = model_->impl().model;
  return pinocchio::updateFramePlacement(model, impl_->data, model_->impl().foot_frames[leg]).translation();
}

Mat3 rpy_to_matrix(double roll, double pitch, double yaw) { return pinocchio::rpy::rpyToMatrix(roll, pitch, yaw); }

Vec3 matrix_to_rpy(const Mat3& rotation) { return pinocchio::rpy::matrixToRpy(rotation); }

Vec3 log3(const Mat3& rotation) { return pinocchio::log3(rotation); }

}  // namespace solo
