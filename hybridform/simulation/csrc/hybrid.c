/* The hybrid loop of the stepper: context, sampling instants, switches, chattering and
 * limits, output rows, and the functions the library exports (see _engine.py).
 *
 * hf_run advances the context with adaptive steps of the Runge-Kutta pair (rk.c); after
 * every accepted step it looks for events (events.c). A switch writes two output rows
 * (mode before, mode after) and an event row, changes the mode and restarts the pair
 * (the stage derivative of the old mode is not reused). Sampling instants, the end of a
 * dwell time and t_final are hit exactly by shortening the step. Python is never
 * called: hf_run returns when t_stop is reached, an output buffer is full, or the run
 * terminated (status other than HF_STATUS_RUNNING).
 */

/* Step-size controller h_new = h * clamp(SAFETY * err^(-1/(q+1)), SHRINK_MIN, GROW_MAX)
 * (Hairer & Wanner II.4). SAFETY 0.9: aim a little below the predicted optimum so the
 * next step is accepted with high probability (Hairer's fac). */
#define HF_SAFETY 0.9
/* At most a 5x reduction after a rejection: one bad estimate does not collapse h. */
#define HF_SHRINK_MIN 0.2
/* A non-finite step has no error estimate to scale from: quarter the step. */
#define HF_SHRINK_NONFINITE 0.25
/* At most 5x growth per step: a step whose error estimate was accidentally tiny does not
 * throw the next one far out (Hairer's codes allow 10 for DOPRI5, 6 for DOP853). */
#define HF_GROW_MAX 5.0
/* Step-size underflow: below 1e-14 |t| (about 45 ulp of t) t + h barely differs from t,
 * so the run cannot advance; it stops with HF_FAIL_STEP_UNDERFLOW. */
#define HF_H_UNDERFLOW 1e-14
/* A step that would end within 1% before a sampling instant (or dwell end, t_final) is
 * stretched to hit it, instead of leaving a sliver step that costs a full step. */
#define HF_STRETCH 1.01
/* Rows kept free while writing dense-output rows (any number per step: the step is not
 * capped at the output interval), for the rows one pass writes besides them: two at a
 * switch, one at a sample, one at the end, with margin. */
#define HF_ROWS_RESERVE 8
/* Event rows one pass can write: one switch or terminal event, after the end of a sliding
 * interval; or an alpha sample and the end of the interval (at t_final or at rest). */
#define HF_EVENTS_PER_PASS 2
/* Guard rates of up to this many modes fit on the stack; more go to the heap. */
#define HF_GDOT_STACK 64
/* Rest (at_rest): a flow below this many error tolerances per second. A converged flow
 * cannot be slower than the errors each step admits feed back into it: at rtol = atol =
 * 1e-12 the converged Fig. 1 triangle moves at 2-5e-12 /s (2-3 tolerances per second),
 * so one tolerance per second would never be met; ten is still 1e-11 /s there. */
#define HF_REST_FACTOR 10.0
/* Chattering needs at least two switches in the window (also the ring's smallest size). */
#define HF_CHATTER_MIN_COUNT 2

static void f_rhs(hf_ctx *c, const double *z, double *out) {
    m_rhs(c, z, out);
    c->nfev++;
}

/* Filippov's sliding flow (1 - alpha) f_sj + alpha f_sk (events.c, slide_rates): both flows
 * through the one wrapper f_rhs, each with its own held vector */
static void slide_flow(hf_ctx *c, const double *z, double *zdot) {
    int i;
    double hj, hk, a;
    memcpy(c->p, c->pk, sizeof(double) * c->np);
    f_rhs(c, z, c->fk);
    memcpy(c->p, c->pj, sizeof(double) * c->np);
    f_rhs(c, z, c->fj);
    slide_rates(c, z, &hj, &hk);
    a = slide_alpha(hj, hk);
    for (i = 0; i < c->nz; i++) zdot[i] = (1 - a) * c->fj[i] + a * c->fk[i];
}

/* the Runge-Kutta pair's flow: the generated right-hand side in the current mode, or the
 * sliding flow on a surface */
static void hf_rk_rhs(void *user, const double *z, double *zdot) {
    hf_ctx *c = (hf_ctx *)user;
    if (c->sliding) slide_flow(c, z, zdot);
    else f_rhs(c, z, zdot);
}

static void f_control(hf_ctx *c, const double *z) { m_control(c, z, c->p + c->pm + c->ns); }

static void f_sample(hf_ctx *c, const double *z) {
    /* the sensor block lives at p[M:M+ns]; then the held inputs, under sampled control */
    m_sample(c, z, c->p + c->pm);
    if (c->sampled_ctrl) f_control(c, z);
    c->nsamples++;
}

int hf_abi_version(void) { return HF_ABI_VERSION; }

void hf_free(hf_ctx *c);

/* a context from the option vector o (HF_N_OPT slots, HF_OPT_*) and the run-time data k
 * (length nk); NULL when out of memory or when k does not describe a team these kernels
 * can run (the engine checks that before calling) */
hf_ctx *hf_new(const double *o, const double *k, int nk) {
    hf_ctx *c = (hf_ctx *)calloc(1, sizeof(hf_ctx));
    if (!c) return NULL;
    c->nprm = nk;
    c->prm = (double *)calloc(nk + 1, sizeof(double));
    if (!c->prm) { free(c); return NULL; }
    if (nk) memcpy(c->prm, k, sizeof(double) * nk);
    if (m_open(c, c->prm, nk) != 0) { m_close(c); free(c->prm); free(c); return NULL; }
    c->sampled_ctrl = o[HF_OPT_SAMPLED_CONTROL] != 0.0;
    c->has_goal = o[HF_OPT_HAS_GOAL] != 0.0;
    c->ne = c->ng + c->nc + (c->has_goal ? 1 : 0) + c->nr;
    c->qrange = c->ng + c->nc + (c->has_goal ? 1 : 0);
    c->rtol = o[HF_OPT_RTOL]; c->atol = o[HF_OPT_ATOL]; c->h = c->h0 = o[HF_OPT_H0]; c->hmax = o[HF_OPT_HMAX];
    c->tfinal = o[HF_OPT_T_FINAL]; c->sample_dt = o[HF_OPT_SAMPLE_DT]; c->out_dt = o[HF_OPT_OUT_DT];
    c->hyst = o[HF_OPT_HYSTERESIS]; c->dwell = o[HF_OPT_MIN_DWELL]; c->chat_win = o[HF_OPT_CHATTER_WINDOW];
    c->chat_count = (long)o[HF_OPT_CHATTER_COUNT]; c->max_steps = (long)o[HF_OPT_MAX_STEPS];
    c->max_events = (long)o[HF_OPT_MAX_EVENTS]; c->nsub = (int)o[HF_OPT_NSUB]; c->hold = o[HF_OPT_HOLD] != 0.0;
    c->tie_rtol = o[HF_OPT_TIE_RTOL]; c->converge = o[HF_OPT_CONVERGE] != 0.0;
    c->slide_opt = o[HF_OPT_SLIDING] != 0.0;
    c->pend_ev = -1;
    c->extra_rows = c->blocks ? 2 * c->nc + 1 : (c->nr ? 1 : 0);
    c->extra_events = (c->blocks ? c->nc : 0) + c->nr;
    if (c->nsub < 1) c->nsub = 1;
    if (c->chat_count < HF_CHATTER_MIN_COUNT) c->chat_count = HF_CHATTER_MIN_COUNT;
    c->z = (double *)calloc(c->nz, sizeof(double));
    c->p = (double *)calloc(c->np, sizeof(double));
    c->rk.n = c->nz;
    c->rk.method = o[HF_OPT_METHOD] == HF_METHOD_DOP853 ? HF_METHOD_DOP853 : HF_METHOD_DOPRI5;
    c->rk.rtol = c->rtol; c->rk.atol = c->atol;
    c->rk.y = c->z;
    c->rk.user = c;
    c->eprev = (double *)calloc(c->ne, sizeof(double));
    c->ecur = (double *)calloc(c->ne, sizeof(double));
    c->emid = (double *)calloc(c->ne, sizeof(double));
    c->G = (double *)calloc(c->ng, sizeof(double));
    c->yloc = (double *)calloc(c->nz, sizeof(double));
    c->eloc = (double *)calloc(c->ne, sizeof(double));
    c->hist = (double *)calloc((size_t)c->chat_count * (c->blocks ? c->nc : 1), sizeof(double));
    c->nhistr = (long *)calloc((size_t)c->nc + 1, sizeof(long));
    c->msave = (int *)calloc((size_t)c->nc + 1, sizeof(int));
    c->dwr = (int *)calloc((size_t)c->nc + 1, sizeof(int));
    c->dwell_endr = (double *)calloc((size_t)c->nc + 1, sizeof(double));
    {   /* event-search work; never a 0-byte request */
        size_t ne = (size_t)c->ne + 1, M = (size_t)c->ng + 1, nz = (size_t)c->nz + 1, np = (size_t)c->np + 1;
        c->tau = (double *)calloc(M, sizeof(double)); c->taub = (double *)calloc(M, sizeof(double));
        c->rprev = (double *)calloc(ne, sizeof(double)); c->rcur = (double *)calloc(ne, sizeof(double));
        c->rmid = (double *)calloc(ne, sizeof(double)); c->rloc = (double *)calloc(ne, sizeof(double));
        c->gd = (double *)calloc(M, sizeof(double)); c->yb = (double *)calloc(nz, sizeof(double));
        c->efd = (double *)calloc(ne, sizeof(double)); c->eland = (double *)calloc(ne, sizeof(double));
        c->yland = (double *)calloc(nz, sizeof(double)); c->psave = (double *)calloc(np, sizeof(double));
        c->cand = (int *)calloc(M, sizeof(int));
        c->pj = (double *)calloc(np, sizeof(double)); c->pk = (double *)calloc(np, sizeof(double));
        c->fj = (double *)calloc(nz, sizeof(double)); c->fk = (double *)calloc(nz, sizeof(double));
        c->gdk = (double *)calloc(M, sizeof(double));
    }
    /* calloc of 0 bytes may return NULL: only a requested array missing is a failure */
    if (rk_setup(&c->rk) != 0 || (c->nz && (!c->z || !c->yloc))
        || (c->np && !c->p) || !c->prm || (c->ne && (!c->eprev || !c->ecur || !c->emid || !c->eloc))
        || (c->M && !c->G) || !c->hist || !c->nhistr || !c->msave || !c->dwr || !c->dwell_endr || !c->tau || !c->taub || !c->rprev || !c->rcur || !c->rmid
        || !c->rloc || !c->gd || !c->yb || !c->efd || !c->eland || !c->yland || !c->psave || !c->cand
        || !c->pj || !c->pk || !c->fj || !c->fk || !c->gdk) {
        hf_free(c);
        return NULL;
    }
    return c;
}

void hf_free(hf_ctx *c) {
    if (!c) return;
    m_close(c);
    free(c->z); free(c->p); free(c->prm);
    rk_release(&c->rk);
    free(c->eprev); free(c->ecur); free(c->emid); free(c->G); free(c->hist); free(c->nhistr); free(c->msave); free(c->dwr); free(c->dwell_endr); free(c->yloc); free(c->eloc);
    free(c->tau); free(c->taub); free(c->rprev); free(c->rcur); free(c->rmid); free(c->rloc); free(c->gd);
    free(c->yb); free(c->efd); free(c->eland); free(c->yland); free(c->psave); free(c->cand);
    free(c->pj); free(c->pk); free(c->fj); free(c->fk); free(c->gdk);
    free(c);
}

static void set_mode(hf_ctx *c, int j) {
    int k;
    c->mode = j;
    if (c->blocks) { for (k = 0; k < c->nc; k++) c->p[k] = (double)j; return; } /* every robot in j */
    for (k = 0; k < c->M; k++) c->p[k] = (k == j) ? 1.0 : 0.0;
}

/* Robot scope: every robot's initial mode, the first formation (declaration order) within
 * the tie band of its least local cost G_j(V_j^i) (as the team's initial mode). */
static void initial_modes(hf_ctx *c) {
    int i, j, M = c->M;
    m_costs(c, c->z, c->G);
    for (i = 0; i < c->nc; i++) {
        const double *g = c->G + (size_t)i * M;
        double gmin = INFINITY;
        for (j = 0; j < M; j++) if (g[j] < gmin) gmin = g[j];
        for (j = 0; j < M; j++) if (g[j] <= gmin + c->tie_rtol * fmax(fabs(g[j]), fabs(gmin))) break;
        c->p[i] = (double)(j < M ? j : 0);
    }
    c->mode = (int)c->p[0];
}

/* Everything a run changes, back to a fresh context's: status, failure, counters, the
 * step size, the dwell and chattering history, the pending work of the last step, the
 * model's neighbour list. */
static void reset_run(hf_ctx *c) {
    c->status = HF_STATUS_RUNNING;
    c->fail_kind = HF_FAIL_NONE; c->fail_t = 0.0; c->fail_h = 0.0; c->nbr_fail = 0;
    c->nsteps = c->nrej = c->nfev = c->nevents = c->nsamples = c->nroot = c->nevf = c->ngdot = c->nrebuild = 0;
    c->h = c->h0;
    c->alpha = 0.0; c->sj = c->sk = 0;
    c->pend_sample = 0; c->pend_t = c->pend_h = c->pend_end = 0.0; c->pend_incl = 0;
    c->th_sub_a = 0.0; c->root_exact = c->found_exact = 0;
    memset(c->nhistr, 0, sizeof(long) * ((size_t)c->nc + 1));
    memset(c->dwr, 0, sizeof(int) * ((size_t)c->nc + 1));
    memset(c->dwell_endr, 0, sizeof(double) * ((size_t)c->nc + 1));
    m_reset(c);
}

/* p_held: initial held block (length np - M); resampled at once when hold is on. A context
 * may run again: hf_init starts every run as on a fresh context (reset_run). */
int hf_init(hf_ctx *c, double t0, const double *z0, int mode, const double *p_held) {
    reset_run(c);
    memcpy(c->z, z0, sizeof(double) * c->nz);
    memcpy(c->p + c->pm, p_held, sizeof(double) * (c->np - c->pm));
    c->t = t0; c->t0 = t0;
    set_mode(c, mode);
    c->k_out = 0; c->t_last_out = -INFINITY;
    c->k_sample = 0;
    c->in_dwell = 0; c->dwell_end = t0; c->nhist = 0;
    if (c->hold) f_sample(c, c->z);
    else if (c->nr) m_sample(c, c->z, c->p + c->pm); /* range events: the relation at t0 */
    if (c->blocks) { initial_modes(c); if (c->sampled_ctrl) f_control(c, c->z); }
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    c->pend = 0; c->pend_ev = -1; c->pend_post = 0; c->sliding = 0;
    f_events(c, c->z, c->eprev);
    /* already at the goal (no crossing will ever happen): stop at once */
    if (c->has_goal && c->eprev[c->ng + c->nc] < 0) c->status = HF_STATUS_GOAL;
    return 0;
}

/* set the mode and the held block (length np - M) without sampling (for hf_eval) */
void hf_set_held(hf_ctx *c, int mode, const double *p_held) {
    set_mode(c, mode);
    memcpy(c->p + c->pm, p_held, sizeof(double) * (c->np - c->pm));
}

/* robot scope: set the robots' modes (N values) without sampling (for hf_eval) */
void hf_set_modes(hf_ctx *c, const int *modes) {
    int i;
    if (!c->blocks) { set_mode(c, modes[0]); return; }
    for (i = 0; i < c->nc; i++) c->p[i] = (double)modes[i];
    c->mode = modes[0];
}

/* robot scope: where output rows also write their costs (ng per row, row-aligned with the
 * row buffer of the next hf_run; NULL: not written) */
void hf_set_rowbuf(hf_ctx *c, double *buf) { c->rowbuf = buf; }

/* an event row with every column at its default (no robot, no pair, no rate, no alpha) */
static double *ev_row(double *ev, int *evn) {
    double *row = ev + HF_N_EVCOL * (*evn);
    int k;
    for (k = 0; k < HF_N_EVCOL; k++) row[k] = NAN;
    row[HF_EVCOL_ROBOT] = row[HF_EVCOL_PAIR_I] = row[HF_EVCOL_PAIR_K] = -1;
    (*evn)++;
    return row;
}

/* One output row. Under robot scope the row's mode column is the number of switches made
 * so far (the robots' modes follow from the event rows), and its costs go to rowbuf. */
static void out_row(hf_ctx *c, double t, const double *z, int mode, double *ot, double *oz, int *om, int *on) {
    c->t_last_out = t;
    ot[*on] = t;
    memcpy(oz + (size_t)(*on) * c->nz, z, sizeof(double) * c->nz);
    om[*on] = c->blocks ? (int)c->nevents : mode;
    if (c->blocks && c->rowbuf) m_costs(c, z, c->rowbuf + (size_t)(*on) * c->ng);
    (*on)++;
}

/* an event row of a sliding interval: kind (HF_EVENT_SLIDE_*), the pair, the exit mode (or -1) */
static void slide_row(hf_ctx *c, int kind, int target, double *ev, int *evn) {
    double *row = ev_row(ev, evn);
    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = c->sj; row[HF_EVCOL_TARGET] = target;
    row[HF_EVCOL_GUARD_RATE] = NAN; row[HF_EVCOL_KIND] = kind; row[HF_EVCOL_ALPHA] = c->alpha;
}

/* the held vector of flow sk from the current one (pj): one-hot sk, the same sensor block,
 * and under sampled control sk's own inputs at z */
static void slide_hold(hf_ctx *c) {
    int m;
    memcpy(c->pj, c->p, sizeof(double) * c->np);
    for (m = 0; m < c->M; m++) c->p[m] = (m == c->sk) ? 1.0 : 0.0;
    if (c->sampled_ctrl) f_control(c, c->z);
    memcpy(c->pk, c->p, sizeof(double) * c->np);
    memcpy(c->p, c->pj, sizeof(double) * c->np);
}

/* At a switch from mode j to k at z: if f_j pushes onto the surface H = G_k - G_j = 0
 * from j's side (dH/dt < 0) and f_k from k's side (> 0), start sliding instead (returns 1). */
static int slide_start(hf_ctx *c, int k, double *ev, int *evn) {
    double hj, hk;
    c->sj = c->mode; c->sk = k;
    slide_hold(c);
    slide_rates(c, c->z, &hj, &hk);
    if (!(hj < 0 && hk > 0)) return 0;
    c->alpha = slide_alpha(hj, hk);
    c->sliding = 1;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    slide_row(c, HF_EVENT_SLIDE_START, k, ev, evn);
    f_events(c, c->z, c->eprev);
    return 1;
}

/* the end of the sliding interval at z (exit mode `target`, or -1 when the run ends on it) */
static void slide_end(hf_ctx *c, int target, double *ev, int *evn) {
    double hj, hk;
    slide_rates(c, c->z, &hj, &hk);
    c->alpha = (hj != hk) ? hj / (hj - hk) : 0.5;
    slide_row(c, HF_EVENT_SLIDE_END, target, ev, evn);
    c->sliding = 0;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
}

/* returns 1 if the run ends (chattering or the event limit) */
static int do_switch(hf_ctx *c, int target, double *ot, double *oz, int *om, int *on,
                     double *ev, int *evn) {
    long m, cnt = 0;
    double *row = ev_row(ev, evn);
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    {   /* guard rate d h_{mode,target}/dt along the source mode's flow */
        double gd[HF_GDOT_STACK], *gdp = gd;
        if (c->M > HF_GDOT_STACK) gdp = (double *)calloc(c->M, sizeof(double));
        m_gdot(c, c->z, gdp);
        row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = c->mode; row[HF_EVCOL_TARGET] = target;
        row[HF_EVCOL_GUARD_RATE] = gdp[target] - gdp[c->mode];
        row[HF_EVCOL_KIND] = HF_EVENT_SWITCH; row[HF_EVCOL_ALPHA] = NAN;
        if (gdp != gd) free(gdp);
    }
    set_mode(c, target);
    if (c->sampled_ctrl) f_control(c, c->z); /* the new mode's law acts from the jump on */
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    c->nevents++;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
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
    if (cnt >= c->chat_count) { c->status = HF_STATUS_CHATTER; return 1; }
    if (c->max_events > 0 && c->nevents >= c->max_events) {
        c->status = HF_STATUS_LIMIT; c->fail_kind = HF_FAIL_EVENT_LIMIT; c->fail_t = c->t; return 1;
    }
    return 0;
}

/* Robot scope: robot i's switch to `target` at c->z (two rows, one event row with the robot;
 * under sampled control only robot i's held inputs are recomputed). Returns 1 if the run
 * ends (robot i chattering, or the event limit). */
static int robot_switch(hf_ctx *c, int i, int target, double *ot, double *oz, int *om, int *on, double *ev, int *evn) {
    int M = c->M, j = (int)c->p[i];
    long m, cnt = 0, cc = c->chat_count;
    double *row = ev_row(ev, evn), *hist = c->hist + (size_t)i * cc;
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    f_gdot(c, c->z); /* guard rate d h_{j_i, target}/dt along the flow before the switch */
    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = j; row[HF_EVCOL_TARGET] = target;
    row[HF_EVCOL_GUARD_RATE] = c->gd[i * M + target] - c->gd[i * M + j];
    row[HF_EVCOL_KIND] = HF_EVENT_SWITCH; row[HF_EVCOL_ROBOT] = i;
    c->p[i] = (double)target;
    if (i == 0) c->mode = target;
    if (c->sampled_ctrl) { /* robot i's controller acts on its new mode from the jump on */
        double *u = c->p + c->pm + c->ns;
        m_control(c, c->z, c->fj);
        u[2 * i] = c->fj[2 * i]; u[2 * i + 1] = c->fj[2 * i + 1];
    }
    c->nevents++;
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    hist[c->nhistr[i] % cc] = c->t;
    c->nhistr[i]++;
    if (c->dwell > 0) { c->dwr[i] = 1; c->dwell_endr[i] = c->t + c->dwell; } /* robot i's own dwell */
    for (m = 0; m < cc && m < c->nhistr[i]; m++)
        if (hist[m] > c->t - c->chat_win) cnt++;
    if (cnt >= cc) { c->status = HF_STATUS_CHATTER; return 1; }
    if (c->max_events > 0 && c->nevents >= c->max_events) {
        c->status = HF_STATUS_LIMIT; c->fail_kind = HF_FAIL_EVENT_LIMIT; c->fail_t = c->t; return 1;
    }
    return 0;
}

/* Robot scope: the switch instant at the landing state c->z (c->eprev = f_events there).
 * Every robot with an armed guard beyond its tie band, or reaching it within HF_SIMULTANEOUS
 * at its rate, switches at this instant (the robot whose guard `fired` among them), in robot
 * order, each to its own choose_target; a robot whose guard only ties does not. Then the
 * guards are re-armed as after a team switch. Returns 1 if the run ends. */
static int robot_switches(hf_ctx *c, int fired, double *ot, double *oz, int *om, int *on, double *ev, int *evn) {
    int i, k, M = c->M, N = c->nc;
    double dt = HF_SIMULTANEOUS + HF_LOCATE_TOL * fabs(c->t);
    f_rates(c, c->z, c->rloc);
    for (i = 0; i < N; i++) { /* msave[i]: the guard slot robot i switches by, or -1 */
        double worst = INFINITY;
        c->msave[i] = -1;
        for (k = 0; k < M; k++) {
            int q = i * M + k;
            double v;
            if (k == (int)c->p[i]) continue;
            v = c->eprev[q] + fmin(0.0, c->rloc[q]) * dt + c->tau[q];
            if (q == fired || v < 0) { if (q == fired) v = -INFINITY; if (v < worst) { worst = v; c->msave[i] = q; } }
        }
    }
    for (i = 0; i < N; i++) {
        int target;
        if (c->msave[i] < 0) continue;
        target = choose_target_robot(c, c->msave[i]);
        if (robot_switch(c, i, target, ot, oz, om, on, ev, evn)) return 1;
    }
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    f_events(c, c->z, c->eprev);
    for (k = 0; k < c->ng; k++) if (c->eprev[k] < 0) c->eprev[k] = 0; /* as do_switch: armed at 0 */
    return 0;
}

/* Robot scope: the earliest end of a robot's running dwell time (INFINITY: none runs). */
static double robot_dwell_next(const hf_ctx *c) {
    int i;
    double t = INFINITY;
    if (!c->blocks) return t;
    for (i = 0; i < c->nc; i++) if (c->dwr[i] && c->dwell_endr[i] < t) t = c->dwell_endr[i];
    return t;
}

/* Robot scope, at c->t: the dwell times that ended by now end (as the team's in hf_run: the
 * step was shortened to hit the end exactly). Their robots' guards are armed again at the
 * state reached; if one of them is beyond its tie band, the switch happens at this instant
 * (robot_switches, the most negative such guard as the one that fired, so every robot beyond
 * its band switches, in robot order). Returns 1 if the run ends. */
static int robot_dwell_expiry(hf_ctx *c, double *ot, double *oz, int *om, int *on, double *ev, int *evn) {
    int i, k, M = c->M, released = 0, fired = -1;
    double worst = 0.0;
    if (!c->blocks) return 0;
    for (i = 0; i < c->nc; i++)
        if (c->dwr[i] && c->t >= c->dwell_endr[i]) { c->dwr[i] = 0; released = 1; }
    if (!released) return 0;
    c->rate_ok = 0;
    f_events(c, c->z, c->eprev);
    for (k = 0; k < c->ng; k++)
        if (!c->dwr[k / M] && k != HF_CUR(c, k) && c->eprev[k] < -c->tau[k] && c->eprev[k] < worst) {
            worst = c->eprev[k]; fired = k;
        }
    if (fired >= 0) return robot_switches(c, fired, ot, oz, om, on, ev, evn);
    return 0;
}

/* A pair entered or left range (continuous sensing) at the landing c->z, where c->eprev =
 * f_events(c->z): every pair whose range function is negative there changed (one event row
 * each, pair order; target 1 = entered, 0 = left), the held relation is taken again at z
 * (mask, sensed points), and under robot scope every robot whose local costs now cross a
 * guard switches at once. Returns 1 if the run ends. */
static int range_event(hf_ctx *c, double *ot, double *oz, int *om, int *on, double *ev, int *evn) {
    int r, a, b, k, fired = -1;
    double worst = 0.0;
    for (r = 0; r < c->nr; r++) {
        double *row;
        if (!(c->eprev[c->qrange + r] < 0)) continue;
        range_pair(c, r, &a, &b);
        row = ev_row(ev, evn);
        row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = sensed(c, a, b); row[HF_EVCOL_TARGET] = !sensed(c, a, b);
        row[HF_EVCOL_KIND] = HF_EVENT_RANGE; row[HF_EVCOL_PAIR_I] = a; row[HF_EVCOL_PAIR_K] = b;
    }
    m_sample(c, c->z, c->p + c->pm);
    c->nsamples++;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    f_events(c, c->z, c->eprev);
    if (c->blocks && !c->in_dwell)
        for (k = 0; k < c->ng; k++)
            if (k != HF_CUR(c, k) && c->eprev[k] < -c->tau[k] && c->eprev[k] < worst) { worst = c->eprev[k]; fired = k; }
    if (fired >= 0) return robot_switches(c, fired, ot, oz, om, on, ev, evn);
    for (k = c->qrange; k < c->ne; k++) if (c->eprev[k] < 0) c->eprev[k] = 0;
    return 0;
}

/* Write the output rows of the last accepted step (its dense output, on [pend_t, pend_t +
 * pend_h]) on the output grid up to pend_end (inclusive when pend_incl). Returns 0 when
 * the buffer filled first (the rest is written by the next call: the step's dense output
 * stays valid until the next step is prepared). */
static int flush_rows(hf_ctx *c, double *ot, double *oz, int *om, int cap, int *on) {
    while (c->pend) {
        double t_out = c->t0 + (double)c->k_out * c->out_dt;
        if (t_out > c->tfinal || (c->pend_incl ? t_out > c->pend_end : t_out >= c->pend_end)) { c->pend = 0; break; }
        if (*on + HF_ROWS_RESERVE > cap) return 0;
        if (t_out > c->t_last_out) {
            rk_dense(&c->rk, (t_out - c->pend_t) / c->pend_h, c->yloc);
            out_row(c, t_out, c->yloc, c->mode, ot, oz, om, on);
        }
        c->k_out++;
    }
    return 1;
}

/* At rest within tolerance with no event ahead: every component of the flow at z is
 * below HF_REST_FACTOR error tolerances per second (|zdot_i| <= HF_REST_FACTOR (atol +
 * rtol |z_i|) / s), the guards are armed, and no armed event
 * function reaches its band before t_final at its current rate (e_q + tau_q >
 * |de_q/dt| (t_final - t), rates of the step end). The flow is k[0] (FSAL). */
static int at_rest(hf_ctx *c) {
    int i, q;
    double left = c->tfinal - c->t;
    if (!c->converge || c->in_dwell || robot_dwell_next(c) < INFINITY || !c->rk.fsal_ok || !c->rate_ok) return 0;
    for (i = 0; i < c->nz; i++)
        if (!(fabs(c->rk.k[0][i]) <= HF_REST_FACTOR * (c->atol + c->rtol * fabs(c->z[i])))) return 0;
    for (q = 0; q < c->ne; q++) {
        double tau = q < c->ng ? c->tau[q] : 0.0;
        if (q < c->ng && q == HF_CUR(c, q)) continue;
        if (c->eprev[q] < -tau) continue; /* not armed: it came from below and stays (at rest) */
        if (!(c->eprev[q] + tau > fabs(c->rprev[q]) * left)) return 0;
    }
    return 1;
}

/* Run until t_stop (<= tfinal), a termination, or buffers nearly full.
 * ot/oz/om: output rows (capacity cap, > HF_ROWS_RESERVE); ev: event rows (HF_N_EVCOL
 * doubles each, HF_EVCOL_*), capacity evcap. Returns an HF_STATUS_*.
 * One pass: write the rows the last step left pending, then act on what it found (an
 * event, a sampling instant, the end of a dwell, rest, t_final), then take the next step. */
int hf_run(hf_ctx *c, double t_stop, double *ot, double *oz, int *om, int cap, int *on,
           double *ev, int evcap, int *evn) {
    int i;
    *on = 0; *evn = 0;
    if (c->t == c->t0 && c->nsteps == 0 && c->k_out == 0) {
        out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
        c->k_out = 1;
    }
    if (c->status) return c->status;
    if (t_stop > c->tfinal) t_stop = c->tfinal;
    for (;;) {
        double t_next = c->tfinal, h, err, fac, t_sample = INFINITY, t_old;
        int hit = 0;
        if (c->pend && !flush_rows(c, ot, oz, om, cap, on)) return HF_STATUS_BUFFER;
        if (*on + HF_ROWS_RESERVE + c->extra_rows > cap || *evn + HF_EVENTS_PER_PASS + c->extra_events > evcap)
            return HF_STATUS_BUFFER;
        if (c->pend_ev >= 0) { /* the event the last step landed on */
            int q = c->pend_ev;
            c->pend_ev = -1;
            if (c->pend_sample) { /* landed on a sampling instant: sample there, its rows are the switch's */
                c->pend_sample = 0;
                c->k_sample++;
                f_sample(c, c->z);
                if (c->sliding) slide_hold(c); /* both flows' held vectors take the new sample */
            }
            f_events(c, c->z, c->eprev); /* fills G and the tie bands */
            if (c->sliding) { /* leave the surface: into sj, sk, or through another event */
                int exit_to = q == c->sj ? c->sj : (q == c->sk ? c->sk : -1);
                slide_end(c, q >= c->M ? -1 : (exit_to >= 0 ? exit_to : q), ev, evn);
                f_events(c, c->z, c->eprev);
                if (exit_to == c->mode) {
                    for (i = 0; i < c->M; i++) if (c->eprev[i] < 0) c->eprev[i] = 0; /* on the surface: armed */
                    if (c->t >= c->tfinal) { c->status = HF_STATUS_FINAL; return c->status; }
                    continue;
                }
                if (exit_to >= 0) {
                    if (do_switch(c, exit_to, ot, oz, om, on, ev, evn)) return c->status;
                    if (c->t >= c->tfinal) { c->status = HF_STATUS_FINAL; return c->status; }
                    continue;
                }
            }
            if (q >= c->qrange && c->nr) { /* a pair entered or left range */
                if (range_event(c, ot, oz, om, on, ev, evn)) return c->status;
                if (robot_dwell_expiry(c, ot, oz, om, on, ev, evn)) return c->status; /* ends at this instant */
                if (c->t >= c->tfinal) { c->status = HF_STATUS_FINAL; return c->status; }
                continue;
            }
            if (q >= c->ng) {
                double *row = ev_row(ev, evn);
                out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
                c->status = (q >= c->ng + c->nc) ? HF_STATUS_GOAL : HF_STATUS_COLLISION;
                row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = -1; row[HF_EVCOL_TARGET] = q - c->ng;
                row[HF_EVCOL_GUARD_RATE] = NAN;
                row[HF_EVCOL_KIND] = HF_EVENT_SWITCH; row[HF_EVCOL_ALPHA] = NAN;
                return c->status;
            }
            if (c->blocks) {
                if (robot_switches(c, q, ot, oz, om, on, ev, evn)) return c->status;
                if (robot_dwell_expiry(c, ot, oz, om, on, ev, evn)) return c->status; /* ends at this instant */
                if (c->t >= c->tfinal) { c->status = HF_STATUS_FINAL; return c->status; }
                continue;
            }
            {
                int target = choose_target(c, q);
                if (c->slide_opt && !c->sliding && slide_start(c, target, ev, evn)) {
                    if (c->t >= c->tfinal) { slide_end(c, -1, ev, evn); c->status = HF_STATUS_FINAL; return c->status; }
                    continue;
                }
                if (do_switch(c, target, ot, oz, om, on, ev, evn)) return c->status;
            }
            if (c->t >= c->tfinal) { c->status = HF_STATUS_FINAL; return c->status; }
            continue;
        }
        if (c->pend_post) { /* the full step just accepted */
            c->pend_post = 0;
            if (c->pend_sample) {
                c->pend_sample = 0;
                c->k_sample++;
                f_sample(c, c->z);
                if (c->sliding) slide_hold(c);
                c->rk.fsal_ok = 0; c->rate_ok = 0;
                out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
            }
            if (c->sliding) { /* alpha along the sliding interval, once per step */
                double hj, hk;
                slide_rates(c, c->z, &hj, &hk);
                c->alpha = slide_alpha(hj, hk);
                slide_row(c, HF_EVENT_SLIDE_ALPHA, c->sk, ev, evn);
            }
            if (c->in_dwell && c->t >= c->dwell_end) {
                int target;
                c->in_dwell = 0; c->rate_ok = 0;
                f_events(c, c->z, c->eprev);
                for (i = 0, target = -1; i < c->M; i++) if (c->eprev[i] < -c->tau[i]) target = i;
                if (target >= 0 && do_switch(c, choose_target(c, target), ot, oz, om, on, ev, evn)) return c->status;
            }
            if (c->blocks && robot_dwell_expiry(c, ot, oz, om, on, ev, evn)) return c->status;
            if (c->t >= c->tfinal) {
                if (c->t_last_out < c->t) out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
                if (c->sliding) slide_end(c, -1, ev, evn);
                c->status = HF_STATUS_FINAL;
                return c->status;
            }
            if (at_rest(c)) {
                if (c->t_last_out < c->t) out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
                if (c->sliding) slide_end(c, -1, ev, evn);
                c->status = HF_STATUS_CONVERGED;
                return c->status;
            }
        }
        if (!(c->t < t_stop)) break; /* t_stop is a check-in time only: it never truncates a step */
        if (c->nsteps + c->nrej >= c->max_steps) {
            c->status = HF_STATUS_LIMIT; c->fail_kind = HF_FAIL_STEP_LIMIT; c->fail_t = c->t; return c->status;
        }
        if (c->hold) {
            t_sample = c->t0 + (double)(c->k_sample + 1) * c->sample_dt;
            if (t_sample < t_next) t_next = t_sample;
        }
        if (c->in_dwell && c->dwell_end < t_next) t_next = c->dwell_end;
        if (c->blocks) { double te = robot_dwell_next(c); if (te < t_next) t_next = te; }
        h = c->h;
        if (h > c->hmax) h = c->hmax;
        if (c->t + h >= t_next || c->t + HF_STRETCH * h >= t_next) { h = t_next - c->t; hit = 1; }
        err = rk_step(&c->rk, h);
        if (c->nbr_fail) {
            c->status = HF_STATUS_FAIL; c->fail_kind = HF_FAIL_OUT_OF_MEMORY; c->fail_t = c->t; return c->status;
        }
#ifdef HF_DEBUG
        fprintf(stderr, "step t=%.6g h=%.3g err=%.3g\n", c->t, h, err);
#endif
        if (!(err <= 1.0)) {
            c->nrej++;
            fac = isfinite(err) ? fmax(HF_SHRINK_MIN, HF_SAFETY * pow(err, c->rk.err_exp)) : HF_SHRINK_NONFINITE;
            c->h = h * fac;
            if (c->h < HF_H_UNDERFLOW * fmax(1.0, fabs(c->t))) {
                c->status = HF_STATUS_FAIL; c->fail_kind = isfinite(err) ? HF_FAIL_STEP_UNDERFLOW : HF_FAIL_NON_FINITE;
                c->fail_t = c->t; c->fail_h = c->h;
                return c->status;
            }
            continue;
        }
        c->nsteps++;
        fac = (err > 0) ? fmin(HF_GROW_MAX, fmax(HF_SHRINK_MIN, HF_SAFETY * pow(err, c->rk.err_exp))) : HF_GROW_MAX;
        rk_dense_prepare(&c->rk, h);
        t_old = c->t;
        {
            double found_th, off;
            int found_q = find_event(c, h, &found_th, &off);
            if (found_q >= 0) {
                double te;
                found_th = land(c, &found_q, found_th, off, h);
                te = c->t + found_th * h;
                if (hit && (found_th >= 1.0 || te > t_next)) te = t_next; /* on the instant itself */
                memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
                c->t = te;
                c->rk.fsal_ok = 0; c->rate_ok = 0;
                c->h = h;
                c->pend_ev = found_q;
                c->pend_sample = hit && c->hold && te == t_sample;
                /* rows strictly before the (polished) event time, in the old mode */
                if (!c->hold) { c->pend = 1; c->pend_t = t_old; c->pend_h = h; c->pend_end = te; c->pend_incl = 0; }
                continue;
            }
        }
        /* accept the full step */
        memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
        memcpy(c->rk.k[0], c->rk.k[c->rk.klast], sizeof(double) * c->nz);
        c->t = hit ? t_next : c->t + h;
        memcpy(c->eprev, c->ecur, sizeof(double) * c->ne);
        memcpy(c->rprev, c->rcur, sizeof(double) * c->ne);
        memcpy(c->tau, c->taub, sizeof(double) * c->ng);
        c->rate_ok = 1;
        if (!hit) c->h = h * fac;
        else if (h * fac > c->h) c->h = fmin(h * fac, c->h * HF_GROW_MAX);
        if (!c->hold) { c->pend = 1; c->pend_t = t_old; c->pend_h = h; c->pend_end = c->t; c->pend_incl = 1; }
        c->pend_post = 1;
        c->pend_sample = hit && c->hold && c->t == t_sample;
    }
    return c->status;
}

/* a reading of the context: an HF_GET_* */
double hf_get(hf_ctx *c, int what) {
    switch (what) {
    case HF_GET_T: return c->t;
    case HF_GET_STEPS: return (double)c->nsteps;
    case HF_GET_REJECTED_STEPS: return (double)c->nrej;
    case HF_GET_RHS_EVALUATIONS: return (double)c->nfev;
    case HF_GET_SWITCHES: return (double)c->nevents;
    case HF_GET_SAMPLES: return (double)c->nsamples;
    case HF_GET_ROOT_ITERATIONS: return (double)c->nroot;
    case HF_GET_FAIL_KIND: return (double)c->fail_kind;
    case HF_GET_FAIL_T: return c->fail_t;
    case HF_GET_FAIL_H: return c->fail_h;
    case HF_GET_MODE: return (double)c->mode;
    case HF_GET_H: return c->h;
    case HF_GET_EVENT_EVALUATIONS: return (double)c->nevf;
    case HF_GET_RATE_EVALUATIONS: return (double)c->ngdot;
    case HF_GET_NEIGHBOUR_REBUILDS: return (double)c->nrebuild;
    case HF_GET_NZ: return (double)c->nz;
    case HF_GET_NP: return (double)c->np;
    case HF_GET_NM: return (double)c->M;
    case HF_GET_NC: return (double)c->nc;
    case HF_GET_NS: return (double)c->ns;
    case HF_GET_NG: return (double)c->ng;
    case HF_GET_PM: return (double)c->pm;
    default: return NAN;
    }
}

void hf_state(hf_ctx *c, double *z, double *p) {
    memcpy(z, c->z, sizeof(double) * c->nz);
    memcpy(p, c->p, sizeof(double) * c->np);
}

/* Mean wall time [s] of one call of a generated function at the current state, for the
 * benchmark's "where the time goes": which is an HF_TIME_*. */
double hf_time_fn(hf_ctx *c, int which, long reps) {
    struct timespec a, b;
    long r;
    double *buf = (double *)calloc(c->np + c->nz + c->ne, sizeof(double));
    double *saved = (double *)calloc(c->np, sizeof(double));
    memcpy(saved, c->p, sizeof(double) * c->np);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (r = 0; r < reps; r++) {
        if (which == HF_TIME_RHS) f_rhs(c, c->z, buf);
        else if (which == HF_TIME_SAMPLE) f_sample(c, c->z);
        else f_events(c, c->z, buf);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    memcpy(c->p, saved, sizeof(double) * c->np);
    free(buf); free(saved);
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / (double)reps;
}

/* Evaluate a generated function on `rows` states Z (row-major, nz each) into out:
 * which is an HF_EVAL_*: costs (M per row), clearances (nc), held sample (np - M),
 * flow (nz, with the context's current p), goal (1). Returns the row width, or -1. */
int hf_eval(hf_ctx *c, int which, const double *Z, int rows, double *out) {
    int r, width;
    switch (which) {
    case HF_EVAL_COSTS: width = c->ng; break;
    case HF_EVAL_CLEAR: width = c->nc; break;
    case HF_EVAL_SAMPLE: width = c->ns; break;
    case HF_EVAL_RHS: width = c->nz; break;
    case HF_EVAL_GOAL: width = 1; break;
    case HF_EVAL_CONTROL: width = 2 * (c->nc); break;
    case HF_EVAL_GDOT: width = c->ng; break;
    default: return -1;
    }
    for (r = 0; r < rows; r++) {
        const double *z = Z + (size_t)r * c->nz;
        double *o = out + (size_t)r * width;
        if (which == HF_EVAL_COSTS) m_costs(c, z, o);
        else if (which == HF_EVAL_CLEAR) m_clear(c, z, o);
        else if (which == HF_EVAL_SAMPLE) { m_sample(c, z, o); }
        else if (which == HF_EVAL_RHS) m_rhs(c, z, o);
        else if (which == HF_EVAL_CONTROL) m_control(c, z, o);
        else if (which == HF_EVAL_GDOT) m_gdot(c, z, o);
        else m_goal(c, z, o);
    }
    return width;
}
