/* The apply and record phases of the hybrid loop (hybrid.c): what an event does to the
 * context once its landing state is known — a team switch, robot switches, a range event,
 * the start and the end of a Filippov sliding interval — and the rows it writes (output
 * rows, event rows: hf_out). Those that can end the run return 1 then (c->st.status set). */

/* Guard rates of up to this many modes fit on the stack; more go to the heap. */
#define HF_GDOT_STACK 64

/* the team mode j (one-hot p[0:M]), or under robot scope every robot in j */
static void set_mode(hf_ctx *c, int j) {
    int k;
    c->mode = j;
    if (c->blocks) { for (k = 0; k < c->nc; k++) c->p[k] = (double)j; return; } /* every robot in j */
    for (k = 0; k < c->M; k++) c->p[k] = (k == j) ? 1.0 : 0.0;
}

/* an event row with every column at its default (no robot, no pair, no rate, no alpha) */
static double *ev_row(hf_out *out) {
    double *row = out->ev + HF_N_EVCOL * (*out->evn);
    int k;
    for (k = 0; k < HF_N_EVCOL; k++) row[k] = NAN;
    row[HF_EVCOL_ROBOT] = row[HF_EVCOL_PAIR_I] = row[HF_EVCOL_PAIR_K] = -1;
    (*out->evn)++;
    return row;
}

/* One output row. Under robot scope the row's mode column is the number of switches made
 * so far (the robots' modes follow from the event rows), and its costs go to rowbuf. */
static void out_row(hf_ctx *c, double t, const double *z, int mode, hf_out *out) {
    int n = *out->on;
    c->t_last_out = t;
    out->ot[n] = t;
    memcpy(out->oz + (size_t)n * c->nz, z, sizeof(double) * c->nz);
    out->om[n] = c->blocks ? (int)c->st.nevents : mode;
    if (c->blocks && c->rowbuf) m_costs(c, z, c->rowbuf + (size_t)n * c->ng);
    (*out->on)++;
}

/* an event row of a sliding interval: kind (HF_EVENT_SLIDE_*), the pair, the exit mode (or -1) */
static void slide_row(hf_ctx *c, int kind, int target, hf_out *out) {
    double *row = ev_row(out);
    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = c->sl.sj; row[HF_EVCOL_TARGET] = target;
    row[HF_EVCOL_GUARD_RATE] = NAN; row[HF_EVCOL_KIND] = kind; row[HF_EVCOL_ALPHA] = c->sl.alpha;
}

/* the held vector of flow sk from the current one (pj): one-hot sk, the same sensor block,
 * and under sampled control sk's own inputs at z */
static void slide_hold(hf_ctx *c) {
    int m;
    memcpy(c->sl.pj, c->p, sizeof(double) * c->np);
    for (m = 0; m < c->M; m++) c->p[m] = (m == c->sl.sk) ? 1.0 : 0.0;
    if (c->opt.sampled_ctrl) f_control(c, c->z);
    memcpy(c->sl.pk, c->p, sizeof(double) * c->np);
    memcpy(c->p, c->sl.pj, sizeof(double) * c->np);
}

/* At a switch from mode j to k at z: if f_j pushes onto the surface H = G_k - G_j = 0
 * from j's side (dH/dt < 0) and f_k from k's side (> 0), start sliding instead (returns 1). */
static int slide_start(hf_ctx *c, int k, hf_out *out) {
    double hj, hk;
    c->sl.sj = c->mode; c->sl.sk = k;
    slide_hold(c);
    slide_rates(c, c->z, &hj, &hk);
    if (!(hj < 0 && hk > 0)) return 0;
    c->sl.alpha = slide_alpha(hj, hk);
    c->sl.on = 1;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    slide_row(c, HF_EVENT_SLIDE_START, k, out);
    f_events(c, c->z, c->eprev);
    return 1;
}

/* the end of the sliding interval at z (exit mode `target`, or -1 when the run ends on it) */
static void slide_end(hf_ctx *c, int target, hf_out *out) {
    double hj, hk;
    slide_rates(c, c->z, &hj, &hk);
    c->sl.alpha = (hj != hk) ? hj / (hj - hk) : 0.5;
    slide_row(c, HF_EVENT_SLIDE_END, target, out);
    c->sl.on = 0;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
}

/* returns 1 if the run ends (chattering or the event limit) */
static int do_switch(hf_ctx *c, int target, hf_out *out) {
    long m, cnt = 0;
    double *row = ev_row(out);
    out_row(c, c->t, c->z, c->mode, out);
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
    if (c->opt.sampled_ctrl) f_control(c, c->z); /* the new mode's law acts from the jump on */
    out_row(c, c->t, c->z, c->mode, out);
    c->st.nevents++;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    c->hist[c->nhist % c->opt.chat_count] = c->t;
    c->nhist++;
    for (m = 0; m < c->opt.chat_count && m < c->nhist; m++)
        if (c->hist[m] > c->t - c->opt.chat_win) cnt++;
    if (c->opt.dwell > 0) { c->in_dwell = 1; c->dwell_end = c->t + c->opt.dwell; }
    f_events(c, c->z, c->eprev);
    /* If the landing could not be placed strictly beyond the surface (refine's fallback),
     * a reverse guard may start slightly negative; arm it at 0 so that a flow pushing
     * further into it (sliding) still fires, at once, instead of being ignored. */
    for (m = 0; m < c->M; m++) if (c->eprev[m] < 0) c->eprev[m] = 0;
    if (cnt >= c->opt.chat_count) { c->st.status = HF_STATUS_CHATTER; return 1; }
    if (c->opt.max_events > 0 && c->st.nevents >= c->opt.max_events) {
        c->st.status = HF_STATUS_LIMIT; c->st.fail_kind = HF_FAIL_EVENT_LIMIT; c->st.fail_t = c->t; return 1;
    }
    return 0;
}

/* Robot scope: robot i's switch to `target` at c->z (two rows, one event row with the robot;
 * under sampled control only robot i's held inputs are recomputed). Returns 1 if the run
 * ends (robot i chattering, or the event limit). */
static int robot_switch(hf_ctx *c, int i, int target, hf_out *out) {
    int M = c->M, j = (int)c->p[i];
    long m, cnt = 0, cc = c->opt.chat_count;
    double *row = ev_row(out), *hist = c->hist + (size_t)i * cc;
    out_row(c, c->t, c->z, c->mode, out);
    f_gdot(c, c->z); /* guard rate d h_{j_i, target}/dt along the flow before the switch */
    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = j; row[HF_EVCOL_TARGET] = target;
    row[HF_EVCOL_GUARD_RATE] = c->gd[i * M + target] - c->gd[i * M + j];
    row[HF_EVCOL_KIND] = HF_EVENT_SWITCH; row[HF_EVCOL_ROBOT] = i;
    c->p[i] = (double)target;
    if (i == 0) c->mode = target;
    if (c->opt.sampled_ctrl) { /* robot i's controller acts on its new mode from the jump on */
        double *u = c->p + c->pm + c->ns;
        m_control(c, c->z, c->sl.fj);
        u[2 * i] = c->sl.fj[2 * i]; u[2 * i + 1] = c->sl.fj[2 * i + 1];
    }
    c->st.nevents++;
    out_row(c, c->t, c->z, c->mode, out);
    hist[c->nhistr[i] % cc] = c->t;
    c->nhistr[i]++;
    if (c->opt.dwell > 0) { c->dwr[i] = 1; c->dwell_endr[i] = c->t + c->opt.dwell; } /* robot i's own dwell */
    for (m = 0; m < cc && m < c->nhistr[i]; m++)
        if (hist[m] > c->t - c->opt.chat_win) cnt++;
    if (cnt >= cc) { c->st.status = HF_STATUS_CHATTER; return 1; }
    if (c->opt.max_events > 0 && c->st.nevents >= c->opt.max_events) {
        c->st.status = HF_STATUS_LIMIT; c->st.fail_kind = HF_FAIL_EVENT_LIMIT; c->st.fail_t = c->t; return 1;
    }
    return 0;
}

/* Robot scope: the switch instant at the landing state c->z (c->eprev = f_events there).
 * Every robot with an armed guard beyond its tie band, or reaching it within HF_SIMULTANEOUS
 * at its rate, switches at this instant (the robot whose guard `fired` among them), in robot
 * order, each to its own choose_target; a robot whose guard only ties does not. Then the
 * guards are re-armed as after a team switch. Returns 1 if the run ends. */
static int robot_switches(hf_ctx *c, int fired, hf_out *out) {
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
        if (robot_switch(c, i, target, out)) return 1;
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
static int robot_dwell_expiry(hf_ctx *c, hf_out *out) {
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
    if (fired >= 0) return robot_switches(c, fired, out);
    return 0;
}

/* A pair entered or left range (continuous sensing) at the landing c->z, where c->eprev =
 * f_events(c->z): every pair whose range function is negative there changed (one event row
 * each, pair order; target 1 = entered, 0 = left), the held relation is taken again at z
 * (mask, sensed points), and under robot scope every robot whose local costs now cross a
 * guard switches at once. Returns 1 if the run ends. */
static int range_event(hf_ctx *c, hf_out *out) {
    int r, a, b, k, fired = -1;
    double worst = 0.0;
    for (r = 0; r < c->nr; r++) {
        double *row;
        if (!(c->eprev[c->qrange + r] < 0)) continue;
        range_pair(c, r, &a, &b);
        row = ev_row(out);
        row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = sensed(c, a, b); row[HF_EVCOL_TARGET] = !sensed(c, a, b);
        row[HF_EVCOL_KIND] = HF_EVENT_RANGE; row[HF_EVCOL_PAIR_I] = a; row[HF_EVCOL_PAIR_K] = b;
    }
    m_sample(c, c->z, c->p + c->pm);
    c->st.nsamples++;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    out_row(c, c->t, c->z, c->mode, out);
    f_events(c, c->z, c->eprev);
    if (c->blocks && !c->in_dwell)
        for (k = 0; k < c->ng; k++)
            if (k != HF_CUR(c, k) && c->eprev[k] < -c->tau[k] && c->eprev[k] < worst) { worst = c->eprev[k]; fired = k; }
    if (fired >= 0) return robot_switches(c, fired, out);
    for (k = c->qrange; k < c->ne; k++) if (c->eprev[k] < 0) c->eprev[k] = 0;
    return 0;
}

