/* The plant the native stack runs against in ControlStack::run_ticks and ControlStack::env_step
 * (the simulator side).
 *
 * Plain C callbacks passed in a PyCapsule named SOLO_PLANT_CAPSULE, so the simulator module
 * (solo_gym/native) and the stack module share no C++ types: the stack knows nothing of MuJoCo.
 * Per tick: measure, actuate (and foothold_regions at an MPC period's first tick); per env step,
 * around its ticks: begin_step and end_step, so the whole native part of a step is one call.
 */
#ifndef SOLO_PLANT_H
#define SOLO_PLANT_H

#define SOLO_PLANT_CAPSULE "solo_gym.native.Plant"
#define SOLO_PLANT_MEASUREMENT_SIZE 34 /* quat xyzw 4, gyro 3, acc 3, q_joints 12, v_joints 12 */
#define SOLO_PLANT_TRUTH_SIZE 13       /* pos 3, quat xyzw 4, linvel world 3, angvel base 3 */
#define SOLO_PLANT_REGION_VERTICES 4   /* vertices of each foothold region (a field's rectangular tops) */
#define SOLO_PLANT_OBS_SENSORS 31      /* the observation's sensors: IMU quat wxyz 4, gyro 3, q_joints 12, v_joints 12 */
#define SOLO_PLANT_READOUT_SIZE 17     /* the state an env step reads after its ticks (solo_gym.plant.Readout) */
/* A log row (solo_gym.stack_replay.StackInputLog): the measurement in [0, 34), the tick's command in
   [34, 37), the step's footstep residual (xy per foot) in [37, 45), the ground truth from truth_column. */
#define SOLO_PLANT_LOG_COMMAND 34
#define SOLO_PLANT_LOG_RESIDUAL 37
#define SOLO_PLANT_LOG_INPUTS_END 45

#ifdef __cplusplus
extern "C" {
#endif

/* What an env step hands the plant before its ticks (solo_gym.native.MujocoPlant.open_step). */
typedef struct solo_plant_step {
  double* rows;        /* the step's input log (rows_capacity, row_width) row-major: one reading per tick */
  int rows_capacity;
  int row_width;
  int truth_column;    /* first ground-truth column of a row, -1: none logged */
  const double* noise; /* (noise_rows, 33) sensor noise, row k added to the k-th reading; NULL: clean */
  int noise_rows;
  int observe;         /* non-zero: take the tick statistics at each reading */
  /* The step's inputs, written into the log rows when the step opens (NULL: the caller logged them). */
  const double* commands; /* (n_commands, 3) row-major, one per tick */
  int n_commands;
  const double* residual; /* (4, 2) row-major, metres */
} solo_plant_step;

/* What the plant reports of an env step after its ticks (solo_plant.end_step). */
typedef struct solo_plant_report {
  int recorded;        /* readings recorded (one per tick begun) */
  int noise_used;      /* readings that took a noise row (or would have: past the rows) */
  int warnings;        /* MuJoCo warnings kept during the step (messages to take), dropped ones included */
  int regions;         /* foothold region sets handed to the stack during the step */
  int diverged;        /* the simulation diverged since the step began */
  double torque_peak, slip_max, slip_sum; /* tick statistics (observe) */
  int slip_count;
} solo_plant_report;

typedef struct solo_plant {
  void* self;
  /* Fill the measurement and, when truth is not NULL, the ground truth (layouts above). */
  void (*measure)(void* self, double* measurement, double* truth);
  /* Apply the PD targets (12 each) for one control tick; return non-zero if the simulation diverged. */
  int (*actuate)(void* self, const double* q_des, const double* v_des, const double* tau_ff);
  /* The foothold regions for the MPC period starting now, asked at its first tick before the
     measurement (NULL: the plant hands none, the regions held stay): sets *vertices to m convex
     quadrilaterals (m, SOLO_PLANT_REGION_VERTICES, 2) row-major, counter-clockwise in frame h,
     valid until the next call, and returns m; -1 when it cannot build them (a non-finite pose). */
  int (*foothold_regions)(void* self, const double** vertices);
  /* Open an env step (the PD gains and divergence baseline of now, the log rows, noise and
     statistics of ``step``); returns 0, or -1 when the step cannot be opened (a row too narrow,
     statistics without feet), with the reason in *error (static text). NULL: not supported. */
  int (*begin_step)(void* self, const solo_plant_step* step, const char** error);
  /* Close the step: fill ``report`` and, of the state reached, the observation's sensors into
     ``obs`` (SOLO_PLANT_OBS_SENSORS values; NULL: none) and ``readout`` (SOLO_PLANT_READOUT_SIZE). */
  void (*end_step)(void* self, solo_plant_report* report, double* obs, double* readout);
} solo_plant;

#ifdef __cplusplus
}

#include <optional>

/* A step's log rows (capacity, width), ground-truth column, noise rows (none: clean) and statistics
   flag as the plant takes them, its inputs left NULL (the caller logs them, or ControlStack::env_step
   hands them): from the arrays of either extension's bindings (anything with data() and shape(i)). */
template <class Rows, class Noise>
solo_plant_step solo_plant_step_of(const Rows& rows, int truth_column, const std::optional<Noise>& noise,
                                   bool observe) {
  return solo_plant_step{rows.data(),
                         static_cast<int>(rows.shape(0)),
                         static_cast<int>(rows.shape(1)),
                         truth_column,
                         noise.has_value() ? noise->data() : nullptr,
                         noise.has_value() ? static_cast<int>(noise->shape(0)) : 0,
                         observe ? 1 : 0,
                         nullptr,
                         0,
                         nullptr};
}
#endif

#endif /* SOLO_PLANT_H */
