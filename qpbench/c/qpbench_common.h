/*
 * qpbench_common.h: what both compiled ticks share (qpbench_controller.c, one QP by DAQP's LDP
 * interface; qpbench_hierarchy.c, the strict hierarchy by DAQP's hierarchical QP).
 *
 * The generated QP function of qpbench (qpbench_casadi.c, sizes and names in qpbench_model.h)
 * evaluated into one buffer data = [vec(P); q; vec(A); b; lb; ub], the checks of qpbench's
 * Problem.instance and check_instance on it, and the tick's bookkeeping.  Static functions only:
 * each template includes this header once, after its solver's headers and with _POSIX_C_SOURCE
 * defined first (clock_gettime).  Part of qpbench (BSD-3-Clause).
 */
#ifndef QPBENCH_COMMON_H
#define QPBENCH_COMMON_H

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "qpbench_controller.h"

#define N QPBENCH_NX  /* QP variables */
#define M QPBENCH_NEQ /* equality rows */
#define AT_LEAST_1(k) ((k) > 0 ? (k) : 1)

/* Offsets of the arrays in data = [vec(P); q; vec(A); b; lb; ub]. */
#define OFF_P 0
#define OFF_Q (OFF_P + N * N)
#define OFF_A (OFF_Q + N)
#define OFF_B (OFF_A + M * N)
#define OFF_LB (OFF_B + M)
#define OFF_UB (OFF_LB + N)

/* The generated QP function, its buffers and its outputs used by the ticks. */
typedef struct {
    double params[QPBENCH_NPARAMS];
    int params_set;
    double data[QPBENCH_NDATA];     /* [vec(P); q; vec(A); b; lb; ub] */
    double mu, checksum, convexity; /* its other outputs used here */
    double qdot_prev[QPBENCH_NQ];   /* the last command */
    double t;
    double cholesky[N * N];         /* the semidefiniteness check's factor */
    const double *qp_arg[AT_LEAST_1(QPB_QP_SZ_ARG)];
    double *qp_res[AT_LEAST_1(QPB_QP_SZ_RES)];
    casadi_int qp_iw[AT_LEAST_1(QPB_QP_SZ_IW)];
    double qp_w[AT_LEAST_1(QPB_QP_SZ_W)];
} qpb_model;

static double elapsed_us(const struct timespec *a, const struct timespec *b) {
    return 1e6 * (double)(b->tv_sec - a->tv_sec) + 1e-3 * (double)(b->tv_nsec - a->tv_nsec);
}

static int all_finite(const double *v, int k) {
    double sum = 0.0;
    int i;
    for (i = 0; i < k; i++) sum += v[i];
    return isfinite(sum) || k == 0; /* one NaN or inf makes the sum so */
}

/* The model's buffers wired to the generated function; the baked constants, if the export has them. */
static void qpb_model_init(qpb_model *m) {
    int i;
#ifdef QPB_PARAMS
    {
        static const double baked[QPBENCH_NPARAMS] = QPB_PARAMS;
        memcpy(m->params, baked, sizeof(baked));
        m->params_set = 1;
    }
#endif
    /* The generated QP function reads its inputs and writes the outputs used here; the others are skipped. */
    for (i = 0; i < AT_LEAST_1(QPB_QP_SZ_RES); i++) m->qp_res[i] = NULL;
    m->qp_arg[QPB_IN_Q_STATE] = NULL;
    m->qp_arg[QPB_IN_PARAMS] = m->params;
    m->qp_arg[QPB_IN_T] = &m->t;
    m->qp_res[QPB_OUT_P] = m->data + OFF_P;
    m->qp_res[QPB_OUT_Q] = m->data + OFF_Q;
    m->qp_res[QPB_OUT_A] = m->data + OFF_A;
    m->qp_res[QPB_OUT_B] = m->data + OFF_B;
    m->qp_res[QPB_OUT_LB] = m->data + OFF_LB;
    m->qp_res[QPB_OUT_UB] = m->data + OFF_UB;
    m->qp_res[QPB_OUT_MU] = &m->mu;
    m->qp_res[QPB_OUT_CHECKSUM] = &m->checksum;
    m->qp_res[QPB_OUT_CONVEXITY] = &m->convexity;
}

/* Whether P + 1e-9 (1 + max |P_ii|) I has a Cholesky factor: P positive semidefinite (check_instance). */
static int semidefinite(qpb_model *m) {
    const double *P = m->data + OFF_P;
    double *L = m->cholesky, big = 0.0, shift, s;
    int i, j, k;
    for (i = 0; i < N; i++) {
        if (P[i * (N + 1)] > big) big = P[i * (N + 1)];
        if (-P[i * (N + 1)] > big) big = -P[i * (N + 1)];
    }
    shift = 1e-9 * (1.0 + big);
    for (j = 0; j < N; j++) {
        for (i = j; i < N; i++) {
            s = P[i + j * N] + (i == j ? shift : 0.0);
            for (k = 0; k < j; k++) s -= L[i + k * N] * L[j + k * N];
            if (i == j) {
                if (!(s > 0.0)) return 0;
                L[j + j * N] = sqrt(s);
            } else {
                L[i + j * N] = s / L[j + j * N];
            }
        }
    }
    return 1;
}

/* check_instance of qpbench for data the generated function did not certify: the reason, or QPBENCH_OK. */
static int check_data(qpb_model *m, int *index) {
    static const int start[4] = {OFF_P, OFF_Q, OFF_A, OFF_B}, size[4] = {N * N, N, M * N, M};
    const double *lb = m->data + OFF_LB, *ub = m->data + OFF_UB;
    int i;
    for (i = 0; i < 4; i++) {
        if (!all_finite(m->data + start[i], size[i])) {
            *index = i;
            return QPBENCH_NONFINITE_DATA;
        }
    }
    for (i = 0; i < N; i++) {
        if (!(lb[i] <= ub[i])) {
            *index = i;
            return isnan(lb[i]) || isnan(ub[i]) ? QPBENCH_NAN_BOUND : QPBENCH_CROSSED_BOX;
        }
    }
    return semidefinite(m) ? QPBENCH_OK : QPBENCH_NOT_CONVEX;
}

static void start(qpbench_tick_info *info) {
    info->status = QPBENCH_FAILED;
    info->reason = QPBENCH_OK;
    info->index = -1;
    info->exitflag = 0;
    info->iterations = 0;
    info->setup = 0;
    info->retried = 0;
    info->primal_residual = info->dual_residual = info->duality_gap = NAN;
    info->tip_residual = info->rcm_residual = NAN;
    info->mu = NAN;
    info->model_us = info->solve_us = info->daqp_us = 0.0;
}

/* Problem.instance of qpbench: the state checked, then the generated QP function at (q, qdot_prev, t).
 * Returns -1 (info->reason says why) if there is no data to solve, else whether the function
 * certified its data (finite checksum and a convexity margin above QPBENCH_CONVEXITY_MARGIN). */
static int evaluate(qpb_model *m, const double *q, const double *qdot_prev, double t, qpbench_tick_info *info) {
    struct timespec t0, t1;
    int i;
    if (!isfinite(t)) info->reason = QPBENCH_BAD_INPUT;
    for (i = 0; i < QPBENCH_NQ && info->reason == QPBENCH_OK; i++) {
        if (!isfinite(q[i]) || (QPB_IN_QDOT_PREV >= 0 && !isfinite(qdot_prev[i]))) {
            info->reason = QPBENCH_BAD_INPUT;
            info->index = i;
        }
    }
    if (info->reason == QPBENCH_OK && !m->params_set) info->reason = QPBENCH_NO_PARAMS;
    if (info->reason != QPBENCH_OK) return -1;
    m->t = t;
    m->qp_arg[QPB_IN_Q_STATE] = q;
#if QPB_IN_QDOT_PREV >= 0
    m->qp_arg[QPB_IN_QDOT_PREV] = qdot_prev;
#endif
    clock_gettime(CLOCK_MONOTONIC, &t0);
    QPB_QP(m->qp_arg, m->qp_res, m->qp_iw, m->qp_w, 0);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    info->model_us = elapsed_us(&t0, &t1);
    info->mu = m->mu;
    if (m->mu < QPBENCH_MU_MIN) {
        info->reason = QPBENCH_SINGULAR;
        return -1;
    }
    return isfinite(m->checksum) && m->convexity > QPBENCH_CONVEXITY_MARGIN;
}

/* The command of a tick (zeros when it failed: the hold), kept as the next tick's qdot_prev. */
static void command(qpb_model *m, const double *x, const qpbench_tick_info *info, double *qdot) {
    if (info->status == QPBENCH_FAILED) memset(qdot, 0, QPBENCH_NQ * sizeof(double));
    else memcpy(qdot, x, QPBENCH_NQ * sizeof(double));
    memcpy(m->qdot_prev, qdot, QPBENCH_NQ * sizeof(double));
}

#endif /* QPBENCH_COMMON_H */
