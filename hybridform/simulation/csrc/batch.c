/* Many runs of one structure in one call (hf_batch, hf_batch_geo): for each of nruns
 * parameter sets k (same length nk: the same team sizes) and initial states z0, the run
 * hf.simulate makes — its initial mode and held block, then hf_run to the end in the same
 * chunks of the horizon (HF_BATCH_CHUNKS) — with its rows discarded and a summary kept: one
 * row of HF_N_BCOL values (HF_BCOL_*) and its first ns switches (time, source, target; NaN
 * beyond the last). Nothing is called back; a run that cannot start (no memory, k that does
 * not fit) has its own status row (HF_STATUS_FAIL).
 *
 * With a geometry vector per run (hf_batch_geo), the reductions a sweep's outcome columns
 * take over a run's output rows are made here, row by row as each pass writes them, with
 * the arithmetic of the numpy reductions over the stored rows (the same operations in the
 * same order, so the same doubles): the smallest body-to-obstacle gap, the smallest
 * centre-to-centre distance, the first row time at which the goal's stop rule holds, the
 * last row time and the initial mode. The geometry vector of a run (HF_GEO_* then the
 * obstacles as (cx, cy, r) and, for target "slots", the slot offsets (M x N x 2)) is built
 * by the caller from the model (hybridform.simulation._batch). */

/* rows of scratch output per pass (the loop needs HF_ROWS_RESERVE plus a switch instant's) */
#define HF_BATCH_ROWS 64
/* the chunks of the horizon hf.simulate calls hf_run with (its default chunks = 20) */
#define HF_BATCH_CHUNKS 20

/* the geometry vector's head (doubles), then 3 per obstacle, then the slot offsets */
enum { HF_GEO_N, HF_GEO_D, HF_GEO_UNICYCLE, HF_GEO_OFFSET, HF_GEO_RADIUS, HF_GEO_NOBS, HF_GEO_GOAL,
       HF_GEO_TARGET, HF_GEO_GX, HF_GEO_GY, HF_GEO_STOP, HF_GEO_M, HF_GEO_ROBOT_SCOPE, HF_GEO_HEAD };
enum { HF_GOAL_EACH = 0, HF_GOAL_CENTROID = 1, HF_GOAL_SLOTS = 2 };

/* the reductions of one run over its rows */
typedef struct batch_acc {
    const double *geo;
    double clear, dist, t_goal, t_last, mode0;
    long rows;
} batch_acc;

/* the team's initial mode at z: the first formation (declaration order) within the tie
 * band of the least cost, as the simulator's (and initial_modes' per robot) */
static int team_initial_mode(hf_ctx *c, const double *z) {
    int j;
    double gmin = INFINITY;
    m_costs(c, z, c->G);
    for (j = 0; j < c->M; j++) if (c->G[j] < gmin) gmin = c->G[j];
    for (j = 0; j < c->M; j++) if (c->G[j] <= gmin + c->opt.tie_rtol * fmax(fabs(c->G[j]), fabs(gmin))) return j;
    return 0;
}

/* the switch event rows of one hf_run call into sw (HF_N_SWCOL per switch, up to ns switches) */
static void batch_switches(const double *ev, int evn, double *sw, int ns, long *nsw) {
    int j;
    for (j = 0; j < evn; j++) {
        const double *row = ev + (size_t)j * HF_N_EVCOL;
        if (row[HF_EVCOL_KIND] != HF_EVENT_SWITCH || row[HF_EVCOL_SOURCE] < 0) continue;
        if (*nsw < ns) {
            double *s = sw + (size_t)HF_N_SWCOL * *nsw;
            s[HF_SWCOL_T] = row[HF_EVCOL_T]; s[HF_SWCOL_SOURCE] = row[HF_EVCOL_SOURCE];
            s[HF_SWCOL_TARGET] = row[HF_EVCOL_TARGET]; s[HF_SWCOL_ROBOT] = row[HF_EVCOL_ROBOT];
        }
        (*nsw)++;
    }
}

/* the output point of robot i at state z (numpy's states[..., :2] + l * (cos, sin)) */
static void batch_point(const double *g, const double *z, int i, double *x, double *y) {
    int d = (int)g[HF_GEO_D];
    *x = z[(size_t)i * d]; *y = z[(size_t)i * d + 1];
    if (g[HF_GEO_UNICYCLE] != 0.0) {
        double th = z[(size_t)i * d + 2];
        *x = *x + g[HF_GEO_OFFSET] * cos(th);
        *y = *y + g[HF_GEO_OFFSET] * sin(th);
    }
}

/* what the goal's stop rule measures at one row (runstats.goal_distance): NaN propagates */
static double batch_goal_distance(const double *g, const double *z, int mode) {
    int n = (int)g[HF_GEO_N], i, target = (int)g[HF_GEO_TARGET], nobs = (int)g[HF_GEO_NOBS];
    double gx = g[HF_GEO_GX], gy = g[HF_GEO_GY], x, y, dx, dy, best = -INFINITY, sx = 0.0, sy = 0.0;
    const double *off = g + HF_GEO_HEAD + 3 * nobs + (size_t)mode * n * 2;
    if (target == HF_GOAL_CENTROID) {
        for (i = 0; i < n; i++) {
            batch_point(g, z, i, &x, &y);
            if (i == 0) { sx = x; sy = y; } else { sx = sx + x; sy = sy + y; }
        }
        dx = sx / n - gx; dy = sy / n - gy;
        return sqrt(dx * dx + dy * dy);
    }
    for (i = 0; i < n; i++) {
        double v;
        batch_point(g, z, i, &x, &y);
        if (target == HF_GOAL_SLOTS) { x = x - off[2 * i]; y = y - off[2 * i + 1]; }
        dx = x - gx; dy = y - gy;
        v = sqrt(dx * dx + dy * dy);
        if (isnan(v)) return NAN;
        if (v > best) best = v;
    }
    return best;
}

/* fold rows [0, on) of one pass into the run's reductions (runstats: obstacle_clearance,
 * centre_separation, _time_to_goal; non-finite values are skipped by the minima) */
static void batch_reduce(batch_acc *a, const double *ot, const double *oz, const int *om, int on, int nz) {
    const double *g = a->geo;
    int n = (int)g[HF_GEO_N], d = (int)g[HF_GEO_D], nobs = (int)g[HF_GEO_NOBS], r, i, k, o;
    const double *obs = g + HF_GEO_HEAD;
    double rad = g[HF_GEO_RADIUS];
    for (r = 0; r < on; r++) {
        const double *z = oz + (size_t)r * nz;
        if (a->rows == 0) a->mode0 = om[r];
        a->rows++;
        a->t_last = ot[r];
        for (i = 0; i < n; i++) {
            double px = z[(size_t)i * d], py = z[(size_t)i * d + 1];
            for (o = 0; o < nobs; o++) {
                double dx = px - obs[3 * o], dy = py - obs[3 * o + 1];
                double gap = sqrt(dx * dx + dy * dy) - obs[3 * o + 2] - rad;
                if (isfinite(gap) && !(gap >= a->clear)) a->clear = gap;
            }
            for (k = i + 1; k < n; k++) {
                double dx = px - z[(size_t)k * d], dy = py - z[(size_t)k * d + 1];
                double dist = sqrt(dx * dx + dy * dy);
                if (isfinite(dist) && !(dist >= a->dist)) a->dist = dist;
            }
        }
        if (g[HF_GEO_GOAL] != 0.0 && isnan(a->t_goal)) {
            int mode = (g[HF_GEO_ROBOT_SCOPE] != 0.0 || om[r] < 0) ? 0 : om[r];
            if (batch_goal_distance(g, z, mode) <= g[HF_GEO_STOP]) a->t_goal = ot[r];
        }
    }
}

/* the summary row of a finished run */
static void batch_row(hf_ctx *c, int status, long nsw, const batch_acc *a, double *row) {
    row[HF_BCOL_STATUS] = status;
    row[HF_BCOL_T_END] = c->t;
    row[HF_BCOL_SWITCHES] = (double)nsw;
    row[HF_BCOL_STEPS] = (double)c->st.nsteps;
    row[HF_BCOL_REJECTED_STEPS] = (double)c->st.nrej;
    row[HF_BCOL_RHS_EVALUATIONS] = (double)c->st.nfev;
    row[HF_BCOL_FAIL_KIND] = c->st.fail_kind;
    row[HF_BCOL_ROWS] = (double)a->rows;
    row[HF_BCOL_T_LAST] = a->rows ? a->t_last : NAN;
    row[HF_BCOL_MODE0] = a->rows ? a->mode0 : NAN;
    row[HF_BCOL_MIN_CLEARANCE] = isfinite(a->clear) ? a->clear : NAN;
    row[HF_BCOL_MIN_DISTANCE] = isfinite(a->dist) ? a->dist : NAN;
    row[HF_BCOL_TIME_TO_GOAL] = a->t_goal;
}

/* the robots' initial modes as the simulator's majority (the formation most robots hold,
 * ties: the earlier declared); team scope: the first row's mode (set by batch_reduce) */
static double batch_majority(hf_ctx *c) {
    int n = c->pm, j, i, best = 0, cnt, bestc = -1;
    for (j = 0; j < c->M; j++) {
        for (cnt = 0, i = 0; i < n; i++) cnt += (int)c->p[i] == j;
        if (cnt > bestc) { bestc = cnt; best = j; }
    }
    return best;
}

/* the scratch buffers of one context's runs: the held block, output rows and event rows */
typedef struct batch_buf {
    int cap, evcap;
    double *held, *ot, *oz, *ev;
    int *om;
} batch_buf;

static void batch_buf_free(batch_buf *b) {
    free(b->held); free(b->ot); free(b->oz); free(b->ev); free(b->om);
    memset(b, 0, sizeof(*b));
}

/* the buffers for runs on context c; 0, or -1 out of memory */
static int batch_buf_alloc(batch_buf *b, hf_ctx *c) {
    b->cap = HF_BATCH_ROWS + 2 * c->extra_rows;
    b->evcap = 16 + 4 * (c->extra_events + 2);
    b->held = (double *)calloc((size_t)(c->np - c->pm) + 1, sizeof(double));
    b->ot = (double *)calloc((size_t)b->cap, sizeof(double));
    b->oz = (double *)calloc((size_t)b->cap * c->nz + 1, sizeof(double));
    b->ev = (double *)calloc((size_t)b->evcap * HF_N_EVCOL, sizeof(double));
    b->om = (int *)calloc((size_t)b->cap, sizeof(int));
    return (b->held && b->ot && b->oz && b->ev && b->om) ? 0 : -1;
}

/* one run of the batch on context c from z0 (reductions by geometry g, or none), with the
 * context's buffers b */
static void batch_one(hf_ctx *c, batch_buf *b, const double *z0, const double *g, double *row, double *sw, int ns) {
    int on, evn, status = 0, q;
    long nsw = 0;
    double mode0 = NAN;
    batch_acc acc = {g, INFINITY, INFINITY, NAN, NAN, NAN, 0};
    memset(b->held, 0, sizeof(double) * ((size_t)(c->np - c->pm) + 1)); /* held inputs 0 (hf_init takes them) */
    m_sample(c, z0, b->held); /* the held sensor block at z0 */
    hf_init(c, 0.0, z0, c->blocks ? 0 : team_initial_mode(c, z0), b->held);
    if (c->blocks) mode0 = batch_majority(c);
    for (q = 1; q <= HF_BATCH_CHUNKS; q++) {
        double t_stop = q == HF_BATCH_CHUNKS ? c->opt.tfinal : c->opt.tfinal * q / HF_BATCH_CHUNKS;
        do {
            status = hf_run(c, t_stop, b->ot, b->oz, b->om, b->cap, &on, b->ev, b->evcap, &evn);
            batch_switches(b->ev, evn, sw, ns, &nsw);
            if (g) batch_reduce(&acc, b->ot, b->oz, b->om, on, c->nz);
        } while (status == HF_STATUS_BUFFER);
        if (status != HF_STATUS_RUNNING) break;
    }
    if (c->blocks && acc.rows) acc.mode0 = mode0;
    batch_row(c, status, nsw, &acc, row);
}

/* nruns runs: options o (as hf_new), parameter sets K (nruns x nk, row-major), initial
 * states Z0 (nruns x nz), geometry vectors G (nruns x ng, or NULL: no reductions); out:
 * nruns x HF_N_BCOL summary rows; sw: nruns x ns x HF_N_SWCOL switches (t, source, target, robot), NaN
 * where a run switched fewer times. Returns the number of runs that could not start
 * (their rows say HF_STATUS_FAIL). Consecutive runs with the same k (byte for byte: an
 * ensemble over starts) run on one context and its buffers (hf_init starts every run as
 * on a fresh context); the general path (HF_NO_FAST_PATHS) makes a context per run. */
int hf_batch_geo(const double *o, const double *K, int nk, int nruns, const double *Z0, int nz, const double *G,
                 int ng, double *out, int ns, double *sw) {
    int r, i, failed = 0, ready = 0;
    hf_ctx *c = NULL;
    const double *kc = NULL;
    batch_buf buf;
    memset(&buf, 0, sizeof(buf));
    for (r = 0; r < nruns; r++) {
        double *row = out + (size_t)r * HF_N_BCOL, *s = sw + (size_t)r * ns * HF_N_SWCOL;
        const double *g = G ? G + (size_t)r * ng : NULL, *k = K + (size_t)r * nk;
        if (!(HF_FAST_PATHS && c && kc && memcmp(k, kc, sizeof(double) * (size_t)nk) == 0)) {
            hf_free(c);
            batch_buf_free(&buf);
            c = hf_new(o, k, nk);
            kc = k;
            ready = c && batch_buf_alloc(&buf, c) == 0;
        }
        for (i = 0; i < HF_N_SWCOL * ns; i++) s[i] = NAN;
        for (i = 0; i < HF_N_BCOL; i++) row[i] = NAN;
        if (!ready || c->nz != nz) {
            row[HF_BCOL_STATUS] = HF_STATUS_FAIL;
            row[HF_BCOL_FAIL_KIND] = c ? HF_FAIL_OUT_OF_MEMORY : HF_FAIL_NONE;
            failed++;
            continue;
        }
        batch_one(c, &buf, Z0 + (size_t)r * nz, g, row, s, ns);
    }
    hf_free(c);
    batch_buf_free(&buf);
    return failed;
}

/* hf_batch_geo without reductions (summaries of the loop only), so without the rows of the output grid */
int hf_batch(const double *o, const double *K, int nk, int nruns, const double *Z0, int nz, double *out, int ns,
             double *sw) {
    double oo[HF_N_OPT];
    memcpy(oo, o, sizeof(oo));
    /* no reductions read the rows: none on the output grid (out_dt only places those rows;
     * the rows a switch, a sample or the end writes, and the integration, are unchanged) */
    if (HF_FAST_PATHS) oo[HF_OPT_OUT_DT] = INFINITY;
    return hf_batch_geo(oo, K, nk, nruns, Z0, nz, NULL, 0, out, ns, sw);
}
