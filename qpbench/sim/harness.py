"""Closed-loop runs: one scenario, one backend, one plant, and the paper's metrics.

At every control tick ``k`` (``t = k dt``) the harness

1. reads q and qdot from the plant (MuJoCo's state) into the record,
2. asks the backend for the tick's command, ``backend.tick(problem, q, t,
   dt)``: ``inst = problem.instance(q, t)`` and ``s = backend.step(inst, dt)``
   (a compiled tick does both in one C call; ``tick_us`` times it),
3. applies ``s.qdot`` to the plant for one period, and checks it: the primal residual of the
   step against the instance's own constraints (:mod:`qpbench.sim.checks`, in ``plant_us``).

The tool-tip and wrist positions of each tick are computed after the loop
from the recorded q by MuJoCo's forward kinematics (the values the plant
held at that tick, bit for bit), and X_d from the scenario's trajectory, so
that a tick records only what it must (``plant_us`` times the rest of it).

A failed step, an exception from ``problem.instance`` (e.g.
:class:`~qpbench.model.instance.SingularConfiguration`), or a command that is not
finite or exceeds :data:`COMMAND_LIMIT` times the velocity limit holds the
robot (qdot = 0) and is counted; the run goes on, and NaN never reaches the
plant.  Metrics are computed once, after the run, from the
recorded series (``docs/harness.md`` defines every key).
"""

from __future__ import annotations

import operator
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.backends.base import Backend, StepResult, failed
from qpbench.backends.registry import backend as make_backend
from qpbench.model.loading import load_problem
from qpbench.model.problem import Problem
from qpbench.sim.checks import StepChecker
from qpbench.sim.metrics import STATUS_CODE, finite_mean, metrics
from qpbench.sim.plant import Plant
from qpbench.sim.plants import make_plant
from qpbench.sim.series import Series, fill_positions, run_ticks, series_dict

#: A command beyond this multiple of a joint's velocity limit is refused (a failed step).
COMMAND_LIMIT = 10.0
#: Progress callbacks are called this many times per simulated run.
_PROGRESS_CALLS = 100


@dataclass
class RunResult:
    """Outcome of :func:`run`.

    Attributes
    ----------
    summary : dict
        The metrics of ``docs/harness.md`` and the run's identification,
        plain JSON values (float, int, str or None).
    series : dict of ndarray
        One row per control tick (see :class:`Series`).
    failures : list of (float, str)
        Time (s) and reason of every failed tick.
    """

    summary: dict[str, Any]
    series: dict[str, np.ndarray]
    failures: list[tuple[float, str]] = field(default_factory=list)


def run(
    problem: str | Path | Problem,
    backend: str | Backend,
    plant: str | Plant = "dynamic",
    duration: float | None = None,
    seed: int = 0,
    formulation: str | None = None,
    progress: Callable[[float], None] | None = None,
    mu_baseline: bool = False,
    tip_threshold_mm: float = 1.0,
    rcm_threshold_mm: float = 1.0,
    budget_us: float | None = None,
    verify: bool = True,
) -> RunResult:
    """Run ``backend`` in closed loop on ``problem`` and measure it.

    Parameters
    ----------
    problem
        A scenario name or path (loaded with ``formulation`` and ``seed``) or a
        :class:`Problem` (``seed`` is then only recorded: its q0 is already drawn).
    backend
        A backend name (``qpbench.backend(name)``) or a :class:`Backend`; it is
        ``reset`` at the start of the run.
    plant
        ``"dynamic"`` (MuJoCo, default), ``"kinematic"`` or ``"stiff"``
        (:data:`qpbench.sim.plants.PLANTS`), or a :class:`Plant` built for the problem.
    duration
        Seconds to simulate; the scenario's duration by default.
    formulation
        Overrides the problem's formulation.
    progress
        Called with the fraction done (0 to 1) about a hundred times.
    mu_baseline
        Also run the same backend with h0 = 0 (:func:`baseline_mu_mean`) to
        fill ``mu_gain_pct``.
    tip_threshold_mm, rcm_threshold_mm
        Error thresholds of ``convergence_time_s`` (the RCM's beyond the formulation's
        tolerance, ``[trocar] radius`` for ``vfi``: :func:`qpbench.sim.safety.rcm_threshold`).
    budget_us
        The deadline of a tick (µs) for ``deadline_misses``; the control period by default.
    verify
        Check every applied step against its instance (:mod:`qpbench.sim.checks`) and count
        the ``unverified_steps``; off, those keys are null (for timing the check itself).
    """
    problem = _resolve_problem(problem, formulation, seed)
    backend = make_backend(backend) if isinstance(backend, str) else backend
    n = run_ticks(problem, duration)
    split = 0.5 if mu_baseline else 1.0
    plant = _plant(plant, problem)
    series, failures = simulate(problem, backend, plant, n, _scaled(progress, 0.0, split), verify)
    baseline = None
    if mu_baseline:
        baseline = baseline_mu_mean(
            problem, backend, plant, n * problem.dt, progress=_scaled(progress, 0.5, 0.5)
        )
    summary = {
        "problem": problem.name,
        "backend": getattr(backend, "name", "") or type(backend).__name__,
        "formulation": problem.formulation,
        "plant": plant.name,
        "duration_s": n * problem.dt,
        "seed": int(seed),
        "ticks": n,
        **metrics(
            series,
            problem,
            failures,
            tip_threshold_mm,
            rcm_threshold_mm,
            baseline,
            deadline_us=problem.dt * 1e6 if budget_us is None else float(budget_us),
            tolerance=getattr(backend, "accuracy", None) if verify else None,
        ),
    }
    return RunResult(summary=summary, series=series_dict(series, problem), failures=failures)


def baseline_mu_mean(
    problem: Problem,
    backend: str | Backend,
    plant: str | Plant = "dynamic",
    duration: float | None = None,
    progress: Callable[[float], None] | None = None,
) -> float | None:
    """Mean manipulability of ``backend`` on ``problem`` with h0 = 0.

    The reference of ``mu_gain_pct``.

    The closed loop of :func:`run` on :func:`without_manipulability` of the
    problem.  Combine it with the summary of the h0 > 0 run with
    :func:`with_mu_gain` (what ``run(..., mu_baseline=True)`` does in one go).

    Parameters
    ----------
    problem
        A loaded :class:`Problem` (the h0 > 0 one).
    backend, plant, duration, progress
        As for :func:`run`.

    Returns
    -------
    float or None
        The mean of the run's finite ``mu``; None if no tick built an instance.
    """
    backend = make_backend(backend) if isinstance(backend, str) else backend
    base, _ = simulate(without_manipulability(problem), backend, _plant(plant, problem),
                       run_ticks(problem, duration), progress)  # fmt: skip
    return finite_mean(base.mu)


def simulate(
    problem: Problem,
    backend: Backend,
    plant: Plant,
    n: int,
    progress: Callable[[float], None] | None = None,
    verify: bool = True,
) -> tuple[Series, list[tuple[float, str]]]:
    """The closed loop itself: ``n`` ticks from rest at ``problem.q0``.

    A tick records q, qdot (one plant call: the true state), the command,
    mu, the times, whether the torques saturated and (``verify``) the applied
    step's primal residual against its instance (:class:`~qpbench.sim.checks.StepChecker`,
    against ``backend.last_instance``); the backend is given
    ``plant.measure(q)`` (q itself unless the scenario has a ``[sensor]``);
    ``tip``, ``wrist`` (:meth:`Plant.body_positions` of the recorded q) and
    ``X_d`` (``problem.target``) are filled after the loop.
    """
    rec = Series(n, problem.q0.size, problem.dt)
    failures: list[tuple[float, str]] = []
    plant.reset(problem.q0)
    backend.reset(problem, problem.q0.copy())
    dt, bound = problem.dt, COMMAND_LIMIT * problem.qd_max
    limits = bound.tolist()
    every = max(1, n // _PROGRESS_CALLS)
    clock, read_state, apply, measure = (
        time.perf_counter_ns,
        plant.read_state,
        plant.apply,
        plant.measure,
    )
    saturated = rec.torque_saturated
    checker = StepChecker(rec.primal_residual, getattr(backend, "claims_equalities", True))
    previous = np.zeros(
        problem.q0.size
    )  # then the previous tick's row of qdot_cmd: the command applied last
    t0 = clock()  # then the end of the previous tick: plant_us covers the loop's own work too
    for k, (state, q, command) in enumerate(zip(rec.state, rec.q, rec.qdot_cmd)):
        t = k * dt
        read_state(state)  # q is a view of it: the instance may keep it, it never changes again
        t1 = clock()
        step, mu = _solve(
            problem, backend, measure(q), t, dt, previous
        )  # the controller reads the sensor's q
        t2 = clock()
        step = _checked(step, bound, limits)
        if step.ok:
            command[:] = step.qdot
            if verify:
                checker.add(k, getattr(backend, "last_instance", None), step)
        else:
            failures.append((t, step.reason))
        apply(command)  # zeros (hold) unless the step succeeded
        previous = command
        saturated[k] = plant.saturated
        rec.status[k] = STATUS_CODE[step.status]
        rec.tick_us[k] = (t2 - t1) * 1e-3
        if mu is not None:
            rec.mu[k] = mu
            if step.ok:  # a held tick's time is no solve time (docs/harness.md)
                rec.solve_us[k] = step.solve_time_us
        if progress is not None and k % every == 0:
            progress(k / n)
        t3 = clock()
        rec.plant_us[k] = (t3 - t2 + t1 - t0) * 1e-3
        t0 = t3
    checker.flush()
    fill_positions(rec, problem, plant)
    if progress is not None:
        progress(1.0)
    return rec, failures


def replay(problem: Problem, plant: Plant, commands: np.ndarray) -> RunResult:
    """The recorded ``commands`` (ticks x nq, rad/s) applied open loop to ``plant``, from q0.

    The closed loop of :func:`simulate` with the controller taken out: tick
    k reads the state into the record, then holds ``commands[k]`` for one
    period, whatever the state.  On the plant a run was made on, the
    recorded commands of that run give back its q bit for bit (the plants
    are deterministic in their commands, the sensor only feeds the
    controller).  The summary has :func:`metrics` of the replay (``mu``
    and the times are NaN: no instance is built, nothing is solved) and
    the identification keys, ``backend`` ``"replay"``.
    """
    commands = np.asarray(commands, dtype=float)
    n = commands.shape[0]
    rec = Series(n, problem.q0.size, problem.dt)
    rec.qdot_cmd[:] = commands
    rec.tick_us[:] = np.nan  # no controller ran
    plant.reset(problem.q0)
    for k, (state, command) in enumerate(zip(rec.state, rec.qdot_cmd)):
        plant.read_state(state)
        plant.apply(command)
        rec.torque_saturated[k] = plant.saturated
    fill_positions(rec, problem, plant)
    summary = {
        "problem": problem.name,
        "backend": "replay",
        "formulation": problem.formulation,
        "plant": plant.name,
        "duration_s": n * problem.dt,
        "seed": None,
        "ticks": n,
        **metrics(rec, problem, []),
    }
    return RunResult(summary=summary, series=series_dict(rec, problem))


def _solve(
    problem: Problem, backend: Backend, q: np.ndarray, t: float, dt: float, qdot_prev: np.ndarray
) -> tuple[StepResult, float | None]:
    """The backend's tick at the state: the step and mu.

    See :meth:`~qpbench.backends.base.Backend.tick`.

    ``qdot_prev`` is the command applied last period (the acceleration bounds
    start from it).  A tick returns its failures; an exception from one is a
    bug of its backend, recorded as a failed step all the same.
    """
    try:
        return backend.tick(problem, q, t, dt, qdot_prev)
    except Exception as exc:  # noqa: BLE001 - recorded as data, the run goes on
        return failed(f"tick raised {type(exc).__name__}: {exc}", nq=q.size), None


def _checked(step: StepResult, bound: np.ndarray, limits: list[float]) -> StepResult:
    """The step, or a failed one if its qdot must not reach the plant.

    Refused: a wrong shape, a non-finite entry, or an entry beyond ``bound``
    (:data:`COMMAND_LIMIT` times the velocity limit; ``limits`` is
    ``bound.tolist()``), which no robot would execute and which would wreck
    the simulation.  A good command is passed in Python floats (a third of
    the numpy calls' cost on 7 entries); anything else gets :func:`_refusal`.
    """
    qdot = step.qdot
    if not step.ok or (
        type(qdot) is np.ndarray and qdot.shape == bound.shape
        and all(map(operator.le, map(abs, qdot.tolist()), limits))  # False for NaN too
    ):  # fmt: skip
        return step
    return _refusal(step, bound)


def _refusal(step: StepResult, bound: np.ndarray) -> StepResult:
    """:func:`_checked` in numpy, for any qdot.

    A failed step saying why, or ``step`` if it is fine.
    """
    nq = bound.size
    if np.shape(step.qdot) != (nq,):
        return failed(
            f"qdot has shape {np.shape(step.qdot)}, expected ({nq},)", step.solve_time_us, nq
        )
    if (np.abs(step.qdot) <= bound).all():  # False for NaN too
        return step
    if not np.isfinite(step.qdot).all():
        return failed("non-finite qdot", step.solve_time_us, nq)
    j = int(np.argmax(np.abs(step.qdot) / bound))
    reason = (
        f"qdot beyond {COMMAND_LIMIT:g}x the velocity limit (joint {j + 1}: {step.qdot[j]:.3g} "
        "rad/s)"
    )
    return failed(reason, step.solve_time_us, nq)


def without_manipulability(problem: Problem) -> Problem:
    """The same problem with h0 = 0 (no manipulability term), the baseline of ``mu_gain_pct``."""
    return replace(problem, weights={**problem.weights, "h0": 0.0})


def _plant(plant: str | Plant, problem: Problem) -> Plant:
    """``plant`` itself, or the plant of that name for ``problem``."""
    return plant if isinstance(plant, Plant) else make_plant(plant, problem)


def _resolve_problem(problem: str | Path | Problem, formulation: str | None, seed: int) -> Problem:
    if isinstance(problem, Problem):
        return problem.with_formulation(formulation) if formulation else problem
    return load_problem(problem, formulation=formulation, seed=seed)


def _scaled(
    progress: Callable[[float], None] | None, start: float, span: float
) -> Callable[[float], None] | None:
    if progress is None:
        return None
    return lambda fraction: progress(start + span * fraction)
