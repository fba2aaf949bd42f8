/*
 * qpbench_tick_api.h: the public functions of qpbench_controller.h that both compiled ticks implement
 * alike.  Included once, at the end of a template, after it defines struct qpbench_controller (with
 * the fields model, a qpb_model, and x, the solution) and solve_loaded(c, certified, info), which
 * loads c->model.data into its solver, solves and classifies (qpbench_common.h has the rest).
 * Part of qpbench (BSD-3-Clause).
 */
#ifndef QPBENCH_TICK_API_H
#define QPBENCH_TICK_API_H

void qpbench_controller_set_params(qpbench_controller *c, const double *params) {
    memcpy(c->model.params, params, sizeof(c->model.params));
    c->model.params_set = 1;
    qpbench_controller_reset(c);
}

int qpbench_controller_tick(qpbench_controller *c, const double *q, const double *qdot_prev, double t,
                            double *qdot, qpbench_tick_info *info) {
    int certified;
    start(info);
    certified = evaluate(&c->model, q, qdot_prev == NULL ? c->model.qdot_prev : qdot_prev, t, info);
    if (certified >= 0) solve_loaded(c, certified, info);
    command(&c->model, c->x, info, qdot);
    return info->status;
}

int qpbench_controller_solve(qpbench_controller *c, const double *data, int certified,
                             qpbench_tick_info *info) {
    start(info);
    memcpy(c->model.data, data, sizeof(c->model.data));
    return solve_loaded(c, certified, info);
}

const double *qpbench_controller_solution(const qpbench_controller *c) { return c->x; }

const double *qpbench_controller_data(const qpbench_controller *c) { return c->model.data; }

#endif /* QPBENCH_TICK_API_H */
