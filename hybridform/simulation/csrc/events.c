/* Event location of the stepper.
 *
 * The event contract
 * ------------------
 * Event functions. In mode j the event vector e (length ne = M + nc [+ 1]) is
 *   e[k]         guard h_jk = G_k - G_j + hysteresis, for k != j;  e[j] = 1 (never fires);
 *                every guard is 1 while the dwell time after a switch runs (disarmed);
 *   e[M + i]     robot i's smallest body clearance (m_clear): a collision when it fires;
 *   e[M + nc]    the goal function (m_goal), when the model has a goal.
 * Ties. Costs within tau_jk = tie_rtol * max(|G_j|, |G_k|) of each other are a tie, not a
 * crossing (tie_rtol: HF_OPT_TIE_RTOL, 1e-12 by default in Python): a guard fires only
 * when it goes below -tau (its tie band), and ties go to the earlier declaration (the
 * initial mode is the first formation within the band of the least cost; see the
 * target rule below). Clearances and the goal have no band (tau = 0).
 * Direction. An event fires when its function goes from >= -tau to < -tau (never the
 * other way; a function that starts below its band has to come back first). The time
 * of the event is the root of e itself (e = 0) when e >= 0 at the start of the
 * sub-interval searched, else the instant e leaves the band (e = -tau): that only happens
 * when the last sub-point fell inside the lower half of the band, and the time is then
 * late by at most the time e takes to cross that half (tau / |de/dt|).
 * Sign checks inside a step. After every accepted step, e is evaluated at nsub equally
 * spaced points theta = s/nsub, s = 1..nsub, of the step (dense output; the step end is
 * the exact step state), together with the rates de/dt there: guards from the compiled
 * cost rates (m_gdot along the current flow), clearances and the goal from a one-sided
 * difference quotient on the dense output (HF_FD_DTHETA).
 * Extremum checks inside a step. In a sub-interval where an armed event function stays
 * in or above its band at both sub-points but its rate goes from < 0 to > 0, and the
 * intersection of its two end tangents lies below its band (tangent_bound: a convex
 * function cannot lie below it), the interior minimum is located (Illinois on the rate,
 * dense output, to HF_EXTREMUM_TOL in theta) and e is tested there. When the dense value
 * there is below or near zero (within HF_NEAR_FRAC of the sub-point values) the minimum
 * and the crossing are searched again on exact steps: the dense output places a dip only
 * to its own error in time, which on long steps exceeds a short dip's width. If e is below
 * its band at the minimum, the first crossing, in [sub-point, minimum], is the event.
 * What is guaranteed: an event function that is convex between two consecutive
 * sub-points, with its rate changing sign there from - to + (resolved at the sub-points:
 * above the tie band for guards, above HF_FD_NOISE of e for the others), and that goes
 * below its band by more than the error of the integrated state, is found, however short
 * the dip: both crossings of a guard dipping 1e-9 below zero for 1 us, on steps about
 * 1e3 times longer, land within 5e-12 s of their closed form (tests/test_event_semantics.py,
 * the tangent family, with both methods). What cannot be: several minima between two
 * sub-points, or a dip that is not convex there (a flat function with a narrow spike,
 * whose rate at the sub-points is rounding noise): raise nsub; a dip shallower than the
 * state's error (it may not exist in the exact flow either); for clearances and the goal,
 * whose rates are difference quotients (HF_FD_DTHETA), dips narrower than about 1e2
 * HF_FD_DTHETA of a step.
 * Earliest first. Inside the first sub-interval with an event every event there is
 * located; the smallest root wins (equal roots: the lowest index, i.e. guards before
 * clearances before the goal, guards in declaration order). The winner is then polished
 * (below), and if another armed event function is already beyond its band at the exact
 * landing state, it crossed first (two roots closer than the dense output's error, e.g.
 * 1e-9 s apart under DOP853's cubic interpolant): that one is located and polished
 * instead (land), until no other event precedes the landing.
 * Illinois refinement (locate). The root is bracketed on the dense output by the
 * Illinois variant of regula falsi until the bracket is a few ulp of t wide; the
 * returned end is the one with e < 0. When only an exact step showed the dip (above), the
 * same search runs on exact steps.
 * Newton polish (refine). The dense output of DOP853 is a cubic and that of DOPRI5 of
 * order 4, while a step itself has the method's order and is error-controlled, so the
 * root is then polished by Newton iterations on exact steps from the step start
 * (measured: 6e-10 s event error from the interpolant alone on a smooth problem, 2e-11
 * after), keeping an exact-step bracket [lo, hi] with e(lo) >= 0 > e(hi). The slope of a
 * guard is its compiled rate; that of a clearance or the goal a dense-output secant.
 * Landing side. The state after the event is an exact-step state with e < 0 (the far
 * side of the surface), within a few ulp of t of the root. Only when no exact step
 * could be placed beyond the surface does the state come from the dense output.
 * Target. At the landing, the candidates are the guard that fired, every armed guard
 * within its tie band of zero, and every guard that reaches its band within
 * HF_SIMULTANEOUS (1e-12 s) at its current rate: simultaneous crossings. The least cost
 * among them wins; candidates tied with it are resolved by their own flows (the first
 * in declaration order whose cost stays least among them under its own flow, else the
 * first in declaration order). So three guards crossing at once make one switch, never
 * a zero-length mode (choose_target).
 * Robot scope (blocks). With one automaton per robot the guards are N blocks of M:
 *   e[i M + k]   h_{j_i,k} = G_k(V_k^i) - G_{j_i}(V_{j_i}^i) + hysteresis (e[i M + j_i] = 1;
 *                robot i's block is 1 while its own dwell time after its own last switch runs),
 * with robot i's own mode j_i = p[i] and its local costs (model.c, local_potentials), then
 * the clearances, the goal and, under continuous sensing, one range function per pair
 * (m_range: it turns negative when the pair's held in-range relation changes). Every rule
 * above applies slot by slot. At a landing on a guard of robot i, every robot with an armed
 * guard beyond its band or reaching it within HF_SIMULTANEOUS switches at that instant, in
 * robot order, each to its own target (choose_target_robot: the same rule within its
 * block, candidates' flows with that robot's mode changed alone); a robot whose guard only
 * ties does not (hybrid.c, robot_switches). A range event re-takes the held relation at the
 * landing, writes one row per pair that changed (pair order), and then switches every robot
 * whose local costs now cross a guard, at the same instant (hybrid.c, range_event).
 * No re-trigger. Because the state lands where the fired guard h_jk < 0, the reverse
 * guard h_kj = -h_jk + 2 hysteresis of the new mode starts strictly positive, so it
 * cannot fire at once. If the landing had to fall back to the dense state, a reverse
 * guard can start slightly negative: the switch arms it at 0 (hybrid.c, do_switch), so
 * a flow pushing further into it (sliding) fires at once instead of being ignored.
 */

/* Illinois: the end kept twice in a row has its value halved (Dowell & Jarratt 1971),
 * which turns regula falsi's one-sided linear convergence into superlinear (~1.44). */
#define HF_ILLINOIS_FACTOR 0.5
/* Bracket width at which the Illinois search stops, in units of ulp of t (4e-16 is
 * about 2 machine epsilons): narrower than the rounding of t itself is meaningless. */
#define HF_LOCATE_TOL 4e-16
/* Iteration cap of the Illinois search. Bisection alone (the fallback of every step
 * that leaves the bracket) needs ~52 halvings from theta in [0, 1] to 4e-16; 200 is
 * never reached by a regular search and only ends one on a non-finite event function. */
#define HF_LOCATE_MAXIT 200
/* Half-width in theta of the dense-output secant that gives Newton's slope: small
 * enough to be the local slope, large enough that the difference of two e values is
 * far above their rounding. */
#define HF_REFINE_DTHETA 1e-4
/* Tolerance of the Newton polish: 8e-16 (about 4 ulp of t) in theta units. */
#define HF_REFINE_TOL 8e-16
/* The polish stops when its exact-step bracket is at most this many tolerances wide:
 * rounding of e near its root makes a tighter exact-step bracket unreachable. */
#define HF_REFINE_BRACKET 64
/* Iteration cap of the polish: Newton converges in a few steps on a transversal
 * crossing; the doubling nudge (below) needs at most ~40 steps to cross any gap in
 * theta; 60 leaves room for both. */
#define HF_REFINE_MAXIT 60
/* The nudge past a root that Newton undershoots doubles each iteration, up to
 * 2^40 tolerances (~1e-3 of the step): geometric growth reaches the far side in few
 * steps, the cap keeps a nudge from jumping across a second root. */
#define HF_REFINE_NUDGE_MAXDOUBLE 40
/* Simultaneous crossings: guards reaching their band within this time [s] of the landing
 * (plus a few ulp of t) are one switch to the least cost among them. */
#define HF_SIMULTANEOUS 1e-12
/* Theta tolerance of the interior-minimum search: the value at the minimum is
 * insensitive to its place (quadratic), so 1e-13 of a step is far more than enough. */
#define HF_EXTREMUM_TOL 1e-13
/* A dense-output minimum within this fraction of the smaller sub-point value from zero
 * is checked on an exact step (the dense output of DOP853 is only a cubic). */
#define HF_NEAR_FRAC 1e-3
/* Theta step of the difference quotient that gives the rates of clearances and the goal:
 * small enough not to span a short dip (1e-8 of a step), large enough that the quotient of
 * values rounded to 1e-16 is resolved to ~1e-8 relative. */
#define HF_FD_DTHETA 1e-8
/* Rate changes of a clearance or the goal over a sub-interval below this fraction of the
 * function's values are difference-quotient noise (HF_FD_DTHETA), not an extremum. */
#define HF_FD_NOISE 1e-7

static void slide_rates(hf_ctx *c, const double *z, double *hj, double *hk);

/* the guard slot of the current mode of guard q's block: the team mode, or (robot scope)
 * robot q / M's own mode */
#define HF_CUR(c, q) ((c)->blocks ? ((q) / (c)->M) * (c)->M + (int)(c)->p[(q) / (c)->M] : (c)->mode)
/* guard q's block is disarmed by a dwell time: the team's, or (robot scope) robot q / M's own */
#define HF_DWELL(c, q) ((c)->blocks ? (c)->dwr[(q) / (c)->M] : (c)->in_dwell)

/* the event functions after the guards at state z, into e[ng:ne]: the clearances, the
 * goal, the range functions (no costs: what the difference-quotient rates need) */
static void f_events_tail(hf_ctx *c, const double *z, double *e) {
    m_clear(c, z, e + c->ng);
    if (c->opt.has_goal) m_goal(c, z, e + c->ng + c->nc);
    if (c->nr) m_range(c, z, e + c->qrange);
}

/* event vector at state z, in the current mode */
static void f_events(hf_ctx *c, const double *z, double *e) {
    int j, M = c->M;
    c->st.nevf++;
    if (!c->one_mode) m_costs(c, z, c->G); /* one formation: every guard is 1 (its own mode) */
    if (c->blocks) { /* robot scope: robot i's guards h_{j_i,k} = G_k(V_k^i) - G_{j_i}(V_{j_i}^i) + hysteresis */
        for (j = 0; j < c->ng; j++) {
            int cur = HF_CUR(c, j), off = j == cur || HF_DWELL(c, j);
            e[j] = off ? 1.0 : c->G[j] - c->G[cur] + c->opt.hyst;
            c->tau[j] = off ? 0.0 : c->opt.tie_rtol * fmax(fabs(c->G[j]), fabs(c->G[cur]));
        }
        f_events_tail(c, z, e);
        return;
    }
    for (j = 0; j < M; j++) {
        int off = j == c->mode || c->in_dwell;
        e[j] = off ? 1.0 : c->G[j] - c->G[c->mode] + c->opt.hyst;
        c->tau[j] = off ? 0.0 : c->opt.tie_rtol * fmax(fabs(c->G[j]), fabs(c->G[c->mode]));
    }
    if (c->sl.on) { /* exits: alpha leaves [0, 1] when a flow stops pushing onto the surface */
        double hj, hk;
        slide_rates(c, z, &hj, &hk);
        e[c->sl.sj] = -hj; e[c->sl.sk] = hk;
        c->tau[c->sl.sj] = c->tau[c->sl.sk] = 0.0;
    }
    f_events_tail(c, z, e);
}

/* cost rates dG/dt at state z along the flow of the held vector p, into c->gd: the one
 * place the event search calls the model's m_gdot. f_rates: the guard rates
 * r[k] = dG_k/dt - dG_mode/dt of h_mode,k along the current flow (0 for the current mode
 * and while the guards are disarmed). */
static void f_gdot(hf_ctx *c, const double *z) {
    m_gdot(c, z, c->gd);
    c->st.ngdot++;
}

/* Sliding (Filippov). On the surface H = G_sk - G_sj = 0 the flow is (1 - alpha) f_sj +
 * alpha f_sk, alpha = Hj / (Hj - Hk), where Hj, Hk are dH/dt along f_sj (< 0: it pushes
 * onto the surface from sj's side, H > 0) and along f_sk (> 0: from sk's side). The
 * held vector of each flow is pj, pk (one-hot sj / sk, the same sensor block, each its
 * own held inputs under sampled control). slide_rates leaves c->p = pj, the cost rates
 * along f_sj in c->gd and along f_sk in c->sl.gdk. */
static void slide_rates(hf_ctx *c, const double *z, double *hj, double *hk) {
    memcpy(c->p, c->sl.pk, sizeof(double) * c->np);
    f_gdot(c, z);
    memcpy(c->sl.gdk, c->gd, sizeof(double) * c->M);
    *hk = c->gd[c->sl.sk] - c->gd[c->sl.sj];
    memcpy(c->p, c->sl.pj, sizeof(double) * c->np);
    f_gdot(c, z);
    *hj = c->gd[c->sl.sk] - c->gd[c->sl.sj];
}

/* the equivalent control, clamped to [0, 1] (outside it the exit events fire) */
static double slide_alpha(double hj, double hk) {
    double a = (hj != hk) ? hj / (hj - hk) : 0.5;
    return a < 0 ? 0.0 : (a > 1 ? 1.0 : a);
}

/* exit functions of the sliding pair have no compiled rate (they are rates themselves) */
#define HF_EXIT_SLOT(c, q) ((c)->sl.on && ((q) == (c)->sl.sj || (q) == (c)->sl.sk))

static void f_rates(hf_ctx *c, const double *z, double *r) {
    int k;
    if (c->sl.on) { /* along the sliding flow: the convex combination of the rates */
        double hj, hk, a;
        slide_rates(c, z, &hj, &hk);
        a = slide_alpha(hj, hk);
        for (k = 0; k < c->M; k++)
            r[k] = HF_EXIT_SLOT(c, k) ? 0.0
                 : (1 - a) * (c->gd[k] - c->gd[c->sl.sj]) + a * (c->sl.gdk[k] - c->sl.gdk[c->sl.sj]);
        return;
    }
    if (c->one_mode) { r[0] = 0.0; return; } /* the own mode's slot: no rate needed */
    f_gdot(c, z);
    if (c->blocks) {
        for (k = 0; k < c->ng; k++) { int cur = HF_CUR(c, k); r[k] = (k == cur || HF_DWELL(c, k)) ? 0.0 : c->gd[k] - c->gd[cur]; }
        return;
    }
    for (k = 0; k < c->M; k++) r[k] = (k == c->mode || c->in_dwell) ? 0.0 : c->gd[k] - c->gd[c->mode];
}

/* rates of the non-guard event functions (clearances, goal) at dense theta th, where
 * their values are e: a one-sided difference on the dense output (no compiled rate). Only
 * those functions are evaluated at the second point (f_events_tail): the costs there,
 * half of a full event vector, were computed and never read. */
static void fd_rates(hf_ctx *c, double th, const double *e, double h, double *r) {
    int q;
    double d = th >= HF_FD_DTHETA ? -HF_FD_DTHETA : HF_FD_DTHETA;
    if (c->ne == c->ng) return;
    c->st.nevf++;
    rk_dense(&c->rk, th + d, c->yloc); f_events_tail(c, c->yloc, c->eloc);
    for (q = c->ng; q < c->ne; q++) r[q] = (c->eloc[q] - e[q]) / (d * h);
}

/* the rate of event q at dense theta th (state y there) */
static double rate_at(hf_ctx *c, int q, double th, const double *y, double h) {
    if (q < c->ng) { f_rates(c, y, c->rloc); return c->rloc[q]; }
    f_events(c, y, c->efd);
    fd_rates(c, th, c->efd, h, c->rloc);
    return c->rloc[q];
}

/* event function q at theta th of the step: dense output, or an exact step from the step
 * start (which overwrites the pair's y1 and stages, see find_event) */
static double e_at(hf_ctx *c, int q, double th, double h, int exact) {
    if (exact) { rk_step(&c->rk, th * h); f_events(c, c->rk.y1, c->eloc); }
    else { rk_dense(&c->rk, th, c->yloc); f_events(c, c->yloc, c->eloc); }
    return c->eloc[q];
}

/* Illinois for event index q, on e_q + off, between theta a (e + off >= 0) and b (< 0):
 * on the dense output, or on exact steps when the dense output does not show the sign
 * change the exact steps show (exact = 1) */
static double locate(hf_ctx *c, int q, double off, double a, double fa, double b, double fb, double h, int exact) {
    int it, side = 0;
    /* 1e-300: the tolerance is never zero */
    double tol = HF_LOCATE_TOL * (fabs(c->t) + fabs(h)) / fabs(h) + 1e-300;
    for (it = 0; it < HF_LOCATE_MAXIT && (b - a) > tol; it++) {
        double m = (fb != fa) ? b - fb * (b - a) / (fb - fa) : 0.5 * (a + b);
        double fm;
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        fm = e_at(c, q, m, h, exact) + off;
        if (fm < 0) { b = m; fb = fm; if (side == -1) fa *= HF_ILLINOIS_FACTOR; side = -1; }
        else { a = m; fa = fm; if (side == 1) fb *= HF_ILLINOIS_FACTOR; side = 1; }
        c->st.nroot++;
    }
    return b;
}

/* the rate of event q at theta th on an exact step from the step start (overwrites y1) */
static double rate_exact(hf_ctx *c, int q, double th, double h) {
    if (q < c->ng) { rk_step(&c->rk, th * h); f_rates(c, c->rk.y1, c->rloc); return c->rloc[q]; }
    {
        double d = th >= HF_FD_DTHETA ? -HF_FD_DTHETA : HF_FD_DTHETA, e0 = e_at(c, q, th, h, 1);
        return (e_at(c, q, th + d, h, 1) - e0) / (d * h);
    }
}

/* Illinois on the rate of event q between theta a (rate ra < 0) and b (rb > 0): the
 * interior minimum of e_q, to HF_EXTREMUM_TOL in theta, on the dense output or on exact
 * steps */
static double locate_min(hf_ctx *c, int q, double a, double ra, double b, double rb, double h, int exact) {
    int it, side = 0;
    for (it = 0; it < HF_LOCATE_MAXIT && (b - a) > HF_EXTREMUM_TOL; it++) {
        double m = (rb != ra) ? b - rb * (b - a) / (rb - ra) : 0.5 * (a + b);
        double rm;
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        if (exact) rm = rate_exact(c, q, m, h);
        else { rk_dense(&c->rk, m, c->yloc); rm = rate_at(c, q, m, c->yloc, h); }
        if (rm > 0) { b = m; rb = rm; if (side == -1) ra *= HF_ILLINOIS_FACTOR; side = -1; }
        else { a = m; ra = rm; if (side == 1) rb *= HF_ILLINOIS_FACTOR; side = 1; }
        c->st.nroot++;
    }
    return 0.5 * (a + b);
}

/* Lower bound of a function that is convex on [0, L] with values ea, eb and slopes
 * ra < 0 < rb at the ends: it lies above both end tangents, so above their intersection
 * (clamped to the interval). A minimum whose bound is above the band cannot cross it. */
static double tangent_bound(double ea, double ra, double eb, double rb, double L) {
    double x = (ea - eb + rb * L) / (rb - ra);
    if (!(x > 0)) x = 0;
    if (x > L) x = L;
    return ea + ra * x;
}

/* tie band of event q at the last f_events: tie_rtol * max(|G_q|, |G_mode|) for a guard, 0 else */
#define HF_TAU(c, q) ((q) < (c)->ng ? (c)->tau[q] : 0.0)

/* The first crossing of event q below its band in [a, b] (theta; e(a) = ea >= -tau with
 * rate ra, e(b) = eb < -tau with rate rb): returns its theta and the offset off of the
 * function located (e + off = 0). When e(a) is clearly above the band, the root of e
 * itself. When it starts inside the band (a landing leaves the reverse guard there, at
 * rounding level), the root of e near a is rounding noise: if e rises clearly above the
 * band first (an interior maximum, rate + to -), the root of e after that maximum;
 * else the instant e leaves the band (e = -tau), late by at most tau / |de/dt|. */
static double first_crossing(hf_ctx *c, int q, double tau, double a, double ea, double ra, double b, double eb,
                             double rb, double h, int exact, double *off) {
    *off = 0.0;
    if (ea > tau) return locate(c, q, 0.0, a, ea, b, eb, h, exact);
    if (ra > 0 && rb < 0) {
        double tm, em;
        int it, side = 0;
        for (it = 0; it < HF_LOCATE_MAXIT && (b - a) > HF_EXTREMUM_TOL; it++) { /* the maximum: Illinois on the rate */
            double m = (rb != ra) ? b - rb * (b - a) / (rb - ra) : 0.5 * (a + b), rm;
            if (!(m > a && m < b)) m = 0.5 * (a + b);
            if (exact) rm = rate_exact(c, q, m, h);
            else { rk_dense(&c->rk, m, c->yloc); rm = rate_at(c, q, m, c->yloc, h); }
            if (rm < 0) { b = m; rb = rm; if (side == -1) ra *= HF_ILLINOIS_FACTOR; side = -1; }
            else { a = m; ra = rm; if (side == 1) rb *= HF_ILLINOIS_FACTOR; side = 1; }
            c->st.nroot++;
        }
        tm = 0.5 * (a + b);
        em = e_at(c, q, tm, h, exact);
        if (em > tau) return locate(c, q, 0.0, tm, em, b, eb, h, exact);
    }
    *off = tau;
    return locate(c, q, tau, a, ea + tau, b, eb + tau, h, exact);
}

/* Is an interior minimum of armed event q possible in the sub-interval of length dt_sub
 * (values ea, eb in or above the band tau, rates rmid < 0 < rcur): the rates resolved
 * (above the band for guards, above HF_FD_NOISE of e for the others) and the end tangents
 * meeting below the band (tangent_bound)? */
static int dip_possible(hf_ctx *c, int q, double tau, double ea, double eb, double dt_sub) {
    double ra = c->rmid[q], rb = c->rcur[q];
    if (HF_EXIT_SLOT(c, q) || !(ra < 0 && rb > 0)) return 0;
    if (!((fabs(ra) + fabs(rb)) * dt_sub > (q < c->ng ? tau : HF_FD_NOISE * (fabs(ea) + fabs(eb))))) return 0;
    return tangent_bound(ea, ra, eb, rb, dt_sub) < -tau;
}

/* The dip of event q searched on exact steps (see find_event): the minimum in the
 * sub-interval [th_a, th_b] if the exact rates bracket it there, else in the step; the
 * first crossing below the band before it (*exact = 1), or 2 (none). */
static double exact_dip(hf_ctx *c, int q, double tau, double th_a, double th_b, double ea, double h, double *o,
                        int *exact) {
    double xa = th_a, xb = th_b, sa = rate_exact(c, q, th_a, h), sb = rate_exact(c, q, th_b, h), xm, em, exa;
    if (!(sa < 0 && sb > 0)) { xa = 0.0; xb = 1.0; sa = c->rprev[q]; sb = rate_exact(c, q, 1.0, h); }
    if (!(sa < 0 && sb > 0)) return 2.0;
    xm = locate_min(c, q, xa, sa, xb, sb, h, 1);
    em = e_at(c, q, xm, h, 1);
    if (!(em < -HF_TAU(c, q))) return 2.0;
    exa = xa == th_a ? ea : c->eprev[q];
    if (!(exa >= -tau)) return 2.0;
    *exact = 1;
    return first_crossing(c, q, tau, xa, exa, sa, xm, em, 0.0, h, 1, o);
}

/* Detect event q in the sub-interval [th_a, th_b] (values c->emid / c->ecur, rates
 * c->rmid / c->rcur): its first crossing below its band, at a sign change or inside a dip;
 * returns its theta (2: none), *o the offset of the located function, *exact when it was
 * located on exact steps, *clobbered when exact steps overwrote the step's end. */
static double check_event(hf_ctx *c, int q, double th_a, double th_b, double dt_sub, double h, double *o, int *exact,
                          int *clobbered) {
    double tau = q < c->ng ? c->taub[q] : 0.0, ea = c->emid[q], eb = c->ecur[q], tm, em;
    *o = 0.0; *exact = 0;
    if (ea < -tau || (q < c->ng && !c->sl.on && (q == HF_CUR(c, q) || HF_DWELL(c, q)))) return 2.0; /* not armed */
    if (eb < -tau) return first_crossing(c, q, tau, th_a, ea, c->rmid[q], th_b, eb, c->rcur[q], h, 0, o);
    if (!dip_possible(c, q, tau, ea, eb, dt_sub)) return 2.0;
    /* an interior minimum: is e below the band there? */
    tm = locate_min(c, q, th_a, c->rmid[q], th_b, c->rcur[q], h, 0);
    em = e_at(c, q, tm, h, 0);
    if (!(em < -HF_TAU(c, q) || em < HF_NEAR_FRAC * fmin(ea + tau, eb + tau))) return 2.0;
    /* Below or near zero: the dense output places a short dip only to its own error in
     * time (ms on a step of 1.6 s under DOP853's cubic, far more than a dip of 1 us), so the
     * minimum and the crossing are searched on exact steps. */
    *clobbered = 1;
    return exact_dip(c, q, tau, th_a, th_b, ea, h, o, exact);
}

/* the event values and rates at sub-point th_b (the s-th of nsub) of the step of size h,
 * into c->ecur, c->taub, c->rcur */
static void sub_point(hf_ctx *c, int s, double th_b, double h) {
    if (s == c->opt.nsub) memcpy(c->rk.ytmp, c->rk.y1, sizeof(double) * c->nz);
    else rk_dense(&c->rk, th_b, c->rk.ytmp);
    memcpy(c->yb, c->rk.ytmp, sizeof(double) * c->nz); /* ytmp is a stage buffer of exact steps */
    f_events(c, c->yb, c->ecur);
    memcpy(c->taub, c->tau, sizeof(double) * c->ng);
    f_rates(c, c->yb, c->rcur);
    fd_rates(c, th_b, c->ecur, h, c->rcur);
}

/* The sign checks and extremum checks of the step just taken (size h, dense output
 * prepared): returns the index of the earliest event, writes its dense-output theta to
 * *th and the offset of its located function (0, or the tie band: see the contract) to
 * *off, or returns -1 (*th = 2). Leaves c->ecur / c->rcur at the last sub-point checked
 * (the step end when nothing fired); c->th_sub_a is the start of the sub-interval searched. */
static int find_event(hf_ctx *c, double h, double *th, double *off) {
    int q, s, found_q = -1, clobbered = 0;
    double th_a = 0.0, found_th = 2.0, found_off = 0.0; /* 2: beyond any theta of the step */
    double dt_sub = fabs(h) / c->opt.nsub;
    if (!c->rate_ok) { f_rates(c, c->z, c->rprev); fd_rates(c, 0.0, c->eprev, h, c->rprev); c->rate_ok = 1; }
    memcpy(c->emid, c->eprev, sizeof(double) * c->ne);
    memcpy(c->rmid, c->rprev, sizeof(double) * c->ne);
    c->found_exact = 0;
    for (s = 1; s <= c->opt.nsub && found_q < 0; s++) {
        double th_b = (double)s / c->opt.nsub;
        sub_point(c, s, th_b, h);
        for (q = 0; q < c->ne; q++) {
            double o;
            int exact;
            double r = check_event(c, q, th_a, th_b, dt_sub, h, &o, &exact, &clobbered);
            if (r < found_th) { found_th = r; found_q = q; found_off = o; c->found_exact = exact; }
        }
        if (found_q < 0) {
            memcpy(c->emid, c->ecur, sizeof(double) * c->ne);
            memcpy(c->rmid, c->rcur, sizeof(double) * c->ne);
            th_a = th_b;
        }
    }
    if (found_q < 0 && clobbered) rk_step(&c->rk, h); /* the step end and its stages again (bitwise) */
    c->th_sub_a = th_a;
    *th = found_th; *off = found_off;
    return found_q;
}

/* Newton's slope for event q at the dense root th: a guard's compiled rate (no secant across
 * a short dip), else a dense-output secant over HF_REFINE_DTHETA; -INFINITY when it is not
 * a usable descent (then Newton keeps the dense root) */
static double refine_slope(hf_ctx *c, int q, double th, double h) {
    double d = HF_REFINE_DTHETA, slope;
    double a0 = th - d < 0 ? 0 : th - d, b0 = th + d > 1 ? 1 : th + d;
    if (q < c->ng && !HF_EXIT_SLOT(c, q)) {
        rk_dense(&c->rk, th, c->yloc); slope = rate_at(c, q, th, c->yloc, h) * h;
    } else {
        rk_dense(&c->rk, a0, c->yloc); f_events(c, c->yloc, c->eloc); slope = c->eloc[q];
        rk_dense(&c->rk, b0, c->yloc); f_events(c, c->yloc, c->eloc); slope = (c->eloc[q] - slope) / (b0 - a0);
    }
    if (!(slope < 0) || !isfinite(slope)) slope = -INFINITY;
    return slope;
}

/* the next iterate of the polish from th, where e (>= 0: not beyond the root yet) was
 * found: Newton's step, or a nudge past a root it undershoots (doubling with it), kept
 * inside the exact-step bracket [lo, hi] once there is one and inside [0, 1] */
static double refine_next(double th, double e, double slope, double tol, int it, double lo, double hi) {
    double step = -e / slope;
    if (e >= 0 && step < tol) /* nudge past */
        step = tol * (double)(1L << (it < HF_REFINE_NUDGE_MAXDOUBLE ? it : HF_REFINE_NUDGE_MAXDOUBLE));
    th += step;
    if (hi <= 1.0 && lo >= 0.0 && (th <= lo || th >= hi)) th = 0.5 * (lo + hi);
    if (th > 1.0) th = 1.0;
    if (th < 0.0) th = 0.0;
    return th;
}

/* Refine the dense-output root th of event q with exact steps of size th*h from the
 * step start (Newton with the dense output's slope). Leaves the landing state, with
 * e_q < 0, in c->rk.y1 and returns its theta. */
static double refine(hf_ctx *c, int q, double th, double off, double h) {
    int it;
    double e = 0, slope = refine_slope(c, q, th, h);
    double lo = -1.0, hi = 2.0; /* exact-step bracket: e(lo) >= 0, e(hi) < 0; outside [0, 1]: not found yet */
    double tol = HF_REFINE_TOL * (fabs(c->t) + fabs(h)) / fabs(h); /* a few ulp of t, in theta units */
    for (it = 0; it < HF_REFINE_MAXIT; it++) {
        rk_step(&c->rk, th * h);
        f_events(c, c->rk.y1, c->eloc);
        e = c->eloc[q] + off;
        c->st.nroot++;
#ifdef HF_DEBUG
        fprintf(stderr, "refine it=%d th=%.17g e=%.3g slope=%.3g\n", it, th, e, slope);
#endif
        /* lo only left of hi: beyond a short dip e is >= 0 again, and that is not the bracket */
        if (e < 0) { if (th < hi) hi = th; } else if (th > lo && th < hi) lo = th;
        if (hi <= 1.0 && lo >= 0.0 && hi - lo <= HF_REFINE_BRACKET * tol) break;
        if (e < 0 && fabs(-e / slope) <= tol) break;
        th = refine_next(th, e, slope, tol, it, lo, hi);
    }
    if (hi > 1.0) { /* never landed beyond the surface with exact steps: use the dense state */
        rk_dense(&c->rk, th, c->rk.y1);
        return th;
    }
    if (hi != th || e >= 0) rk_step(&c->rk, hi * h);
    return hi;
}

/* Refine the event q found at dense theta th (offset off) and land beyond it; then make
 * sure it was the earliest: if another armed event is already beyond its band at the
 * (exact) landing state, it crossed first, so it is located in [th_sub_a, landing] and
 * refined instead (at most ne rounds, each landing strictly earlier). This is what makes
 * the earliest of two crossings closer than the dense output's error win. Returns the
 * landing theta (state in c->rk.y1) and the event in *qp. */
static double land(hf_ctx *c, int *qp, double th, double off, double h) {
    int q = *qp, it, q2, M = c->ng;
    double thl, a = c->th_sub_a;
    if (c->found_exact) { rk_step(&c->rk, th * h); thl = th; } /* located on exact steps already */
    else thl = refine(c, q, th, off, h);
    for (it = 0; it < c->ne; it++) {
        int best = -1;
        double o = 0.0, tau = 0.0, ea, eb, r, r2;
        memcpy(c->yland, c->rk.y1, sizeof(double) * c->nz);
        f_events(c, c->yland, c->eland);
        for (q2 = 0; q2 < c->ne && best < 0; q2++) {
            tau = HF_TAU(c, q2);
            if (q2 == q || c->emid[q2] < -HF_TAU(c, q2) || (q2 < M && !c->sl.on && (q2 == HF_CUR(c, q2) || HF_DWELL(c, q2))))
                continue;
            if (c->eland[q2] < -tau) best = q2;
        }
        if (best < 0) break;
        ea = c->emid[best];
        eb = c->eland[best];
        if (e_at(c, best, thl, h, 0) < -tau) /* the dense output shows it: locate there */
            r = first_crossing(c, best, tau, a, ea, c->rmid[best], thl, c->eloc[best], 0.0, h, 0, &o);
        else
            r = first_crossing(c, best, tau, a, ea, c->rmid[best], thl, eb, 0.0, h, 1, &o);
        r2 = refine(c, best, r, o, h);
        if (!(r2 < thl)) { /* the same instant to rounding: keep the first landing */
            memcpy(c->rk.y1, c->yland, sizeof(double) * c->nz);
            break;
        }
        q = best; thl = r2;
    }
    *qp = q;
    return thl;
}

/* The candidates of a switch by guard slot `fired` in the block starting at slot base
 * (team scope: 0; robot i: i M), whose current mode is j, at the landing state c->z with
 * c->eprev = f_events(c->z) and c->rloc = the rates there: the guard that fired, every
 * armed guard within its tie band of zero, and every guard that reaches its band within
 * HF_SIMULTANEOUS at its rate; then only those within the tie band of the least cost among
 * them. c->cand[k] marks them (k = 0..M-1); returns how many, *best the first. */
static int candidates(hf_ctx *c, int fired, int base, int j, int *best) {
    int k, M = c->M, n = 0;
    double dt = HF_SIMULTANEOUS + HF_LOCATE_TOL * fabs(c->t), gmin = INFINITY;
    const double *e = c->eprev;
    for (k = 0; k < M; k++) {
        int q = base + k;
        c->cand[k] = k != j && (q == fired || e[q] <= c->tau[q] || e[q] + fmin(0.0, c->rloc[q]) * dt <= c->tau[q]);
        if (c->cand[k] && c->G[q] < gmin) gmin = c->G[q];
    }
    *best = -1;
    for (k = 0; k < M; k++) {
        int q = base + k;
        if (c->cand[k] && c->G[q] > gmin + c->opt.tie_rtol * fmax(fabs(c->G[q]), fabs(gmin))) c->cand[k] = 0;
        if (c->cand[k]) { n++; if (*best < 0) *best = k; }
    }
    return n;
}

/* the held vector of candidate k's flow: team scope (robot < 0) the one-hot mode k and,
 * under sampled control, its inputs; robot scope robot i's mode alone, and its own inputs */
static void candidate_flow(hf_ctx *c, int robot, int k) {
    int m;
    if (robot < 0) {
        for (m = 0; m < c->M; m++) c->p[m] = (m == k) ? 1.0 : 0.0;
        if (c->opt.sampled_ctrl) f_control(c, c->z);
        return;
    }
    c->p[robot] = (double)k;
    if (!c->opt.sampled_ctrl) return;
    f_control(c, c->z); /* robot i's own inputs under its candidate mode; the others' held */
    for (m = 0; m < c->nc; m++) if (m != robot) {
        c->p[c->pm + c->ns + 2 * m] = c->psave[c->pm + c->ns + 2 * m];
        c->p[c->pm + c->ns + 2 * m + 1] = c->psave[c->pm + c->ns + 2 * m + 1];
    }
}

/* candidate k's cost stays least among the candidates under its own flow (c->gd: the cost
 * rates along it; rates equal within tie_rtol count as equal) */
static int stays_least(hf_ctx *c, int base, int k) {
    int m;
    for (m = 0; m < c->M; m++)
        if (c->cand[m] && m != k
            && c->gd[base + k] > c->gd[base + m] + c->opt.tie_rtol * fmax(fabs(c->gd[base + k]), fabs(c->gd[base + m])))
            return 0;
    return 1;
}

/* several candidates tied: the first (declaration order) whose cost stays least under its
 * own flow, else `best` */
static int tie_by_flows(hf_ctx *c, int robot, int best) {
    int k, base = robot < 0 ? 0 : robot * c->M;
    memcpy(c->psave, c->p, sizeof(double) * c->np);
    for (k = 0; k < c->M; k++) {
        int ok;
        if (!c->cand[k]) continue;
        candidate_flow(c, robot, k);
        f_gdot(c, c->z);
        ok = stays_least(c, base, k);
        memcpy(c->p, c->psave, sizeof(double) * c->np);
        if (ok) return k;
    }
    return best;
}

/* The target of a switch from the current mode at the landing state c->z, with c->eprev
 * = f_events(c->z) (so c->G and c->tau are the landing's). Candidates (candidates): the
 * guard that fired, every armed guard within its tie band of zero, and every guard that
 * reaches its band within HF_SIMULTANEOUS at its rate along the current flow. The lowest
 * cost among them wins; candidates whose costs tie with it (tie band) are resolved by
 * their own flows: the first in declaration order whose cost stays lowest among them under
 * its own flow (rates equal within tie_rtol count as equal), else the first in declaration
 * order. So simultaneous crossings make one switch, and not a zero-length mode. */
static int choose_target_robot(hf_ctx *c, int fired);

static int choose_target(hf_ctx *c, int fired) {
    int best, n;
    if (c->blocks) return choose_target_robot(c, fired);
    f_rates(c, c->z, c->rloc);
    n = candidates(c, fired, 0, c->mode, &best);
    if (n <= 1) return best >= 0 ? best : fired;
    return tie_by_flows(c, -1, best);
}

/* choose_target within the block of guard slot `fired` (robot scope): the same rule over
 * robot i = fired / M's guards, the flows of the candidates being robot i's mode changed
 * alone. Returns the target formation (0..M-1). */
static int choose_target_robot(hf_ctx *c, int fired) {
    int M = c->M, i = fired / M, base = i * M, best, n;
    f_rates(c, c->z, c->rloc);
    n = candidates(c, fired, base, (int)c->p[i], &best);
    if (n <= 1) return best >= 0 ? best : fired - base;
    return tie_by_flows(c, i, best);
}
