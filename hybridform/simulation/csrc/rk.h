/* Embedded Runge-Kutta pairs of the stepper (rk.c): the interface between the steps and
 * their caller. Self-contained (no generated code): the hybrid loop is one caller, a
 * test driver with a hand-written right-hand side is another.
 *
 * The caller owns the step start `y` (length n), fills `method`, `rtol`, `atol`, calls
 * rk_setup, and defines hf_rk_rhs: the autonomous flow zdot = f(z), called with `user`.
 * A step never moves y: it writes the step end to y1 and returns the error norm; the
 * caller accepts it by copying y1 to y and k[klast] to k[0] (first same as last). */
#ifndef HF_RK_H
#define HF_RK_H

/* stages: DOP853 has 12 plus its FSAL stage plus 3 for its dense output; DOPRI5 uses the first 7 */
#define HF_RK_STAGES 16
/* coefficient vectors of the dense output polynomial (rk_dense) */
#define HF_RK_DENSE 8

typedef struct hf_rk {
    int n;          /* state dimension */
    int method;     /* HF_METHOD_DOPRI5 or HF_METHOD_DOP853 */
    int klast;      /* the FSAL stage: k[6] (DOPRI5) or k[12] (DOP853; k[13..15]: dense output) */
    double err_exp; /* exponent of the step controller, -1/(q+1) for an estimate of order q */
    double rtol, atol;
    double *y;      /* step start (owned by the caller) */
    double *k[HF_RK_STAGES], *y1, *ytmp, *rc[HF_RK_DENSE];
    int fsal_ok;    /* k[0] holds f(y) */
    void *user;     /* handed to hf_rk_rhs */
} hf_rk;

/* the flow, defined by whoever includes rk.c */
static void hf_rk_rhs(void *user, const double *z, double *zdot);

/* allocate the work arrays for `n`, `method` (0 on success, -1 out of memory) */
static int rk_setup(hf_rk *r);
static void rk_release(hf_rk *r);
/* one step of size h from y: y1 and the stages; returns the error norm (+inf if not finite) */
static double rk_step(hf_rk *r, double h);
/* after an accepted step of size h: the coefficients of the dense output on [t, t+h] */
static void rk_dense_prepare(hf_rk *r, double h);
/* dense output at theta in [0, 1] of the last prepared step */
static void rk_dense(const hf_rk *r, double th, double *y);

#endif
