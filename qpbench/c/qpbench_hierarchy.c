/*
 * qpbench_hierarchy.c: the compiled tick of the strict hierarchy RCM > tip > manipulability
 * (qpbench.backends.hierarchy; the backend daqp-hqp-compiled), with the API of qpbench_controller.h.
 *
 * Hand-written template, compiled with the generated qpbench_casadi.c (the QP function of
 * formulation "hierarchy" of qpbench/model/qp.py: H, f, the tip and RCM rows with each level's rows of
 * equal norm, the joint box with the acceleration bounds) and qpbench_model.h.  One call of DAQP's
 * hierarchical QP a tick (daqp_quadprog with break_points: the box hard, then the RCM rows, then
 * the tip rows, then the objective), linked from the daqp package, whose API is declared in
 * daqp_hqp_api.h.  DAQP's hierarchical solver forms its working set level by level at every
 * solve, so the tick keeps no warm start (docs/backends.md: a warm-started DAQP workspace took the
 * same iterations); daqp_quadprog allocates its workspace in each call (docs/deploy.md).
 *
 * The checks and the status rule are those of qpbench's Python path (Problem.instance,
 * check_instance, qpbench.backends.hierarchy.step_result), so that both give the same command.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include "daqp_hqp_api.h"
#include "qpbench_common.h"

#define NC (QPBENCH_NX + QPBENCH_NEQ) /* DAQP's constraints: the n bounds, then the level rows */
#define N_TIP 3                       /* the instance's rows: [tip (3); RCM (2)] */
#define N_RCM (QPBENCH_NEQ - N_TIP)
#define DAQP_OPTIMAL 1
#define DAQP_SOFT_OPTIMAL 2
#define DAQP_CONSTRAINED_POINT 3

#if N_RCM != 2 || QPBENCH_NX != QPBENCH_NQ
#error "qpbench_hierarchy.c needs the QP function of formulation hierarchy (x = qdot, 3 + 2 rows)"
#endif

struct qpbench_controller {
    qpb_model model; /* the generated QP function and its data */
    double accuracy;
    /* DAQP: min 1/2 x'Hx + f'x  s.t.  blower <= [x; A x] <= bupper, levels at break_points */
    double A_rows[M * N]; /* the RCM rows, then the tip rows, row-major */
    double bupper[NC], blower[NC];
    int sense[NC];
    int break_points[3];
    double x[N], lam[NC];
    DAQPProblem qp;
    DAQPSettings settings;
};

qpbench_controller *qpbench_controller_new(void) {
    qpbench_controller *c = calloc(1, sizeof(qpbench_controller));
    if (c == NULL) return NULL;
    qpb_model_init(&c->model);
    c->accuracy = QPB_ACCURACY;
    c->break_points[0] = N;
    c->break_points[1] = N + N_RCM;
    c->break_points[2] = N + N_RCM + N_TIP;
    c->qp.n = N;
    c->qp.m = NC;
    c->qp.ms = N;
    c->qp.H = c->model.data + OFF_P; /* P is symmetric: column-major is row-major */
    c->qp.f = c->model.data + OFF_Q;
    c->qp.A = c->A_rows;
    c->qp.bupper = c->bupper;
    c->qp.blower = c->blower;
    c->qp.sense = c->sense;
    c->qp.break_points = c->break_points;
    c->qp.nh = 3;
    c->qp.problem_type = 0;
    daqp_default_settings(&c->settings);
    c->settings.rho_soft = QPB_DAQP_RHO_SOFT;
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
    else if (strcmp(name, "eps_prox") == 0) s->eps_prox = value;
    else if (strcmp(name, "eta_prox") == 0) s->eta_prox = value;
    else if (strcmp(name, "rho_soft") == 0) s->rho_soft = value;
    else if (strcmp(name, "w_soft") == 0) s->w_soft = value;
    else if (strcmp(name, "sing_tol") == 0) s->sing_tol = value;
    else if (strcmp(name, "refactor_tol") == 0) s->refactor_tol = value;
    else return -1;
    return 0;
}

void qpbench_controller_reset(qpbench_controller *c) {
    memset(c->model.qdot_prev, 0, sizeof(c->model.qdot_prev));
}

/* DAQP's form of the data: the RCM rows first (the first level after the box), A row-major,
 * bupper = [ub; b_rcm; b_tip], blower = [lb; b_rcm; b_tip]. */
static void load(qpbench_controller *c) {
    const double *A = c->model.data + OFF_A, *b = c->model.data + OFF_B;
    int i, j, row;
    for (i = 0; i < M; i++) {
        row = i < N_RCM ? N_TIP + i : i - N_RCM; /* the instance's row of DAQP's row i */
        for (j = 0; j < N; j++) c->A_rows[i * N + j] = A[row + j * M];
        c->bupper[N + i] = c->blower[N + i] = b[row];
    }
    memcpy(c->bupper, c->model.data + OFF_UB, N * sizeof(double));
    memcpy(c->blower, c->model.data + OFF_LB, N * sizeof(double));
    memset(c->sense, 0, sizeof(c->sense));
}

/* |A_rows x - b| over DAQP's rows [from, to) (qpbench.backends.hierarchy.task_residuals). */
static double level_residual(const qpbench_controller *c, int from, int to) {
    double sum = 0.0, r;
    int i, j;
    for (i = from; i < to; i++) {
        r = -c->bupper[N + i];
        for (j = 0; j < N; j++) r += c->A_rows[i * N + j] * c->x[j];
        sum += r * r;
    }
    return sqrt(sum);
}

/* The hard level's primal residual, max(0, max(lb - x), max(x - ub)) (qpbench.backends.hierarchy.box_residual). */
static double box_residual(const qpbench_controller *c) {
    double worst = 0.0;
    int i;
    for (i = 0; i < N; i++) {
        if (c->blower[i] - c->x[i] > worst) worst = c->blower[i] - c->x[i];
        if (c->x[i] - c->bupper[i] > worst) worst = c->x[i] - c->bupper[i];
    }
    return worst;
}

/* Load, solve, classify: daqp-hqp's solve and qpbench.backends.hierarchy.step_result. */
static int solve_loaded(qpbench_controller *c, int certified, qpbench_tick_info *info) {
    struct timespec t0, t1, t2;
    DAQPResult result;
    if (!certified) {
        info->reason = check_data(&c->model, &info->index);
        if (info->reason != QPBENCH_OK) return info->status;
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    load(c);
    info->setup = 1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    memset(&result, 0, sizeof(result));
    result.x = c->x;
    result.lam = c->lam;
    daqp_quadprog(&result, &c->qp, &c->settings);
    clock_gettime(CLOCK_MONOTONIC, &t2);
    info->solve_us = elapsed_us(&t0, &t2);
    info->daqp_us = elapsed_us(&t1, &t2);
    info->exitflag = result.exitflag;
    info->iterations = result.iter;
    if (result.exitflag != DAQP_OPTIMAL && result.exitflag != DAQP_SOFT_OPTIMAL &&
        result.exitflag != DAQP_CONSTRAINED_POINT) {
        info->reason = QPBENCH_SOLVER_FAILED;
        return info->status;
    }
    if (!all_finite(c->x, N)) {
        info->reason = QPBENCH_NO_SOLUTION;
        return info->status;
    }
    info->primal_residual = box_residual(c);
    info->rcm_residual = level_residual(c, 0, N_RCM);
    info->tip_residual = level_residual(c, N_RCM, M);
    if (result.exitflag == DAQP_CONSTRAINED_POINT) {
        info->status = QPBENCH_INACCURATE;
        info->reason = QPBENCH_LEVEL_FAILED;
    } else if (!(info->primal_residual <= c->accuracy)) {
        info->status = QPBENCH_INACCURATE;
        info->reason = QPBENCH_RESIDUALS;
    } else {
        info->status = QPBENCH_SOLVED;
    }
    return info->status;
}

void qpbench_controller_free(qpbench_controller *c) { free(c); }

/* 0 if DAQP's defaults read through daqp_hqp_api.h are those DAQP 0.11 documents and fill no more
 * than the declared fields (qpbench.backends.compiled_tick checks it before the first tick). */
int qpbench_daqp_abi(void) {
    DAQPSettings s;
    size_t i;
    memset(&s, 0xA5, sizeof(s));
    daqp_default_settings(&s);
    for (i = 0; i < sizeof(s.reserved); i++)
        if ((unsigned char)s.reserved[i] != 0xA5) return 1;
    return !(s.primal_tol == 1e-6 && s.dual_tol == 1e-12 && s.zero_tol == 1e-11 && s.pivot_tol == 1e-8 &&
             s.cycle_tol == 10 && s.iter_limit == 10000 && s.fval_bound == 1e30 && s.eps_prox == -1e-6 &&
             s.eta_prox == -1.0 && s.rho_soft == 1e-6 && s.sing_tol == 3.7e-11 && s.refactor_tol == 1e-9 &&
             s.time_limit == 0.0 && s.w_soft == 0.0 && s.presolve == 1);
}

#include "qpbench_tick_api.h"
