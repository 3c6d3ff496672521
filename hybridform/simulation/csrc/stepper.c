/* hybridform's compiled hybrid integrator: the stepper's one translation unit.
 *
 * The stepper drives the CasADi-generated functions of one model structure (hf_gen.c):
 *   hf_rhs     -> zdot     flow, with held parameters p
 *   hf_sample  -> held     sonar vector and range mask, at sampling instants
 *   hf_control -> u        inputs held under sampled control (at samples and switches)
 *   hf_costs   -> G (M)    formation costs; guards h_jk = G_k - G_j + hysteresis
 *   hf_clear   -> c (K)    body clearances (collision when a c turns negative)
 *   hf_goal    -> g        goal function (goal reached when it turns negative)
 *   hf_gdot    -> dG/dt    cost rates along the flow (the guard rate of an event)
 * Every generated function takes (z, p, k): state, held vector, run-time constants.
 * k (the model's numbers: gains, distances, obstacles, ...) is set once per context by
 * hf_set_params, so one library serves every model of the same structure.
 *
 * It is written in three parts, included here so that they compile as one unit (the
 * compiler inlines across them exactly as it did when they were one file):
 *   rk.c      the Runge-Kutta pairs DOP853 and DOPRI5: tableaux, steps, dense output;
 *   events.c  event functions and their location (the event contract is at its top);
 *   hybrid.c  the hybrid loop and the functions the library exports.
 * hf_abi.h (option slots, status codes, readings, ...) is generated from Python's
 * definition of the interface when the library is built; hf_abi_version() returns the
 * version it was built with.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef HF_DEBUG
#include <stdio.h>
#endif
#include "stepper.h"

#include "rk.c"
#include "events.c"
#include "hybrid.c"
