/* Event location of the stepper.
 *
 * The event contract
 * ------------------
 * Event functions. In mode j the event vector e (length ne = M + nc [+ 1]) is
 *   e[k]         guard h_jk = G_k - G_j + hysteresis, for k != j;  e[j] = 1 (never fires);
 *                every guard is 1 while the dwell time after a switch runs (disarmed);
 *   e[M + i]     robot i's smallest body clearance (m_clear): a collision when it fires;
 *   e[M + nc]    the goal function (m_goal), when the model has a goal.
 * Direction. An event fires when its function goes from >= 0 to < 0 (never the other
 * way; a function that starts negative has to come back to >= 0 first).
 * Sign checks inside a step. After every accepted step, e is evaluated at nsub equally
 * spaced points theta = s/nsub, s = 1..nsub, of the step (dense output; the step end is
 * the exact step state). The first sub-interval [theta_a, theta_b] in which some e
 * goes from >= 0 to < 0 is the one searched; so two crossings in one step are both seen
 * unless they fall between the same two sub-points (a guard that goes - and back +
 * between two sub-points is missed: raise nsub for very fast guards).
 * Earliest first. Inside that sub-interval every bracketed function is located; the
 * smallest root wins (equal roots: the lowest index, i.e. guards before clearances
 * before the goal, guards in declaration order).
 * Illinois refinement (locate). The root is bracketed on the dense output by the
 * Illinois variant of regula falsi until the bracket is a few ulp of t wide; the
 * returned end is the one with e < 0.
 * Newton polish (refine). The dense output of DOP853 is a cubic and that of DOPRI5 of
 * order 4, while a step itself has the method's order and is error-controlled, so the
 * root is then polished by Newton iterations on exact steps from the step start
 * (measured: 6e-10 s event error from the interpolant alone on a smooth problem, 2e-11
 * after), keeping an exact-step bracket [lo, hi] with e(lo) >= 0 > e(hi).
 * Landing side. The state after the event is an exact-step state with e < 0 (the far
 * side of the surface), within a few ulp of t of the root. Only when no exact step
 * could be placed beyond the surface does the state come from the dense output.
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

/* event vector at state z, in the current mode */
static void f_events(hf_ctx *c, const double *z, double *e) {
    int j, M = c->M;
    c->nevf++;
    m_costs(c, z, c->G);
    for (j = 0; j < M; j++)
        e[j] = (j == c->mode || c->in_dwell) ? 1.0 : c->G[j] - c->G[c->mode] + c->hyst;
    m_clear(c, z, e + M);
    if (c->has_goal) m_goal(c, z, e + M + c->nc);
}

/* Illinois on the dense output for event index q between theta a (e>=0) and b (e<0) */
static double locate(hf_ctx *c, int q, double a, double fa, double b, double fb, double h) {
    int it, side = 0;
    /* 1e-300: the tolerance is never zero */
    double tol = HF_LOCATE_TOL * (fabs(c->t) + fabs(h)) / fabs(h) + 1e-300;
    for (it = 0; it < HF_LOCATE_MAXIT && (b - a) > tol; it++) {
        double m = (fb != fa) ? b - fb * (b - a) / (fb - fa) : 0.5 * (a + b);
        double fm;
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        rk_dense(&c->rk, m, c->yloc);
        f_events(c, c->yloc, c->eloc);
        fm = c->eloc[q];
        if (fm < 0) { b = m; fb = fm; if (side == -1) fa *= HF_ILLINOIS_FACTOR; side = -1; }
        else { a = m; fa = fm; if (side == 1) fb *= HF_ILLINOIS_FACTOR; side = 1; }
        c->nroot++;
    }
    return b;
}

/* The sign checks of the step just taken (size h, dense output prepared): returns the
 * index of the earliest event and writes its dense-output theta to *th, or returns -1
 * (*th = 2). Leaves c->ecur at the last sub-point checked (the step end when nothing
 * fired). */
static int find_event(hf_ctx *c, double h, double *th) {
    int q, s, found_q = -1;
    double th_a = 0.0, found_th = 2.0; /* 2: beyond any theta of the step */
    memcpy(c->emid, c->eprev, sizeof(double) * c->ne);
    for (s = 1; s <= c->nsub && found_q < 0; s++) {
        double th_b = (double)s / c->nsub;
        if (s == c->nsub) memcpy(c->rk.ytmp, c->rk.y1, sizeof(double) * c->nz);
        else rk_dense(&c->rk, th_b, c->rk.ytmp);
        f_events(c, c->rk.ytmp, c->ecur);
        for (q = 0; q < c->ne; q++) {
            if (c->emid[q] >= 0 && c->ecur[q] < 0) {
                double r = locate(c, q, th_a, c->emid[q], th_b, c->ecur[q], h);
                if (r < found_th) { found_th = r; found_q = q; }
            }
        }
        if (found_q < 0) { memcpy(c->emid, c->ecur, sizeof(double) * c->ne); th_a = th_b; }
    }
    *th = found_th;
    return found_q;
}

/* Refine the dense-output root th of event q with exact steps of size th*h from the
 * step start (Newton with the dense output's slope). Leaves the landing state, with
 * e_q < 0, in c->rk.y1 and returns its theta. */
static double refine(hf_ctx *c, int q, double th, double h) {
    int it;
    double d = HF_REFINE_DTHETA, slope, e = 0, step;
    double lo = -1.0, hi = 2.0; /* exact-step bracket: e(lo) >= 0, e(hi) < 0; outside [0, 1]: not found yet */
    double tol = HF_REFINE_TOL * (fabs(c->t) + fabs(h)) / fabs(h); /* a few ulp of t, in theta units */
    double a0 = th - d < 0 ? 0 : th - d, b0 = th + d > 1 ? 1 : th + d;
    rk_dense(&c->rk, a0, c->yloc); f_events(c, c->yloc, c->eloc); slope = c->eloc[q];
    rk_dense(&c->rk, b0, c->yloc); f_events(c, c->yloc, c->eloc); slope = (c->eloc[q] - slope) / (b0 - a0);
    if (!(slope < 0) || !isfinite(slope)) slope = -INFINITY; /* no Newton: keep the dense root */
    for (it = 0; it < HF_REFINE_MAXIT; it++) {
        rk_step(&c->rk, th * h);
        f_events(c, c->rk.y1, c->eloc);
        e = c->eloc[q];
        c->nroot++;
#ifdef HF_DEBUG
        fprintf(stderr, "refine it=%d th=%.17g e=%.3g slope=%.3g\n", it, th, e, slope);
#endif
        if (e < 0) { if (th < hi) hi = th; } else if (th > lo) lo = th;
        if (hi <= 1.0 && lo >= 0.0 && hi - lo <= HF_REFINE_BRACKET * tol) break;
        step = -e / slope;
        if (e < 0 && fabs(step) <= tol) break;
        if (e >= 0 && step < tol) /* nudge past */
            step = tol * (double)(1L << (it < HF_REFINE_NUDGE_MAXDOUBLE ? it : HF_REFINE_NUDGE_MAXDOUBLE));
        th += step;
        if (hi <= 1.0 && lo >= 0.0 && (th <= lo || th >= hi)) th = 0.5 * (lo + hi);
        if (th > 1.0) th = 1.0;
        if (th < 0.0) th = 0.0;
    }
    if (hi > 1.0) { /* never landed beyond the surface with exact steps: use the dense state */
        rk_dense(&c->rk, th, c->rk.y1);
        return th;
    }
    if (hi != th || e >= 0) rk_step(&c->rk, hi * h);
    return hi;
}
