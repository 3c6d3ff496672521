/* The model side of the stepper: the team as run-time data, looped over generated kernels.
 *
 * The generated code (hf_gen.c) holds small kernels only — one robot's behaviours and
 * input map (hf_krobot), its output point (hf_kpoint), one pair term and its gradient
 * (hf_kpair, hf_kpair_w), one cost (hf_kcost), one beam against one circle (hf_kdir,
 * hf_kray, hf_ksonar), one clearance, the approach-target vector of a reference point
 * (hf_kgoalb), the goal test at a reference point (hf_kgoal), one range test. Everything that
 * grows with the team — robots, the formations' edge lists, gains, obstacles, beams — is
 * the run-time vector k (layout: hf_abi.h HF_K_*, then the arrays documented in
 * _dynamics.py), read here once per context. So one library serves every team size.
 *
 * What the stepper calls (hybrid.c, events.c), each at a state z with the context's held
 * vector p (one-hot formation weights, sonar, range mask per edge, held inputs):
 *   m_rhs     -> zdot (nz)        m_sample  -> held block (ns = 2N + E)
 *   m_control -> u (2N)           m_costs   -> G (M)
 *   m_gdot    -> dG/dt (M)        m_clear   -> q (N): per robot, the smallest squared gap
 *   m_goal    -> g (1)                        ‖p_i − c‖² − R² to an obstacle or a robot k > i
 * Goal target (HF_K_GOAL_TARGET): the approach-target vector and the stop test are the
 * kernels hf_kgoalb / hf_kgoal at reference points x_r (goal_refs): each robot's point
 * (1, "each"), the team's centroid (2, "centroid": one evaluation per state, O(N)), or
 * x_i − o_i with o_i robot i's slot offset in the formations weighted by p (3, "slots").
 * Cost per call: O(N + E) plus the neighbour pairs (collisions, sonar against robots),
 * found from a Verlet list (below); obstacles are tested against every robot with a
 * distance cull before any beam is cast.
 *
 * Neighbour lists. Pairs of bodies within reach + skin (reach: two radii, or the sonar's
 * D plus a radius) are found with a hashed uniform grid of cell size reach + skin and
 * kept until some body has moved more than skin/2 from where it was at the build; then
 * every pair left out is still farther apart than reach, so no contact and no sonar hit
 * can involve it. The check runs at every state evaluated (an O(N) pass) and the list is
 * rebuilt at that state when it fails, so the sign of every clearance event is always
 * that of the true minimum over all pairs.
 */

#define K_CALL(m, fn) fn((m)->arg, (m)->res, (m)->iw, (m)->w, 0)

typedef struct hf_model {
    int N, D, M, E, nobst, nbeam, sonar, sensing;
    int target;  /* an HF_TARGET_*: the goal's reference points */
    int scope;   /* an HF_SCOPE_*: one team mode, or a mode per robot with incident or sensed local costs */
    int rev;     /* 1: range events (continuous sensing): every pair i < k is an event function */
    int heldx;   /* 1: the held block ends with the sensed points (2N): robot scope sensed, or range events */
    double *VR;  /* robot scope: V_j^i (N·M), dV_j^i/dt (N·M) */
    const double *tp, *cw, *dw, *gik, *gki, *obst, *beam, *slot;
    int *fs, *ei, *ek;
    double *X, *XD, *H, *BF, *zd, *V, *s, *BG, *XR;
    double *zlast; /* the state m->X and m->H were last computed at */
    int have_last;
    const casadi_real *arg[8];
    casadi_real *res[4];
    casadi_int *iw;
    casadi_real *w;
    /* neighbour list (CSR over robots, both directions) */
    double reach, skin, *ref;
    int built, *nstart, *nidx;
    long ncap;
    /* hashed grid */
    int nb, *bstart, *bitem, *bcell, *bcur;
    /* sonar candidates of one robot: circles (cx, cy, rho) */
    double *circ;
} hf_model;

static void kgrow(casadi_int *a, casadi_int *r, casadi_int *i, casadi_int *w,
                  int (*wk)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
    casadi_int a2, r2, i2, w2;
    wk(&a2, &r2, &i2, &w2);
    if (a2 > *a) *a = a2;
    if (r2 > *r) *r = r2;
    if (i2 > *i) *i = i2;
    if (w2 > *w) *w = w2;
}

static void m_close(hf_ctx *c) {
    hf_model *m = (hf_model *)c->model;
    if (!m) return;
    free(m->fs); free(m->ei); free(m->ek); free(m->X); free(m->XD); free(m->H); free(m->zlast); free(m->BF); free(m->zd); free(m->V); free(m->VR);
    free(m->s); free(m->iw); free(m->w); free(m->ref); free(m->nstart); free(m->nidx);
    free(m->bstart); free(m->bitem); free(m->bcell); free(m->bcur); free(m->circ);
    free(m->BG); free(m->XR);
    free(m);
    c->model = NULL;
}

/* Forget what the last run left (the neighbour list and the cached state): a new run
 * starts as on a fresh context. */
static void m_reset(hf_ctx *c) {
    hf_model *m = (hf_model *)c->model;
    m->built = 0;
    m->have_last = 0;
}

/* m_open's parts: the header's sizes and codes, the arrays of k (hf_k_layout, generated
 * from the interface's one table), the kernels' work, the model's own arrays, and the
 * context's sizes. Each returns 0, or -1 when k does not fit these kernels or memory ran out. */

static int m_read_header(hf_model *m, const double *k, int nk) {
    hf_klayout L;
    m->N = (int)k[HF_K_N]; m->D = (int)k[HF_K_D]; m->M = (int)k[HF_K_M]; m->E = (int)k[HF_K_E];
    m->nobst = (int)k[HF_K_NOBST]; m->nbeam = (int)k[HF_K_NBEAM];
    m->sonar = (int)k[HF_K_SONAR]; m->sensing = k[HF_K_SENSING] != 0.0;
    m->target = (int)k[HF_K_GOAL_TARGET];
    m->scope = (int)k[HF_K_SCOPE]; m->rev = k[HF_K_RANGE_EVENTS] != 0.0 && m->sensing;
    m->heldx = m->scope == HF_SCOPE_ROBOT_SENSED || m->rev;
    if (m->scope < 0 || m->scope >= HF_N_SCOPE || m->target < 0 || m->target >= HF_N_TARGET) return -1;
    if (m->N < 1 || m->M < 1 || m->E < 0 || m->D != (int)hf_kpoint_sparsity_in(0)[0]) return -1;
    hf_k_layout(k, &L);
    return L.end == nk ? 0 : -1;
}

/* the arrays of k: pointers into it, and the edge lists as ints (checked) */
static int m_map_arrays(hf_model *m, const double *k) {
    hf_klayout L;
    int q;
    hf_k_layout(k, &L);
    m->tp = k + HF_K_RADIUS;
    m->cw = k + L.cw; m->dw = k + L.dw; m->gik = k + L.gik; m->gki = k + L.gki;
    m->obst = k + L.obst; m->beam = k + L.beam;
    m->slot = m->target == HF_TARGET_SLOTS ? k + L.slot : NULL;
    m->fs = (int *)calloc(m->M + 1, sizeof(int));
    m->ei = (int *)calloc(m->E + 1, sizeof(int));
    m->ek = (int *)calloc(m->E + 1, sizeof(int));
    if (!m->fs || !m->ei || !m->ek) return -1;
    for (q = 0; q <= m->M; q++) m->fs[q] = (int)k[L.fstart + q];
    for (q = 0; q < m->E; q++) {
        m->ei[q] = (int)k[L.ei + q]; m->ek[q] = (int)k[L.ek + q];
        if (m->ei[q] < 0 || m->ei[q] >= m->N || m->ek[q] < 0 || m->ek[q] >= m->N) return -1;
    }
    return (m->fs[0] != 0 || m->fs[m->M] != m->E) ? -1 : 0;
}

/* the kernels' largest work sizes, and their work arrays */
static int m_kernel_work(hf_model *m) {
    casadi_int a = 0, r = 0, i = 0, w = 0;
    kgrow(&a, &r, &i, &w, hf_kpoint_work); kgrow(&a, &r, &i, &w, hf_krobot_work);
    kgrow(&a, &r, &i, &w, hf_kpair_work); kgrow(&a, &r, &i, &w, hf_kpair_w_work);
    kgrow(&a, &r, &i, &w, hf_kcost_work); kgrow(&a, &r, &i, &w, hf_kdir_work);
    kgrow(&a, &r, &i, &w, hf_kray_work); kgrow(&a, &r, &i, &w, hf_ksonar_work);
    kgrow(&a, &r, &i, &w, hf_kclear_work); kgrow(&a, &r, &i, &w, hf_kgoal_work);
    kgrow(&a, &r, &i, &w, hf_kinrange_work); kgrow(&a, &r, &i, &w, hf_kgoalb_work);
    if (a > 8 || r > 4) return -1;
    m->iw = (casadi_int *)calloc(i + 1, sizeof(casadi_int));
    m->w = (casadi_real *)calloc(w + 1, sizeof(casadi_real));
    return (m->iw && m->w) ? 0 : -1;
}

/* n zeroed elements of `size` bytes (never a 0-byte request); *fail set when out of memory */
static void *hf_calloc(int *fail, size_t n, size_t size) {
    void *p = calloc(n ? n : 1, size);
    if (!p) *fail = 1;
    return p;
}

/* the model's own arrays: points, headings, costs, neighbour list and grid, sonar work */
static int m_alloc(hf_model *m) {
    int fail = 0;
    size_t N = (size_t)m->N, M = (size_t)m->M, nz = N * (size_t)m->D, d = sizeof(double);
    m->X = (double *)hf_calloc(&fail, 2 * N, d); m->XD = (double *)hf_calloc(&fail, 2 * N, d);
    m->H = (double *)hf_calloc(&fail, 2 * N, d); m->zlast = (double *)hf_calloc(&fail, nz, d);
    m->BF = (double *)hf_calloc(&fail, 2 * N, d); m->zd = (double *)hf_calloc(&fail, nz, d);
    m->V = (double *)hf_calloc(&fail, M, d); m->VR = (double *)hf_calloc(&fail, 2 * N * M, d);
    m->s = (double *)hf_calloc(&fail, 2 * N, d); m->ref = (double *)hf_calloc(&fail, 2 * N, d);
    m->nstart = (int *)hf_calloc(&fail, N + 1, sizeof(int));
    m->bcell = (int *)hf_calloc(&fail, N, sizeof(int)); m->bitem = (int *)hf_calloc(&fail, N, sizeof(int));
    for (m->nb = 16; m->nb < 2 * m->N; m->nb *= 2) {}
    m->bstart = (int *)hf_calloc(&fail, (size_t)m->nb + 1, sizeof(int));
    m->bcur = (int *)hf_calloc(&fail, (size_t)m->nb, sizeof(int));
    m->circ = (double *)hf_calloc(&fail, 3 * ((size_t)m->nobst + N), d);
    m->BG = (double *)hf_calloc(&fail, 2 * N, d); m->XR = (double *)hf_calloc(&fail, 2 * N, d);
    return fail ? -1 : 0;
}

/* the neighbour lists' reach (two radii, or the sonar's D plus a radius) and skin; the
 * context's sizes */
static void m_sizes(hf_ctx *c, hf_model *m) {
    int N = m->N;
    double R = m->tp[HF_K_RADIUS - HF_K_RADIUS], D = m->tp[HF_K_AV_D - HF_K_RADIUS];
    m->reach = 2 * R;
    if (m->nbeam > 0 && m->sonar != HF_SONAR_NONE && D + R > m->reach) m->reach = D + R;
    m->skin = m->tp[HF_K_SKIN - HF_K_RADIUS];
    if (!(m->skin >= 0)) m->skin = 0;
    c->nz = N * m->D;
    c->M = m->M;
    c->nc = N;
    c->ns = 2 * N + m->E + (m->heldx ? 2 * N : 0);
    c->blocks = m->scope != HF_SCOPE_TEAM;
    c->ng = c->blocks ? N * m->M : m->M;
    c->pm = c->blocks ? N : m->M;
    c->nr = m->rev ? N * (N - 1) / 2 : 0;
    c->np = c->pm + c->ns + 2 * N;
}

/* Read the run-time data k (length nk) into a new model of the context and set the
 * context's sizes. Returns 0, or -1 when k does not fit these kernels or memory ran out
 * (the caller frees what was allocated: m_close). */
static int m_open(hf_ctx *c, const double *k, int nk) {
    hf_model *m;
    if (nk < HF_K_HEADER) return -1;
    m = (hf_model *)calloc(1, sizeof(hf_model));
    if (!m) return -1;
    c->model = m;
    if (m_read_header(m, k, nk) || m_map_arrays(m, k) || m_kernel_work(m) || m_alloc(m)) return -1;
    m_sizes(c, m);
    return 0;
}

#define TPV(m, slot) ((m)->tp[(slot) - HF_K_RADIUS])

/* output points of every robot into m->X, headings (cos, sin) into m->H (and the points'
 * velocities into m->XD when zd) */
static void m_points(hf_model *m, const double *z, const double *zd) {
    int i;
    size_t nz = (size_t)m->N * m->D;
    /* the event vector evaluates costs, clearances and the goal at one state: compute its
     * points (one sincos per unicycle) once */
    if (!zd && m->have_last && memcmp(z, m->zlast, sizeof(double) * nz) == 0) return;
    memcpy(m->zlast, z, sizeof(double) * nz);
    m->have_last = 1;
    for (i = 0; i < m->N; i++) {
        const casadi_real *A[3]; casadi_real *R[3];
        A[0] = z + (size_t)i * m->D; A[1] = zd ? zd + (size_t)i * m->D : NULL; A[2] = m->tp;
        R[0] = m->X + 2 * i; R[1] = zd ? m->XD + 2 * i : NULL; R[2] = m->H + 2 * i;
        hf_kpoint(A, R, m->iw, m->w, 0);
    }
}

/* --- neighbour lists ------------------------------------------------------------------ */

static unsigned cell_hash(long cx, long cy, int nb) {
    unsigned long h = (unsigned long)cx * 73856093UL ^ (unsigned long)cy * 19349663UL;
    return (unsigned)(h & (unsigned long)(nb - 1));
}

static long cell_of(double v, double h) { return (long)floor(v / h); }

/* the neighbour list's next entry k (grown by doubling); 0 or -1 (memory) */
static int nbr_push(hf_model *m, long *cnt, int k) {
    if (*cnt >= m->ncap) {
        long nc = m->ncap ? 2 * m->ncap : 8L * m->N;
        int *ni = (int *)realloc(m->nidx, sizeof(int) * nc);
        if (!ni) return -1;
        m->nidx = ni; m->ncap = nc;
    }
    m->nidx[(*cnt)++] = k;
    return 0;
}

/* counting sort of the robots (at m->ref) by grid bucket of cell size h */
static void nbr_buckets(hf_model *m, double h) {
    int i, b, N = m->N;
    memset(m->bstart, 0, sizeof(int) * (m->nb + 1));
    for (i = 0; i < N; i++) {
        double x = m->ref[2 * i], y = m->ref[2 * i + 1];
        m->bcell[i] = isfinite(x) && isfinite(y) ? (int)cell_hash(cell_of(x, h), cell_of(y, h), m->nb) : -1;
        if (m->bcell[i] >= 0) m->bstart[m->bcell[i] + 1]++;
    }
    for (b = 0; b < m->nb; b++) m->bstart[b + 1] += m->bstart[b];
    /* place items: a cursor per bucket, from its start */
    memcpy(m->bcur, m->bstart, sizeof(int) * m->nb);
    for (i = 0; i < N; i++) if (m->bcell[i] >= 0) m->bitem[m->bcur[m->bcell[i]]++] = i;
}

/* robot i's neighbours within h (squared h2) from the 3x3 block of buckets around it;
 * 0 or -1 (memory) */
static int nbr_robot(hf_model *m, int i, double h, double h2, long *cnt) {
    double x = m->ref[2 * i], y = m->ref[2 * i + 1];
    long cx = cell_of(x, h), cy = cell_of(y, h);
    unsigned bks[9];
    int b, p, q;
    for (b = 0; b < 9; b++) bks[b] = cell_hash(cx + b / 3 - 1, cy + b % 3 - 1, m->nb);
    for (b = 0; b < 9; b++) {
        unsigned bk = bks[b];
        int dup = 0;
        /* a bucket reached twice from this 3x3 block (hash collision) is scanned once */
        for (p = 0; p < b; p++) if (bks[p] == bk) dup = 1;
        if (dup) continue;
        for (q = m->bstart[bk]; q < m->bstart[bk + 1]; q++) {
            int k = m->bitem[q];
            double ax = m->ref[2 * k] - x, ay = m->ref[2 * k + 1] - y;
            if (k == i || ax * ax + ay * ay > h2) continue;
            if (nbr_push(m, cnt, k) != 0) return -1;
        }
    }
    return 0;
}

/* rebuild the list of pairs within reach + skin at the bodies of z; 0 or -1 (memory) */
static int nbr_build(hf_model *m, const double *z) {
    int i, N = m->N;
    double h = m->reach + m->skin, h2 = h * h;
    long cnt = 0;
    for (i = 0; i < N; i++) { m->ref[2 * i] = z[(size_t)i * m->D]; m->ref[2 * i + 1] = z[(size_t)i * m->D + 1]; }
    m->built = 1;
    if (!(h > 0) || N < 2) { memset(m->nstart, 0, sizeof(int) * (N + 1)); return 0; }
    nbr_buckets(m, h);
    for (i = 0; i < N; i++) {
        m->nstart[i] = (int)cnt;
        if (m->bcell[i] >= 0 && nbr_robot(m, i, h, h2, &cnt) != 0) return -1;
    }
    m->nstart[N] = (int)cnt;
    return 0;
}

/* make the list valid at the bodies of z (rebuild when a body moved more than skin/2) */
static void nbr_ensure(hf_ctx *c, const double *z) {
    hf_model *m = (hf_model *)c->model;
    int i;
    double lim = 0.25 * m->skin * m->skin;
    if (m->built) {
        for (i = 0; i < m->N; i++) {
            double ax = z[(size_t)i * m->D] - m->ref[2 * i], ay = z[(size_t)i * m->D + 1] - m->ref[2 * i + 1];
            if (!(ax * ax + ay * ay <= lim)) break;
        }
        if (i == m->N) return;
    }
    if (nbr_build(m, z) != 0) { m->built = 0; c->nbr_fail = 1; }
    c->st.nrebuild++;
}

/* --- behaviours ------------------------------------------------------------------------ */

/* world-frame sonar vector of robot i at z (bodies of z; list valid at z) into s[2] */
static void ring(hf_model *m, const double *z, int i, double *s) {
    const double *zi = z + (size_t)i * m->D;
    double th = m->D == 3 ? zi[2] : 0.0, D = TPV(m, HF_K_AV_D), R = TPV(m, HF_K_RADIUS), u[2], d, r, bs[2];
    int q, b, nc = 0;
    bs[0] = bs[1] = 0.0;
    /* circles that can give a reading below D: centre within D + radius of the body */
    for (q = 0; q < m->nobst; q++) {
        const double *o = m->obst + 3 * q;
        double ax = o[0] - zi[0], ay = o[1] - zi[1], lim = D + o[2];
        if (ax * ax + ay * ay > lim * lim) continue;
        m->circ[3 * nc] = o[0]; m->circ[3 * nc + 1] = o[1]; m->circ[3 * nc + 2] = o[2]; nc++;
    }
    if (m->built) for (q = m->nstart[i]; q < m->nstart[i + 1]; q++) {
        const double *zk = z + (size_t)m->nidx[q] * m->D;
        double ax = zk[0] - zi[0], ay = zk[1] - zi[1], lim = D + R;
        if (ax * ax + ay * ay > lim * lim) continue;
        m->circ[3 * nc] = zk[0]; m->circ[3 * nc + 1] = zk[1]; m->circ[3 * nc + 2] = R; nc++;
    }
    for (b = 0; b < m->nbeam; b++) {
        m->arg[0] = &th; m->arg[1] = m->beam + 2 * b; m->res[0] = u;
        K_CALL(m, hf_kdir);
        d = D;
        for (q = 0; q < nc; q++) {
            double dn;
            m->arg[0] = zi; m->arg[1] = u; m->arg[2] = m->circ + 3 * q; m->arg[3] = &d; m->res[0] = &dn;
            K_CALL(m, hf_kray);
            d = dn;
        }
        m->arg[0] = &d; m->arg[1] = m->tp; m->res[0] = &r;
        K_CALL(m, hf_ksonar);
        bs[0] += r * m->beam[2 * b]; bs[1] += r * m->beam[2 * b + 1]; /* body frame */
    }
    m->arg[0] = &th; m->arg[1] = bs; m->res[0] = s; /* to the world frame */
    K_CALL(m, hf_kdir);
}

/* --- the edge pass ---------------------------------------------------------------------
 * Every loop over a formation's edges (flow, costs, cost rates) is one pass over the edge
 * arrays, structure of arrays (ei, ek, dw, gik, gki, mask), with the generated pair kernel
 * inlined into it: edge_pair copies the edge's arguments into local arrays and calls
 * hf_kpair / hf_kpair_w with local argument tables, so once gcc inlines the kernel (HF_FUSED
 * forces it: the kernels are in this translation unit) the arguments are registers, the
 * kernel's tests for absent arguments fold away, an unwanted W is never computed, and the
 * pass is straight-line code per edge with no call. The formulas are CasADi's, unchanged:
 * the same operations in the same order as a call of the kernel, so the results are the
 * kernel path's bit for bit.
 * Compiled with -DHF_PER_EDGE_CALLS, edge_pair calls the kernel once per edge through the
 * context's argument tables instead (the path before the fused pass; a test compares both). */
#ifdef HF_PER_EDGE_CALLS
#define HF_FUSED __attribute__((noinline))
static __attribute__((noinline)) void edge_pair(hf_model *m, const double *xi, const double *xk, const double *dw,
                                                double *W, double *g) {
    m->arg[0] = xi; m->arg[1] = xk; m->arg[2] = dw; m->res[0] = W; m->res[1] = g;
    if (g) K_CALL(m, hf_kpair); else K_CALL(m, hf_kpair_w);
}
#else
#define HF_FUSED __attribute__((flatten))
/* W_e (when W) and ∂W_e/∂x_i (when g) of the edge (xi, xk) with data dw = (Δ_e, τ_e) */
static inline void edge_pair(hf_model *m, const double *xi, const double *xk, const double *dw,
                             double *W, double *g) {
    casadi_real a[2] = {xi[0], xi[1]}, b[2] = {xk[0], xk[1]}, d[2] = {dw[0], dw[1]}, w1[1], g2[2];
    const casadi_real *A[3] = {a, b, d};
    casadi_real *R[2] = {W ? w1 : NULL, g2};
    if (g) hf_kpair(A, R, m->iw, m->w, 0); else hf_kpair_w(A, R, m->iw, m->w, 0);
    if (W) *W = w1[0];
    if (g) { g[0] = g2[0]; g[1] = g2[1]; }
}
#endif

/* The formation flow of edges e0 .. e1-1 with weight wj, added into m->BF in edge order:
 * BF_i −= wj γ_ik m_e ∂W_e/∂x_i, BF_k += wj γ_ki m_e ∂W_e/∂x_i (edges out of range skipped). */
static HF_FUSED void edges_flow(hf_model *m, int e0, int e1, double wj, const double *mask) {
    const int *restrict ei = m->ei, *restrict ek = m->ek;
    const double *restrict X = m->X, *restrict dw = m->dw, *restrict gik = m->gik, *restrict gki = m->gki;
    double *restrict BF = m->BF;
    int e;
    for (e = e0; e < e1; e++) {
        int i = ei[e], k = ek[e];
        double g[2], a, b;
        if (mask[e] == 0.0) continue;
        edge_pair(m, X + 2 * i, X + 2 * k, dw + 2 * e, NULL, g);
        a = wj * gik[e] * mask[e]; b = wj * gki[e] * mask[e];
        BF[2 * i] -= a * g[0]; BF[2 * i + 1] -= a * g[1];
        BF[2 * k] += b * g[0]; BF[2 * k + 1] += b * g[1];
    }
}

/* V = Σ W_e over edges e0 .. e1-1 (in edge order); and, when XD holds the points'
 * velocities, dV/dt = Σ ∂W_e/∂x_i · (ẋ_i − ẋ_k) into *dV */
static HF_FUSED double edges_potential(hf_model *m, int e0, int e1, const double *XD, double *dV) {
    const int *restrict ei = m->ei, *restrict ek = m->ek;
    const double *restrict X = m->X, *restrict dw = m->dw;
    double V = 0.0, R = 0.0;
    int e;
    for (e = e0; e < e1; e++) {
        int i = ei[e], k = ek[e];
        double W, g[2];
        if (!XD) { edge_pair(m, X + 2 * i, X + 2 * k, dw + 2 * e, &W, NULL); V += W; continue; }
        edge_pair(m, X + 2 * i, X + 2 * k, dw + 2 * e, &W, g);
        V += W;
        R += g[0] * (XD[2 * i] - XD[2 * k]) + g[1] * (XD[2 * i + 1] - XD[2 * k + 1]);
    }
    if (dV) *dV = R;
    return V;
}

/* formation behaviour of every robot into m->BF (m->X must hold the points of z):
 * −Σ_j p_j Σ_{e in j} γ m_e ∂W_e/∂x, with p_j the held formation weights */
static HF_FUSED void behaviour(hf_ctx *c) {
    hf_model *m = (hf_model *)c->model;
    const double *mask = c->p + c->pm + 2 * m->N;
    int j, e;
    memset(m->BF, 0, sizeof(double) * 2 * m->N);
    if (m->scope != HF_SCOPE_TEAM) { /* robot scope: each robot's term from its own mode's edges (c->p[i] = j_i) */
        for (j = 0; j < m->M; j++) {
            for (e = m->fs[j]; e < m->fs[j + 1]; e++) {
                int i = m->ei[e], k = m->ek[e], on_i = (int)c->p[i] == j, on_k = (int)c->p[k] == j;
                double g[2], a, b;
                if (mask[e] == 0.0 || !(on_i || on_k)) continue;
                edge_pair(m, m->X + 2 * i, m->X + 2 * k, m->dw + 2 * e, NULL, g);
                a = on_i ? m->gik[e] * mask[e] : 0.0; b = on_k ? m->gki[e] * mask[e] : 0.0;
                m->BF[2 * i] -= a * g[0]; m->BF[2 * i + 1] -= a * g[1];
                m->BF[2 * k] += b * g[0]; m->BF[2 * k + 1] += b * g[1];
            }
        }
        return;
    }
    for (j = 0; j < m->M; j++) {
        double wj = c->p[j];
        if (wj == 0.0) continue;
        edges_flow(m, m->fs[j], m->fs[j + 1], wj, mask);
    }
}

/* sonar vectors of every robot (2N): cast now into m->s (sonar in the flow), the held ones
 * in p (sampled), or m->s as allocated, zero (no sonar: nothing writes it) */
static const double *sonar_now(hf_ctx *c, const double *z) {
    hf_model *m = (hf_model *)c->model;
    int i;
    if (m->sonar == HF_SONAR_FLOW) {
        nbr_ensure(c, z);
        for (i = 0; i < m->N; i++) ring(m, z, i, m->s + 2 * i);
    } else if (m->sonar == HF_SONAR_SAMPLED) {
        return c->p + c->pm;
    }
    return m->s;
}

/* Reference points of the goal target into m->XR (m->X must hold the points); returns how
 * many there are: N (each robot's own, or x_i − o_i for slots) or 1 (the centroid). */
static int goal_refs(hf_ctx *c) {
    hf_model *m = (hf_model *)c->model;
    int i, j;
    if (m->target == HF_TARGET_CENTROID) {
        double sx = 0.0, sy = 0.0;
        for (i = 0; i < m->N; i++) { sx += m->X[2 * i]; sy += m->X[2 * i + 1]; }
        m->XR[0] = sx / m->N; m->XR[1] = sy / m->N;
        return 1;
    }
    memcpy(m->XR, m->X, sizeof(double) * 2 * m->N);
    if (m->target == HF_TARGET_SLOTS && m->scope != HF_SCOPE_TEAM) { /* robot scope: robot i's slot in its own formation j_i = p[i] */
        for (i = 0; i < m->N; i++) {
            const double *o = m->slot + 2L * m->N * (int)c->p[i] + 2 * i;
            m->XR[2 * i] -= o[0]; m->XR[2 * i + 1] -= o[1];
        }
        return m->N;
    }
    if (m->target == HF_TARGET_SLOTS)
        for (j = 0; j < m->M; j++) {
            const double *o = m->slot + 2L * m->N * j;
            double wj = c->p[j];
            if (wj == 0.0) continue;
            for (i = 0; i < 2 * m->N; i++) m->XR[i] -= wj * o[i];
        }
    return m->N;
}

/* approach-target vectors of every robot into m->BG (zero without a goal) */
static void goal_behaviour(hf_ctx *c) {
    hf_model *m = (hf_model *)c->model;
    int i, nr;
    if (m->target == HF_TARGET_NONE) return; /* m->BG as allocated, zero: nothing writes it */
    nr = goal_refs(c);
    for (i = 0; i < nr; i++) {
        m->arg[0] = m->XR + 2 * i; m->arg[1] = m->tp; m->res[0] = m->BG + 2 * i;
        K_CALL(m, hf_kgoalb);
    }
    for (i = nr; i < m->N; i++) { m->BG[2 * i] = m->BG[0]; m->BG[2 * i + 1] = m->BG[1]; } /* the centroid's */
}

/* the robots' flow (zdot, when not NULL) and inputs (u, 2 per robot, when not NULL) */
static void robots(hf_ctx *c, const double *z, double *zdot, double *u) {
    hf_model *m = (hf_model *)c->model;
    const double *uh = c->p + c->pm + c->ns, *sv;
    int i;
    m_points(m, z, NULL);
    behaviour(c);
    goal_behaviour(c);
    sv = sonar_now(c, z);
    for (i = 0; i < m->N; i++) {
        const casadi_real *A[7]; casadi_real *R[2];
        A[0] = z + (size_t)i * m->D; A[1] = m->H + 2 * i; A[2] = m->BF + 2 * i;
        A[3] = sv + 2 * i; A[4] = uh + 2 * i; A[5] = m->tp; A[6] = m->BG + 2 * i;
        R[0] = zdot ? zdot + (size_t)i * m->D : NULL; R[1] = u ? u + 2 * i : NULL;
        hf_krobot(A, R, m->iw, m->w, 0);
    }
}

static void m_rhs(hf_ctx *c, const double *z, double *zdot) { robots(c, z, zdot, NULL); }

static void m_control(hf_ctx *c, const double *z, double *u) { robots(c, z, NULL, u); }

/* the held block: sonar vectors (sampled sonar) and the range mask per edge */
static void m_sample(hf_ctx *c, const double *z, double *held) {
    hf_model *m = (hf_model *)c->model;
    int i, e;
    double *mask = held + 2 * m->N;
    if (m->sonar == HF_SONAR_SAMPLED) {
        nbr_ensure(c, z);
        for (i = 0; i < m->N; i++) ring(m, z, i, held + 2 * i);
    } else {
        memset(held, 0, sizeof(double) * 2 * m->N);
    }
    if (m->sensing) {
        m_points(m, z, NULL);
        for (e = 0; e < m->E; e++) {
            m->arg[0] = m->X + 2 * m->ei[e]; m->arg[1] = m->X + 2 * m->ek[e]; m->arg[2] = m->tp;
            m->res[0] = mask + e;
            K_CALL(m, hf_kinrange);
        }
    } else {
        for (e = 0; e < m->E; e++) mask[e] = 1.0;
    }
    if (m->heldx) { /* the points the sensed relation is taken at (robot scope, range events) */
        m_points(m, z, NULL);
        memcpy(mask + m->E, m->X, sizeof(double) * 2 * m->N);
    }
}

/* robot a senses robot b by the held sensed points (itself always; every robot without [sensing]) */
static int sensed(hf_ctx *c, int a, int b) {
    hf_model *m = (hf_model *)c->model;
    const double *xs = c->p + c->pm + 2 * m->N + m->E;
    double v;
    if (a == b || !m->sensing) return 1;
    m->arg[0] = xs + 2 * a; m->arg[1] = xs + 2 * b; m->arg[2] = m->tp; m->res[0] = &v;
    K_CALL(m, hf_kinrange);
    return v != 0.0;
}

/* Robot scope: V_j^i into m->VR[i·M + j] and, when xd (m->XD holds the points' velocities),
 * dV_j^i/dt into m->VR[N·M + i·M + j]. Incident: the terms of the pairs (i, k) of j with k in
 * range (the held mask); sensed: the terms of the pairs of j whose robots i both senses
 * (held sensed points). Terms are summed in edge order, as the team's V_j (so with every
 * pair sensed, V_j^i is V_j bitwise). */
static void local_potentials(hf_ctx *c, int xd) {
    hf_model *m = (hf_model *)c->model;
    const double *mask = c->p + c->pm + 2 * m->N;
    int j, e, i, N = m->N, M = m->M;
    double *V = m->VR, *dV = m->VR + (size_t)N * M;
    memset(m->VR, 0, sizeof(double) * 2 * (size_t)N * M);
    for (j = 0; j < M; j++) {
        for (e = m->fs[j]; e < m->fs[j + 1]; e++) {
            int a = m->ei[e], b = m->ek[e];
            double W, g[2], r = 0.0;
            if (xd) {
                edge_pair(m, m->X + 2 * a, m->X + 2 * b, m->dw + 2 * e, &W, g);
                r = g[0] * (m->XD[2 * a] - m->XD[2 * b]) + g[1] * (m->XD[2 * a + 1] - m->XD[2 * b + 1]);
            } else {
                edge_pair(m, m->X + 2 * a, m->X + 2 * b, m->dw + 2 * e, &W, NULL);
            }
            if (m->scope == HF_SCOPE_ROBOT_INCIDENT) {
                if (mask[e] == 0.0) continue;
                V[a * M + j] += W; V[b * M + j] += W;
                if (xd) { dV[a * M + j] += r; dV[b * M + j] += r; }
            } else {
                for (i = 0; i < N; i++) {
                    if (!(sensed(c, i, a) && sensed(c, i, b))) continue;
                    V[i * M + j] += W;
                    if (xd) dV[i * M + j] += r;
                }
            }
        }
    }
}

/* V_j of every formation into m->V (m->X must hold the points) */
static void potentials(hf_model *m) {
    int j;
    for (j = 0; j < m->M; j++) m->V[j] = edges_potential(m, m->fs[j], m->fs[j + 1], NULL, NULL);
}

static void m_costs(hf_ctx *c, const double *z, double *G) {
    hf_model *m = (hf_model *)c->model;
    int j;
    m_points(m, z, NULL);
    if (m->scope != HF_SCOPE_TEAM) { /* G[i·M + j] = G_j(V_j^i) */
        int q;
        local_potentials(c, 0);
        for (q = 0; q < m->N * m->M; q++) {
            m->arg[0] = m->VR + q; m->arg[1] = m->cw + 2 * (q % m->M); m->res[0] = G + q; m->res[1] = NULL;
            K_CALL(m, hf_kcost);
        }
        return;
    }
    potentials(m);
    for (j = 0; j < m->M; j++) {
        m->arg[0] = m->V + j; m->arg[1] = m->cw + 2 * j; m->res[0] = G + j; m->res[1] = NULL;
        K_CALL(m, hf_kcost);
    }
}

/* dG_j/dt along the current flow: G_j'(V_j) Σ_e ∂W_e/∂x_i · (ẋ_i − ẋ_k) */
static void m_gdot(hf_ctx *c, const double *z, double *gd) {
    hf_model *m = (hf_model *)c->model;
    int j;
    robots(c, z, m->zd, NULL);
    m_points(m, z, m->zd);
    if (m->scope != HF_SCOPE_TEAM) { /* dG_j(V_j^i)/dt = G_j'(V_j^i) dV_j^i/dt */
        int q, NM = m->N * m->M;
        double G, dG;
        local_potentials(c, 1);
        for (q = 0; q < NM; q++) {
            m->arg[0] = m->VR + q; m->arg[1] = m->cw + 2 * (q % m->M); m->res[0] = &G; m->res[1] = &dG;
            K_CALL(m, hf_kcost);
            gd[q] = dG * m->VR[NM + q];
        }
        return;
    }
    for (j = 0; j < m->M; j++) {
        double dV, G, dG, V = edges_potential(m, m->fs[j], m->fs[j + 1], m->XD, &dV);
        m->arg[0] = &V; m->arg[1] = m->cw + 2 * j; m->res[0] = &G; m->res[1] = &dG;
        K_CALL(m, hf_kcost);
        gd[j] = dG * dV;
    }
}

/* per robot i: the smallest squared gap to an obstacle or to a robot k > i (1 if none) */
static void m_clear(hf_ctx *c, const double *z, double *q) {
    hf_model *m = (hf_model *)c->model;
    int i, o, a;
    double R = TPV(m, HF_K_RADIUS), r2 = 2 * R;
    nbr_ensure(c, z);
    for (i = 0; i < m->N; i++) {
        const double *zi = z + (size_t)i * m->D;
        double best = INFINITY, v, rs;
        for (o = 0; o < m->nobst; o++) {
            rs = m->obst[3 * o + 2] + R;
            m->arg[0] = zi; m->arg[1] = m->obst + 3 * o; m->arg[2] = &rs; m->res[0] = &v;
            K_CALL(m, hf_kclear);
            if (!(v >= best)) best = v; /* NaN propagates */
        }
        if (m->built) for (a = m->nstart[i]; a < m->nstart[i + 1]; a++) {
            int k = m->nidx[a];
            if (k <= i) continue;
            m->arg[0] = zi; m->arg[1] = z + (size_t)k * m->D; m->arg[2] = &r2; m->res[0] = &v;
            K_CALL(m, hf_kclear);
            if (!(v >= best)) best = v;
        }
        q[i] = best == INFINITY ? 1.0 : best;
    }
}

/* max over the reference points x_r of ‖x_r − x_g‖² − R² (negative: every robot, the
 * centroid, or every robot relative to its slot inside the stop radius) */
static void m_goal(hf_ctx *c, const double *z, double *g) {
    hf_model *m = (hf_model *)c->model;
    int i, nr;
    double best = -INFINITY, v;
    m_points(m, z, NULL);
    nr = goal_refs(c);
    for (i = 0; i < nr; i++) {
        m->arg[0] = m->XR + 2 * i; m->arg[1] = m->tp; m->res[0] = &v;
        K_CALL(m, hf_kgoal);
        if (v > best || isnan(v)) best = v;
    }
    *g = best;
}

/* Range events (continuous sensing), one per pair a < b in pair order: the squared distance
 * against δ², signed so that it turns negative when the pair's held relation changes
 * (δ² − d² while held in range, d² − δ² while held out of range). */
static void m_range(hf_ctx *c, const double *z, double *r) {
    hf_model *m = (hf_model *)c->model;
    int a, b, q = 0;
    double dl = TPV(m, HF_K_RANGE), v;
    m_points(m, z, NULL);
    for (a = 0; a < m->N; a++)
        for (b = a + 1; b < m->N; b++, q++) {
            m->arg[0] = m->X + 2 * a; m->arg[1] = m->X + 2 * b; m->arg[2] = &dl; m->res[0] = &v;
            K_CALL(m, hf_kclear);
            r[q] = sensed(c, a, b) ? -v : v;
        }
}

/* the pair (a < b) of range event q */
static void range_pair(hf_ctx *c, int q, int *a, int *b) {
    int N = ((hf_model *)c->model)->N, i = 0;
    while (q >= N - 1 - i) { q -= N - 1 - i; i++; }
    *a = i; *b = i + 1 + q;
}
