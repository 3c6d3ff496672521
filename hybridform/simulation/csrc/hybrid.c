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
/* Output rows one pass of the loop can write, with margin: dense-output rows (hmax <=
 * out_dt keeps them to 2 per step), two at a switch, one at a sample, one at the end. */
#define HF_ROWS_PER_PASS(nsub) (2 * (nsub) + 8)
/* Rows kept free while writing dense-output rows, for the switch rows that may follow. */
#define HF_ROWS_RESERVE 8
/* Event rows one pass can write (one switch or one terminal event), with margin. */
#define HF_EVENTS_PER_PASS 2
/* Guard rates of up to this many modes fit on the stack; more go to the heap. */
#define HF_GDOT_STACK 64
/* Chattering needs at least two switches in the window (also the ring's smallest size). */
#define HF_CHATTER_MIN_COUNT 2

static void f_rhs(hf_ctx *c, const double *z, double *out) {
    m_rhs(c, z, out);
    c->nfev++;
}

/* the Runge-Kutta pair's flow: the generated right-hand side in the current mode */
static void hf_rk_rhs(void *user, const double *z, double *zdot) { f_rhs((hf_ctx *)user, z, zdot); }

static void f_control(hf_ctx *c, const double *z) { m_control(c, z, c->p + c->M + c->ns); }

static void f_sample(hf_ctx *c, const double *z) {
    /* the sensor block lives at p[M:M+ns]; then the held inputs, under sampled control */
    m_sample(c, z, c->p + c->M);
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
    c->ne = c->M + c->nc + (c->has_goal ? 1 : 0);
    c->rtol = o[HF_OPT_RTOL]; c->atol = o[HF_OPT_ATOL]; c->h = o[HF_OPT_H0]; c->hmax = o[HF_OPT_HMAX];
    c->tfinal = o[HF_OPT_T_FINAL]; c->sample_dt = o[HF_OPT_SAMPLE_DT]; c->out_dt = o[HF_OPT_OUT_DT];
    c->hyst = o[HF_OPT_HYSTERESIS]; c->dwell = o[HF_OPT_MIN_DWELL]; c->chat_win = o[HF_OPT_CHATTER_WINDOW];
    c->chat_count = (long)o[HF_OPT_CHATTER_COUNT]; c->max_steps = (long)o[HF_OPT_MAX_STEPS];
    c->max_events = (long)o[HF_OPT_MAX_EVENTS]; c->nsub = (int)o[HF_OPT_NSUB]; c->hold = o[HF_OPT_HOLD] != 0.0;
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
    c->G = (double *)calloc(c->M, sizeof(double));
    c->yloc = (double *)calloc(c->nz, sizeof(double));
    c->eloc = (double *)calloc(c->ne, sizeof(double));
    c->hist = (double *)calloc(c->chat_count, sizeof(double));
    /* calloc of 0 bytes may return NULL: only a requested array missing is a failure */
    if (rk_setup(&c->rk) != 0 || (c->nz && (!c->z || !c->yloc))
        || (c->np && !c->p) || !c->prm || (c->ne && (!c->eprev || !c->ecur || !c->emid || !c->eloc))
        || (c->M && !c->G) || !c->hist) {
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
    free(c->eprev); free(c->ecur); free(c->emid); free(c->G); free(c->hist); free(c->yloc); free(c->eloc);
    free(c);
}

static void set_mode(hf_ctx *c, int j) {
    int k;
    c->mode = j;
    for (k = 0; k < c->M; k++) c->p[k] = (k == j) ? 1.0 : 0.0;
}

/* p_held: initial held block (length np - M); resampled at once when hold is on */
int hf_init(hf_ctx *c, double t0, const double *z0, int mode, const double *p_held) {
    memcpy(c->z, z0, sizeof(double) * c->nz);
    memcpy(c->p + c->M, p_held, sizeof(double) * (c->np - c->M));
    c->t = t0; c->t0 = t0;
    set_mode(c, mode);
    c->k_sample = 0; c->k_out = 0; c->t_last_out = -INFINITY;
    c->in_dwell = 0; c->dwell_end = t0; c->nhist = 0;
    if (c->hold) f_sample(c, c->z);
    c->rk.fsal_ok = 0;
    f_events(c, c->z, c->eprev);
    /* already at the goal (no crossing will ever happen): stop at once */
    if (c->has_goal && c->eprev[c->M + c->nc] < 0) c->status = HF_STATUS_GOAL;
    return 0;
}

/* set the mode and the held block (length np - M) without sampling (for hf_eval) */
void hf_set_held(hf_ctx *c, int mode, const double *p_held) {
    set_mode(c, mode);
    memcpy(c->p + c->M, p_held, sizeof(double) * (c->np - c->M));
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

/* returns 1 if the run ends (chattering or the event limit) */
static int do_switch(hf_ctx *c, int target, double *ot, double *oz, int *om, int *on,
                     double *ev, int *evn) {
    long m, cnt = 0;
    double *row = ev + HF_N_EVCOL * (*evn);
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    {   /* guard rate d h_{mode,target}/dt along the source mode's flow */
        double gd[HF_GDOT_STACK], *gdp = gd;
        if (c->M > HF_GDOT_STACK) gdp = (double *)calloc(c->M, sizeof(double));
        m_gdot(c, c->z, gdp);
        row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = c->mode; row[HF_EVCOL_TARGET] = target;
        row[HF_EVCOL_GUARD_RATE] = gdp[target] - gdp[c->mode];
        if (gdp != gd) free(gdp);
    }
    (*evn)++;
    set_mode(c, target);
    if (c->sampled_ctrl) f_control(c, c->z); /* the new mode's law acts from the jump on */
    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
    c->nevents++;
    c->rk.fsal_ok = 0;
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

/* Run until t_stop (<= tfinal), a termination, or buffers nearly full.
 * ot/oz/om: output rows (capacity cap, >= HF_ROWS_PER_PASS(nsub)); ev: event rows
 * (HF_N_EVCOL doubles each, HF_EVCOL_*), capacity evcap. Returns an HF_STATUS_*. */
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
    while (c->t < t_stop) {
        double t_next = c->tfinal, h, err, fac, t_sample = INFINITY, t_out; /* t_stop is a check-in time only: it never truncates a step */
        int hit = 0;
        if (*on + HF_ROWS_PER_PASS(c->nsub) > cap || *evn + HF_EVENTS_PER_PASS > evcap) return HF_STATUS_BUFFER;
        if (c->nsteps + c->nrej >= c->max_steps) {
            c->status = HF_STATUS_LIMIT; c->fail_kind = HF_FAIL_STEP_LIMIT; c->fail_t = c->t; return c->status;
        }
        if (c->hold) {
            t_sample = c->t0 + (double)(c->k_sample + 1) * c->sample_dt;
            if (t_sample < t_next) t_next = t_sample;
        }
        if (c->in_dwell && c->dwell_end < t_next) t_next = c->dwell_end;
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
        {
            double found_th;
            int found_q = find_event(c, h, &found_th);
            /* dense output rows on the output grid (when nothing is held) */
            if (!c->hold) {
                double t_end = (found_q >= 0) ? c->t + found_th * h : c->t + h;
                for (;;) {
                    t_out = c->t0 + (double)c->k_out * c->out_dt;
                    if (t_out > c->tfinal || (found_q >= 0 ? t_out >= t_end : t_out > t_end)) break;
                    if (t_out > c->t_last_out) {
                        rk_dense(&c->rk, (t_out - c->t) / h, c->yloc);
                        out_row(c, t_out, c->yloc, c->mode, ot, oz, om, on);
                    }
                    c->k_out++;
                    if (*on + HF_ROWS_RESERVE > cap) break;
                }
            }
            if (found_q >= 0) {
                double te;
                found_th = refine(c, found_q, found_th, h);
                te = c->t + found_th * h;
                memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
                c->t = te;
                c->rk.fsal_ok = 0;
                c->h = h;
                if (found_q >= c->M) {
                    double *row = ev + HF_N_EVCOL * (*evn);
                    f_events(c, c->z, c->eprev);
                    out_row(c, c->t, c->z, c->mode, ot, oz, om, on);
                    c->status = (found_q >= c->M + c->nc) ? HF_STATUS_GOAL : HF_STATUS_COLLISION;
                    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = -1; row[HF_EVCOL_TARGET] = found_q - c->M;
                    row[HF_EVCOL_GUARD_RATE] = NAN;
                    (*evn)++;
                    return c->status;
                }
                f_events(c, c->z, c->eprev); /* fills G */
                if (do_switch(c, argmin_target(c, found_q), ot, oz, om, on, ev, evn)) return c->status;
                continue;
            }
        }
        /* accept the full step */
        memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
        memcpy(c->rk.k[0], c->rk.k[c->rk.klast], sizeof(double) * c->nz);
        c->t = hit ? t_next : c->t + h;
        memcpy(c->eprev, c->ecur, sizeof(double) * c->ne);
        if (!hit) c->h = h * fac;
        else if (h * fac > c->h) c->h = fmin(h * fac, c->h * HF_GROW_MAX);
        if (hit && c->hold && c->t == t_sample) {
            c->k_sample++;
            f_sample(c, c->z);
            c->rk.fsal_ok = 0;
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
            c->status = HF_STATUS_FINAL;
            return c->status;
        }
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
    case HF_GET_NEIGHBOUR_REBUILDS: return (double)c->nrebuild;
    case HF_GET_NZ: return (double)c->nz;
    case HF_GET_NP: return (double)c->np;
    case HF_GET_NM: return (double)c->M;
    case HF_GET_NC: return (double)c->nc;
    case HF_GET_NS: return (double)c->ns;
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
    case HF_EVAL_COSTS: width = c->M; break;
    case HF_EVAL_CLEAR: width = c->nc; break;
    case HF_EVAL_SAMPLE: width = c->ns; break;
    case HF_EVAL_RHS: width = c->nz; break;
    case HF_EVAL_GOAL: width = 1; break;
    case HF_EVAL_CONTROL: width = 2 * (c->nc); break;
    case HF_EVAL_GDOT: width = c->M; break;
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
