// Contact schedule, footstep heuristic and swing-foot trajectories; mirror controllers/gait.py,
// controllers/footsteps.py and controllers/swing.py block for block (same names, same arithmetic).
#pragma once

#include <optional>
#include <vector>

#include "common.hpp"

namespace solo {

// ------------------------------------------------------------------ gait.py
class Gait {
 public:
  // pattern: rows of stance flags (one per MPC period), columns FL FR HL HR; dt: seconds per row.
  Gait(const std::vector<Contacts>& pattern, double dt);

  void reset() { row = 0; }
  void advance() { row = (row + 1) % n_rows(); }
  const Contacts& contacts_now() const { return table_[row]; }
  Contacts horizon_row(int k) const { return table_[(row + k) % n_rows()]; }
  // (elapsed, duration) of each foot's current phase, seconds.
  void phase(double time_in_row, Eigen::Vector4d& elapsed, Eigen::Vector4d& duration) const;
  Eigen::Vector4i rows_until_touchdown() const;
  Eigen::Vector4d stance_duration() const;
  int n_rows() const { return static_cast<int>(table_.size()); }
  double dt() const { return dt_; }

  int row = 0;

 private:
  std::vector<Contacts> table_;
  std::vector<Eigen::Vector4i> rows_since_, rows_length_;
  double dt_;
};

// ------------------------------------------------------------------ footsteps.py
// controllers.config.PlannerConfig (+ GRAVITY of eq. 11).
struct PlannerConfig {
  double k_feedback, max_offset;
  Feet2 shoulders_xy;
  double h_ref;
  double gravity;
  double foothold_inset = 0.0;  // metres, PlannerConfig.foothold.inset: targets kept this far inside a region
};

// controllers.footholds.RegionSet: a period's foothold regions (convex, counter-clockwise, in h)
// as half-planes n·p <= c - margin, padded to K edges, with the meeting points of each region's
// edge lines that lie in it; project() moves a point to the nearest margin-safe point of a region.
class RegionSet {
 public:
  RegionSet() = default;
  // vertices (R, K, 2) row-major, padded; counts (R) vertices of each region; margin metres.
  RegionSet(const std::vector<double>& vertices, const std::vector<int>& counts, int max_vertices, double margin);
  bool empty() const { return n_regions_ == 0; }
  // Moves (x, y) to the nearest margin-safe point (first nearest region, first nearest candidate);
  // returns the region's index, or -1 (the point kept) when no region can hold it.
  int project(double& x, double& y) const;
  // Edges per region (K, padded) and the half-plane n·p <= c - margin of edge e of region r
  // (padding edges: zero normal, a huge offset; never active).
  int edges() const { return k_; }
  double normal_x(int r, int e) const { return nx_[r * k_ + e]; }
  double normal_y(int r, int e) const { return ny_[r * k_ + e]; }
  double shrunk_offset(int r, int e) const { return c_[r * k_ + e]; }

 private:
  int n_regions_ = 0, k_ = 0, n_pairs_ = 0;
  std::vector<double> nx_, ny_, c_;  // (R * K) outward unit normals and shrunk offsets
  std::vector<double> corner_x_, corner_y_;  // (R * P) feasible meeting points (NaN: none)
};

// Base xy displacement and yaw after t seconds at v_ref = (vx, vy, wz) (an arc).
void base_displacement(const Vec3& v_ref, double t, double& dx, double& dy, double& yaw);

class FootstepPlanner {
 public:
  FootstepPlanner(const PlannerConfig& config, const Eigen::Vector4d& stance_duration);

  // The offsets from the shoulders of eq. 11 plus residual_xy (nullptr: none), clamped to
  // max_offset per axis last, so that no residual moves a target beyond it.
  Feet2 heuristic_offsets(const Vec3& v_avg_h, const Vec3& v_ref, const Feet2* residual_xy) const;
  Feet2 heuristic_offsets(const Vec3& v_avg_h, const Vec3& v_ref) const {
    return heuristic_offsets(v_avg_h, v_ref, nullptr);
  }
  // Touchdown points xy (4, 2) in h, landing time_to_touchdown (4,) seconds from now.
  // regions: the foothold map's (projected onto), or nullptr / empty for none.
  Feet2 touchdown_targets(const Eigen::Vector4d& time_to_touchdown, const Vec3& v_avg_h, const Vec3& v_ref,
                          const Feet2* residual_xy, const RegionSet* regions = nullptr) const;
  Feet2 shoulders_at(const Eigen::Vector4d& t, const Vec3& v_ref) const;
  // Contact points (N, 4, 3) in h for MPC nodes starting now, row-major into `out` (N * 12).
  void horizon_footholds(const std::vector<Contacts>& contacts, const Feet2& stance_feet_xy, double node_dt,
                         const Vec3& v_avg_h, const Vec3& v_ref, const Feet2* residual_xy, double* out,
                         const RegionSet* regions = nullptr) const;
  const PlannerConfig& config() const { return config_; }

 private:
  Feet2 targets_at(const Eigen::Vector4d& t, const Feet2& offsets, const Vec3& v_ref) const;
  // Foot i's row of targets_at.
  void target_at(int i, double t, const Feet2& offsets, const Vec3& v_ref, double& x, double& y) const;

  PlannerConfig config_;
  Eigen::Vector4d stance_duration_;
  double centrifugal_gain_;
};

// controllers.mpc.base.reference_states: x_ref (n_nodes, 12) row-major into `out`, nodes 1..N in h.
void reference_states(const Vec3& v_ref, int n_nodes, double dt, const Vec3& com_offset, double com_height,
                      double* out);

// ------------------------------------------------------------------ swing.py
// controllers.config.SwingConfig
struct SwingConfig {
  double apex_height, horizontal_margin, freeze_before_touchdown;
};

using Quintic = std::array<double, 6>;
Quintic quintic_coefficients(double p0, double v0, double a0, double pf, double tau);
void quintic_eval(const Quintic& c, double s, double& p, double& v, double& a);
void bump(double t, double duration, double height, double& z, double& dz, double& ddz);

class SwingTrajectories {
 public:
  SwingTrajectories(const SwingConfig& config, double ground_z);

  void reset(const Feet2& feet_xy);
  void update(const Contacts& swing, const Eigen::Vector4d& elapsed, const Eigen::Vector4d& duration,
              const Feet2& targets_xy, double dt);

  Feet3 pos, vel, acc;  // odometry frame o

 private:
  SwingConfig config_;
  double ground_z_;
  std::array<std::optional<std::array<Quintic, 2>>, N_LEGS> coeffs_;
  std::array<double, N_LEGS> coeff_t0_{};
};

}  // namespace solo
