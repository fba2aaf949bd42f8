"""The compiled control tick (issue 17).

``daqp-compiled``, ``qpbench.controller`` and the exported C controller.

The reference is ``daqp-native`` (the ``daqp`` package through Python) on the
same closed loops: every command equal to 1e-9 and every status equal, on a
scenario made to have failed ticks (a target faster than the joint box
allows) and bound-active ticks (joint 7 beyond its limit, so that the merged
box of Section III-B pins its velocity), on both plants.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import warnings
from dataclasses import replace
from types import SimpleNamespace

import casadi as ca
import daqp
import numpy as np
import pytest
from click.testing import CliRunner

import qpbench
from qpbench.backends import c_controller
from qpbench.backends import compiled_tick as ct
from qpbench.backends import export
from qpbench.backends import c_sources
from qpbench.sim import harness
from qpbench.experiments import perf
from qpbench.backends import solution
from qpbench.backends.base import Backend, Status, StepResult, failed
from qpbench.cli import cli
from qpbench.sim.plants import make_plant
from qpbench.model.instance import qp_data_layout
from qpbench.report import terminal

FORMULATIONS = (
    "projected",
    "condensed",
)  # paper: casadi's DAQP cannot reduce its equalities (test below)
STATUS = {Status.SOLVED: 0, Status.INACCURATE: 1, Status.FAILED: 2}


def stress(base: qpbench.Problem, formulation: str) -> qpbench.Problem:
    """The sinusoid with failed and bound-active ticks.

    The tip target starts at the tip, at rest (phase pi/2), then moves faster
    than a quarter of the velocity limits allows: (22) is infeasible from
    t = 0.7 s to 2.2 s.  Joint 7 starts 0.05 rad beyond its upper limit, so
    that the box alpha (q_max - q) < 0 pins its velocity at every solvable
    tick (joint 7 rolls about the shaft: the tasks do not see it).
    """
    amplitude = np.array([0.03, 0.02, 0.0])
    trajectory = replace(
        base.trajectory,
        amplitude=amplitude,
        frequency=0.3,
        phase=np.array([np.pi / 2, np.pi / 2, 0.0]),
        center=base.trajectory.center - amplitude,
    )
    q0 = base.q0.copy()
    q0[6] = base.q_max[6] + 0.05
    return replace(
        base.with_formulation(formulation), q0=q0, qd_max=0.25 * base.qd_max, trajectory=trajectory
    )


@pytest.fixture(scope="module")
def stressed(problems_by_formulation) -> dict[str, qpbench.Problem]:
    return {f: stress(problems_by_formulation["projected"], f) for f in FORMULATIONS}


def bound_active(problem: qpbench.Problem, series: dict[str, np.ndarray]) -> int:
    """Solved ticks whose command sits on a bound of the box (within 1e-9 rad/s)."""
    count = 0
    for q, t, qdot, status in zip(series["q"], series["t"], series["qdot_cmd"], series["status"]):
        if status == 0:
            inst = problem.instance(q, t)
            count += bool(
                np.min(np.minimum(np.abs(qdot - inst.lb[:7]), np.abs(qdot - inst.ub[:7]))) < 1e-9
            )
    return count


# --------------------------------------------------------------- against daqp-native
@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_compiled_tick_equals_daqp_native_along_a_closed_loop(stressed, plant, formulation):
    problem = stressed[formulation]
    compiled = qpbench.run(problem, "daqp-compiled", plant=plant, duration=3.0)
    native = qpbench.run(problem, "daqp-native", plant=plant, duration=3.0)
    assert qpbench.backend("daqp-compiled").fused
    status = compiled.series["status"]
    np.testing.assert_array_equal(status, native.series["status"])
    np.testing.assert_allclose(
        compiled.series["qdot_cmd"], native.series["qdot_cmd"], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(compiled.series["mu"], native.series["mu"], rtol=1e-12)
    failed_ticks = np.flatnonzero(status == 2)
    assert len(failed_ticks) > 1000 and failed_ticks[-1] < len(status) - 500  # fails, then recovers
    assert all("infeasible" in reason for _, reason in compiled.failures)
    assert bound_active(problem, compiled.series) > 1000


def test_nominal_sinusoid_matches_and_never_fails(sinusoid):
    compiled = qpbench.run(sinusoid, "daqp-compiled", plant="dynamic", duration=1.0)
    native = qpbench.run(sinusoid, "daqp-native", plant="dynamic", duration=1.0)
    assert compiled.summary["failures"] == 0
    np.testing.assert_allclose(
        compiled.series["qdot_cmd"], native.series["qdot_cmd"], rtol=0, atol=1e-9
    )


@pytest.fixture(scope="module")
def off_trocar_soft() -> qpbench.Problem:
    """``soft`` 5 mm off the trocar (``random_start``, seed 0): its RCM target limited at t = 0."""
    return qpbench.load_problem("random_start", formulation="soft", seed=0)


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_soft_off_the_trocar_equals_daqp_native(off_trocar_soft, plant):
    """``soft``'s limited RCM target in the compiled tick: daqp-native's commands to 1e-9.

    The statuses agree except where casadi's DAQP (0.5, no refactorization) calls a tick
    inaccurate that the daqp package (0.11) solves: its iterate leaves A x - b at ~1e-12,
    which the tip slack's multipliers (w_tip |s| ~ 1e6, the tip 50 mm off) make a duality
    gap above the accuracy 1e-6 (the test below).
    """
    compiled = compiled_as_native(off_trocar_soft, plant)
    rcm = compiled.series["rcm_error_mm"]
    assert rcm.max() <= rcm[0] + 1e-9 and rcm[-1] < 0.1 * rcm[0]


def compiled_as_native(problem: qpbench.Problem, plant: str) -> qpbench.RunResult:
    """1 s of ``daqp-compiled``, checked against ``daqp-native``'s run: commands to 1e-9, mu to
    1e-12, statuses but for casadi's DAQP's inaccurate ticks, no failure; the compiled run."""
    compiled = qpbench.run(problem, "daqp-compiled", plant=plant, duration=1.0)
    native = qpbench.run(problem, "daqp-native", plant=plant, duration=1.0)
    np.testing.assert_allclose(
        compiled.series["qdot_cmd"], native.series["qdot_cmd"], rtol=0, atol=1e-9
    )
    np.testing.assert_allclose(compiled.series["mu"], native.series["mu"], rtol=1e-12)
    pairs = set(zip(compiled.series["status"].tolist(), native.series["status"].tolist()))
    assert pairs <= {(0, 0), (1, 1), (1, 0)} and (0, 0) in pairs
    assert compiled.summary["failures"] == native.summary["failures"] == 0
    assert compiled.summary["held_ticks"] == 0
    return compiled


@pytest.fixture(scope="module")
def off_trocar_vfi() -> qpbench.Problem:
    """``vfi`` 5 mm off the trocar (``random_start``, seed 0): its RCM inequality binds."""
    return qpbench.load_problem("random_start", formulation="vfi", seed=0)


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_vfi_off_the_trocar_equals_daqp_native(off_trocar_vfi, plant):
    """``vfi``'s inequality row and slack in the compiled tick: daqp-native's commands to 1e-9."""
    rcm = compiled_as_native(off_trocar_vfi, plant).series["rcm_error_mm"]
    assert rcm[0] == pytest.approx(5.0) and rcm[-1] < 1.1  # pulled in towards r = 1 mm


def test_soft_s_status_differences_are_the_duality_gap_of_casadi_s_daqp(off_trocar_soft):
    """At the start, both cold: the same x to 1e-9; casadi's DAQP inaccurate by its gap alone."""
    problem = off_trocar_soft
    inst = problem.instance(problem.q0, 0.0, np.zeros(problem.nq))
    steps = {}
    for name in ("daqp-compiled", "daqp-native"):
        backend = qpbench.backend(name)
        backend.reset(problem, problem.q0)
        steps[name] = backend.step(inst, problem.dt)
    compiled, native = steps["daqp-compiled"], steps["daqp-native"]
    accuracy = qpbench.backend("daqp-native").accuracy
    assert native.status is Status.SOLVED and compiled.status is Status.INACCURATE
    assert np.abs(compiled.x - native.x).max() < 1e-9
    assert compiled.primal_residual < 1e-9 and compiled.dual_residual < accuracy
    assert compiled.duality_gap > accuracy
    assert max(native.primal_residual, native.dual_residual, native.duality_gap) < accuracy


@pytest.mark.parametrize("nq", [6, 8])
def test_other_arms_give_the_same_commands(tmp_path, nq):
    """The 6- and 8-joint arms of tests/integration/test_arms.py.

    Sizes from the model, the same commands as daqp-native.
    """
    from test_arms import scenario

    problem = qpbench.load_problem(scenario(tmp_path, nq))
    for formulation in FORMULATIONS:
        compiled = qpbench.run(
            problem.with_formulation(formulation), "daqp-compiled", plant="dynamic", duration=0.3
        )
        native = qpbench.run(
            problem.with_formulation(formulation), "daqp-native", plant="dynamic", duration=0.3
        )
        assert compiled.summary["failures"] == 0 and compiled.series["qdot_cmd"].shape[1] == nq
        np.testing.assert_allclose(
            compiled.series["qdot_cmd"], native.series["qdot_cmd"], rtol=0, atol=1e-9
        )


def test_the_warm_start_is_kept_and_dropped_after_a_failure(stressed):
    """Set up once, warm afterwards (one iteration).

    Set up from scratch again after each failed tick.
    """
    problem = stressed["projected"]
    ctrl = qpbench.controller(problem)
    assert ctrl.compiled
    plant, previous_failed, warm_iterations, setups = make_plant("kinematic", problem), True, [], 0
    plant.reset(problem.q0)
    for k in range(2500):
        s = ctrl(plant.q.copy(), k * problem.dt)
        if s.status is not Status.FAILED:
            assert s.info["setup"] is previous_failed
            setups += s.info["setup"]
            if not s.info["setup"]:
                warm_iterations.append(s.iterations)
        previous_failed = s.status is Status.FAILED
        plant.apply(s.qdot)
    assert (
        setups == 2 and len(warm_iterations) > 900
    )  # the first tick and the first after the failures
    assert np.median(warm_iterations) == 1  # the last working set is optimal again


def test_instances_give_the_same_answers_as_daqp_native(sinusoid):
    """``step(inst)`` solves a given instance with the compiled code.

    The instance benchmark's path.
    """
    compiled, native = (
        qpbench.backend("daqp-compiled", preset="high"),
        qpbench.backend("daqp-native", preset="high"),
    )
    compiled.reset(sinusoid, sinusoid.q0)
    native.reset(sinusoid, sinusoid.q0)
    rng = np.random.default_rng(3)
    for q in sinusoid.q0 + rng.uniform(-0.1, 0.1, size=(20, sinusoid.nq)):
        inst = sinusoid.instance(q, float(rng.uniform(0, 10)))
        a, b = compiled.step(inst, 1e-3), native.step(inst, 1e-3)
        assert a.status is b.status is Status.SOLVED
        assert np.abs(a.x - b.x).max() < 1e-9 and a.primal_residual < 1e-9


def test_paper_fails_every_tick_with_the_reason(problems_by_formulation):
    """casadi's DAQP has no eq_reduction.

    paper's 15 equality rows of rank 14 are refused at every setup.
    """
    result = qpbench.run(
        problems_by_formulation["paper"], "daqp-compiled", plant="dynamic", duration=0.02
    )
    assert result.summary["failures"] == result.summary["ticks"]
    assert all("overdetermined initial active set" in reason for _, reason in result.failures)


# ----------------------------------------------------------------- DAQP's settings
class _DaqpSettings(ctypes.Structure):
    """``DAQPSettings`` of casadi's ``include/daqp/types.h``."""

    _fields_ = [
        (name, ctypes.c_double)
        for name in ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol")
    ]
    _fields_ += [("cycle_tol", ctypes.c_int), ("iter_limit", ctypes.c_int)]
    _fields_ += [
        (name, ctypes.c_double)
        for name in ("fval_bound", "eps_prox", "eta_prox", "rho_soft", "rel_subopt", "abs_subopt")
    ]


def test_settings_are_those_of_the_daqp_package():
    """casadi's DAQP defaults, with DAQP_SETTINGS applied, equal daqp.Model()'s.

    For every setting they share.
    """
    library = ctypes.CDLL(str(c_sources.daqp_location().lib / "libdaqp.so"))
    settings = _DaqpSettings()
    library.daqp_default_settings(ctypes.byref(settings))
    ours = {
        name: getattr(settings, name) for name, _ in _DaqpSettings._fields_
    } | c_sources.DAQP_SETTINGS
    package = daqp.Model().settings
    shared = (
        "primal_tol",
        "dual_tol",
        "zero_tol",
        "pivot_tol",
        "progress_tol",
        "cycle_tol",
        "iter_limit",
        "fval_bound",
        "rel_subopt",
        "abs_subopt",
    )
    assert {k: ours[k] for k in shared} == {k: package[k] for k in shared}
    assert ours["eps_prox"] == 0  # the plain dual active set, no proximal iterations (H > 0)
    assert set(c_sources.SETTABLE) <= set(ours)


def test_failure_flags_follow_the_status_rule():
    assert ct.failure_flags() == [
        -1,
        -5,
        -6,
        -8,
    ]  # infeasible, non convex, overdetermined, unsupported


def test_the_c_checks_and_status_rule_are_the_python_ones(sinusoid):
    """Uncertified data: the C checks refuse what check_instance refuses.

    Inaccurate answers are worded alike.
    """
    tick = c_controller.load_tick(sinusoid)
    data = sinusoid.instance(sinusoid.q0, 0.0).qp_data()
    lb = qp_data_layout(tick.n, tick.m)["lb"][
        0
    ]  # where lb starts in [vec(P); q; vec(A); b; lb; ub]
    defects = {
        "P has non-finite": (1, np.nan, ct.NONFINITE_DATA, 0),
        "NaN at x[4]": (lb + 4, np.nan, ct.NAN_BOUND, 4),
        "lb > ub at x[2]": (lb + 2, 1e3, ct.CROSSED_BOX, 2),
        "non-convex": (0, -10.0, ct.NOT_CONVEX, -1),
    }
    for words, (at, value, reason, index) in defects.items():
        bad = data.copy()
        bad[at] = value
        assert tick.solve(bad, certified=False) == ct.FAILED
        info = tick.info()
        assert (info.reason, info.index) == (reason, index) and words in solution.check_instance(
            tick.instance()
        )
    assert tick.solve(data, certified=False) == ct.SOLVED  # the same data, checked in C: fine
    backend = qpbench.backend(
        "daqp-compiled", options={"iter_limit": 1}
    )  # DAQP stops before its first iteration
    backend.reset(sinusoid, sinusoid.q0)
    inst = sinusoid.instance(sinusoid.q0, 0.0)
    for _ in range(
        3
    ):  # cold, then warm: the same answer, DAQP's starting point -P^-1 q as the primal x
        step, _ = backend.tick(sinusoid, sinusoid.q0, 0.0, sinusoid.dt)
        assert step.status is Status.INACCURATE and "iteration limit" in step.reason
        np.testing.assert_allclose(step.x, np.linalg.solve(inst.P, -inst.q), rtol=0, atol=1e-12)
    backend = qpbench.backend("daqp-compiled")
    backend.default_accuracy = 1e-30  # the status threshold of both rules (set in C at reset)
    backend.reset(sinusoid, sinusoid.q0)
    step, _ = backend.tick(sinusoid, sinusoid.q0, 0.0, sinusoid.dt)
    assert step.status is Status.INACCURATE and "residuals above 1e-30" in step.reason


# ------------------------------------------------------------------ inputs by name
def test_the_generator_reads_the_inputs_by_name(sinusoid):
    """The QP function's inputs are found by name.

    In another order, or without ``qdot_prev``, the same ticks.
    """
    f = sinusoid.evaluator.function
    assert ct._inputs(f) == {"q_state": 0, "qdot_prev": 1, "t": 2, "params": 3}
    q, qdot_prev, t, params = f.sx_in()
    outputs = f.call([q, qdot_prev, t, params])
    reordered = ca.Function(
        "qp_reordered",
        [params, t, q, qdot_prev],
        outputs,
        ["params", "t", "q_state", "qdot_prev"],
        f.name_out(),
    )
    without = ca.Function(
        "qp_without_qdot_prev",
        [q, t, params],
        f.call([q, ca.DM.zeros(sinusoid.nq), t, params]),
        ["q_state", "t", "params"],
        f.name_out(),
    )
    assert ct._inputs(reordered) == {"q_state": 2, "qdot_prev": 3, "t": 1, "params": 0}
    assert ct._inputs(without)["qdot_prev"] == -1
    plain = c_controller.load_tick(sinusoid)
    ticks = {}
    for function in (reordered, without):
        stub = SimpleNamespace(
            evaluator=SimpleNamespace(function=function),
            name="stub",
            formulation="projected",
            q0=sinusoid.q0,
            params=sinusoid.params,
        )
        ticks[function.name()] = c_controller.load_tick(stub)
    for k in range(20):
        qk = sinusoid.q0 + 1e-3 * k
        assert plain.tick(qk, k * 1e-3) == ct.SOLVED
        for other in ticks.values():
            assert other.tick(qk, k * 1e-3) == ct.SOLVED
            np.testing.assert_array_equal(other.qdot, plain.qdot)
    renamed = ca.Function(
        "qp_bad",
        [q, qdot_prev, t, params],
        outputs,
        ["joints", "qdot_prev", "t", "params"],
        f.name_out(),
    )
    with pytest.raises(ValueError, match="unknown \\['joints'\\]"):
        ct._inputs(renamed)


# ------------------------------------------------------- bad input and no compiler
def test_bad_input_is_a_failed_tick_and_the_next_one_is_fine(sinusoid):
    ctrl = qpbench.controller(sinusoid)
    first = ctrl(sinusoid.q0, 0.0)
    assert first.status is Status.SOLVED and first.info["setup"]
    q_nan = sinusoid.q0.copy()
    q_nan[2] = np.nan
    for q, t, words in (
        (q_nan, 0.001, "q must be 7 finite"),
        (sinusoid.q0, float("inf"), "t must be a finite"),
        (sinusoid.q0[:6], 0.001, "q must be 7 finite"),
    ):
        s = ctrl(q, t)
        assert (
            s.status is Status.FAILED and not s.qdot.any() and words in s.reason and ctrl.mu is None
        ), s.reason
    after = ctrl(sinusoid.q0, 0.001)
    assert (
        after.status is Status.SOLVED and not after.info["setup"]
    )  # bad input leaves the warm start alone


def test_a_singular_state_fails_like_problem_instance(problems_by_formulation):
    condensed = qpbench.backend("daqp-compiled")
    problem = problems_by_formulation["condensed"]
    condensed.reset(problem, problem.q0)
    step, mu = condensed.tick(
        problem, np.zeros(problem.nq), 0.0, problem.dt
    )  # arm stretched: J_T J_T^T singular
    assert step.status is Status.FAILED and mu is None and "SingularConfiguration" in step.reason


def test_unknown_solver_and_settings_are_clear_errors(sinusoid):
    with pytest.raises(ValueError, match="no compiled tick for solver 'osqp'"):
        qpbench.controller(sinusoid, solver="osqp")
    with pytest.raises(ValueError, match="eq_reduction"):
        qpbench.backend("daqp-compiled", options={"eq_reduction": 1})
    tick = c_controller.load_tick(sinusoid)
    with pytest.raises(ValueError, match="unknown setting 'tolerance'"):
        tick.set("tolerance", 1e-6)


@pytest.mark.parametrize("how", ["CC=/nonexistent", "no compiler on the PATH"])
def test_without_a_compiler_it_warns_and_runs_the_python_path(tmp_path, monkeypatch, how):
    monkeypatch.setenv("QPBENCH_CACHE", str(tmp_path))  # nothing compiled yet
    if how.startswith("CC="):
        monkeypatch.setenv("CC", "/nonexistent")
    else:
        monkeypatch.delenv("CC", raising=False)
        monkeypatch.setattr(ct, "find_compiler", lambda: None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # with CC=/nonexistent the QP function falls back to SX too
        problem = qpbench.load_problem("sinusoid")
    backend = qpbench.backend("daqp-compiled")
    with pytest.warns(UserWarning, match="Python path"):
        backend.reset(problem, problem.q0)
    assert not backend.compiled and not list(tmp_path.glob("tick_*.so"))
    fallback = qpbench.run(problem, backend, plant="kinematic", duration=0.1)
    native = qpbench.run(problem, "daqp-native", plant="kinematic", duration=0.1)
    assert fallback.summary["failures"] == 0
    np.testing.assert_array_equal(fallback.series["qdot_cmd"], native.series["qdot_cmd"])


# ----------------------------------------------------------- harness and perf hooks
class _Fused(Backend):
    """A fused backend that records its calls and holds."""

    name, fused = "fused-probe", True

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple] = []

    def tick(self, problem, q, t, dt, qdot_prev=None) -> tuple[StepResult, float | None]:
        self.calls.append((problem, q.copy(), t, dt))
        return (
            (failed("probe"), None)
            if len(self.calls) % 2
            else (StepResult(np.zeros(problem.nq), Status.SOLVED, 1.0), 0.5)
        )

    def solve(self, inst, dt):  # pragma: no cover - must not be called
        raise AssertionError("the harness built an instance for a fused backend")


def test_the_harness_calls_a_fused_backend_with_the_state(sinusoid):
    probe = _Fused()
    result = harness.run(sinusoid, probe, plant="kinematic", duration=0.01)
    assert len(probe.calls) == 10 and all(
        c[0] is sinusoid and c[3] == sinusoid.dt for c in probe.calls
    )
    assert [c[2] for c in probe.calls] == pytest.approx(list(np.arange(10) * sinusoid.dt))
    np.testing.assert_array_equal(result.series["mu"], [np.nan, 0.5] * 5)
    assert result.summary["failures"] == 5


def test_perf_times_the_fused_tick_as_one_call(sinusoid):
    rows, _ = perf.run_perf(sinusoid, ["daqp-compiled"], ticks=30)
    row = next(r for r in rows if r["backend"] == "daqp-compiled")
    assert np.isnan(row["instance_median_us"]) and row["tick_median_us"] == row["step_median_us"]
    assert (
        0 < row["c_model_median_us"] < row["tick_median_us"]
        and row["internal_median_us"] <= row["solve_median_us"]
    )
    (line,) = perf.fused_summary(rows)
    assert line.startswith("daqp-compiled: tick median") and "naive osqp tick / tick" in line


# ------------------------------------------------------------------ the C export
def _states_file(series: dict[str, np.ndarray], path) -> None:
    """One line per tick: t, q, and the command applied the tick before (zeros at the first)."""
    previous = np.vstack([np.zeros_like(series["qdot_cmd"][:1]), series["qdot_cmd"][:-1]])
    rows = np.column_stack([series["t"], series["q"], previous])
    np.savetxt(path, rows, fmt="%.17g")
    with open(path, "a") as f:  # a bad state last: the driver must report it failed and go on
        f.write(" ".join(["0.5", "nan", *["0"] * (2 * series["q"].shape[1] - 1)]) + "\n")


def _exported_statuses(
    problem: qpbench.Problem, series: dict[str, np.ndarray], tmp_path
) -> np.ndarray:
    """Export, build and drive ``problem``'s controller through ``series``' states and a bad one.

    Checks that it ran every tick, gave the statuses and commands (1e-9) of ``series`` and
    failed the bad state; returns its statuses.
    """
    out = tmp_path / "controller"
    export.export_controller(problem, out)
    build = subprocess.run(
        ["make", "-C", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "CFLAGS": "-O2"},
    )
    assert build.returncode == 0, build.stderr
    _states_file(series, tmp_path / "states.txt")
    driver = subprocess.run(
        [str(out / "driver"), str(tmp_path / "states.txt")],
        capture_output=True,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"},
    )
    assert driver.returncode == 0, driver.stderr
    assert f"{len(series['t']) + 1} ticks" in driver.stderr
    lines = np.loadtxt(driver.stdout.splitlines())
    status, reason, qdot = lines[:, 0].astype(int), lines[:, 1].astype(int), lines[:, 3:]
    np.testing.assert_array_equal(status[:-1], series["status"])
    np.testing.assert_allclose(qdot[:-1], series["qdot_cmd"], rtol=0, atol=1e-9)
    assert status[-1] == 2 and reason[-1] == ct.BAD_INPUT and not qdot[-1].any()
    return status


NO_COMPILER = shutil.which("make") is None or shutil.which("cc") is None


@pytest.mark.skipif(NO_COMPILER, reason="needs make and a C compiler")
def test_exported_controller_builds_and_agrees_with_python(stressed, tmp_path):
    problem = stressed["projected"]
    run = qpbench.run(problem, "daqp-compiled", plant="dynamic", duration=3.0)
    status = _exported_statuses(problem, run.series, tmp_path)
    assert (status == 2).sum() > 1000 and (status == 0).sum() > 1000  # failed, solved ticks


@pytest.mark.skipif(NO_COMPILER, reason="needs make and a C compiler")
def test_exported_soft_controller_agrees_off_the_trocar(off_trocar_soft, tmp_path):
    """``qpbench export-controller --formulation soft``: the limited RCM target, in C."""
    run = qpbench.run(off_trocar_soft, "daqp-compiled", plant="dynamic", duration=1.0)
    status = _exported_statuses(off_trocar_soft, run.series, tmp_path)
    assert not (status[:-1] == 2).any()  # never held


@pytest.mark.skipif(NO_COMPILER, reason="needs make and a C compiler")
def test_exported_vfi_controller_agrees_off_the_trocar(off_trocar_vfi, tmp_path):
    """``qpbench export-controller --formulation vfi``: the inequality row's slack, in C."""
    run = qpbench.run(off_trocar_vfi, "daqp-compiled", plant="dynamic", duration=1.0)
    status = _exported_statuses(off_trocar_vfi, run.series, tmp_path)
    assert not (status[:-1] == 2).any()  # never held
    result = CliRunner().invoke(
        cli, ["export-controller", "sinusoid", "--formulation", "vfi", "--out", str(tmp_path / "c")]
    )
    assert result.exit_code == 0, result.output
    assert '#define QPBENCH_FORMULATION "vfi"' in (tmp_path / "c" / "qpbench_model.h").read_text()


def test_export_command_prints_the_daqp_location_and_refuses_paper(tmp_path, monkeypatch):
    # A narrow terminal: the paths must come out whole however long the install path is.
    monkeypatch.setattr(terminal.out_console, "_width", 30)
    runner = CliRunner()
    result = runner.invoke(cli, ["export-controller", "sinusoid", "--out", str(tmp_path / "c")])
    assert result.exit_code == 0, result.output
    daqp_dir = c_sources.daqp_location()
    assert (
        f"DAQP_INCLUDE={daqp_dir.include}" in result.output
        and f"DAQP_LIB={daqp_dir.lib}" in result.output
    )
    names = {p.name for p in (tmp_path / "c").iterdir()}
    assert names == {
        "qpbench_casadi.c",
        "qpbench_casadi.h",
        "qpbench_model.h",
        "qpbench_controller.c",
        "qpbench_controller.h",
        "qpbench_common.h",
        "qpbench_tick_api.h",
        "driver.c",
        "Makefile",
    }
    assert "#define QPB_PARAMS {" in (tmp_path / "c" / "qpbench_model.h").read_text()
    for args, words in (
        (["--formulation", "paper"], "formulation 'paper'"),
        (["--solver", "osqp"], "'osqp'"),
    ):
        result = runner.invoke(
            cli, ["export-controller", "sinusoid", "--out", str(tmp_path / "x"), *args]
        )
        assert result.exit_code == 2 and words in result.output, result.output


ALLOCATION_PROBE = r"""
#include <stdio.h>
#include <stdlib.h>
#include "qpbench_controller.h"
static long calls = 0;
void *__real_malloc(size_t n);
void *__real_calloc(size_t k, size_t n);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { calls++; return __real_malloc(n); }
void *__wrap_calloc(size_t k, size_t n) { calls++; return __real_calloc(k, n); }
void *__wrap_realloc(void *p, size_t n) { calls++; return __real_realloc(p, n); }
int main(void) {
    static const double q0[QPBENCH_NQ] = {@Q0@};
    double q[QPBENCH_NQ], qdot[QPBENCH_NQ];
    qpbench_tick_info info;
    long at_new, solved = 0;
    int k, i;
    qpbench_controller *c = qpbench_controller_new();
    at_new = calls;
    for (k = 0; k < 500; k++) {
        for (i = 0; i < QPBENCH_NQ; i++) q[i] = q0[i] + 1e-4 * k * (i + 1);
        solved += qpbench_controller_tick(c, q, NULL, 1e-3 * k, qdot, &info) == QPBENCH_SOLVED;
    }
    printf("%ld %ld %ld\n", at_new, calls - at_new, solved);
    qpbench_controller_free(c);
    return 0;
}
"""


@pytest.mark.skipif(
    shutil.which("make") is None or shutil.which("cc") is None, reason="needs make and a C compiler"
)
def test_the_exported_tick_allocates_nothing(sinusoid, tmp_path):
    """malloc, calloc and realloc wrapped at link time: calls in new, none in 500 ticks.

    DAQP is linked statically.
    """
    export.export_controller(sinusoid, tmp_path)
    assert (
        subprocess.run(
            ["make", "-C", str(tmp_path), "libqpbench_controller.a"], capture_output=True
        ).returncode
        == 0
    )
    (tmp_path / "probe.c").write_text(
        ALLOCATION_PROBE.replace("@Q0@", ", ".join(map(repr, sinusoid.q0.tolist())))
    )
    static_daqp = c_sources.daqp_location().lib / "libdaqpstat.a"
    build = subprocess.run(
        [
            "cc",
            "-O2",
            "probe.c",
            "libqpbench_controller.a",
            str(static_daqp),
            "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc",
            "-lm",
            "-o",
            "probe",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stderr
    at_new, in_ticks, solved = map(
        int,
        subprocess.run(["./probe"], cwd=tmp_path, capture_output=True, text=True).stdout.split(),
    )
    assert at_new > 0 and in_ticks == 0 and solved == 500


def test_a_failed_warm_start_is_retried_from_scratch_within_the_tick():
    """noise on vfi: at t = 0.012 s casadi's DAQP refuses the last tick's working set.

    "overdetermined initial active set" held 2 ticks; the tick is now solved again from
    scratch in C (``info["retried"]``) instead of holding the robot, as ``daqp-native`` does.
    """
    problem = qpbench.load_problem("noise", formulation="vfi")
    result = qpbench.run(problem, "daqp-compiled", duration=0.02)
    assert result.summary["failures"] == 0, result.failures
    assert result.summary["held_ticks"] == 0
