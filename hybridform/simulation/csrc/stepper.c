/* hybridform's compiled hybrid integrator: the stepper's one translation unit.
 *
 * The stepper drives the model functions of model.c, which loop over the CasADi-generated
 * kernels of one model structure (hf_gen.c) with the team as run-time data k:
 *   m_rhs     -> zdot     flow, with held parameters p
 *   m_sample  -> held     sonar vector and range mask, at sampling instants
 *   m_control -> u        inputs held under sampled control (at samples and switches)
 *   m_costs   -> G (M)    formation costs; guards h_jk = G_k - G_j + hysteresis
 *   m_clear   -> q (N)    body clearances (collision when a q turns negative)
 *   m_goal    -> g        goal function (goal reached when it turns negative)
 *   m_gdot    -> dG/dt    cost rates along the flow (the guard rate of an event)
 * k (sizes, edge lists, gains, obstacles, ...) is given to hf_new, so one library serves
 * every team of the same structure (dynamics, input law, control mode, behaviours).
 *
 * It is written in seven parts, included here so that they compile as one unit (the
 * compiler inlines across them exactly as it did when they were one file):
 *   rk.c      the Runge-Kutta pairs DOP853 and DOPRI5: tableaux, steps, dense output;
 *   model.c   the team as data: loops over the kernels, neighbour lists;
 *   events.c  event functions and their location (the event contract is at its top);
 *   apply.c   what an event does (switches, range events, sliding) and the rows it writes;
 *   hybrid.c  the hybrid loop hf_run, in named phases;
 *   context.c the context's life cycle and the other exported functions;
 *   batch.c   many runs of one structure in one call, summaries only (hf_batch).
 * hf_abi.h (option slots, status codes, readings, ...) is generated from Python's
 * definition of the interface when the library is built; hf_abi_version() returns the
 * version it was built with.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef HF_DEBUG
#include <stdio.h>
#endif
#include "stepper.h"

/* The generated kernels are compiled in this unit, so that the compiler can inline them
 * into the loops of model.c (they are a few dozen operations each; a call through the
 * library's PLT per kernel was a third of a Fig. 5 run). Generated code is not ours to
 * keep warning-free. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#pragma GCC diagnostic ignored "-Wunused-function"
#pragma GCC diagnostic ignored "-Wunused-variable"
#pragma GCC diagnostic ignored "-Wsign-compare"
#include "hf_gen.c"
#pragma GCC diagnostic pop

#include "rk.c"
#include "model.c"
#include "events.c"
#include "apply.c"
#include "hybrid.c"
#include "context.c"
#include "batch.c"
