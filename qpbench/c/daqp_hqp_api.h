/*
 * daqp_hqp_api.h: the part of DAQP's public C API that qpbench_hierarchy.c calls, as DAQP 0.11
 * documents it (https://darnstrom.github.io/daqp: "C/C++", "Hierarchical QP", "Parameters").
 *
 * The daqp wheel on PyPI ships DAQP compiled into its Python extension module, which exports
 * daqp_quadprog and daqp_default_settings, but no headers; this file declares the three types of
 * that call.  qpbench builds the hierarchy tick only against the DAQP release these declarations
 * are written for (qpbench.backends.compiled_tick.DAQP_HQP_VERSION), reads the documented defaults back
 * through them before use (qpbench.backends.compiled_tick.check_daqp_abi), and tests the tick against
 * daqp.solve.  The padding leaves room for fields a later release might append.
 * Part of qpbench (BSD-3-Clause).
 */
#ifndef QPBENCH_DAQP_HQP_API_H
#define QPBENCH_DAQP_HQP_API_H

typedef struct {
    int n;             /* variables */
    int m;             /* constraints: the ms simple bounds, then the rows of A */
    int ms;            /* simple bounds */
    double *H, *f;     /* min 1/2 x'Hx + f'x */
    double *A;         /* the m - ms rows, row-major */
    double *bupper, *blower;
    int *sense;        /* constraint types (0: inequality) */
    int *break_points; /* the end of each priority level; the first level is hard */
    int nh;            /* levels */
    int problem_type;  /* 0: QP */
} DAQPProblem;

typedef struct {
    double primal_tol, dual_tol, zero_tol, pivot_tol, progress_tol;
    int cycle_tol, iter_limit;
    double fval_bound, eps_prox, eta_prox, rho_soft, rel_subopt, abs_subopt, sing_tol, refactor_tol;
    double time_limit, w_soft;
    int eq_reduction, presolve;
    char reserved[256];
} DAQPSettings;

typedef struct {
    double *x, *lam;
    double fval, soft_slack;
    int exitflag, iter, nodes;
    double solve_time, setup_time;
    char reserved[256];
} DAQPResult;

void daqp_quadprog(DAQPResult *res, DAQPProblem *qp, DAQPSettings *settings);
void daqp_default_settings(DAQPSettings *settings);

#endif /* QPBENCH_DAQP_HQP_API_H */
