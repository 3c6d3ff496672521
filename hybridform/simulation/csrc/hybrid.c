/* The hybrid loop of the stepper: hf_run and its phases.
 *
 * One pass of hf_run: record (the output rows the last step left pending, and room in the
 * buffers for what one pass may write), apply (what the last step found: the event it
 * landed on — apply_event: a switch, robot switches, a range event, a terminal event, the
 * start or end of a sliding interval (apply.c) — or, after a full step, a sampling
 * instant, the end of a dwell, t_final, rest: apply_step_end), then advance (one adaptive
 * step of the Runge-Kutta pair, rk.c), detect and locate (the earliest event of the step,
 * events.c; the context moves to its landing and the event is left pending) or accept the
 * full step. A switch writes two output rows (mode before, mode after) and an event row,
 * changes the mode and restarts the pair (the stage derivative of the old mode is not
 * reused). Sampling instants, the end of a dwell time and t_final are hit exactly by
 * shortening the step. Python is never called: hf_run returns when t_stop is reached, an
 * output buffer is full, or the run terminated (status other than HF_STATUS_RUNNING).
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
/* An instant up to this many controller steps ahead is reached in equal steps (the
 * distance over the number of steps it needs), not in full steps and a sliver: at 20 Hz
 * sampling Fig. 5's intervals were one step at the controller's size (error norm ~0.3)
 * and a short remainder; the step after the sample, at the controller's size again, was
 * rejected whenever the new held block made the flow rougher (a quarter of all rejected
 * steps). Two half-interval steps have an error norm ~0.01, well inside the tolerance. */
#define HF_SPLIT_MAX 4
/* Rows kept free while writing dense-output rows (any number per step: the step is not
 * capped at the output interval), for the rows one pass writes besides them: two at a
 * switch, one at a sample, one at the end, with margin. */
#define HF_ROWS_RESERVE 8
/* Event rows one pass can write: one switch or terminal event, after the end of a sliding
 * interval; or an alpha sample and the end of the interval (at t_final or at rest). */
#define HF_EVENTS_PER_PASS 2
/* Rest (at_rest): a flow below this many error tolerances per second. A converged flow
 * cannot be slower than the errors each step admits feed back into it: at rtol = atol =
 * 1e-12 the converged Fig. 1 triangle moves at 2-5e-12 /s (2-3 tolerances per second),
 * so one tolerance per second would never be met; ten is still 1e-11 /s there. */
#define HF_REST_FACTOR 10.0

static void f_rhs(hf_ctx *c, const double *z, double *out) {
    m_rhs(c, z, out);
    c->st.nfev++;
}

/* Filippov's sliding flow (1 - alpha) f_sj + alpha f_sk (events.c, slide_rates): both flows
 * through the one wrapper f_rhs, each with its own held vector */
static void slide_flow(hf_ctx *c, const double *z, double *zdot) {
    int i;
    double hj, hk, a;
    memcpy(c->p, c->sl.pk, sizeof(double) * c->np);
    f_rhs(c, z, c->sl.fk);
    memcpy(c->p, c->sl.pj, sizeof(double) * c->np);
    f_rhs(c, z, c->sl.fj);
    slide_rates(c, z, &hj, &hk);
    a = slide_alpha(hj, hk);
    for (i = 0; i < c->nz; i++) zdot[i] = (1 - a) * c->sl.fj[i] + a * c->sl.fk[i];
}

/* the Runge-Kutta pair's flow: the generated right-hand side in the current mode, or the
 * sliding flow on a surface */
static void hf_rk_rhs(void *user, const double *z, double *zdot) {
    hf_ctx *c = (hf_ctx *)user;
    if (c->sl.on) slide_flow(c, z, zdot);
    else f_rhs(c, z, zdot);
}

static void f_control(hf_ctx *c, const double *z) { m_control(c, z, c->p + c->pm + c->ns); }

static void f_sample(hf_ctx *c, const double *z) {
    /* the sensor block lives at p[M:M+ns]; then the held inputs, under sampled control */
    m_sample(c, z, c->p + c->pm);
    if (c->opt.sampled_ctrl) f_control(c, z);
    c->st.nsamples++;
}

/* Write the output rows of the last accepted step (its dense output, on [pend_t, pend_t +
 * pend_h]) on the output grid up to pend_end (inclusive when pend_incl). Returns 0 when
 * the buffer filled first (the rest is written by the next call: the step's dense output
 * stays valid until the next step is prepared). */
static int flush_rows(hf_ctx *c, hf_out *out) {
    while (c->pend.rows) {
        double t_out = c->t0 + (double)c->k_out * c->opt.out_dt;
        if (t_out > c->opt.tfinal || (c->pend.incl ? t_out > c->pend.end : t_out >= c->pend.end)) { c->pend.rows = 0; break; }
        if (*out->on + HF_ROWS_RESERVE > out->cap) return 0;
        if (t_out > c->t_last_out) {
            rk_dense(&c->rk, (t_out - c->pend.t) / c->pend.h, c->yloc);
            out_row(c, t_out, c->yloc, c->mode, out);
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
    double left = c->opt.tfinal - c->t;
    if (!c->opt.converge || c->in_dwell || robot_dwell_next(c) < INFINITY || !c->rk.fsal_ok || !c->rate_ok) return 0;
    for (i = 0; i < c->nz; i++)
        if (!(fabs(c->rk.k[0][i]) <= HF_REST_FACTOR * (c->opt.atol + c->opt.rtol * fabs(c->z[i])))) return 0;
    for (q = 0; q < c->ne; q++) {
        double tau = q < c->ng ? c->tau[q] : 0.0;
        if (q < c->ng && q == HF_CUR(c, q)) continue;
        if (c->eprev[q] < -tau) continue; /* not armed: it came from below and stays (at rest) */
        if (!(c->eprev[q] + tau > fabs(c->rprev[q]) * left)) return 0;
    }
    return 1;
}

/* The phases of one pass of hf_run. Those that may end the run return 0 to go on, or the
 * HF_STATUS_* hf_run returns (a termination, or HF_STATUS_BUFFER). */

/* the status of the end of the horizon, when the run reached it (else 0) */
static int final_time(hf_ctx *c) {
    if (c->t < c->opt.tfinal) return 0;
    c->st.status = HF_STATUS_FINAL;
    return c->st.status;
}

/* the run's end at t: the last row, and the end of a sliding interval it ends on */
static int finish(hf_ctx *c, int status, hf_out *out) {
    if (c->t_last_out < c->t) out_row(c, c->t, c->z, c->mode, out);
    if (c->sl.on) slide_end(c, -1, out);
    c->st.status = status;
    return status;
}

/* record: the rows the last step left, and room for what one pass may write */
static int record_pending(hf_ctx *c, hf_out *out) {
    if (c->pend.rows && !flush_rows(c, out)) return HF_STATUS_BUFFER;
    if (*out->on + HF_ROWS_RESERVE + c->extra_rows > out->cap
        || *out->evn + HF_EVENTS_PER_PASS + c->extra_events > out->evcap)
        return HF_STATUS_BUFFER;
    return 0;
}

/* apply, at a sampling instant the step ended on: the held block, and both sliding
 * flows' held vectors while sliding */
static void take_sample(hf_ctx *c) {
    c->pend.sample = 0;
    c->k_sample++;
    f_sample(c, c->z);
    if (c->sl.on) slide_hold(c);
}

/* apply, while sliding, an event q at the landing: the interval ends (into sj, sk, or
 * through another event). Returns -1 when q is another event (handled next), else 0 or
 * the status of the run's end. */
static int leave_slide(hf_ctx *c, int q, hf_out *out) {
    int i, exit_to = q == c->sl.sj ? c->sl.sj : (q == c->sl.sk ? c->sl.sk : -1);
    slide_end(c, q >= c->M ? -1 : (exit_to >= 0 ? exit_to : q), out);
    f_events(c, c->z, c->eprev);
    if (exit_to == c->mode) {
        for (i = 0; i < c->M; i++) if (c->eprev[i] < 0) c->eprev[i] = 0; /* on the surface: armed */
        return final_time(c);
    }
    if (exit_to < 0) return -1;
    if (do_switch(c, exit_to, out)) return c->st.status;
    return final_time(c);
}

/* apply a terminal event q (a clearance or the goal): the last row, its event row */
static int terminal_event(hf_ctx *c, int q, hf_out *out) {
    double *row = ev_row(out);
    out_row(c, c->t, c->z, c->mode, out);
    c->st.status = (q >= c->ng + c->nc) ? HF_STATUS_GOAL : HF_STATUS_COLLISION;
    row[HF_EVCOL_T] = c->t; row[HF_EVCOL_SOURCE] = -1; row[HF_EVCOL_TARGET] = q - c->ng;
    row[HF_EVCOL_GUARD_RATE] = NAN;
    row[HF_EVCOL_KIND] = HF_EVENT_SWITCH; row[HF_EVCOL_ALPHA] = NAN;
    return c->st.status;
}

/* apply a team guard q: the switch to its target, or the start of a sliding interval */
static int team_switch(hf_ctx *c, int q, hf_out *out) {
    int target = choose_target(c, q);
    if (c->opt.slide_opt && !c->sl.on && slide_start(c, target, out)) {
        if (c->t >= c->opt.tfinal) { slide_end(c, -1, out); c->st.status = HF_STATUS_FINAL; return c->st.status; }
        return 0;
    }
    if (do_switch(c, target, out)) return c->st.status;
    return final_time(c);
}

/* apply the event the last step landed on (c->pend.ev) at the landing state */
static int apply_event(hf_ctx *c, hf_out *out) {
    int q = c->pend.ev, r;
    c->pend.ev = -1;
    if (c->pend.sample) take_sample(c); /* landed on a sampling instant: its rows are the switch's */
    f_events(c, c->z, c->eprev); /* fills G and the tie bands */
    if (c->sl.on && (r = leave_slide(c, q, out)) >= 0) return r;
    if (q >= c->qrange && c->nr) { /* a pair entered or left range */
        if (range_event(c, out) || robot_dwell_expiry(c, out)) return c->st.status; /* dwell ends at this instant */
        return final_time(c);
    }
    if (q >= c->ng) return terminal_event(c, q, out);
    if (c->blocks) {
        if (robot_switches(c, q, out) || robot_dwell_expiry(c, out)) return c->st.status;
        return final_time(c);
    }
    return team_switch(c, q, out);
}

/* apply, at the end of a team dwell time: a guard already beyond its band switches now */
static int team_dwell_expiry(hf_ctx *c, hf_out *out) {
    int i, target;
    c->in_dwell = 0; c->rate_ok = 0;
    f_events(c, c->z, c->eprev);
    for (i = 0, target = -1; i < c->M; i++) if (c->eprev[i] < -c->tau[i]) target = i;
    return target >= 0 && do_switch(c, choose_target(c, target), out);
}

/* apply what the full step just accepted reached: a sampling instant, alpha along a
 * sliding interval, the end of a dwell, t_final, rest */
static int apply_step_end(hf_ctx *c, hf_out *out) {
    c->pend.post = 0;
    if (c->pend.sample) {
        take_sample(c);
        c->rk.fsal_ok = 0; c->rate_ok = 0;
        out_row(c, c->t, c->z, c->mode, out);
    }
    if (c->sl.on) { /* alpha along the sliding interval, once per step */
        double hj, hk;
        slide_rates(c, c->z, &hj, &hk);
        c->sl.alpha = slide_alpha(hj, hk);
        slide_row(c, HF_EVENT_SLIDE_ALPHA, c->sl.sk, out);
    }
    if (c->in_dwell && c->t >= c->dwell_end && team_dwell_expiry(c, out)) return c->st.status;
    if (c->blocks && robot_dwell_expiry(c, out)) return c->st.status;
    if (c->t >= c->opt.tfinal) return finish(c, HF_STATUS_FINAL, out);
    if (at_rest(c)) return finish(c, HF_STATUS_CONVERGED, out);
    return 0;
}

/* the next instant a step must end on: t_final, a sampling instant (*t_sample, else
 * INFINITY), the end of a dwell time */
static double next_instant(hf_ctx *c, double *t_sample) {
    double t_next = c->opt.tfinal;
    *t_sample = INFINITY;
    if (c->opt.hold) {
        *t_sample = c->t0 + (double)(c->k_sample + 1) * c->opt.sample_dt;
        if (*t_sample < t_next) t_next = *t_sample;
    }
    if (c->in_dwell && c->dwell_end < t_next) t_next = c->dwell_end;
    if (c->blocks) { double te = robot_dwell_next(c); if (te < t_next) t_next = te; }
    return t_next;
}

/* what advance found */
enum { HF_STEP_ACCEPTED = -1, HF_STEP_REJECTED = -2 };

/* advance: one step of the pair from (t, z) towards t_next: *h the step tried (shortened
 * to hit t_next, *hit), *fac the controller's factor for the next. Returns
 * HF_STEP_ACCEPTED, HF_STEP_REJECTED (c->h shrunk), or the status of a failure. */
static int advance(hf_ctx *c, double t_next, double *h, int *hit, double *fac) {
    double err;
    *h = c->h;
    *hit = 0;
    if (*h > c->opt.hmax) *h = c->opt.hmax;
    if (c->t + *h >= t_next || c->t + HF_STRETCH * *h >= t_next) { *h = t_next - c->t; *hit = 1; }
    else if (t_next - c->t < HF_SPLIT_MAX * *h) *h = (t_next - c->t) / ceil((t_next - c->t) / *h);
    err = rk_step(&c->rk, *h);
    if (c->nbr_fail) {
        c->st.status = HF_STATUS_FAIL; c->st.fail_kind = HF_FAIL_OUT_OF_MEMORY; c->st.fail_t = c->t; return c->st.status;
    }
#ifdef HF_DEBUG
    fprintf(stderr, "step t=%.6g h=%.3g err=%.3g\n", c->t, *h, err);
#endif
    if (!(err <= 1.0)) {
        c->st.nrej++;
        *fac = isfinite(err) ? fmax(HF_SHRINK_MIN, HF_SAFETY * pow(err, c->rk.err_exp)) : HF_SHRINK_NONFINITE;
        c->h = *h * *fac;
        c->pend.rejected = 1;
        if (c->h < HF_H_UNDERFLOW * fmax(1.0, fabs(c->t))) {
            c->st.status = HF_STATUS_FAIL; c->st.fail_kind = isfinite(err) ? HF_FAIL_STEP_UNDERFLOW : HF_FAIL_NON_FINITE;
            c->st.fail_t = c->t; c->st.fail_h = c->h;
            return c->st.status;
        }
        return HF_STEP_REJECTED;
    }
    c->st.nsteps++;
    *fac = (err > 0) ? fmin(HF_GROW_MAX, fmax(HF_SHRINK_MIN, HF_SAFETY * pow(err, c->rk.err_exp))) : HF_GROW_MAX;
    if (c->pend.rejected && *fac > 1.0) *fac = 1.0; /* just rejected: no growth on this estimate */
    c->pend.rejected = 0;
    rk_dense_prepare(&c->rk, *h);
    return HF_STEP_ACCEPTED;
}

/* detect and locate: the earliest event of the accepted step of size h from t_old. When
 * there is one, the context moves to its landing and the event is left pending (1). */
static int detect_locate(hf_ctx *c, double h, int hit, double t_next, double t_sample, double t_old) {
    double th, off, te;
    int q = find_event(c, h, &th, &off);
    if (q < 0) return 0;
    th = land(c, &q, th, off, h);
    te = c->t + th * h;
    if (hit && (th >= 1.0 || te > t_next)) te = t_next; /* on the instant itself */
    memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
    c->t = te;
    c->rk.fsal_ok = 0; c->rate_ok = 0;
    c->h = h;
    c->pend.ev = q;
    c->pend.sample = hit && c->opt.hold && te == t_sample;
    /* rows strictly before the (polished) event time, in the old mode */
    if (!c->opt.hold) { c->pend.rows = 1; c->pend.t = t_old; c->pend.h = h; c->pend.end = te; c->pend.incl = 0; }
    return 1;
}

/* accept the full step (no event in it): the step end is the new state; its event values
 * and rates are the next step's start; the rows up to it are pending */
static void accept_step(hf_ctx *c, double h, double fac, int hit, double t_next, double t_sample, double t_old) {
    memcpy(c->z, c->rk.y1, sizeof(double) * c->nz);
    memcpy(c->rk.k[0], c->rk.k[c->rk.klast], sizeof(double) * c->nz);
    c->t = hit ? t_next : c->t + h;
    memcpy(c->eprev, c->ecur, sizeof(double) * c->ne);
    memcpy(c->rprev, c->rcur, sizeof(double) * c->ne);
    memcpy(c->tau, c->taub, sizeof(double) * c->ng);
    c->rate_ok = 1;
    if (!hit) c->h = h * fac;
    else if (h * fac > c->h) c->h = fmin(h * fac, c->h * HF_GROW_MAX);
    if (!c->opt.hold) { c->pend.rows = 1; c->pend.t = t_old; c->pend.h = h; c->pend.end = c->t; c->pend.incl = 1; }
    c->pend.post = 1;
    c->pend.sample = hit && c->opt.hold && c->t == t_sample;
}

/* the step limit (accepted and rejected steps) */
static int step_limit(hf_ctx *c) {
    if (c->st.nsteps + c->st.nrej < c->opt.max_steps) return 0;
    c->st.status = HF_STATUS_LIMIT; c->st.fail_kind = HF_FAIL_STEP_LIMIT; c->st.fail_t = c->t;
    return c->st.status;
}

/* Run until t_stop (<= tfinal), a termination, or buffers nearly full.
 * ot/oz/om: output rows (capacity cap, > HF_ROWS_RESERVE); ev: event rows (HF_N_EVCOL
 * doubles each, HF_EVCOL_*), capacity evcap. Returns an HF_STATUS_*.
 * One pass: record the rows the last step left pending, apply what it found (an event,
 * a sampling instant, the end of a dwell, rest, t_final), then advance one step, detect
 * and locate its earliest event, and accept it up to there. */
int hf_run(hf_ctx *c, double t_stop, double *ot, double *oz, int *om, int cap, int *on,
           double *ev, int evcap, int *evn) {
    hf_out out = {ot, oz, om, cap, on, ev, evcap, evn};
    *on = 0; *evn = 0;
    if (c->t == c->t0 && c->st.nsteps == 0 && c->k_out == 0) {
        out_row(c, c->t, c->z, c->mode, &out);
        c->k_out = 1;
    }
    if (c->st.status) return c->st.status;
    if (t_stop > c->opt.tfinal) t_stop = c->opt.tfinal;
    for (;;) {
        double t_next, t_sample, t_old, h, fac;
        int hit, r;
        if ((r = record_pending(c, &out))) return r;
        if (c->pend.ev >= 0) {
            if ((r = apply_event(c, &out))) return r;
            continue;
        }
        if (c->pend.post && (r = apply_step_end(c, &out))) return r;
        if (!(c->t < t_stop)) break; /* t_stop is a check-in time only: it never truncates a step */
        if ((r = step_limit(c))) return r;
        t_next = next_instant(c, &t_sample);
        r = advance(c, t_next, &h, &hit, &fac);
        if (r == HF_STEP_REJECTED) continue;
        if (r != HF_STEP_ACCEPTED) return r;
        t_old = c->t;
        if (!detect_locate(c, h, hit, t_next, t_sample, t_old)) accept_step(c, h, fac, hit, t_next, t_sample, t_old);
    }
    return c->st.status;
}

