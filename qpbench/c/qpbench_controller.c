/*
 * qpbench_controller.c: the compiled control tick of qpbench (see qpbench_controller.h).
 *
 * Hand-written template, compiled with two generated files: qpbench_casadi.c
 * (CasADi's C code of the QP function of qpbench/model/qp.py and of qpsolvers'
 * residuals) and qpbench_model.h (sizes, names, the status table).  DAQP is
 * linked, not copied: casadi's wheel ships libdaqp.so and its headers, and a
 * DAQP built from github.com/darnstrom/daqp with the same API links as well.
 *
 * The order of the checks and the status rule are those of qpbench's Python
 * path (Problem.instance, check_instance, PersistentBackend.solve,
 * step_result), so that both give the same command at every tick.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include "api.h"
#include "utils.h"
#include "qpbench_common.h"

#define NC (QPBENCH_NX + QPBENCH_NEQ) /* DAQP's constraints: the n bounds, then the equality rows */

/* DAQP's constraint type of an equality row: active and immutable. */
#define DAQP_EQUALITY (ACTIVE + IMMUTABLE)
#define UPDATE_DATA (UPDATE_Rinv + UPDATE_M + UPDATE_v + UPDATE_d)

struct qpbench_controller {
    qpb_model model;                /* the generated QP function and its data */
    double accuracy;
    int cold;                       /* the next DAQP stage starts from scratch */
    /* DAQP: min 1/2 x'Hx + f'x  s.t.  blower <= [x; A x] <= bupper */
    double A_rows[M * N];           /* A, row-major */
    double bupper[NC], blower[NC];
    int sense[NC];
    double x[N], lam[NC];
    DAQPProblem qp;
    DAQPSettings settings;
    DAQPWorkspace work;
    /* CasADi's buffers of the residual function */
    const double *res_arg[AT_LEAST_1(QPB_RES_SZ_ARG)];
    double *res_res[AT_LEAST_1(QPB_RES_SZ_RES)];
    casadi_int res_iw[AT_LEAST_1(QPB_RES_SZ_IW)];
    double res_w[AT_LEAST_1(QPB_RES_SZ_W)];
    double residuals[3];
};

/* DAQP's settings as qpbench's daqp-native has them (DAQP's defaults of the daqp Python package). */
static void default_settings(DAQPSettings *s) {
    daqp_default_settings(s);
    s->pivot_tol = QPB_DAQP_PIVOT_TOL;
    s->iter_limit = QPB_DAQP_ITER_LIMIT;
}

qpbench_controller *qpbench_controller_new(void) {
    qpbench_controller *c = calloc(1, sizeof(qpbench_controller));
    int i, flag;
    if (c == NULL) return NULL;
    qpb_model_init(&c->model);
    c->accuracy = QPB_ACCURACY;
    c->cold = 1;
    c->res_arg[0] = c->model.data;
    c->res_arg[1] = c->x;
    c->res_arg[2] = c->lam + N; /* y: the equality rows' multipliers */
    c->res_arg[3] = c->lam;     /* z_box: the bounds' */
    for (i = 0; i < 3; i++) c->res_res[i] = c->residuals + i;
    /* DAQP's problem points at the buffers above; set up once here on placeholder data (H = I), so that
     * every allocation happens now.  The first tick sets it up from scratch on its own data. */
    for (i = 0; i < N; i++) c->model.data[OFF_P + i * (N + 1)] = 1.0;
    for (i = 0; i < NC; i++) c->sense[i] = i < N ? 0 : DAQP_EQUALITY;
    c->qp.n = N;
    c->qp.m = NC;
    c->qp.ms = N;
    c->qp.H = c->model.data + OFF_P; /* P is symmetric: column-major is row-major */
    c->qp.f = c->model.data + OFF_Q;
    c->qp.A = c->A_rows;
    c->qp.bupper = c->bupper;
    c->qp.blower = c->blower;
    c->qp.sense = c->sense;
    default_settings(&c->settings);
    c->work.settings = &c->settings;
    allocate_daqp_workspace(&c->work, N, 0);
    flag = setup_daqp_ldp(&c->work, &c->qp);
    if (flag < 0) {
        qpbench_controller_free(c);
        return NULL;
    }
    return c;
}

int qpbench_controller_set(qpbench_controller *c, const char *name, double value) {
    DAQPSettings *s = &c->settings;
    if (strcmp(name, "accuracy") == 0) c->accuracy = value;
    else if (strcmp(name, "primal_tol") == 0) s->primal_tol = value;
    else if (strcmp(name, "dual_tol") == 0) s->dual_tol = value;
    else if (strcmp(name, "zero_tol") == 0) s->zero_tol = value;
    else if (strcmp(name, "pivot_tol") == 0) s->pivot_tol = value;
    else if (strcmp(name, "progress_tol") == 0) s->progress_tol = value;
    else if (strcmp(name, "cycle_tol") == 0) s->cycle_tol = (int)value;
    else if (strcmp(name, "iter_limit") == 0) s->iter_limit = (int)value;
    else if (strcmp(name, "fval_bound") == 0) s->fval_bound = value;
    else if (strcmp(name, "eta_prox") == 0) s->eta_prox = value;
    else if (strcmp(name, "rho_soft") == 0) s->rho_soft = value;
    else if (strcmp(name, "rel_subopt") == 0) s->rel_subopt = value;
    else if (strcmp(name, "abs_subopt") == 0) s->abs_subopt = value;
    else return -1;
    c->cold = 1;
    return 0;
}

void qpbench_controller_reset(qpbench_controller *c) {
    c->cold = 1;
    memset(c->model.qdot_prev, 0, sizeof(c->model.qdot_prev));
}

/* DAQP's form of the data: A row-major, bupper = [ub; b], blower = [lb; b]. */
static void load(qpbench_controller *c) {
    const double *A = c->model.data + OFF_A, *b = c->model.data + OFF_B;
    int i, j;
    for (i = 0; i < M; i++)
        for (j = 0; j < N; j++) c->A_rows[i * N + j] = A[i + j * M];
    memcpy(c->bupper, c->model.data + OFF_UB, N * sizeof(double));
    memcpy(c->blower, c->model.data + OFF_LB, N * sizeof(double));
    memcpy(c->bupper + N, b, M * sizeof(double));
    memcpy(c->blower + N, b, M * sizeof(double));
}

/* Whether a failed attempt may be a stale warm start's: DAQP refused the last tick's working set
 * (overdetermined, dependent rows), reported the QP infeasible from it, or returned no finite x. */
static int warm_failure(int reason) {
    return reason == QPBENCH_UPDATE_FAILED || reason == QPBENCH_SOLVER_FAILED || reason == QPBENCH_NO_SOLUTION;
}

/* One DAQP attempt on the loaded data (warm unless c->cold), classified as step_result does.  The
 * times run from t0 (before the load) and t1 (after it), so that a retry's cover both attempts. */
static int attempt(qpbench_controller *c, const struct timespec *t0, const struct timespec *t1,
                   qpbench_tick_info *info) {
    struct timespec t2;
    DAQPResult result;
    double worst;
    int flag, i;
    info->setup = c->cold;
    c->cold = 1; /* until this tick succeeds */
    /* casadi's DAQP (0.5) keeps a diagonal H's factor in RinvD and sets Rinv to NULL, then takes
     * RinvD = Rinv (NULL) at the next update with a diagonal H and crashes: give the buffer back. */
    if (c->work.Rinv == NULL && c->work.RinvD != NULL) {
        c->work.Rinv = c->work.RinvD;
        c->work.RinvD = NULL;
    }
    if (info->setup) { /* from scratch: the equalities alone in the working set */
        for (i = 0; i < NC; i++) c->sense[i] = i < N ? 0 : DAQP_EQUALITY;
        flag = update_ldp(UPDATE_DATA + UPDATE_sense, &c->work);
    } else { /* warm: the data change, the working set of the last tick stays */
        flag = update_ldp(UPDATE_DATA, &c->work);
    }
    if (flag >= 0) {
        reset_daqp_workspace(&c->work);
        flag = activate_constraints(&c->work); /* factorizes the working set (marked active in sense) */
    }
    if (flag < 0) {
        clock_gettime(CLOCK_MONOTONIC, &t2);
        info->exitflag = flag;
        info->reason = info->setup ? QPBENCH_SETUP_FAILED : QPBENCH_UPDATE_FAILED;
        info->solve_us = elapsed_us(t0, &t2);
        info->daqp_us = elapsed_us(t1, &t2);
        return info->status;
    }
    result.x = c->x;
    result.lam = c->lam;
    /* DAQP's iterate u (x aliases it) is recomputed by every iteration; zero, a solve stopped before its
     * first iteration gives x = -P^-1 q, the unconstrained minimizer, instead of a stale iterate. */
    memset(c->work.u, 0, N * sizeof(double));
    daqp_solve(&result, &c->work);
    clock_gettime(CLOCK_MONOTONIC, &t2);
    info->solve_us = elapsed_us(t0, &t2);
    info->daqp_us = elapsed_us(t1, &t2);
    info->exitflag = result.exitflag;
    info->iterations += result.iter;
    /* step_result: no finite x, or no success with a status naming a failure: failed */
    if (!all_finite(c->x, N)) {
        info->reason = QPBENCH_NO_SOLUTION;
        return info->status;
    }
    if (result.exitflag <= 0 && QPB_FLAG_IS_FAILURE(result.exitflag)) {
        info->reason = QPBENCH_SOLVER_FAILED;
        return info->status;
    }
    if (result.exitflag <= 0) { /* no success (cycling, iteration limit): DAQP's last iterate, as a primal x */
        ldp2qp_solution(&c->work);
        daqp_extract_result(&result, &c->work);
        if (!all_finite(c->x, N)) {
            info->reason = QPBENCH_NO_SOLUTION;
            return info->status;
        }
    }
    QPB_RES(c->res_arg, c->res_res, c->res_iw, c->res_w, 0);
    info->primal_residual = c->residuals[0];
    info->dual_residual = c->residuals[1];
    info->duality_gap = c->residuals[2];
    worst = c->residuals[0]; /* Python's max(r_p, r_d, gap), NaN included */
    if (c->residuals[1] > worst) worst = c->residuals[1];
    if (c->residuals[2] > worst) worst = c->residuals[2];
    if (result.exitflag <= 0) {
        info->status = QPBENCH_INACCURATE;
        info->reason = QPBENCH_NOT_CONVERGED;
    } else if (worst > c->accuracy) {
        info->status = QPBENCH_INACCURATE;
        info->reason = QPBENCH_RESIDUALS;
    } else {
        info->status = QPBENCH_SOLVED;
    }
    c->cold = 0;
    return info->status;
}

/* Load, solve, classify: PersistentBackend.solve and step_result of qpbench.  A warm attempt that
 * fails (warm_failure) is retried from scratch within the tick, as daqp-native does (info->retried):
 * the last tick's working set may not suit this tick's QP (on vfi: overdetermined, or infeasible). */
static int solve_loaded(qpbench_controller *c, int certified, qpbench_tick_info *info) {
    struct timespec t0, t1;
    if (!certified) {
        info->reason = check_data(&c->model, &info->index);
        if (info->reason != QPBENCH_OK) return info->status; /* the warm start is kept, as in qpbench */
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    load(c);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    attempt(c, &t0, &t1, info);
    if (info->status == QPBENCH_FAILED && !info->setup && warm_failure(info->reason)) {
        info->retried = 1;
        info->reason = QPBENCH_OK;
        attempt(c, &t0, &t1, info); /* c->cold is set: from scratch */
    }
    return info->status;
}

void qpbench_controller_free(qpbench_controller *c) {
    if (c == NULL) return;
    c->work.settings = NULL; /* ours, not DAQP's to free */
    free_daqp_ldp(&c->work);
    free_daqp_workspace(&c->work);
    free(c);
}

#include "qpbench_tick_api.h"
