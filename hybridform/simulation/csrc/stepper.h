/* Types shared by model.c, events.c and hybrid.c (internal to the stepper's one translation unit,
 * stepper.c): the integrator context and the wrappers of the generated functions. */
#ifndef HF_STEPPER_H
#define HF_STEPPER_H

#include "hf_abi.h"
#include "hf_gen.h"
#include "rk.h"

/* Fast paths (a single formation in team scope: no costs or cost rates in the event
 * search, context.c and events.c; the finite-difference rates of clearances and the goal
 * without the guards, events.c; one context for consecutive runs of a batch with the same
 * run-time data and no output grid without reductions, batch.c) give the general path's
 * results bit for bit; compiled with -DHF_NO_FAST_PATHS (HF_EXTRA_CFLAGS) the library
 * takes the general path, which tests/test_batch_ensemble.py compares them with. */
#ifdef HF_NO_FAST_PATHS
#define HF_FAST_PATHS 0
#else
#define HF_FAST_PATHS 1
#endif

/* The run options (HF_OPT_*, read by hf_new; fixed for the context's life) */
typedef struct hf_opts {
    double rtol, atol, h0, hmax, tfinal, sample_dt, out_dt, hyst, dwell, chat_win;
    double tie_rtol;  /* costs within tie_rtol of their magnitude are a tie (events.c) */
    long chat_count, max_steps, max_events;
    int nsub, hold, has_goal, sampled_ctrl;
    int converge;     /* end a run at rest with HF_STATUS_CONVERGED */
    int slide_opt;    /* 1: Filippov sliding on surfaces both flows push onto (events.c) */
} hf_opts;

/* What a run reports: its counters (hf_get), its status and why it failed */
typedef struct hf_stats {
    long nsteps, nrej, nfev, nevents, nsamples, nroot, nevf, ngdot, nrebuild;
    int status;
    double fail_t, fail_h;
    int fail_kind;    /* an HF_FAIL_* */
} hf_stats;

/* What the last accepted step left for the next pass of hf_run (hybrid.c): its output rows
 * still to write (rows: on its dense output [t, t + h] up to end, inclusive when incl),
 * the event it landed on (ev, or -1), a full step to act on (post), a sampling instant it
 * ended on (sample); rejected: the last step tried was rejected (the step accepted next
 * does not let the controller grow h, as in Hairer's codes and scipy) */
typedef struct hf_pending {
    int rows, incl, ev, post, sample;
    double t, h, end;
    int rejected;
} hf_pending;

/* Filippov sliding between modes sj (= mode) and sk (on): the held vectors of either flow,
 * their flows, the cost rates along f_sk, the last equivalent control alpha (events.c) */
typedef struct hf_slide {
    int on, sj, sk;
    double *pj, *pk, *fj, *fk, *gdk, alpha;
} hf_slide;

/* The integrator context, by role: sizes, options, the hybrid state, the Runge-Kutta pair
 * (integrator state), the event state and search work, sliding, what the last step left,
 * the model (model.c: the team as run-time data, sensing included) and the statistics. */
typedef struct hf_ctx {
    /* sizes. Robot scope (blocks = 1): a mode per robot in p[0:N] (as doubles), ng = N·M
     * guard slots, robot i's are i·M .. i·M + M - 1; team scope: the one-hot mode p[0:M],
     * ng = M. pm: the length of the mode block of p. nr: range events (continuous sensing),
     * after the goal. */
    int nz, np, M, nc, ne, ns;
    int blocks, ng, pm, nr, qrange;
    int extra_rows, extra_events; /* rows / event rows one pass may write beyond the team's */
    hf_opts opt;
    /* hybrid state */
    double t, h, t0;
    int mode;
    double *z, *p;
    long k_sample, k_out;
    double dwell_end;
    int in_dwell;
    /* robot scope: robot i's guards are disarmed while dwr[i] (its own dwell after its own
     * last switch, until dwell_endr[i]); in_dwell stays 0 */
    int *dwr; double *dwell_endr;
    double *hist; long nhist; /* switch times, ring of size chat_count (per robot under robot scope) */
    long *nhistr; /* robot scope: switches per robot */
    int *msave; /* robot scope: the guard slot each robot switches by at a switch instant */
    double *prm; int nprm; /* run-time constants k */
    hf_rk rk; /* the Runge-Kutta pair; its step start is z */
    /* event state: values at the step start, sub-points, landing; tie bands, rates, work (events.c) */
    double *eprev, *ecur, *emid, *G, *yloc, *eloc;
    double *tau, *taub, *rprev, *rcur, *rmid, *rloc, *gd, *yb, *efd, *eland, *yland, *psave;
    int *cand;
    int rate_ok;     /* rprev holds the rates at z in the current flow */
    double th_sub_a; /* start of the sub-interval find_event searched */
    int found_exact; /* the root was located on exact steps (no polish needed) */
    hf_slide sl;
    hf_pending pend;
    double t_last_out;
    double *rowbuf; /* robot scope: the costs (ng) of every output row, when set (hf_set_rowbuf) */
    void *model; /* model.c: the team as run-time data */
    int nbr_fail; /* a neighbour list could not be allocated */
    /* fast path (context.c): team scope with one formation, so no guard is ever armed; the
     * event search then needs neither the costs nor their rates (events.c) */
    int one_mode;
    hf_stats st;
} hf_ctx;

/* The output buffers of one hf_run call: rows (times ot, states oz, modes om; capacity
 * cap, *on written) and event rows (ev, HF_N_EVCOL doubles each; capacity evcap, *evn written). */
typedef struct hf_out {
    double *ot, *oz;
    int *om, cap, *on;
    double *ev;
    int evcap, *evn;
} hf_out;

/* model.c: the model at a state z, with the context's held vector p */
static int m_open(hf_ctx *c, const double *k, int nk);
static void m_close(hf_ctx *c);
static void m_reset(hf_ctx *c);
static void m_rhs(hf_ctx *c, const double *z, double *zdot);
static void m_sample(hf_ctx *c, const double *z, double *held);
static void m_control(hf_ctx *c, const double *z, double *u);
static void m_costs(hf_ctx *c, const double *z, double *G);
static void m_gdot(hf_ctx *c, const double *z, double *gd);
static void m_clear(hf_ctx *c, const double *z, double *q);
static void m_goal(hf_ctx *c, const double *z, double *g);
static void m_range(hf_ctx *c, const double *z, double *r);
static void range_pair(hf_ctx *c, int q, int *a, int *b);

/* hybrid.c: the model's functions, counted */
static void f_rhs(hf_ctx *c, const double *z, double *out);
static void f_sample(hf_ctx *c, const double *z);
static void f_control(hf_ctx *c, const double *z);

/* events.c */
static void f_events(hf_ctx *c, const double *z, double *e);
static int find_event(hf_ctx *c, double h, double *th, double *off);
static double refine(hf_ctx *c, int q, double th, double off, double h);
static double land(hf_ctx *c, int *qp, double th, double off, double h);
static int choose_target(hf_ctx *c, int fired);

#endif
