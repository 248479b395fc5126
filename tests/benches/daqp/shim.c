/* A small owner of one DAQP workspace for the mpc_qp bench (`tests/benches/common/daqp.rs`),
 * written against DAQP's public C API (api.h). It exists so the Rust side needs no copy of
 * DAQP's struct layouts: Rust sees an opaque pointer and five functions.
 *
 * The problem is `min 0.5 x'Hx + f'x  s.t.  bl <= A x <= bu` with H dense (n x n), A dense and
 * row-major (m x n), no simple bounds (ms = 0), every row an ordinary inequality. The caller owns
 * the data arrays and keeps them alive and in place between calls; DAQP reads them in
 * setup/update. A warm update keeps the working set of the previous solve: the new data are
 * formed into DAQP's LDP with the constraint states (sense) of that solve, so the next solve
 * starts from the previous active set (what DAQP's own interfaces call a warm-started model).
 * Timing: DAQP is built with PROFILING, so the solve reports its own solve-phase time (its
 * timer around the active-set iterations, not the update or the result copy). */
#include <stdlib.h>
#include "api.h"

typedef struct {
    DAQPWorkspace work;
    DAQPProblem qp;
    int *sense; /* initial constraint states (all zero: inactive inequalities) */
    int solved;
} BenchDaqp;

BenchDaqp *bench_daqp_setup(int n, int m, double *H, double *f, double *A, double *bu,
                            double *bl, double *setup_time, int *flag) {
    BenchDaqp *b = calloc(1, sizeof(BenchDaqp));
    if (b == NULL) {
        *flag = -100;
        return NULL;
    }
    b->sense = calloc(m > 0 ? m : 1, sizeof(int));
    b->qp.n = n;
    b->qp.m = m;
    b->qp.ms = 0;
    b->qp.H = H;
    b->qp.f = f;
    b->qp.A = A;
    b->qp.bupper = bu;
    b->qp.blower = bl;
    b->qp.sense = b->sense;
    b->qp.break_points = NULL;
    b->qp.nh = 0;
    b->qp.problem_type = 0;
    b->work.settings = NULL; /* setup allocates the default settings */
    *flag = setup_daqp(&b->qp, &b->work, setup_time);
    if (*flag < 0) {
        free(b->sense);
        free(b);
        return NULL;
    }
    return b;
}

/* New values in the arrays given to setup (same pointers, same sizes): re-forms the LDP
 * (factorisation of H, M = A R^-1, bounds), keeping the previous solve's working set. */
int bench_daqp_update(BenchDaqp *b) {
    int mask = DAQP_UPDATE_Rinv | DAQP_UPDATE_M | DAQP_UPDATE_v | DAQP_UPDATE_d;
    if (b->solved) {
        b->qp.sense = b->work.sense;
        mask |= DAQP_UPDATE_sense;
    }
    return daqp_update_ldp(mask, &b->work, &b->qp);
}

/* Solves; writes x (n values), DAQP's solve-phase time in seconds and its iterations. Returns
 * DAQP's exit flag (>= 1: solved). */
int bench_daqp_solve(BenchDaqp *b, double *x, double *lam, double *solve_time, int *iterations) {
    DAQPResult res;
    res.x = x;
    res.lam = lam;
    res.fval = 0;
    res.soft_slack = 0;
    res.exitflag = 0;
    res.iter = 0;
    res.nodes = 0;
    res.solve_time = 0;
    res.setup_time = 0;
    daqp_solve(&res, &b->work);
    b->solved = 1;
    *solve_time = res.solve_time;
    *iterations = b->work.iterations;
    return res.exitflag;
}

void bench_daqp_free(BenchDaqp *b) {
    if (b == NULL) return;
    free_daqp_workspace(&b->work);
    free_daqp_ldp(&b->work);
    free(b->sense);
    free(b);
}
