/* The context of the stepper and the functions the library exports besides hf_run
 * (see _engine.py): hf_new / hf_free, hf_init (a run's start), the setters of the mode
 * and held block, readings (hf_get, hf_state) and row-wise evaluation (hf_eval). */

/* Chattering needs at least two switches in the window (also the ring's smallest size). */
#define HF_CHATTER_MIN_COUNT 2

int hf_abi_version(void) { return HF_ABI_VERSION; }

void hf_free(hf_ctx *c);

/* the run options o (HF_N_OPT slots, HF_OPT_*) and the sizes that follow from them */
static void read_options(hf_ctx *c, const double *o) {
    c->opt.sampled_ctrl = o[HF_OPT_SAMPLED_CONTROL] != 0.0;
    c->opt.has_goal = o[HF_OPT_HAS_GOAL] != 0.0;
    c->ne = c->ng + c->nc + (c->opt.has_goal ? 1 : 0) + c->nr;
    c->qrange = c->ng + c->nc + (c->opt.has_goal ? 1 : 0);
    c->opt.rtol = o[HF_OPT_RTOL]; c->opt.atol = o[HF_OPT_ATOL]; c->h = c->opt.h0 = o[HF_OPT_H0]; c->opt.hmax = o[HF_OPT_HMAX];
    c->opt.tfinal = o[HF_OPT_T_FINAL]; c->opt.sample_dt = o[HF_OPT_SAMPLE_DT]; c->opt.out_dt = o[HF_OPT_OUT_DT];
    c->opt.hyst = o[HF_OPT_HYSTERESIS]; c->opt.dwell = o[HF_OPT_MIN_DWELL]; c->opt.chat_win = o[HF_OPT_CHATTER_WINDOW];
    c->opt.chat_count = (long)o[HF_OPT_CHATTER_COUNT]; c->opt.max_steps = (long)o[HF_OPT_MAX_STEPS];
    c->opt.max_events = (long)o[HF_OPT_MAX_EVENTS]; c->opt.nsub = (int)o[HF_OPT_NSUB]; c->opt.hold = o[HF_OPT_HOLD] != 0.0;
    c->opt.tie_rtol = o[HF_OPT_TIE_RTOL]; c->opt.converge = o[HF_OPT_CONVERGE] != 0.0;
    c->opt.slide_opt = o[HF_OPT_SLIDING] != 0.0;
    c->pend.ev = -1;
    c->extra_rows = c->blocks ? 2 * c->nc + 1 : (c->nr ? 1 : 0);
    c->extra_events = (c->blocks ? c->nc : 0) + c->nr;
    if (c->opt.nsub < 1) c->opt.nsub = 1;
    if (c->opt.chat_count < HF_CHATTER_MIN_COUNT) c->opt.chat_count = HF_CHATTER_MIN_COUNT;
    c->rk.n = c->nz;
    c->rk.method = o[HF_OPT_METHOD] == HF_METHOD_DOP853 ? HF_METHOD_DOP853 : HF_METHOD_DOPRI5;
    c->rk.rtol = c->opt.rtol; c->rk.atol = c->opt.atol;
    c->rk.user = c;
    /* one formation in team scope: no guard can fire. Not with sonar in the flow: the
     * cost rates evaluate the flow, which then keeps the neighbour lists (their rebuilds
     * would move) */
    c->one_mode = HF_FAST_PATHS && !c->blocks && c->M == 1 && ((hf_model *)c->model)->sonar != HF_SONAR_FLOW;
}

/* the context's arrays (state, held vector, event values and rates, switching history,
 * event-search and sliding work); 0, or -1 when out of memory */
static int alloc_work(hf_ctx *c) {
    int fail = 0;
    size_t ne = (size_t)c->ne, ng = (size_t)c->ng, nz = (size_t)c->nz, np = (size_t)c->np, nc = (size_t)c->nc + 1;
    size_t d = sizeof(double);
    c->z = (double *)hf_calloc(&fail, nz, d); c->p = (double *)hf_calloc(&fail, np, d);
    c->eprev = (double *)hf_calloc(&fail, ne, d); c->ecur = (double *)hf_calloc(&fail, ne, d);
    c->emid = (double *)hf_calloc(&fail, ne, d); c->G = (double *)hf_calloc(&fail, ng, d);
    c->yloc = (double *)hf_calloc(&fail, nz, d); c->eloc = (double *)hf_calloc(&fail, ne, d);
    c->hist = (double *)hf_calloc(&fail, (size_t)c->opt.chat_count * (c->blocks ? (size_t)c->nc : 1), d);
    c->nhistr = (long *)hf_calloc(&fail, nc, sizeof(long)); c->msave = (int *)hf_calloc(&fail, nc, sizeof(int));
    c->dwr = (int *)hf_calloc(&fail, nc, sizeof(int)); c->dwell_endr = (double *)hf_calloc(&fail, nc, d);
    c->tau = (double *)hf_calloc(&fail, ng + 1, d); c->taub = (double *)hf_calloc(&fail, ng + 1, d);
    c->rprev = (double *)hf_calloc(&fail, ne + 1, d); c->rcur = (double *)hf_calloc(&fail, ne + 1, d);
    c->rmid = (double *)hf_calloc(&fail, ne + 1, d); c->rloc = (double *)hf_calloc(&fail, ne + 1, d);
    c->gd = (double *)hf_calloc(&fail, ng + 1, d); c->yb = (double *)hf_calloc(&fail, nz + 1, d);
    c->efd = (double *)hf_calloc(&fail, ne + 1, d); c->eland = (double *)hf_calloc(&fail, ne + 1, d);
    c->yland = (double *)hf_calloc(&fail, nz + 1, d); c->psave = (double *)hf_calloc(&fail, np + 1, d);
    c->cand = (int *)hf_calloc(&fail, ng + 1, sizeof(int));
    c->sl.pj = (double *)hf_calloc(&fail, np + 1, d); c->sl.pk = (double *)hf_calloc(&fail, np + 1, d);
    c->sl.fj = (double *)hf_calloc(&fail, nz + 1, d); c->sl.fk = (double *)hf_calloc(&fail, nz + 1, d);
    c->sl.gdk = (double *)hf_calloc(&fail, ng + 1, d);
    c->rk.y = c->z;
    return fail ? -1 : 0;
}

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
    read_options(c, o);
    if (alloc_work(c) != 0 || rk_setup(&c->rk) != 0) {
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
    free(c->sl.pj); free(c->sl.pk); free(c->sl.fj); free(c->sl.fk); free(c->sl.gdk);
    free(c);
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
        for (j = 0; j < M; j++) if (g[j] <= gmin + c->opt.tie_rtol * fmax(fabs(g[j]), fabs(gmin))) break;
        c->p[i] = (double)(j < M ? j : 0);
    }
    c->mode = (int)c->p[0];
}

/* Everything a run changes, back to a fresh context's: status, failure, counters, the
 * step size, the dwell and chattering history, the pending work of the last step, the
 * model's neighbour list. */
static void reset_run(hf_ctx *c) {
    static const hf_stats fresh_stats; /* zero: HF_STATUS_RUNNING, HF_FAIL_NONE, no counts */
    static const hf_pending nothing_left;
    c->st = fresh_stats;
    c->pend = nothing_left;
    c->pend.ev = -1;
    c->nbr_fail = 0;
    c->h = c->opt.h0;
    c->sl.on = 0; c->sl.alpha = 0.0; c->sl.sj = c->sl.sk = 0;
    c->th_sub_a = 0.0; c->found_exact = 0;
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
    if (c->opt.hold) f_sample(c, c->z);
    else if (c->nr) m_sample(c, c->z, c->p + c->pm); /* range events: the relation at t0 */
    if (c->blocks) { initial_modes(c); if (c->opt.sampled_ctrl) f_control(c, c->z); }
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    f_events(c, c->z, c->eprev);
    /* already at the goal (no crossing will ever happen): stop at once */
    if (c->opt.has_goal && c->eprev[c->ng + c->nc] < 0) c->st.status = HF_STATUS_GOAL;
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

/* the counters of the run (HF_GET_T .. HF_GET_NEIGHBOUR_REBUILDS) */
static double get_counter(hf_ctx *c, int what) {
    switch (what) {
    case HF_GET_T: return c->t;
    case HF_GET_STEPS: return (double)c->st.nsteps;
    case HF_GET_REJECTED_STEPS: return (double)c->st.nrej;
    case HF_GET_RHS_EVALUATIONS: return (double)c->st.nfev;
    case HF_GET_SWITCHES: return (double)c->st.nevents;
    case HF_GET_SAMPLES: return (double)c->st.nsamples;
    case HF_GET_ROOT_ITERATIONS: return (double)c->st.nroot;
    case HF_GET_FAIL_KIND: return (double)c->st.fail_kind;
    case HF_GET_FAIL_T: return c->st.fail_t;
    case HF_GET_FAIL_H: return c->st.fail_h;
    case HF_GET_MODE: return (double)c->mode;
    case HF_GET_H: return c->h;
    case HF_GET_EVENT_EVALUATIONS: return (double)c->st.nevf;
    case HF_GET_RATE_EVALUATIONS: return (double)c->st.ngdot;
    case HF_GET_NEIGHBOUR_REBUILDS: return (double)c->st.nrebuild;
    default: return NAN;
    }
}

/* a reading of the context: an HF_GET_* (the sizes, or a counter) */
double hf_get(hf_ctx *c, int what) {
    switch (what) {
    case HF_GET_NZ: return (double)c->nz;
    case HF_GET_NP: return (double)c->np;
    case HF_GET_NM: return (double)c->M;
    case HF_GET_NC: return (double)c->nc;
    case HF_GET_NS: return (double)c->ns;
    case HF_GET_NG: return (double)c->ng;
    case HF_GET_PM: return (double)c->pm;
    default: return get_counter(c, what);
    }
}

void hf_state(hf_ctx *c, double *z, double *p) {
    memcpy(z, c->z, sizeof(double) * c->nz);
    memcpy(p, c->p, sizeof(double) * c->np);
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
