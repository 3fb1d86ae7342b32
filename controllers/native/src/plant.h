/* The plant the native stack runs against in ControlStack::run_ticks (the simulator side).
 *
 * Plain C callbacks passed in a PyCapsule named SOLO_PLANT_CAPSULE, so the simulator module
 * (solo_gym/native) and the stack module share no C++ types: the stack knows nothing of MuJoCo.
 */
#ifndef SOLO_PLANT_H
#define SOLO_PLANT_H

#define SOLO_PLANT_CAPSULE "solo_gym.native.Plant"
#define SOLO_PLANT_MEASUREMENT_SIZE 34 /* quat xyzw 4, gyro 3, acc 3, q_joints 12, v_joints 12 */
#define SOLO_PLANT_TRUTH_SIZE 13       /* pos 3, quat xyzw 4, linvel world 3, angvel base 3 */
#define SOLO_PLANT_REGION_VERTICES 4   /* vertices of each foothold region (a field's rectangular tops) */

#ifdef __cplusplus
extern "C" {
#endif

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
} solo_plant;

#ifdef __cplusplus
}
#endif

#endif /* SOLO_PLANT_H */
