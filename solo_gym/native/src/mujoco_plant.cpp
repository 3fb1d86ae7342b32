// The simulator side of the native env step: MuJoCo stepped from C++ under the motor-board PD,
// exactly as solo_gym.model.Physics.step_pd and solo_gym.conversions.measurement_from_physics do
// from Python. The control stack sees it only through the Plant callbacks (controllers/native/src/
// stack.hpp): the stack's native code knows nothing of MuJoCo.
#include <mujoco/mujoco.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/tuple.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <tuple>
#include <mutex>
#include <optional>
#include <vector>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "plant.h"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

constexpr int N_JOINTS = 12;
// One tick's sensor noise (solo_gym.perturbations.SensorNoiseHook.NOISE_DIM): orientation 3,
// gyro 3, accelerometer 3, encoder positions 12, encoder velocities 12, already scaled.
constexpr int NOISE_DIM = 3 + 3 + 3 + N_JOINTS + N_JOINTS;
constexpr std::size_t MAX_WARNINGS = 16;  // kept per plant; the rest are counted
constexpr int OBS_SENSORS = 4 + 3 + N_JOINTS + N_JOINTS;  // quaternion, gyro, encoders of the observation
constexpr int READOUT_SIZE = SOLO_PLANT_READOUT_SIZE;  // solo_gym.plant.Readout

// MuJoCo's warnings while the plant steps: collected here, not handed to the process's handler
// (solo_gym.mujoco_log routes them to Python logging, a call into Python from inside the native
// step); the plant's owner reports them after the call (MujocoPlant.take_warnings). The handler
// is swapped in for each actuation, process-wide, while any thread is actuating.
std::mutex warning_mutex;
int actuating = 0;
void (*saved_warning_handler)(const char*) = nullptr;
thread_local std::vector<std::string>* warning_sink = nullptr;
thread_local int* warning_overflow = nullptr;

void collect_warning(const char* message) {
  if (warning_sink == nullptr) {
    return;  // another thread's MuJoCo call while a plant actuates: dropped
  }
  if (warning_sink->size() < MAX_WARNINGS) {
    warning_sink->emplace_back(message);
  } else {
    ++*warning_overflow;
  }
}

// Collect MuJoCo's warnings into ``sink`` for this object's lifetime (this thread).
class CollectWarnings {
 public:
  CollectWarnings(std::vector<std::string>& sink, int& overflow) {
    warning_sink = &sink;
    warning_overflow = &overflow;
    std::lock_guard<std::mutex> lock(warning_mutex);
    if (actuating++ == 0) {
      saved_warning_handler = mju_user_warning;
      mju_user_warning = collect_warning;
    }
  }
  ~CollectWarnings() {
    {
      std::lock_guard<std::mutex> lock(warning_mutex);
      if (--actuating == 0) {
        mju_user_warning = saved_warning_handler;
      }
    }
    warning_sink = nullptr;
    warning_overflow = nullptr;
  }
  CollectWarnings(const CollectWarnings&) = delete;
  CollectWarnings& operator=(const CollectWarnings&) = delete;
};

// The tops of a field near a base as convex regions in frame h (solo_gym.terrain.FootholdMap.regions_h,
// bit for bit): each top (x_min, y_min, x_max, y_max) of the n ``rects``, in the layout's order,
// clipped to the window [bx - half, bx + half] x [by - half, by + half]; those left non-empty as
// their 4 corners counter-clockwise relative to the base, rotated by R(-yaw) ((c, s) = cos, sin of
// the yaw) and shifted by (ex, ey), written to the first m rows of ``out`` (room for n, 4, 2). Returns m.
int clipped_regions(const double* rects, std::size_t n, double* out, double bx, double by, double half, double c,
                    double s, double ex, double ey) {
  const double* r = rects;
  double* o = out;
  const double lo_x = bx - half, lo_y = by - half, hi_x = bx + half, hi_y = by + half;
  int m = 0;
  for (std::size_t i = 0; i < n; ++i, r += 4) {
    // The same comparisons as the Python reference.
    const double x0 = lo_x > r[0] ? lo_x : r[0], y0 = lo_y > r[1] ? lo_y : r[1];
    const double x1 = hi_x < r[2] ? hi_x : r[2], y1 = hi_y < r[3] ? hi_y : r[3];
    if (x1 > x0 && y1 > y0) {
      const double corners[8] = {x0 - bx, y0 - by, x1 - bx, y0 - by, x1 - bx, y1 - by, x0 - bx, y1 - by};
      for (int k = 0; k < 8; k += 2) {
        const double x = corners[k], y = corners[k + 1];
        *o++ = x * c + y * s + ex;  // no fused multiply-add (-ffp-contract=off)
        *o++ = y * c - x * s + ey;
      }
      ++m;
    }
  }
  return m;
}

class MujocoPlant {
 public:
  // Sensor addresses in sensordata, quaternion first (wxyz), then gyro, accelerometer, encoders.
  MujocoPlant(std::uintptr_t model_address, std::uintptr_t data_address, const std::array<int, 5>& sensor_adr,
              const nb::ndarray<const double, nb::shape<N_JOINTS>, nb::c_contig, nb::device::cpu>& kp,
              const nb::ndarray<const double, nb::shape<N_JOINTS>, nb::c_contig, nb::device::cpu>& kd,
              int n_substeps, const std::array<int, 3>& divergence_warnings)
      : model_(reinterpret_cast<const mjModel*>(model_address)),
        data_(reinterpret_cast<mjData*>(data_address)),
        sensor_adr_(sensor_adr),
        n_substeps_(n_substeps),
        warnings_(divergence_warnings) {
    if (n_substeps < 1) {
      throw std::invalid_argument("n_substeps must be a positive integer, got " + std::to_string(n_substeps));
    }
    if (model_->nu != N_JOINTS) {
      throw std::invalid_argument("expected 12 actuators, got " + std::to_string(model_->nu));
    }
    for (int i = 0; i < N_JOINTS; ++i) {
      kp_[i] = kp(i);
      kd_[i] = kd(i);
    }
    baseline_ = warning_count();
    plant_ = solo_plant{this, &MujocoPlant::measure, &MujocoPlant::actuate, nullptr, &MujocoPlant::open_step,
                        &MujocoPlant::close_step};
  }

  nb::capsule capsule() { return nb::capsule(&plant_, SOLO_PLANT_CAPSULE); }

  // Start an env step on a plant kept from step to step: the PD gains as the model holds them now
  // (solo_gym.model.Physics.set_gains writes biasprm = -kp, -kd), the divergence baseline of now,
  // the readings recorded into ``rows`` (record()), ``noise`` added (add_noise(); None: clean
  // readings) and, with ``observe``, the tick statistics taken (observe() named the feet before).
  void begin_step(nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu> rows, int truth_column,
                  std::optional<nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>> noise,
                  bool observe) {
    if (noise.has_value() && noise->shape(1) != NOISE_DIM) {
      throw std::invalid_argument("begin_step: expected rows of " + std::to_string(NOISE_DIM) +
                                  " noise values, got " + std::to_string(noise->shape(1)));
    }
    // The inputs: logged by the caller (solo_gym.stack_replay).
    const solo_plant_step step = solo_plant_step_of(rows, truth_column, noise, observe);
    const char* error = nullptr;
    if (open_step(this, &step, &error) != 0) {
      throw std::invalid_argument(std::string("begin_step: ") + error);
    }
  }

  // Hand the stack, at the first tick of each MPC period (plant.h), the tops of ``rects`` (n, 4)
  // near the true base pose as solo_gym.terrain.MapRegions builds them: the window of half-side
  // ``half`` around the base's (x, y), yaw atan2(R[1, 0], R[0, 0]) of its rotation, shifted by
  // (ex, ey) in h. None: hand none (the caller sets the regions). Needs set_readout_ids (the base).
  // take_regions() gives what was handed during the step.
  void set_map(std::optional<nb::ndarray<const double, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu>> rects,
               double half, double ex, double ey) {
    if (!rects.has_value()) {
      plant_.foothold_regions = nullptr;
      map_rects_.clear();
      return;
    }
    if (base_body_ < 0) {
      throw std::invalid_argument("set_map: the base body is not known (set_readout_ids first)");
    }
    map_rects_.assign(rects->data(), rects->data() + rects->size());
    map_half_ = half;
    map_error_ = {ex, ey};
    plant_.foothold_regions = &MujocoPlant::foothold_regions;
  }

  // The regions handed to the stack since begin_step: (reading index k of the step, the regions
  // (m, 4, 2)) for each, in order; then forgotten.
  std::vector<std::tuple<int, nb::ndarray<nb::numpy, double, nb::shape<-1, 4, 2>>>> take_regions() {
    std::vector<std::tuple<int, nb::ndarray<nb::numpy, double, nb::shape<-1, 4, 2>>>> out;
    out.reserve(handed_ticks_.size());
    for (std::size_t i = 0; i < handed_ticks_.size(); ++i) {
      const auto [k, start, m] = handed_ticks_[i];
      double* v = new double[static_cast<std::size_t>(m) * 8 + 1];  // + 1: never a zero-size allocation
      std::copy(handed_vertices_.begin() + start, handed_vertices_.begin() + start + 8 * m, v);
      nb::capsule owner(v, [](void* p) noexcept { delete[] static_cast<double*>(p); });
      out.emplace_back(k, nb::ndarray<nb::numpy, double, nb::shape<-1, 4, 2>>(
                              v, {static_cast<std::size_t>(m), 4, 2}, owner));
    }
    handed_ticks_.clear();
    handed_vertices_.clear();
    return out;
  }

  // What the env's step reads of the state reached (solo_gym.plant.Readout, the same numbers as
  // solo_gym.plant.python_readout): the sensors of the observation into obs[0:31] (when given)
  // and into ``summary`` the base pose and velocity terms, the fall's contacts and the trunk's
  // lowest point, each with the operations of the Python reference in its order; then the values
  // derived from them (solo_gym.plant.python_derived: the yaw-frame velocity and Σ τ²), the same to
  // rounding (the C library's atan2, cos, sin and a sum in joint order against numpy's).
  void readout(std::optional<nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>> obs,
               nb::ndarray<double, nb::shape<READOUT_SIZE>, nb::c_contig, nb::device::cpu> summary) const {
    if (obs.has_value() && obs->shape(0) < OBS_SENSORS) {
      throw std::invalid_argument("readout: obs must hold at least " + std::to_string(OBS_SENSORS) + " values");
    }
    read_state(obs.has_value() ? obs->data() : nullptr, summary.data());
  }

  // The bodies and geoms readout() looks at: the base body, the trunk box and the four shanks.
  void set_readout_ids(int base_body, int trunk_geom, const std::array<int, 4>& shank_geoms) {
    if (base_body < 0 || base_body >= model_->nbody || trunk_geom < 0 || trunk_geom >= model_->ngeom) {
      throw std::invalid_argument("set_readout_ids: the base body or trunk geom is out of the model's range");
    }
    for (int g : shank_geoms) {
      if (g < 0 || g >= model_->ngeom) {
        throw std::invalid_argument("set_readout_ids: a shank geom is out of the model's range");
      }
    }
    base_body_ = base_body;
    trunk_geom_ = trunk_geom;
    shank_geoms_ = shank_geoms;
  }

  // Copy every reading handed to the stack from now on into the rows of ``rows`` (n, width):
  // the measurement in columns [0, 34), the ground truth (when read) from ``truth_column`` on,
  // the layouts of plant.h (those of solo_gym.stack_replay.StackInputLog). The caller keeps
  // ``rows`` alive while the plant is in use.
  void record(nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu> rows, int truth_column) {
    const int width = static_cast<int>(rows.shape(1));
    if (width < SOLO_PLANT_MEASUREMENT_SIZE ||
        (truth_column >= 0 && truth_column + SOLO_PLANT_TRUTH_SIZE > width)) {
      throw std::invalid_argument("record: rows of " + std::to_string(width) +
                                  " columns cannot hold the readings (truth from column " +
                                  std::to_string(truth_column) + ")");
    }
    record_ = rows.data();
    record_width_ = width;
    record_capacity_ = static_cast<int>(rows.shape(0));
    record_truth_ = truth_column;
    recorded_ = 0;
  }

  // Readings recorded since record().
  int recorded() const { return recorded_; }

  // Add row k of ``noise`` (n, NOISE_DIM) to the k-th reading from now on, as
  // SensorNoiseHook.apply does (SensorNoiseHook.draw makes the rows, one per tick); readings past
  // the last row stay clean (noise_used() then exceeds the rows). The caller keeps ``noise`` alive.
  void add_noise(nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu> noise) {
    if (noise.shape(1) != NOISE_DIM) {
      throw std::invalid_argument("add_noise: expected rows of " + std::to_string(NOISE_DIM) +
                                  " noise values, got " + std::to_string(noise.shape(1)));
    }
    noise_ = noise.data();
    noise_rows_ = static_cast<int>(noise.shape(0));
    noise_used_ = 0;
  }

  // Take solo_gym.tick_stats.TickStats.observe at every reading from now on: the torque peak of
  // the last physics step and the contact-point speed of each foot touching the ground for more
  // than ``settle_ticks`` ticks. ``contact_ticks`` (4,) is the TickStats' own counter, updated in
  // place; the caller keeps it alive. tick_stats() returns what the readings gave.
  void observe(nb::ndarray<int32_t, nb::shape<4>, nb::c_contig, nb::device::cpu> contact_ticks,
               const std::array<int, 4>& foot_geoms, const std::array<int, 4>& foot_sites,
               const std::array<int, 4>& foot_bodies, const std::array<int, 4>& roots, double radius,
               int settle_ticks) {
    for (int f = 0; f < 4; ++f) {
      if (foot_geoms[f] < 0 || foot_geoms[f] >= model_->ngeom || foot_sites[f] < 0 || foot_sites[f] >= model_->nsite ||
          foot_bodies[f] < 0 || foot_bodies[f] >= model_->nbody || roots[f] < 0 || roots[f] >= model_->nbody) {
        throw std::invalid_argument("observe: a foot geom, site or body id is out of the model's range");
      }
    }
    contact_ticks_ = contact_ticks.data();
    observing_ = true;
    foot_geoms_ = foot_geoms;
    foot_sites_ = foot_sites;
    foot_bodies_ = foot_bodies;
    roots_ = roots;
    radius_ = radius;
    settle_ticks_ = settle_ticks;
    torque_peak_ = slip_max_ = slip_sum_ = 0.0;
    slip_count_ = 0;
  }

  // (torque_peak Nm, slip_max m/s, slip_sum m/s, slip_count) of the readings since observe().
  std::tuple<double, double, double, int> tick_stats() const {
    return {torque_peak_, slip_max_, slip_sum_, slip_count_};
  }

  // Readings since add_noise() (rows applied, unless more than the rows).
  int noise_used() const { return noise_used_; }

  // The reading the stack would get now (noise added and recorded as for a tick): (34,).
  nb::ndarray<nb::numpy, double, nb::shape<SOLO_PLANT_MEASUREMENT_SIZE>> read() {
    double* m = new double[SOLO_PLANT_MEASUREMENT_SIZE];
    nb::capsule owner(m, [](void* p) noexcept { delete[] static_cast<double*>(p); });
    measure(this, m, nullptr);
    return nb::ndarray<nb::numpy, double, nb::shape<SOLO_PLANT_MEASUREMENT_SIZE>>(m, {SOLO_PLANT_MEASUREMENT_SIZE},
                                                                                  owner);
  }

 private:
  // readout() into raw buffers: obs (OBS_SENSORS values, or null) and out (READOUT_SIZE values).
  void read_state(double* o, double* out) const {
    const mjData* d = data_;
    if (o != nullptr) {
      const mjtNum* s = d->sensordata;
      const int starts[4] = {sensor_adr_[0], sensor_adr_[1], sensor_adr_[3], sensor_adr_[4]};
      const int sizes[4] = {4, 3, N_JOINTS, N_JOINTS};
      for (int b = 0, k = 0; b < 4; ++b) {
        for (int i = 0; i < sizes[b]; ++i) {
          o[k++] = s[starts[b] + i];
        }
      }
    }
    const mjtNum* rot = d->xmat + 9 * base_body_;  // world_R_base, row-major
    const mjtNum* v = d->qvel;  // world linear, base angular
    out[0] = rot[3];
    out[1] = rot[0];
    out[2] = v[0];
    out[3] = v[1];
    out[4] = rot[6] * v[3] + rot[7] * v[4] + rot[8] * v[5];  // yaw rate: world z of the base rate
    out[5] = d->qpos[0];
    out[6] = d->qpos[1];
    out[7] = d->qpos[2];
    out[8] = rot[8];  // base z axis . world z
    bool shank = false, trunk = false;
    for (int c = 0; c < d->ncon; ++c) {
      for (int side = 0; side < 2; ++side) {
        const int g = d->contact[c].geom[side];
        trunk = trunk || g == trunk_geom_;
        for (int f = 0; f < 4; ++f) {
          shank = shank || g == shank_geoms_[f];
        }
      }
    }
    out[9] = shank ? 1.0 : 0.0;
    out[10] = trunk ? 1.0 : 0.0;
    const mjtNum* trunk_rot = d->geom_xmat + 9 * trunk_geom_;
    const mjtNum* trunk_pos = d->geom_xpos + 3 * trunk_geom_;
    const mjtNum* half = model_->geom_size + 3 * trunk_geom_;
    const double support =
        std::fabs(trunk_rot[6]) * half[0] + std::fabs(trunk_rot[7]) * half[1] + std::fabs(trunk_rot[8]) * half[2];
    out[11] = trunk_pos[2] - support;
    out[12] = trunk_pos[0];
    out[13] = trunk_pos[1];
    const double yaw = std::atan2(out[0], out[1]);
    const double c = std::cos(-yaw), s = std::sin(-yaw);  // world -> yaw frame
    out[14] = c * out[2] - s * out[3];
    out[15] = s * out[2] + c * out[3];
    double torque_sq = 0.0;
    for (int i = 0; i < N_JOINTS; ++i) {
      torque_sq += d->actuator_force[i] * d->actuator_force[i];
    }
    out[16] = torque_sq;
  }


  // plant.h begin_step: open an env step (see begin_step()).
  static int open_step(void* self_ptr, const solo_plant_step* step, const char** error) {
    MujocoPlant& self = *static_cast<MujocoPlant*>(self_ptr);
    if (step->row_width < SOLO_PLANT_MEASUREMENT_SIZE ||
        (step->truth_column >= 0 && step->truth_column + SOLO_PLANT_TRUTH_SIZE > step->row_width)) {
      *error = "the log rows cannot hold the readings";
      return -1;
    }
    if (step->observe != 0 && self.contact_ticks_ == nullptr) {
      *error = "observe needs the feet of observe() first";
      return -1;
    }
    if (step->commands != nullptr) {  // the step's inputs into its log rows
      if (step->residual == nullptr || step->row_width < SOLO_PLANT_LOG_INPUTS_END ||
          (step->truth_column >= 0 && step->truth_column < SOLO_PLANT_LOG_INPUTS_END)) {
        *error = "the log rows cannot hold the step's commands and residual";
        return -1;
      }
      for (int k = 0; k < std::min(step->n_commands, step->rows_capacity); ++k) {
        double* row = step->rows + static_cast<std::ptrdiff_t>(k) * step->row_width;
        std::copy_n(step->commands + 3 * k, 3, row + SOLO_PLANT_LOG_COMMAND);
        std::copy_n(step->residual, 8, row + SOLO_PLANT_LOG_RESIDUAL);
      }
    }
    for (int i = 0; i < N_JOINTS; ++i) {
      self.kp_[i] = -self.model_->actuator_biasprm[i * mjNBIAS + 1];
      self.kd_[i] = -self.model_->actuator_biasprm[i * mjNBIAS + 2];
    }
    self.baseline_ = self.warning_count();
    self.warning_messages_.clear();
    self.warnings_dropped_ = 0;
    self.record_ = step->rows;
    self.record_width_ = step->row_width;
    self.record_capacity_ = step->rows_capacity;
    self.record_truth_ = step->truth_column;
    self.recorded_ = 0;
    self.noise_ = step->noise;
    self.noise_rows_ = step->noise == nullptr ? 0 : step->noise_rows;
    self.noise_used_ = 0;
    self.observing_ = step->observe != 0;
    self.torque_peak_ = self.slip_max_ = self.slip_sum_ = 0.0;
    self.slip_count_ = 0;
    self.readings_ = 0;
    self.handed_ticks_.clear();
    self.handed_vertices_.clear();
    return 0;
  }

  // plant.h end_step: what the step did, and the state reached (readout()).
  static void close_step(void* self_ptr, solo_plant_report* report, double* obs, double* readout) {
    const MujocoPlant& self = *static_cast<const MujocoPlant*>(self_ptr);
    report->recorded = self.recorded_;
    report->noise_used = self.noise_used_;
    report->warnings = static_cast<int>(self.warning_messages_.size()) + self.warnings_dropped_;
    report->regions = static_cast<int>(self.handed_ticks_.size());
    report->diverged = self.warning_count() != self.baseline_ ? 1 : 0;
    report->torque_peak = self.torque_peak_;
    report->slip_max = self.slip_max_;
    report->slip_sum = self.slip_sum_;
    report->slip_count = self.slip_count_;
    self.read_state(obs, readout);
  }

  int warning_count() const {
    return data_->warning[warnings_[0]].number + data_->warning[warnings_[1]].number +
           data_->warning[warnings_[2]].number;
  }

  // solo_gym.terrain.MapRegions.__call__ on the state of now, kept for take_regions().
  static int foothold_regions(void* self_ptr, const double** vertices) {
    MujocoPlant& self = *static_cast<MujocoPlant*>(self_ptr);
    const mjData* d = self.data_;
    const double bx = d->qpos[0], by = d->qpos[1];
    const mjtNum* rot = d->xmat + 9 * self.base_body_;  // world_R_base, row-major
    const double yaw = std::atan2(rot[3], rot[0]);
    if (!(std::isfinite(bx) && std::isfinite(by) && std::isfinite(yaw))) {
      return -1;
    }
    const std::size_t n = self.map_rects_.size() / 4;
    const std::size_t start = self.handed_vertices_.size();
    self.handed_vertices_.resize(start + 8 * n);
    double* out = self.handed_vertices_.data() + start;
    const int m = clipped_regions(self.map_rects_.data(), n, out, bx, by, self.map_half_, std::cos(yaw),
                                  std::sin(yaw), self.map_error_[0], self.map_error_[1]);
    self.handed_vertices_.resize(start + 8 * static_cast<std::size_t>(m));
    self.handed_ticks_.push_back({self.readings_, start, m});
    *vertices = out;
    return m;
  }

  // solo_gym.conversions.measurement_from_physics (+ ground_truth_from_physics).
  static void measure(void* self_ptr, double* m, double* truth) {
    static_cast<MujocoPlant*>(self_ptr)->readings_++;
    const MujocoPlant& self = *static_cast<const MujocoPlant*>(self_ptr);
    if (self.observing_) {
      static_cast<MujocoPlant*>(self_ptr)->observe_tick();
    }
    const mjtNum* s = self.data_->sensordata;
    const mjtNum* quat = s + self.sensor_adr_[0];  // wxyz
    m[0] = quat[1];
    m[1] = quat[2];
    m[2] = quat[3];
    m[3] = quat[0];
    for (int k = 0; k < 3; ++k) {
      m[4 + k] = s[self.sensor_adr_[1] + k];
      m[7 + k] = s[self.sensor_adr_[2] + k];
    }
    for (int k = 0; k < N_JOINTS; ++k) {
      m[10 + k] = s[self.sensor_adr_[3] + k];
      m[22 + k] = s[self.sensor_adr_[4] + k];
    }
    MujocoPlant& log = *static_cast<MujocoPlant*>(self_ptr);
    if (log.noise_ != nullptr) {
      // One row per tick; a reading past the last row stays clean and shows in noise_used().
      if (log.noise_used_ < log.noise_rows_) {
        apply_noise(m, log.noise_ + static_cast<std::ptrdiff_t>(log.noise_used_) * NOISE_DIM);
      }
      ++log.noise_used_;
    }
    if (truth != nullptr) {
      const mjtNum* qpos = self.data_->qpos;
      const mjtNum* qvel = self.data_->qvel;
      truth[0] = qpos[0];
      truth[1] = qpos[1];
      truth[2] = qpos[2];
      truth[3] = qpos[4];  // quaternion wxyz -> xyzw
      truth[4] = qpos[5];
      truth[5] = qpos[6];
      truth[6] = qpos[3];
      for (int k = 0; k < 3; ++k) {
        truth[7 + k] = qvel[k];       // world frame (free joint)
        truth[10 + k] = qvel[3 + k];  // base frame
      }
    }
    if (log.record_ != nullptr) {
      // One reading per tick: the rows of record() hold the ticks of one env step.
      if (log.recorded_ >= log.record_capacity_) {
        return;
      }
      double* row = log.record_ + static_cast<std::ptrdiff_t>(log.recorded_) * log.record_width_;
      std::copy(m, m + SOLO_PLANT_MEASUREMENT_SIZE, row);
      if (truth != nullptr && log.record_truth_ >= 0) {
        std::copy(truth, truth + SOLO_PLANT_TRUTH_SIZE, row + log.record_truth_);
      }
      ++log.recorded_;
    }
  }

  // solo_gym.tick_stats.TickStats.observe: the same quantities, in the same order.
  void observe_tick() {
    const mjData* d = data_;
    double torque = 0.0;
    for (int i = 0; i < model_->nu; ++i) {
      torque = std::max(torque, std::fabs(d->actuator_force[i]));
    }
    torque_peak_ = std::max(torque_peak_, torque);
    bool touching[4] = {false, false, false, false};
    for (int c = 0; c < d->ncon; ++c) {
      for (int f = 0; f < 4; ++f) {
        if (d->contact[c].geom[0] == foot_geoms_[f] || d->contact[c].geom[1] == foot_geoms_[f]) {
          touching[f] = true;
        }
      }
    }
    for (int f = 0; f < 4; ++f) {
      contact_ticks_[f] = touching[f] ? contact_ticks_[f] + 1 : 0;
      if (contact_ticks_[f] <= settle_ticks_) {
        continue;
      }
      const mjtNum* rot = d->cvel + 6 * foot_bodies_[f];  // (rot, lin) at the subtree CoM of the root
      const mjtNum* lin = rot + 3;
      const mjtNum* site = d->site_xpos + 3 * foot_sites_[f];
      const mjtNum* com = d->subtree_com + 3 * roots_[f];
      const double o0 = site[0] - com[0], o1 = site[1] - com[1], o2 = site[2] - com[2];
      const double v0 = lin[0] + (rot[1] * o2 - rot[2] * o1);
      const double v1 = lin[1] + (rot[2] * o0 - rot[0] * o2);
      const double speed = std::hypot(v0 - radius_ * rot[1], v1 + radius_ * rot[0]);
      slip_sum_ += speed;
      slip_max_ = std::max(slip_max_, speed);
      ++slip_count_;
    }
  }

  // SensorNoiseHook.apply(m, e): the attitude turned by the rotation vector e[0:3] (quaternion
  // product q * dq, xyzw), then the other readings offset; the same operations in the same order.
  // The angle is np.linalg.norm(e[0:3]), i.e. sqrt of numpy's dot product, which is OpenBLAS's
  // ddot: on x86-64 with FMA (the kernel numpy's wheels dispatch to) it accumulates with fused
  // multiply-adds, so the plain sum of squares differs from it in the last bit for about one
  // rotation vector in ten -- enough to part the noisy episodes of the two paths.
  static void apply_noise(double* m, const double* e) {
    const double angle = std::sqrt(std::fma(e[2], e[2], std::fma(e[1], e[1], e[0] * e[0])));
    if (angle > 0) {
      const double s = std::sin(angle / 2), c = std::cos(angle / 2);
      const double bx = e[0] / angle * s, by = e[1] / angle * s, bz = e[2] / angle * s, bw = c;
      const double ax = m[0], ay = m[1], az = m[2], aw = m[3];
      m[0] = aw * bx + ax * bw + ay * bz - az * by;
      m[1] = aw * by - ax * bz + ay * bw + az * bx;
      m[2] = aw * bz + ax * by - ay * bx + az * bw;
      m[3] = aw * bw - ax * bx - ay * by - az * bz;
    }
    for (int k = 3; k < NOISE_DIM; ++k) {
      m[4 + (k - 3)] += e[k];  // gyro, accelerometer, encoder positions and velocities follow the quaternion
    }
  }

  // solo_gym.model.Physics.step_pd(q_des, v_des, tau_ff, n_substeps); then Physics.diverged().
  static int actuate(void* self_ptr, const double* q_des, const double* v_des, const double* tau_ff) {
    MujocoPlant& self = *static_cast<MujocoPlant*>(self_ptr);
    mjData* d = self.data_;
    for (int i = 0; i < N_JOINTS; ++i) {
      d->ctrl[i] = self.kp_[i] * q_des[i] + self.kd_[i] * v_des[i] + tau_ff[i];
    }
    const CollectWarnings collect(self.warning_messages_, self.warnings_dropped_);
    mj_step2(self.model_, d);
    for (int k = 1; k < self.n_substeps_; ++k) {
      mj_step(self.model_, d);
    }
    mj_step1(self.model_, d);
    return self.warning_count() != self.baseline_;
  }


 public:
  // MuJoCo's warnings of the actuations so far, and how many more there were; then cleared.
  std::tuple<std::vector<std::string>, int> take_warnings() {
    std::tuple<std::vector<std::string>, int> out{std::move(warning_messages_), warnings_dropped_};
    warning_messages_.clear();
    warnings_dropped_ = 0;
    return out;
  }

 private:
  const mjModel* model_;
  mjData* data_;
  std::vector<std::string> warning_messages_;
  int warnings_dropped_ = 0;
  std::array<int, 5> sensor_adr_;
  int n_substeps_;
  std::array<int, 3> warnings_;
  std::array<double, N_JOINTS> kp_{}, kd_{};
  int baseline_ = 0;
  double* record_ = nullptr;  // rows of record(), or none
  const double* noise_ = nullptr;  // rows of add_noise(), or none
  int32_t* contact_ticks_ = nullptr;  // TickStats.contact_ticks of observe(), or none
  bool observing_ = false;  // take the tick statistics at each reading
  int base_body_ = -1, trunk_geom_ = -1;  // of set_readout_ids()
  std::array<int, 4> shank_geoms_{-1, -1, -1, -1};
  std::array<int, 4> foot_geoms_{}, foot_sites_{}, foot_bodies_{}, roots_{};
  double radius_ = 0.0;
  int settle_ticks_ = 0;
  double torque_peak_ = 0.0, slip_max_ = 0.0, slip_sum_ = 0.0;
  int slip_count_ = 0;
  int noise_rows_ = 0, noise_used_ = 0;
  int record_width_ = 0, record_capacity_ = 0, record_truth_ = -1, recorded_ = 0;
  int readings_ = 0;  // since begin_step
  // The map of set_map: tops (n, 4) row-major, window half-side, shift in h; and the regions handed
  // since begin_step: (reading index, start in handed_vertices_, count) each.
  std::vector<double> map_rects_;
  double map_half_ = 0.0;
  std::array<double, 2> map_error_{};
  struct Handed {
    int tick;
    std::size_t start;
    int count;
  };
  std::vector<Handed> handed_ticks_;
  std::vector<double> handed_vertices_;
  solo_plant plant_{};
};

// clipped_regions of ``rects`` (n, 4) into ``out`` (n, 4, 2) (solo_gym.native.window_regions). Returns m.
using Rects = nb::ndarray<const double, nb::shape<-1, 4>, nb::c_contig, nb::device::cpu>;
using RegionsOut = nb::ndarray<double, nb::shape<-1, 4, 2>, nb::c_contig, nb::device::cpu>;

int window_regions(const Rects& rects, const RegionsOut& out, double bx, double by, double half, double c, double s,
                   double ex, double ey) {
  const std::size_t n = rects.shape(0);
  if (out.shape(0) < n) {
    throw std::invalid_argument("window_regions: out must have a row for each top");
  }
  return clipped_regions(rects.data(), n, out.data(), bx, by, half, c, s, ex, ey);
}

}  // namespace

NB_MODULE(_plant, m) {
  m.doc() = "MuJoCo plant of the native env step; use it through solo_gym.native.";
  m.attr("MUJOCO_VERSION") = mj_versionString();
  m.def("window_regions", &window_regions, "rects"_a, "out"_a, "bx"_a, "by"_a, "half"_a, "c"_a, "s"_a, "ex"_a,
        "ey"_a);
  nb::class_<MujocoPlant>(m, "MujocoPlant")
      .def(nb::init<std::uintptr_t, std::uintptr_t, const std::array<int, 5>&,
                    const nb::ndarray<const double, nb::shape<N_JOINTS>, nb::c_contig, nb::device::cpu>&,
                    const nb::ndarray<const double, nb::shape<N_JOINTS>, nb::c_contig, nb::device::cpu>&, int,
                    const std::array<int, 3>&>(),
           "model_address"_a, "data_address"_a, "sensor_adr"_a, "kp"_a, "kd"_a, "n_substeps"_a,
           "divergence_warnings"_a)
      .def("capsule", &MujocoPlant::capsule)
      .def("begin_step", &MujocoPlant::begin_step, "rows"_a, "truth_column"_a, "noise"_a.none(), "observe"_a)
      .def("readout", &MujocoPlant::readout, "obs"_a.none(), "summary"_a)
      .def("set_readout_ids", &MujocoPlant::set_readout_ids, "base_body"_a, "trunk_geom"_a, "shank_geoms"_a)
      .def("record", &MujocoPlant::record, "rows"_a, "truth_column"_a)
      .def("add_noise", &MujocoPlant::add_noise, "noise"_a)
      .def("observe", &MujocoPlant::observe, "contact_ticks"_a, "foot_geoms"_a, "foot_sites"_a, "foot_bodies"_a,
           "roots"_a, "radius"_a, "settle_ticks"_a)
      .def("tick_stats", &MujocoPlant::tick_stats)
      .def_prop_ro("noise_used", &MujocoPlant::noise_used)
      .def("read", &MujocoPlant::read)
      .def_prop_ro("recorded", &MujocoPlant::recorded)
      .def("take_warnings", &MujocoPlant::take_warnings)
      .def("set_map", &MujocoPlant::set_map, "rects"_a.none(), "half"_a, "ex"_a, "ey"_a)
      .def("take_regions", &MujocoPlant::take_regions);
}
