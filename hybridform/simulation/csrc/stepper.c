/* hybridform's compiled hybrid integrator (see hybridform/simulation/_engine.py for the contract).
 *
 * Two embedded Runge-Kutta pairs (Hairer, Norsett & Wanner, "Solving ODEs I"): DOP853
 * (order 8, error estimate of DOP853, cubic Hermite interpolant between steps) and
 * Dormand-Prince 5(4) with its 4th-order dense output (DOPRI5/CONTD5), driving
 * CasADi-generated functions:
 *   hf_rhs     -> zdot     flow, with held parameters p
 *   hf_sample  -> held     sonar vector and range mask, at sampling instants
 *   hf_control -> u        inputs held under sampled control (at samples and switches)
 *   hf_costs   -> G (M)    formation costs; guards h_jk = G_k - G_j + hysteresis
 *   hf_clear   -> c (K)    body clearances (collision when a c turns negative)
 *   hf_goal    -> g        goal function (goal reached when it turns negative)
 * Every generated function takes (z, p, k): state, held vector, run-time constants.
 * k (the model's numbers: gains, distances, obstacles, ...) is set once per context by
 * hf_set_params, so one library serves every model of the same structure.
 *
 * Event functions e (guards of the active mode, clearances, goal) fire when they go
 * from >= 0 to < 0. After every accepted step each e is checked at `nsub` equally spaced
 * points of the dense output (so two crossings in one step are not missed unless they
 * fall between two sub-points), the earliest bracketing sub-interval is refined with
 * the Illinois method on the dense output, then polished by Newton iterations on exact
 * DOPRI5 steps from the step start (the dense interpolant is only 4th order; measured:
 * 6e-10 s event error from the interpolant alone on a smooth problem, 2e-11 after), and
 * the state lands on the far side (e < 0), so the reverse guard of the new mode starts
 * strictly positive: no re-trigger right after a switch.
 *
 * Everything is in this one loop; Python is called never. hf_run returns when t_stop is
 * reached, an output buffer is full, or the run terminated (status != 0).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef HF_DEBUG
#include <stdio.h>
#endif
#include "hf_gen.h"

/* DOP853 coefficients (Hairer & Wanner), transcribed by a script from scipy 1.17.1,
 * scipy/integrate/_ivp/dop853_coefficients.py: A (12x12), B (12), E3 and E5 (13). */
static const double D8_A[12][12] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.05260015195876773, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.0197250569845379, 0.0591751709536137, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.02958758547680685, 0.0, 0.08876275643042054, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402, 0.008273789163814023, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671, 20.154067550477894, -43.48988418106996, 0.0, 0.0, 0.0, 0.0},
    {0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627, 0.0, 0.0, 0.0},
    {-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196, 0.0, 0.0},
    {2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303, 0.6433927460157636, 0.0},
};
static const double D8_B[12] = {0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034, 0.04471061572777259};
static const double D8_E3[13] = {-0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034, 0.02265179219836082, 0.0};
static const double D8_E5[13] = {0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502, 1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571, -0.022355307863886294, 0.0};

#define HF_RUNNING 0
#define HF_FINAL 1
#define HF_GOAL 2
#define HF_CHATTER 3
#define HF_COLLISION 4
#define HF_FAIL 5
#define HF_LIMIT 6
#define HF_BUFFER 100 /* not a termination: output buffer full, call again */

/* option indices (must match engine.py) */
enum { O_RTOL, O_ATOL, O_H0, O_HMAX, O_TFINAL, O_SAMPLE_DT, O_OUT_DT, O_HYST, O_DWELL, O_CHAT_WIN,
       O_CHAT_COUNT, O_MAX_STEPS, O_MAX_EVENTS, O_NSUB, O_HOLD, O_CONT_SONAR, O_HAS_GOAL, O_SAMPLED_CTRL, O_METHOD, O_NOPT };

typedef struct {
    int nz, np, M, nc, ne, nsub, hold, has_goal, ns, sampled_ctrl;
    int method, klast; /* 0: dopri5 (last stage k[6]); 1: dop853 (k[12]) */
    double err_exp;
    double rtol, atol, hmax, tfinal, sample_dt, out_dt, hyst, dwell, chat_win;
    long chat_count, max_steps, max_events;
    /* hybrid state */
    double t, h, t0;
    int mode;
    double *z, *p;
    long k_sample, k_out;
    double dwell_end;
    int in_dwell;
    double *hist; long nhist; /* switch times, ring of size chat_count */
    /* work */
    double *prm; int nprm; /* run-time constants k */
    double *k[13], *y1, *ytmp, *rc[5], *eprev, *ecur, *emid, *G, *yloc, *eloc;
    double t_last_out;
    int fsal_ok;
    const casadi_real **arg; casadi_real **res; casadi_int *iw; casadi_real *w;
    /* stats */
    long nsteps, nrej, nfev, nevents, nsamples, nroot, nevf;
    int status;
    double fail_t, fail_h;
    int fail_kind; /* 1 step underflow, 2 non-finite, 3 step limit, 4 event limit */
} hf_ctx;

static void grow(casadi_int *a, casadi_int *r, casadi_int *i, casadi_int *w,
                 int (*wk)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
    casadi_int a2, r2, i2, w2;
    wk(&a2, &r2, &i2, &w2);
    if (a2 > *a) *a = a2;
    if (r2 > *r) *r = r2;
    if (i2 > *i) *i = i2;
    if (w2 > *w) *w = w2;
}

/* the three inputs of every generated function */
#define HF_ARGS(c, zz) ((c)->arg[0] = (zz), (c)->arg[1] = (c)->p, (c)->arg[2] = (c)->prm)

static void f_rhs(hf_ctx *c, const double *z, double *out) {
    HF_ARGS(c, z); c->res[0] = out;
    hf_rhs(c->arg, c->res, c->iw, c->w, 0);
    c->nfev++;
}

static void f_control(hf_ctx *c, const double *z) {
    HF_ARGS(c, z); c->res[0] = c->p + c->M + c->ns;
    hf_control(c->arg, c->res, c->iw, c->w, 0);
}

static void f_sample(hf_ctx *c, const double *z) {
    /* the sensor block lives at p[M:M+ns]; then the held inputs, under sampled control */
    HF_ARGS(c, z); c->res[0] = c->p + c->M;
    hf_sample(c->arg, c->res, c->iw, c->w, 0);
    if (c->sampled_ctrl) f_control(c, z);
    c->nsamples++;
}

/* event vector at state z, in the current mode */
static void f_events(hf_ctx *c, const double *z, double *e) {
    int j, M = c->M;
    c->nevf++;
    HF_ARGS(c, z); c->res[0] = c->G;
    hf_costs(c->arg, c->res, c->iw, c->w, 0);
    for (j = 0; j < M; j++)
        e[j] = (j == c->mode || c->in_dwell) ? 1.0 : c->G[j] - c->G[c->mode] + c->hyst;
    HF_ARGS(c, z); c->res[0] = e + M;
    hf_clear(c->arg, c->res, c->iw, c->w, 0);
    if (c->has_goal) {
        HF_ARGS(c, z); c->res[0] = e + M + c->nc;
        hf_goal(c->arg, c->res, c->iw, c->w, 0);
    }
}

hf_ctx *hf_new(const double *o) {
    hf_ctx *c = (hf_ctx *)calloc(1, sizeof(hf_ctx));
    casadi_int a = 0, r = 0, i = 0, w = 0;
    int s;
    if (!c) return NULL;
    c->nz = (int)hf_rhs_sparsity_in(0)[0];
    c->np = (int)hf_rhs_sparsity_in(1)[0];
    c->M = (int)hf_costs_sparsity_out(0)[0];
    c->nc = (int)hf_clear_sparsity_out(0)[0];
    c->ns = (int)hf_sample_sparsity_out(0)[0];
    c->nprm = (int)hf_rhs_sparsity_in(2)[0];
    c->sampled_ctrl = o[O_SAMPLED_CTRL] != 0.0;
    c->method = o[O_METHOD] != 0.0;
    c->klast = c->method ? 12 : 6;
    c->err_exp = c->method ? -1.0 / 8.0 : -1.0 / 5.0;
    c->has_goal = o[O_HAS_GOAL] != 0.0;
    c->ne = c->M + c->nc + (c->has_goal ? 1 : 0);
    c->rtol = o[O_RTOL]; c->atol = o[O_ATOL]; c->h = o[O_H0]; c->hmax = o[O_HMAX];
    c->tfinal = o[O_TFINAL]; c->sample_dt = o[O_SAMPLE_DT]; c->out_dt = o[O_OUT_DT];
    c->hyst = o[O_HYST]; c->dwell = o[O_DWELL]; c->chat_win = o[O_CHAT_WIN];
    c->chat_count = (long)o[O_CHAT_COUNT]; c->max_steps = (long)o[O_MAX_STEPS];
    c->max_events = (long)o[O_MAX_EVENTS]; c->nsub = (int)o[O_NSUB]; c->hold = o[O_HOLD] != 0.0;
    if (c->nsub < 1) c->nsub = 1;
    if (c->chat_count < 2) c->chat_count = 2;
    grow(&a, &r, &i, &w, hf_rhs_work);
    grow(&a, &r, &i, &w, hf_sample_work);
    grow(&a, &r, &i, &w, hf_costs_work);
    grow(&a, &r, &i, &w, hf_clear_work);
    grow(&a, &r, &i, &w, hf_goal_work);
    grow(&a, &r, &i, &w, hf_gdot_work);
    grow(&a, &r, &i, &w, hf_control_work);
    c->arg = (const casadi_real **)calloc(a + 1, sizeof(casadi_real *));
    c->res = (casadi_real **)calloc(r + 1, sizeof(casadi_real *));
    c->iw = (casadi_int *)calloc(i + 1, sizeof(casadi_int));
    c->w = (casadi_real *)calloc(w + 1, sizeof(casadi_real));
    c->z = (double *)calloc(c->nz, sizeof(double));
    c->p = (double *)calloc(c->np, sizeof(double));
    c->prm = (double *)calloc(c->nprm + 1, sizeof(double));
    for (s = 0; s < 13; s++) c->k[s] = (double *)calloc(c->nz, sizeof(double));
    for (s = 0; s < 5; s++) c->rc[s] = (double *)calloc(c->nz, sizeof(double));
    c->y1 = (double *)calloc(c->nz, sizeof(double));
    c->ytmp = (double *)calloc(c->nz, sizeof(double));
    c->eprev = (double *)calloc(c->ne, sizeof(double));
    c->ecur = (double *)calloc(c->ne, sizeof(double));
    c->emid = (double *)calloc(c->ne, sizeof(double));
    c->G = (double *)calloc(c->M, sizeof(double));
    c->yloc = (double *)calloc(c->nz, sizeof(double));
    c->eloc = (double *)calloc(c->ne, sizeof(double));
    c->hist = (double *)calloc(c->chat_count, sizeof(double));
    return c;
}

void hf_free(hf_ctx *c) {
    int s;
    if (!c) return;
    free(c->arg); free(c->res); free(c->iw); free(c->w); free(c->z); free(c->p); free(c->prm);
    for (s = 0; s < 13; s++) free(c->k[s]);
    for (s = 0; s < 5; s++) free(c->rc[s]);
    free(c->y1); free(c->ytmp); free(c->eprev); free(c->ecur); free(c->emid); free(c->G); free(c->hist); free(c->yloc); free(c->eloc);
    free(c);
}

/* copy the run-time constants k (length nprm) into the context; returns nprm */
int hf_set_params(hf_ctx *c, const double *k) {
    if (c->nprm) memcpy(c->prm, k, sizeof(double) * c->nprm);
    return c->nprm;
}

int hf_n_params(hf_ctx *c) { return c->nprm; }

static void set_mode(hf_ctx *c, int j) {
    int k;
    c->mode = j;
    for (k = 0; k < c->M; k++) c->p[k] = (k == j) ? 1.0 : 0.0;
}

/* p_held: initial held block (length np - M), used when hold is off or for continuous sonar */
int hf_init(hf_ctx *c, double t0, const double *z0, int mode, const double *p_held) {
    memcpy(c->z, z0, sizeof(double) * c->nz);
    memcpy(c->p + c->M, p_held, sizeof(double) * (c->np - c->M));
    c->t = t0; c->t0 = t0;
    set_mode(c, mode);
    c->k_sample = 0; c->k_out = 0; c->t_last_out = -INFINITY;
    c->in_dwell = 0; c->dwell_end = t0; c->nhist = 0;
    if (c->hold) f_sample(c, c->z);
    c->fsal_ok = 0;
    f_events(c, c->z, c->eprev);
    /* already at the goal (no crossing will ever happen): stop at once */
    if (c->has_goal && c->eprev[c->M + c->nc] < 0) c->status = HF_GOAL;
    return 0;
}

/* dense output at theta in [0,1] of the last step (rc filled) */
static void dense(hf_ctx *c, double th, double *y) {
    int i;
    double th1 = 1.0 - th;
    for (i = 0; i < c->nz; i++)
        y[i] = c->rc[0][i] + th * (c->rc[1][i] + th1 * (c->rc[2][i] + th * (c->rc[3][i] + th1 * c->rc[4][i])));
}

/* one DOPRI5 step of size h from (t, z); returns the error norm (or +inf if non-finite) */
static double dp_step(hf_ctx *c, double h) {
    static const double a21 = 1.0 / 5.0;
    static const double a31 = 3.0 / 40.0, a32 = 9.0 / 40.0;
    static const double a41 = 44.0 / 45.0, a42 = -56.0 / 15.0, a43 = 32.0 / 9.0;
    static const double a51 = 19372.0 / 6561.0, a52 = -25360.0 / 2187.0, a53 = 64448.0 / 6561.0,
                        a54 = -212.0 / 729.0;
    static const double a61 = 9017.0 / 3168.0, a62 = -355.0 / 33.0, a63 = 46732.0 / 5247.0,
                        a64 = 49.0 / 176.0, a65 = -5103.0 / 18656.0;
    static const double a71 = 35.0 / 384.0, a73 = 500.0 / 1113.0, a74 = 125.0 / 192.0,
                        a75 = -2187.0 / 6784.0, a76 = 11.0 / 84.0;
    static const double e1 = 71.0 / 57600.0, e3 = -71.0 / 16695.0, e4 = 71.0 / 1920.0,
                        e5 = -17253.0 / 339200.0, e6 = 22.0 / 525.0, e7 = -1.0 / 40.0;
    int i, n = c->nz;
    double **k = c->k, *y = c->z, *yt = c->ytmp, *y1 = c->y1, err = 0.0;
    if (!c->fsal_ok) { f_rhs(c, y, k[0]); c->fsal_ok = 1; }
    for (i = 0; i < n; i++) yt[i] = y[i] + h * a21 * k[0][i];
    f_rhs(c, yt, k[1]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a31 * k[0][i] + a32 * k[1][i]);
    f_rhs(c, yt, k[2]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a41 * k[0][i] + a42 * k[1][i] + a43 * k[2][i]);
    f_rhs(c, yt, k[3]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a51 * k[0][i] + a52 * k[1][i] + a53 * k[2][i] + a54 * k[3][i]);
    f_rhs(c, yt, k[4]);
    for (i = 0; i < n; i++)
        yt[i] = y[i] + h * (a61 * k[0][i] + a62 * k[1][i] + a63 * k[2][i] + a64 * k[3][i] + a65 * k[4][i]);
    f_rhs(c, yt, k[5]);
    for (i = 0; i < n; i++)
        y1[i] = y[i] + h * (a71 * k[0][i] + a73 * k[2][i] + a74 * k[3][i] + a75 * k[4][i] + a76 * k[5][i]);
    f_rhs(c, y1, k[6]);
    for (i = 0; i < n; i++) {
        double ei = h * (e1 * k[0][i] + e3 * k[2][i] + e4 * k[3][i] + e5 * k[4][i] + e6 * k[5][i] + e7 * k[6][i]);
        double sk = c->atol + c->rtol * fmax(fabs(y[i]), fabs(y1[i]));
        double q = ei / sk;
        if (!isfinite(y1[i]) || !isfinite(q)) return INFINITY;
        err += q * q;
    }
    return sqrt(err / n);
}

/* one DOP853 step (12 stages + FSAL), error norm as in Hairer's DOP853 / scipy */
static double d8_step(hf_ctx *c, double h) {
    int i, j, s, n = c->nz;
    double **k = c->k, *y = c->z, *yt = c->ytmp, *y1 = c->y1;
    double e5 = 0.0, e3 = 0.0;
    if (!c->fsal_ok) { f_rhs(c, y, k[0]); c->fsal_ok = 1; }
    for (s = 1; s < 12; s++) {
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (j = 0; j < s; j++) acc += D8_A[s][j] * k[j][i];
            yt[i] = y[i] + h * acc;
        }
        f_rhs(c, yt, k[s]);
    }
    for (i = 0; i < n; i++) {
        double acc = 0.0;
        for (j = 0; j < 12; j++) acc += D8_B[j] * k[j][i];
        y1[i] = y[i] + h * acc;
    }
    f_rhs(c, y1, k[12]);
    for (i = 0; i < n; i++) {
        double a5 = 0.0, a3 = 0.0, sk;
        for (j = 0; j < 13; j++) { a5 += D8_E5[j] * k[j][i]; a3 += D8_E3[j] * k[j][i]; }
        sk = c->atol + c->rtol * fmax(fabs(y[i]), fabs(y1[i]));
        a5 /= sk; a3 /= sk;
        if (!isfinite(y1[i]) || !isfinite(a5) || !isfinite(a3)) return INFINITY;
        e5 += a5 * a5; e3 += a3 * a3;
    }
    if (e5 == 0.0 && e3 == 0.0) return 0.0;
    return fabs(h) * e5 / sqrt((e5 + 0.01 * e3) * n);
}

static double rk_step(hf_ctx *c, double h) { return c->method ? d8_step(c, h) : dp_step(c, h); }

static void dp_dense_prepare(hf_ctx *c, double h) {
    static const double d1 = -12715105075.0 / 11282082432.0, d3 = 87487479700.0 / 32700410799.0,
                        d4 = -10690763975.0 / 1880347072.0, d5 = 701980252875.0 / 199316789632.0,
                        d6 = -1453857185.0 / 822651844.0, d7 = 69997945.0 / 29380423.0;
    int i;
    double **k = c->k, *kl = c->k[c->klast];
    for (i = 0; i < c->nz; i++) {
        double ydiff = c->y1[i] - c->z[i];
        double bspl = h * k[0][i] - ydiff;
        c->rc[0][i] = c->z[i];
        c->rc[1][i] = ydiff;
        c->rc[2][i] = bspl;
        c->rc[3][i] = ydiff - h * kl[i] - bspl;
        /* DOPRI5: Hairer's 4th-order continuous extension; DOP853: the cubic Hermite
         * interpolant (rc4 = 0), used only to bracket events and for output rows — event
         * times are polished with exact steps (refine). */
        c->rc[4][i] = c->method ? 0.0
            : h * (d1 * k[0][i] + d3 * k[2][i] + d4 * k[3][i] + d5 * k[4][i] + d6 * k[5][i] + d7 * k[6][i]);
    }
}

/* Illinois on the dense output for event index q between theta a (e>=0) and b (e<0) */
static double locate(hf_ctx *c, int q, double a, double fa, double b, double fb, double h) {
    int it, side = 0;
    double tol = 4e-16 * (fabs(c->t) + fabs(h)) / fabs(h) + 1e-300;
    for (it = 0; it < 200 && (b - a) > tol; it++) {
        double m = (fb != fa) ? b - fb * (b - a) / (fb - fa) : 0.5 * (a + b);
        double fm;
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        dense(c, m, c->yloc);
        f_events(c, c->yloc, c->eloc);
        fm = c->eloc[q];
        if (fm < 0) { b = m; fb = fm; if (side == -1) fa *= 0.5; side = -1; }
        else { a = m; fa = fm; if (side == 1) fb *= 0.5; side = 1; }
        c->nroot++;
    }
    return b;
}

/* Refine the dense-output root th of event q with exact DOPRI5 steps of size th*h from the
 * step start (Newton with the dense output's slope): the dense interpolant is only 4th
 * order, the step itself is 5th order and error-controlled. Leaves the landing state,
 * with e_q < 0, in c->y1 and returns its theta. */
static double refine(hf_ctx *c, int q, double th, double h) {
    int it;
    double d = 1e-4, slope, e = 0, step;
    double lo = -1.0, hi = 2.0; /* exact-step bracket: e(lo) >= 0, e(hi) < 0 (unknown yet) */
    double tol = 8e-16 * (fabs(c->t) + fabs(h)) / fabs(h); /* a few ulp of t, in theta units */
    double a0 = th - d < 0 ? 0 : th - d, b0 = th + d > 1 ? 1 : th + d;
    dense(c, a0, c->yloc); f_events(c, c->yloc, c->eloc); slope = c->eloc[q];
    dense(c, b0, c->yloc); f_events(c, c->yloc, c->eloc); slope = (c->eloc[q] - slope) / (b0 - a0);
    if (!(slope < 0) || !isfinite(slope)) slope = -INFINITY; /* no Newton: keep the dense root */
    for (it = 0; it < 60; it++) {
        rk_step(c, th * h);
        f_events(c, c->y1, c->eloc);
        e = c->eloc[q];
        c->nroot++;
#ifdef HF_DEBUG
        fprintf(stderr, "refine it=%d th=%.17g e=%.3g slope=%.3g\n", it, th, e, slope);
#endif
        if (e < 0) { if (th < hi) hi = th; } else if (th > lo) lo = th;
        if (hi <= 1.0 && lo >= 0.0 && hi - lo <= 64 * tol) break;
        step = -e / slope;
        if (e < 0 && fabs(step) <= tol) break;
        if (e >= 0 && step < tol) step = tol * (double)(1L << (it < 40 ? it : 40)); /* nudge past */
        th += step;
        if (hi <= 1.0 && lo >= 0.0 && (th <= lo || th >= hi)) th = 0.5 * (lo + hi);
        if (th > 1.0) th = 1.0;
        if (th < 0.0) th = 0.0;
    }
    if (hi > 1.0) { /* never landed beyond the surface with exact steps: use the dense state */
        dense(c, th, c->y1);
        return th;
    }
    if (hi != th || e >= 0) rk_step(c, hi * h);
    return hi;
}

static void out_row(hf_ctx *c, double t, const double *z, int mode, double *ot, double *oz, int *om, int *on) {
    c->t_last_out = t;
    ot[*on] = t;
    memcpy(oz + (size_t)(*on) * c->nz, z, sizeof(double) * c->nz);
    om[*on] = mode;
    (*on)++;
}

/* target of a switch at the current state: argmin G, ties by declaration order */
static int argmin_target(hf_ctx *c, int fired) {
    int j, best = c->mode;
    double gb = c->G[c->mode] - c->hyst;
    for (j = 0; j < c->M; j++) {
        if (j == c->mode) continue;
        if (c->G[j] < gb || (best != c->mode && c->G[j] == gb && j < best)) { best = j; gb = c->G[j]; }
    }
    /* landed within rounding of the surface: the guard that fired decides */
    if (best == c->mode && fired >= 0 && fired != c->mode) best = fired;
    return best;
}

/* returns 1 if chattering */
static int do_switch(hf_ctx *c, int target, double *ot, double *oz, int *om, int *on,
                     double *ev, int *evn) {
    long m, cnt = 0;
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    {   /* guard rate d h_{mode,target}/dt along the source mode's flow */
        double gd[64], *gdp = gd;
        if (c->M > 64) gdp = (double *)calloc(c->M, sizeof(double));
        HF_ARGS(c, c->z); c->res[0] = gdp;
        hf_gdot(c->arg, c->res, c->iw, c->w, 0);
        ev[4 * (*evn)] = c->t; ev[4 * (*evn) + 1] = c->mode; ev[4 * (*evn) + 2] = target;
        ev[4 * (*evn) + 3] = gdp[target] - gdp[c->mode];
        if (gdp != gd) free(gdp);
    }
    (*evn)++;
    set_mode(c, target);
    if (c->sampled_ctrl) f_control(c, c->z); /* the new mode's law acts from the jump on */
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    c->nevents++;
    c->fsal_ok = 0;
    c->hist[c->nhist % c->chat_count] = c->t;
    c->nhist++;
    for (m = 0; m < c->chat_count && m < c->nhist; m++)
        if (c->hist[m] > c->t - c->chat_win) cnt++;
    if (c->dwell > 0) { c->in_dwell = 1; c->dwell_end = c->t + c->dwell; }
    f_events(c, c->z, c->eprev);
    /* If the landing could not be placed strictly beyond the surface (refine's fallback),
     * a reverse guard may start slightly negative; arm it at 0 so that a flow pushing
     * further into it (sliding) still fires, at once, instead of being ignored. */
    for (m = 0; m < c->M; m++) if (c->eprev[m] < 0) c->eprev[m] = 0;
    if (cnt >= c->chat_count) { c->status = HF_CHATTER; return 1; }
    if (c->max_events > 0 && c->nevents >= c->max_events) {
        c->status = HF_LIMIT; c->fail_kind = 4; c->fail_t = c->t; return 1;
    }
    return 0;
}

/* Run until t_stop (<= tfinal), a termination, or buffers nearly full.
 * ot/oz/om: output rows (capacity cap, >= 8); ev: events (t, from, to, guard rate) rows, capacity evcap. */
int hf_run(hf_ctx *c, double t_stop, double *ot, double *oz, int *om, int cap, int *on,
           double *ev, int evcap, int *evn) {
    int i, q, s;
    *on = 0; *evn = 0;
    if (c->t == c->t0 && c->nsteps == 0 && c->k_out == 0) {
        out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
        c->k_out = 1;
    }
    if (c->status) return c->status;
    if (t_stop > c->tfinal) t_stop = c->tfinal;
    while (c->t < t_stop) {
        double t_next = c->tfinal, h, err, fac, t_sample = INFINITY, t_out; /* t_stop is a check-in time only: it never truncates a step */
        int hit = 0;
        if (*on + 2 * c->nsub + 8 > cap || *evn + 2 > evcap) return HF_BUFFER;
        if (c->nsteps + c->nrej >= c->max_steps) {
            c->status = HF_LIMIT; c->fail_kind = 3; c->fail_t = c->t; return c->status;
        }
        if (c->hold) {
            t_sample = c->t0 + (double)(c->k_sample + 1) * c->sample_dt;
            if (t_sample < t_next) t_next = t_sample;
        }
        if (c->in_dwell && c->dwell_end < t_next) t_next = c->dwell_end;
        h = c->h;
        if (h > c->hmax) h = c->hmax;
        if (c->t + h >= t_next || c->t + 1.01 * h >= t_next) { h = t_next - c->t; hit = 1; }
        err = rk_step(c, h);
#ifdef HF_DEBUG
        fprintf(stderr, "step t=%.6g h=%.3g err=%.3g\n", c->t, h, err);
#endif
        if (!(err <= 1.0)) {
            c->nrej++;
            fac = isfinite(err) ? fmax(0.2, 0.9 * pow(err, c->err_exp)) : 0.25;
            c->h = h * fac;
            if (c->h < 1e-14 * fmax(1.0, fabs(c->t))) {
                c->status = HF_FAIL; c->fail_kind = isfinite(err) ? 1 : 2; c->fail_t = c->t; c->fail_h = c->h;
                return c->status;
            }
            continue;
        }
        c->nsteps++;
        fac = (err > 0) ? fmin(5.0, fmax(0.2, 0.9 * pow(err, c->err_exp))) : 5.0;
        dp_dense_prepare(c, h);
        /* event search on sub-points of the dense output */
        {
            double th_a = 0.0, found_th = 2.0;
            int found_q = -1;
            memcpy(c->emid, c->eprev, sizeof(double) * c->ne);
            for (s = 1; s <= c->nsub && found_q < 0; s++) {
                double th_b = (double)s / c->nsub;
                if (s == c->nsub) memcpy(c->ytmp, c->y1, sizeof(double) * c->nz);
                else dense(c, th_b, c->ytmp);
                f_events(c, c->ytmp, c->ecur);
                for (q = 0; q < c->ne; q++) {
                    if (c->emid[q] >= 0 && c->ecur[q] < 0) {
                        double r = locate(c, q, th_a, c->emid[q], th_b, c->ecur[q], h);
                        if (r < found_th) { found_th = r; found_q = q; }
                    }
                }
                if (found_q < 0) { memcpy(c->emid, c->ecur, sizeof(double) * c->ne); th_a = th_b; }
            }
            /* dense output rows on the output grid (when nothing is held) */
            if (!c->hold) {
                double t_end = (found_q >= 0) ? c->t + found_th * h : c->t + h;
                for (;;) {
                    t_out = c->t0 + (double)c->k_out * c->out_dt;
                    if (t_out > c->tfinal || (found_q >= 0 ? t_out >= t_end : t_out > t_end)) break;
                    if (t_out > c->t_last_out) {
                        dense(c, (t_out - c->t) / h, c->yloc);
                        out_row(c, t_out, c->yloc, c->mode, ot, oz, om, on);
                    }
                    c->k_out++;
                    if (*on + 8 > cap) break;
                }
            }
            if (found_q >= 0) {
                double te;
                found_th = refine(c, found_q, found_th, h);
                te = c->t + found_th * h;
                memcpy(c->z, c->y1, sizeof(double) * c->nz);
                c->t = te;
                c->fsal_ok = 0;
                c->h = h;
                if (found_q >= c->M) {
                    f_events(c, c->z, c->eprev);
                    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
                    c->status = (found_q >= c->M + c->nc) ? HF_GOAL : HF_COLLISION;
                    ev[4 * (*evn)] = c->t; ev[4 * (*evn) + 1] = -1; ev[4 * (*evn) + 2] = found_q - c->M;
                    ev[4 * (*evn) + 3] = NAN;
                    (*evn)++;
                    return c->status;
                }
                f_events(c, c->z, c->eprev); /* fills G */
                if (do_switch(c, argmin_target(c, found_q), ot, oz, om, on, ev, evn)) return c->status;
                continue;
            }
        }
        /* accept the full step */
        memcpy(c->z, c->y1, sizeof(double) * c->nz);
        memcpy(c->k[0], c->k[c->klast], sizeof(double) * c->nz);
        c->t = hit ? t_next : c->t + h;
        memcpy(c->eprev, c->ecur, sizeof(double) * c->ne);
        if (!hit) c->h = h * fac;
        else if (h * fac > c->h) c->h = fmin(h * fac, c->h * 5.0);
        if (hit && c->hold && c->t == t_sample) {
            c->k_sample++;
            f_sample(c, c->z);
            c->fsal_ok = 0;
            out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
        }
        if (c->in_dwell && c->t >= c->dwell_end) {
            int target;
            c->in_dwell = 0;
            f_events(c, c->z, c->eprev);
            for (i = 0, target = -1; i < c->M; i++) if (c->eprev[i] < 0) target = i;
            if (target >= 0 && do_switch(c, argmin_target(c, target), ot, oz, om, on, ev, evn)) return c->status;
        }
        if (c->t >= c->tfinal) {
            if (c->t_last_out < c->t) out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
            c->status = HF_FINAL;
            return c->status;
        }
    }
    return c->status;
}

double hf_get(hf_ctx *c, int what) {
    switch (what) {
    case 0: return c->t;
    case 1: return (double)c->nsteps;
    case 2: return (double)c->nrej;
    case 3: return (double)c->nfev;
    case 4: return (double)c->nevents;
    case 5: return (double)c->nsamples;
    case 6: return (double)c->nroot;
    case 7: return (double)c->fail_kind;
    case 8: return c->fail_t;
    case 9: return c->fail_h;
    case 10: return (double)c->mode;
    case 11: return c->h;
    case 12: return (double)c->nevf;
    default: return NAN;
    }
}

void hf_state(hf_ctx *c, double *z, double *p) {
    memcpy(z, c->z, sizeof(double) * c->nz);
    memcpy(p, c->p, sizeof(double) * c->np);
}

/* Mean wall time [s] of one call of a generated function at the current state, for the
 * benchmark's "where the time goes": which = 0 rhs, 1 sample (sonar ring), 2 events. */
double hf_time_fn(hf_ctx *c, int which, long reps) {
    struct timespec a, b;
    long r;
    double *buf = (double *)calloc(c->np + c->nz + c->ne, sizeof(double));
    double *saved = (double *)calloc(c->np, sizeof(double));
    memcpy(saved, c->p, sizeof(double) * c->np);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < reps; r++) {
        if (which == 0) f_rhs(c, c->z, buf);
        else if (which == 1) f_sample(c, c->z);
        else f_events(c, c->z, buf);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    memcpy(c->p, saved, sizeof(double) * c->np);
    free(buf); free(saved);
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / (double)reps;
}

/* Evaluate a generated function on `rows` states Z (row-major, nz each) into out:
 * which = 0 costs (M per row), 1 clearances (nc), 2 held sample (np - M), 3 flow (nz,
 * with the context's current p), 4 goal (1). Returns the row width, or -1. */
int hf_eval(hf_ctx *c, int which, const double *Z, int rows, double *out) {
    int r, width;
    double *saved = NULL;
    switch (which) {
    case 0: width = c->M; break;
    case 1: width = c->nc; break;
    case 2: width = c->ns; saved = (double *)malloc(sizeof(double) * c->np);
            memcpy(saved, c->p, sizeof(double) * c->np); break;
    case 3: width = c->nz; break;
    case 4: width = 1; break;
    default: return -1;
    }
    for (r = 0; r < rows; r++) {
        const double *z = Z + (size_t)r * c->nz;
        double *o = out + (size_t)r * width;
        HF_ARGS(c, z);
        if (which == 0) { c->res[0] = o; hf_costs(c->arg, c->res, c->iw, c->w, 0); }
        else if (which == 1) { c->res[0] = o; hf_clear(c->arg, c->res, c->iw, c->w, 0); }
        else if (which == 2) { f_sample(c, z); memcpy(o, c->p + c->M, sizeof(double) * width); c->nsamples--; }
        else if (which == 3) { c->res[0] = o; hf_rhs(c->arg, c->res, c->iw, c->w, 0); }
        else { c->res[0] = o; hf_goal(c->arg, c->res, c->iw, c->w, 0); }
    }
    if (saved) { memcpy(c->p, saved, sizeof(double) * c->np); free(saved); }
    return width;
}
