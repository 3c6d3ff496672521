/* Runge-Kutta steps of the stepper: the tableaux, one step of either pair, dense output.
 *
 * Two embedded pairs (Hairer, Norsett & Wanner, "Solving ODEs I", II.4-II.6):
 *   DOPRI5  Dormand & Prince 5(4): 7 stages with FSAL, local extrapolation (the 5th-order
 *           solution is kept), error estimate of order 4, Hairer's 4th-order continuous
 *           extension (CONTD5);
 *   DOP853  Dormand & Prince 8(5,3): 12 stages plus FSAL, Hairer's combined 5th/3rd-order
 *           error estimate, and here a cubic Hermite interpolant between steps (used to
 *           bracket events and for output rows; event times are polished with exact
 *           steps, see events.c).
 * Both compute exactly what scipy.integrate's RK45 and DOP853 compute for one step of the
 * same size (coefficients equal to the last bit, tests/test_stepper_c.py), except that
 * the flow is autonomous (the generated functions take no t, so the nodes c_i are not
 * needed here). The error norm is the RMS over components of err_i / (atol + rtol *
 * max(|y_i|, |y1_i|)), as in Hairer's codes: the step is accepted when it is <= 1.
 */
#include <math.h>
#include <stdlib.h>
#include "hf_abi.h"
#include "rk.h"

/* DOP853 coefficients (Hairer & Wanner), transcribed by a script from scipy 1.17.1,
 * scipy/integrate/_ivp/dop853_coefficients.py (printed with repr, so every literal is
 * the double scipy holds): A (12x12), B (12), E3 and E5 (13, over the 13 stages). */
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

/* Hairer's combined DOP853 estimate err5^2 / sqrt(err5^2 + 0.01 err3^2): the 5th-order
 * estimate is the one controlled; the 3rd-order one only keeps the norm from vanishing
 * when err5 is accidentally tiny. 0.01 is Hairer's weight (also scipy's), kept so that
 * the step sequence is the reference code's. */
#define HF_D8_ERR3_WEIGHT 0.01

static int rk_setup(hf_rk *r) {
    int s, ok = 1;
    r->klast = r->method == HF_METHOD_DOP853 ? 12 : 6;
    /* step controller h_new = h * fac * err^(-1/(q+1)), q the order of the error estimate
     * (Hairer's DOP853 uses 1/8, DOPRI5 1/5) */
    r->err_exp = r->method == HF_METHOD_DOP853 ? -1.0 / 8.0 : -1.0 / 5.0;
    size_t n = r->n > 0 ? (size_t)r->n : 1; /* never a 0-byte request (it may return NULL) */
    for (s = 0; s < HF_RK_STAGES; s++) ok &= (r->k[s] = (double *)calloc(n, sizeof(double))) != NULL;
    for (s = 0; s < HF_RK_DENSE; s++) ok &= (r->rc[s] = (double *)calloc(n, sizeof(double))) != NULL;
    ok &= (r->y1 = (double *)calloc(n, sizeof(double))) != NULL;
    ok &= (r->ytmp = (double *)calloc(n, sizeof(double))) != NULL;
    r->fsal_ok = 0;
    return ok ? 0 : -1;
}

static void rk_release(hf_rk *r) {
    int s;
    for (s = 0; s < HF_RK_STAGES; s++) free(r->k[s]);
    for (s = 0; s < HF_RK_DENSE; s++) free(r->rc[s]);
    free(r->y1); free(r->ytmp);
}

/* one DOPRI5 step of size h from y; returns the error norm (or +inf if non-finite).
 * Written out stage by stage (not as loops over a tableau) so that every sum is formed
 * in the same order as in the reference codes. Coefficients: Dormand & Prince (1980),
 * as in Hairer's DOPRI5 and scipy's RK45 (A, B = a7j, E = -e). */
static double dp_step(hf_rk *r, double h) {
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
    int i, n = r->n;
    double **k = r->k, *y = r->y, *yt = r->ytmp, *y1 = r->y1, err = 0.0;
    if (!r->fsal_ok) { hf_rk_rhs(r->user, y, k[0]); r->fsal_ok = 1; }
    for (i = 0; i < n; i++) yt[i] = y[i] + h * a21 * k[0][i];
    hf_rk_rhs(r->user, yt, k[1]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a31 * k[0][i] + a32 * k[1][i]);
    hf_rk_rhs(r->user, yt, k[2]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a41 * k[0][i] + a42 * k[1][i] + a43 * k[2][i]);
    hf_rk_rhs(r->user, yt, k[3]);
    for (i = 0; i < n; i++) yt[i] = y[i] + h * (a51 * k[0][i] + a52 * k[1][i] + a53 * k[2][i] + a54 * k[3][i]);
    hf_rk_rhs(r->user, yt, k[4]);
    for (i = 0; i < n; i++)
        yt[i] = y[i] + h * (a61 * k[0][i] + a62 * k[1][i] + a63 * k[2][i] + a64 * k[3][i] + a65 * k[4][i]);
    hf_rk_rhs(r->user, yt, k[5]);
    for (i = 0; i < n; i++)
        y1[i] = y[i] + h * (a71 * k[0][i] + a73 * k[2][i] + a74 * k[3][i] + a75 * k[4][i] + a76 * k[5][i]);
    hf_rk_rhs(r->user, y1, k[6]);
    for (i = 0; i < n; i++) {
        double ei = h * (e1 * k[0][i] + e3 * k[2][i] + e4 * k[3][i] + e5 * k[4][i] + e6 * k[5][i] + e7 * k[6][i]);
        double sk = r->atol + r->rtol * fmax(fabs(y[i]), fabs(y1[i]));
        double q = ei / sk;
        if (!isfinite(y1[i]) || !isfinite(q)) return INFINITY;
        err += q * q;
    }
    return sqrt(err / n);
}

/* one DOP853 step (12 stages + FSAL), error norm as in Hairer's DOP853 / scipy */
static double d8_step(hf_rk *r, double h) {
    int i, j, s, n = r->n;
    double **k = r->k, *y = r->y, *yt = r->ytmp, *y1 = r->y1;
    double e5 = 0.0, e3 = 0.0;
    if (!r->fsal_ok) { hf_rk_rhs(r->user, y, k[0]); r->fsal_ok = 1; }
    for (s = 1; s < 12; s++) {
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (j = 0; j < s; j++) acc += D8_A[s][j] * k[j][i];
            yt[i] = y[i] + h * acc;
        }
        hf_rk_rhs(r->user, yt, k[s]);
    }
    for (i = 0; i < n; i++) {
        double acc = 0.0;
        for (j = 0; j < 12; j++) acc += D8_B[j] * k[j][i];
        y1[i] = y[i] + h * acc;
    }
    hf_rk_rhs(r->user, y1, k[12]);
    for (i = 0; i < n; i++) {
        double a5 = 0.0, a3 = 0.0, sk;
        for (j = 0; j < 13; j++) { a5 += D8_E5[j] * k[j][i]; a3 += D8_E3[j] * k[j][i]; }
        sk = r->atol + r->rtol * fmax(fabs(y[i]), fabs(y1[i]));
        a5 /= sk; a3 /= sk;
        if (!isfinite(y1[i]) || !isfinite(a5) || !isfinite(a3)) return INFINITY;
        e5 += a5 * a5; e3 += a3 * a3;
    }
    if (e5 == 0.0 && e3 == 0.0) return 0.0;
    return fabs(h) * e5 / sqrt((e5 + HF_D8_ERR3_WEIGHT * e3) * n);
}

static double rk_step(hf_rk *r, double h) { return r->method == HF_METHOD_DOP853 ? d8_step(r, h) : dp_step(r, h); }

/* Dense output y(t + th h) = rc0 + th (rc1 + (1-th) (rc2 + th (rc3 + (1-th) rc4))), Hairer's
 * CONTD5 form. rc0..rc3 make the cubic Hermite interpolant of (y, f(y)) and (y1, f(y1));
 * DOPRI5 adds rc4 with Hairer's coefficients d_j (scipy's RK45.P[:, 3]) to reach order 4. */
static void rk_dense_prepare(hf_rk *r, double h) {
    static const double d1 = -12715105075.0 / 11282082432.0, d3 = 87487479700.0 / 32700410799.0,
                        d4 = -10690763975.0 / 1880347072.0, d5 = 701980252875.0 / 199316789632.0,
                        d6 = -1453857185.0 / 822651844.0, d7 = 69997945.0 / 29380423.0;
    int i, d8 = r->method == HF_METHOD_DOP853;
    double **k = r->k, *kl = r->k[r->klast];
    for (i = 0; i < r->n; i++) {
        double ydiff = r->y1[i] - r->y[i];
        double bspl = h * k[0][i] - ydiff;
        r->rc[0][i] = r->y[i];
        r->rc[1][i] = ydiff;
        r->rc[2][i] = bspl;
        r->rc[3][i] = ydiff - h * kl[i] - bspl;
        /* DOP853: the cubic Hermite interpolant (rc4 = 0) */
        r->rc[4][i] = d8 ? 0.0
            : h * (d1 * k[0][i] + d3 * k[2][i] + d4 * k[3][i] + d5 * k[4][i] + d6 * k[5][i] + d7 * k[6][i]);
    }
}

static void rk_dense(const hf_rk *r, double th, double *y) {
    int i;
    double th1 = 1.0 - th;
    for (i = 0; i < r->n; i++)
        y[i] = r->rc[0][i] + th * (r->rc[1][i] + th1 * (r->rc[2][i] + th * (r->rc[3][i] + th1 * r->rc[4][i])));
}
