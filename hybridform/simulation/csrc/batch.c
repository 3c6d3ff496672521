/* Many runs of one structure in one call (hf_batch): for each of nruns parameter sets k
 * (same length nk: the same team sizes) and initial states z0, the run hf.simulate makes —
 * its initial mode and held block, then hf_run to the end — with its rows discarded and a
 * summary kept: one row of HF_N_BCOL values (HF_BCOL_*) and its first ns switches (time,
 * source, target; NaN beyond the last). Nothing is called back; a run that cannot start
 * (no memory, k that does not fit) has its own status row (HF_STATUS_FAIL). */

/* rows of scratch output per pass (the loop needs HF_ROWS_RESERVE plus a switch instant's) */
#define HF_BATCH_ROWS 64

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

/* the switch event rows of one hf_run call into sw (3 per switch, up to ns switches) */
static void batch_switches(const double *ev, int evn, double *sw, int ns, long *nsw) {
    int j;
    for (j = 0; j < evn; j++) {
        const double *row = ev + (size_t)j * HF_N_EVCOL;
        if (row[HF_EVCOL_KIND] != HF_EVENT_SWITCH || row[HF_EVCOL_SOURCE] < 0) continue;
        if (*nsw < ns) {
            sw[3 * *nsw] = row[HF_EVCOL_T]; sw[3 * *nsw + 1] = row[HF_EVCOL_SOURCE];
            sw[3 * *nsw + 2] = row[HF_EVCOL_TARGET];
        }
        (*nsw)++;
    }
}

/* the summary row of a finished run */
static void batch_row(hf_ctx *c, int status, long nsw, double *row) {
    row[HF_BCOL_STATUS] = status;
    row[HF_BCOL_T_END] = c->t;
    row[HF_BCOL_SWITCHES] = (double)nsw;
    row[HF_BCOL_STEPS] = (double)c->st.nsteps;
    row[HF_BCOL_REJECTED_STEPS] = (double)c->st.nrej;
    row[HF_BCOL_RHS_EVALUATIONS] = (double)c->st.nfev;
    row[HF_BCOL_FAIL_KIND] = c->st.fail_kind;
}

/* one run of the batch on context c from z0; 0, or -1 out of memory */
static int batch_one(hf_ctx *c, const double *z0, double *row, double *sw, int ns) {
    int cap = HF_BATCH_ROWS + 2 * c->extra_rows, evcap = 16 + 4 * (c->extra_events + 2), on, evn, status;
    long nsw = 0;
    double *held = (double *)calloc((size_t)(c->np - c->pm) + 1, sizeof(double));
    double *ot = (double *)calloc((size_t)cap, sizeof(double)), *oz = (double *)calloc((size_t)cap * c->nz + 1, sizeof(double));
    double *ev = (double *)calloc((size_t)evcap * HF_N_EVCOL, sizeof(double));
    int *om = (int *)calloc((size_t)cap, sizeof(int));
    if (!held || !ot || !oz || !ev || !om) { free(held); free(ot); free(oz); free(ev); free(om); return -1; }
    m_sample(c, z0, held); /* the held sensor block at z0; held inputs 0 (hf_init takes them) */
    hf_init(c, 0.0, z0, c->blocks ? 0 : team_initial_mode(c, z0), held);
    do {
        status = hf_run(c, c->opt.tfinal, ot, oz, om, cap, &on, ev, evcap, &evn);
        batch_switches(ev, evn, sw, ns, &nsw);
    } while (status == HF_STATUS_BUFFER);
    batch_row(c, status, nsw, row);
    free(held); free(ot); free(oz); free(ev); free(om);
    return 0;
}

/* nruns runs: options o (as hf_new), parameter sets K (nruns x nk, row-major), initial
 * states Z0 (nruns x nz); out: nruns x HF_N_BCOL summary rows; sw: nruns x ns x 3 switches
 * (t, source, target), NaN where a run switched fewer times. Returns the number of runs
 * that could not start (their rows say HF_STATUS_FAIL). */
int hf_batch(const double *o, const double *K, int nk, int nruns, const double *Z0, int nz, double *out, int ns,
             double *sw) {
    int r, i, failed = 0;
    for (r = 0; r < nruns; r++) {
        double *row = out + (size_t)r * HF_N_BCOL, *s = sw + (size_t)r * ns * 3;
        hf_ctx *c = hf_new(o, K + (size_t)r * nk, nk);
        for (i = 0; i < 3 * ns; i++) s[i] = NAN;
        for (i = 0; i < HF_N_BCOL; i++) row[i] = NAN;
        if (!c || c->nz != nz || batch_one(c, Z0 + (size_t)r * nz, row, s, ns) != 0) {
            row[HF_BCOL_STATUS] = HF_STATUS_FAIL;
            row[HF_BCOL_FAIL_KIND] = c ? HF_FAIL_OUT_OF_MEMORY : HF_FAIL_NONE;
            failed++;
        }
        hf_free(c);
    }
    return failed;
}
