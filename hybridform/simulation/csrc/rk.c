/* Runge-Kutta steps of the stepper: the tableaux, one step of either pair, dense output.
 *
 * Two embedded pairs (Hairer, Norsett & Wanner, "Solving ODEs I", II.4-II.6):
 *   DOPRI5  Dormand & Prince 5(4): 7 stages with FSAL, local extrapolation (the 5th-order
 *           solution is kept), error estimate of order 4, Hairer's 4th-order continuous
 *           extension (CONTD5);
 *   DOP853  Dormand & Prince 8(5,3): 12 stages plus FSAL, Hairer's combined 5th/3rd-order
 *           error estimate, and Hairer's 7th-order dense output (CONTD8: three more
 *           stages per step, as scipy's DOP853 dense output), used to bracket events and
 *           for output rows; event times are polished with exact steps (events.c). Steps
 *           are no longer capped at the output interval, so the rows between step ends
 *           need an interpolant of the method's quality: the cubic Hermite one it
 *           replaced was off by 7.5e-6 m on 1.2 s steps of a sliding run at rtol 1e-12.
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

/* DOP853 dense output (scipy dop853_coefficients.py, same transcription): the rows 13..15
 * of A for the three extra stages (over the 16 extended stages), and D (4 x 16), which
 * gives the coefficients F3..F6 of the 7th-order interpolant. */
static const double D8_AX[3][16] = {
    {0.056167502283047954, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25350021021662483, -0.2462390374708025, -0.12419142326381637, 0.15329179827876568, 0.00820105229563469, 0.007567897660545699, -0.008298, 0.0, 0.0, 0.0},
    {0.03183464816350214, 0.0, 0.0, 0.0, 0.0, 0.028300909672366776, 0.053541988307438566, -0.05492374857139099, 0.0, 0.0, -0.00010834732869724932, 0.0003825710908356584, -0.00034046500868740456, 0.1413124436746325, 0.0, 0.0},
    {-0.42889630158379194, 0.0, 0.0, 0.0, 0.0, -4.697621415361164, 7.683421196062599, 4.06898981839711, 0.3567271874552811, 0.0, 0.0, 0.0, -0.0013990241651590145, 2.9475147891527724, -9.15095847217987, 0.0},
};
static const double D8_D[4][16] = {
    {-8.428938276109013, 0.0, 0.0, 0.0, 0.0, 0.5667149535193777, -3.0689499459498917, 2.38466765651207, 2.117034582445028, -0.871391583777973, 2.2404374302607883, 0.6315787787694688, -0.08899033645133331, 18.148505520854727, -9.194632392478356, -4.436036387594894},
    {10.427508642579134, 0.0, 0.0, 0.0, 0.0, 242.28349177525817, 165.20045171727028, -374.5467547226902, -22.113666853125306, 7.733432668472264, -30.674084731089398, -9.332130526430229, 15.697238121770845, -31.139403219565178, -9.35292435884448, 35.81684148639408},
    {19.985053242002433, 0.0, 0.0, 0.0, 0.0, -387.0373087493518, -189.17813819516758, 527.8081592054236, -11.57390253995963, 6.8812326946963, -1.0006050966910838, 0.7777137798053443, -2.778205752353508, -60.19669523126412, 84.32040550667716, 11.99229113618279},
    {-25.69393346270375, 0.0, 0.0, 0.0, 0.0, -154.18974869023643, -231.5293791760455, 357.6391179106141, 93.40532418362432, -37.45832313645163, 104.0996495089623, 29.8402934266605, -43.53345659001114, 96.32455395918828, -39.17726167561544, -149.72683625798564},
};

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

/* Dense output y(t + th h) = rc0 + th (rc1 + (1-th) (rc2 + th (rc3 + (1-th) (rc4 + th (rc5
 * + (1-th) (rc6 + th rc7)))))), Hairer's CONTD5 / CONTD8 form. rc0..rc3 make the cubic
 * Hermite interpolant of (y, f(y)) and (y1, f(y1)); DOPRI5 adds rc4 with Hairer's
 * coefficients d_j (scipy's RK45.P[:, 3]) to reach order 4; DOP853 adds rc4..rc7 = h D K
 * over its 16 extended stages (the three extra ones computed here) to reach order 7. */
static void rk_dense_prepare(hf_rk *r, double h) {
    static const double d1 = -12715105075.0 / 11282082432.0, d3 = 87487479700.0 / 32700410799.0,
                        d4 = -10690763975.0 / 1880347072.0, d5 = 701980252875.0 / 199316789632.0,
                        d6 = -1453857185.0 / 822651844.0, d7 = 69997945.0 / 29380423.0;
    int i, j, s, d8 = r->method == HF_METHOD_DOP853;
    double **k = r->k, *kl = r->k[r->klast];
    if (d8) { /* the three extra stages of the dense output */
        for (s = 13; s < 16; s++) {
            for (i = 0; i < r->n; i++) {
                double acc = 0.0;
                for (j = 0; j < s; j++) acc += D8_AX[s - 13][j] * k[j][i];
                r->ytmp[i] = r->y[i] + h * acc;
            }
            hf_rk_rhs(r->user, r->ytmp, k[s]);
        }
    }
    for (i = 0; i < r->n; i++) {
        double ydiff = r->y1[i] - r->y[i];
        double bspl = h * k[0][i] - ydiff;
        r->rc[0][i] = r->y[i];
        r->rc[1][i] = ydiff;
        r->rc[2][i] = bspl;
        r->rc[3][i] = ydiff - h * kl[i] - bspl;
        if (d8) {
            for (s = 0; s < 4; s++) {
                double acc = 0.0;
                for (j = 0; j < 16; j++) acc += D8_D[s][j] * k[j][i];
                r->rc[4 + s][i] = h * acc;
            }
        } else {
            r->rc[4][i] = h * (d1 * k[0][i] + d3 * k[2][i] + d4 * k[3][i] + d5 * k[4][i] + d6 * k[5][i] + d7 * k[6][i]);
            r->rc[5][i] = r->rc[6][i] = r->rc[7][i] = 0.0;
        }
    }
}

static void rk_dense(const hf_rk *r, double th, double *y) {
    int i;
    double th1 = 1.0 - th;
    for (i = 0; i < r->n; i++)
        y[i] = r->rc[0][i] + th * (r->rc[1][i] + th1 * (r->rc[2][i] + th * (r->rc[3][i] + th1 * (r->rc[4][i]
               + th * (r->rc[5][i] + th1 * (r->rc[6][i] + th * r->rc[7][i]))))));
}
