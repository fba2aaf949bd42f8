/*
 * qpbench_controller.h: one control tick of problem (22) of Hu et al. in C.
 *
 * The tick evaluates the CasADi-generated QP of qpbench (kinematics, (20),
 * (21), (22), the joint box; qpbench_casadi.c), loads it into a DAQP
 * workspace kept between ticks (warm start: the working set of the last
 * tick), solves it, computes qpsolvers' residuals (also generated) and
 * classifies the answer with qpbench's status rule (docs/backends.md).
 *
 * Sizes and the problem's constants come from the generated qpbench_model.h.
 * qpbench_controller_new() allocates everything; qpbench_controller_tick()
 * allocates nothing (docs/deploy.md).  Part of qpbench (BSD-3-Clause).
 */
#ifndef QPBENCH_CONTROLLER_H
#define QPBENCH_CONTROLLER_H

#include "qpbench_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* info.status: what the tick's command is worth. */
enum {
    QPBENCH_SOLVED = 0,     /* solved to the accuracy: apply qdot */
    QPBENCH_INACCURATE = 1, /* an answer with residuals above the accuracy, or without DAQP's success */
    QPBENCH_FAILED = 2      /* no usable answer: qdot = 0 (hold) */
};

/* info.reason: why the tick is not solved (QPBENCH_OK when it is). */
enum {
    QPBENCH_OK = 0,
    QPBENCH_BAD_INPUT = 1,       /* a non-finite q, qdot_prev or t; info.index: the entry (-1: t) */
    QPBENCH_NO_PARAMS = 2,       /* the problem's constants were never set */
    QPBENCH_SINGULAR = 3,        /* J_T J_T^T singular (mu below QPBENCH_MU_MIN, condensed form) */
    QPBENCH_NONFINITE_DATA = 4,  /* P, q, A or b non-finite; info.index: 0 P, 1 q, 2 A, 3 b */
    QPBENCH_NAN_BOUND = 5,       /* lb or ub NaN at x[info.index] */
    QPBENCH_CROSSED_BOX = 6,     /* lb > ub at x[info.index] */
    QPBENCH_NOT_CONVEX = 7,      /* P not positive semidefinite */
    QPBENCH_SETUP_FAILED = 8,    /* DAQP could not be set up from scratch (info.exitflag) */
    QPBENCH_UPDATE_FAILED = 9,   /* DAQP could not load the new data (info.exitflag) */
    QPBENCH_NO_SOLUTION = 10,    /* DAQP returned a non-finite x */
    QPBENCH_SOLVER_FAILED = 11,  /* DAQP reported an infeasible or non-convex problem or an error */
    QPBENCH_NOT_CONVERGED = 12,  /* DAQP did not report success (cycling, iteration limit, ...) */
    QPBENCH_RESIDUALS = 13,      /* success reported, but a residual above the accuracy */
    QPBENCH_LEVEL_FAILED = 14    /* hierarchy: a level could not be solved; x meets the levels above it */
};

typedef struct {
    int status;            /* QPBENCH_SOLVED, QPBENCH_INACCURATE or QPBENCH_FAILED */
    int reason;            /* QPBENCH_OK or why not */
    int index;             /* the entry a reason refers to, else -1 */
    int exitflag;          /* DAQP's exit flag (0 if DAQP did not run) */
    int iterations;        /* DAQP's iterations */
    int setup;             /* 1 if this tick set DAQP up from scratch (first tick, after a failure or reset) */
    int retried;           /* 1 if its warm start failed and it was solved again from scratch (setup is then 1) */
    double primal_residual, dual_residual, duality_gap; /* qpsolvers' definitions; NaN if not computed */
    double tip_residual, rcm_residual; /* |J_T qdot - v_d|, |N^T (J_rcm qdot - v_rcm)| (hierarchy); else NaN */
    double mu;             /* manipulability (5) at q; NaN if not computed */
    double model_us;       /* time in the generated QP function */
    double solve_us;       /* time loading the QP into DAQP and solving it */
    double daqp_us;        /* DAQP's own part of it: its update (factorizations) and its solve */
} qpbench_tick_info;

typedef struct qpbench_controller qpbench_controller;

/* A controller with the default settings and, if the export baked them in, the problem's constants. NULL if out of memory. */
qpbench_controller *qpbench_controller_new(void);

/* Set a setting by name: "accuracy" (the status threshold on the residuals) or a DAQP setting
 * ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "cycle_tol", "iter_limit",
 * "fval_bound", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt").  0 on success, -1 for an unknown name. */
int qpbench_controller_set(qpbench_controller *c, const char *name, double value);

/* Replace the problem's constants (QPBENCH_NPARAMS values, qpbench's params layout) and drop the warm start. */
void qpbench_controller_set_params(qpbench_controller *c, const double *params);

/* Drop the warm start: the next tick sets DAQP up from scratch. */
void qpbench_controller_reset(qpbench_controller *c);

/* One control tick at joint angles q (QPBENCH_NQ, rad) and time t (s).  qdot_prev (QPBENCH_NQ) is the
 * previous command; NULL: the controller's own last output.  Writes the command into qdot (QPBENCH_NQ,
 * rad/s; zeros when info->status is QPBENCH_FAILED) and fills info.  Returns info->status. */
int qpbench_controller_tick(qpbench_controller *c, const double *q, const double *qdot_prev, double t,
                            double *qdot, qpbench_tick_info *info);

/* The same solve for QP data given by the caller instead of the generated function:
 * data = [vec(P); q; vec(A); b; lb; ub], column-major, QPBENCH_NDATA values.  certified != 0 skips
 * the checks of the data (as for an instance certified by the generated function). */
int qpbench_controller_solve(qpbench_controller *c, const double *data, int certified, qpbench_tick_info *info);

/* The full primal solution x of the last tick (QPBENCH_NX values) and the QP data it solved. */
const double *qpbench_controller_solution(const qpbench_controller *c);
const double *qpbench_controller_data(const qpbench_controller *c);

void qpbench_controller_free(qpbench_controller *c);

#ifdef __cplusplus
}
#endif
#endif /* QPBENCH_CONTROLLER_H */
