"""The strict-priority cascade ``lex:NAME`` (issue 12, part 2b).

qpbench.backends.lexicographic, solvers/lex.py.

- level 1 attains the least RCM residual inside the box, checked against an
  independent qpsolvers solve (quadprog) of the same task written without a
  slack; it is ~0 on the nominal state;
- where the tip cannot be reached inside the box, the RCM residual of level
  1 is kept by levels 2 and 3, while ``projected`` daqp-native fails;
- where both tasks are feasible the cascade is the ``condensed`` optimum, the
  difference being the regularization eps (it scales with eps);
- names: ``lex:NAME`` for every QP backend NAME, one-line errors otherwise;
- closed loops on the nominal sinusoid (as daqp-native) and on a fast one
  (tests/data/fast_sinusoid.toml: no held tick where daqp-native holds).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import qpsolvers
from click.testing import CliRunner

import qpbench
from qpbench.backends import lexicographic as lex
from qpbench.backends.base import KINDS, Status
from qpbench.cli import cli
from qpbench.cli.options import parse_solvers
from states import trocar_rollout

FAST = Path(__file__).resolve().parents[1] / "data" / "fast_sinusoid.toml"
NATIVE = ("daqp-native", "osqp-native", "proxsuite-native", "clarabel-native")


def cascade_backend(
    problem: qpbench.Problem, name: str = "lex:daqp-native", **settings
) -> qpbench.Backend:
    """The cascade on the instance's own box.

    No acceleration bounds, which single-tick tests start from rest.
    """
    backend = qpbench.backend(name, **{"acceleration_bounds": False, **settings})
    backend.reset(problem, problem.q0)
    return backend


def off_trocar_state(problem: qpbench.Problem) -> qpbench.Instance:
    """q0 moved so that the shaft is ~3 mm off the trocar: v_rcm is not zero."""
    q = problem.q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0])
    inst = problem.instance(q, 0.3)
    assert 1e-3 < np.linalg.norm(inst.rcm_error) < 1e-2
    return inst


def with_box(inst: qpbench.Instance, scale: float) -> qpbench.Instance:
    """``inst`` with its joint box scaled by ``scale`` about zero.

    An ordinary, uncertified instance.
    """
    nq = inst.nq
    lb, ub = inst.lb.copy(), inst.ub.copy()
    lb[:nq] *= scale
    ub[:nq] *= scale
    return dataclasses.replace(inst, lb=lb, ub=ub)


def with_tip_speed(inst: qpbench.Instance, factor: float) -> qpbench.Instance:
    """``inst`` with v_d (20) scaled by ``factor``, in the tip rows of its equalities too."""
    b = inst.b.copy()
    b[:3] *= factor
    return dataclasses.replace(inst, v_d=inst.v_d * factor, b=b)


def least_rcm_residual(inst: qpbench.Instance, eps: float) -> np.ndarray:
    """Level 1 without its slack, by quadprog.

    ``min 1/2 |Jr qdot - vr|^2 + eps/2 |qdot|^2`` over the box.
    """
    Jr, vr, nq = inst.N.T @ inst.J_rcm, inst.N.T @ inst.v_rcm, inst.nq
    P = Jr.T @ Jr + eps * np.eye(nq)
    return qpsolvers.solve_qp(P, -Jr.T @ vr, lb=inst.lb[:nq], ub=inst.ub[:nq], solver="quadprog")


# ------------------------------------------------------------------ level 1
@pytest.mark.parametrize("case", ["nominal", "off the trocar, box too small"])
def test_level_one_attains_the_least_rcm_residual(sinusoid, case):
    # so that quadprog's P = Jr^T Jr + eps I is well enough conditioned to compare the minimizers
    eps = 1e-6
    inst = (
        sinusoid.instance(sinusoid.q0, 0.3)
        if case == "nominal"
        else with_box(off_trocar_state(sinusoid), 0.002)
    )
    t = lex.tasks(inst)
    step = qpbench.backend("daqp-native", preset="high").step(
        lex.level_instance(inst, lex.rcm_level(t, eps), "rcm"), 1e-3
    )
    assert step.status is Status.SOLVED
    qdot = step.qdot
    w1 = step.x[inst.nq :]
    reference = least_rcm_residual(inst, eps)
    np.testing.assert_allclose(w1, t.Jr @ qdot - t.vr, atol=1e-12)  # the slack is the residual
    np.testing.assert_allclose(
        np.linalg.norm(w1), np.linalg.norm(t.Jr @ reference - t.vr), rtol=1e-6, atol=1e-12
    )
    np.testing.assert_allclose(qdot, reference, atol=1e-6)
    if case == "nominal":
        assert np.linalg.norm(w1) < 1e-10
    else:  # the box keeps the shaft from getting back to the trocar in one tick
        assert np.linalg.norm(w1) > 1e-4 and np.linalg.norm(w1) > 0.5 * np.linalg.norm(t.vr)


# ------------------------------------------------------------------ priority
def test_an_unreachable_tip_gives_way_to_the_rcm(sinusoid):
    inst = with_tip_speed(off_trocar_state(sinusoid), 100.0)
    t = lex.tasks(inst)
    # (22) has no solution: daqp-native (projected) fails, and the robot would hold
    plain = qpbench.backend("daqp-native")
    plain.reset(sinusoid, sinusoid.q0)
    assert plain.step(inst, 1e-3).status is Status.FAILED
    step = cascade_backend(sinusoid).step(inst, 1e-3)
    assert step.status is Status.SOLVED, step.reason
    rcm, tip, manipulability = step.info["levels"]
    assert rcm["task_residual"] < 1e-9  # the RCM alone is feasible...
    assert tip["task_residual"] > 0.1 * np.linalg.norm(t.v_d)  # ...the tip is not
    w1 = t.Jr @ np.clip(level_qdot(inst, "rcm"), t.lo, t.hi) - t.vr
    assert (
        np.abs(t.Jr @ step.qdot - t.vr - w1).max() < 1e-9
    )  # level 1's residual is kept by levels 2 and 3
    np.testing.assert_allclose(
        np.linalg.norm(t.J @ step.qdot - t.v_d), tip["task_residual"], rtol=1e-6
    )
    assert (step.qdot >= t.lo - 1e-9).all() and (step.qdot <= t.hi + 1e-9).all()
    assert manipulability["status"] == "solved" and step.info["level"] == 3


def test_a_box_that_forbids_the_rcm_task_keeps_its_least_residual_down_the_cascade(sinusoid):
    inst = with_box(with_tip_speed(off_trocar_state(sinusoid), 100.0), 0.002)
    t = lex.tasks(inst)
    step = cascade_backend(sinusoid, eps=1e-6).step(inst, 1e-3)
    assert step.ok, step.reason
    reference = least_rcm_residual(inst, 1e-6)
    np.testing.assert_allclose(
        step.info["levels"][0]["task_residual"], np.linalg.norm(t.Jr @ reference - t.vr), rtol=1e-6
    )
    np.testing.assert_allclose(
        np.linalg.norm(t.Jr @ step.qdot - t.vr), step.info["levels"][0]["task_residual"], rtol=1e-6
    )


def level_qdot(inst: qpbench.Instance, level: str, eps: float = lex.DEFAULT_EPS) -> np.ndarray:
    """qdot of the cascade's first level alone (``rcm``), by daqp-native at preset high."""
    qp = lex.rcm_level(lex.tasks(inst), eps)
    return (
        qpbench.backend("daqp-native", preset="high")
        .step(lex.level_instance(inst, qp, level), 1e-3)
        .qdot
    )


class FailingAt(qpbench.Backend):
    """quadprog, except on the level named ``level``.

    There its box is crossed (so that it fails).
    """

    name = "failing"
    level = ""

    def solve(self, inst, dt):
        if inst.formulation == f"lexicographic:{self.level}":
            inst = dataclasses.replace(inst, lb=inst.ub + 1)
        return qpbench.backend("qpsolvers:quadprog").step(inst, dt)


@pytest.mark.parametrize(
    "level,status", [(1, Status.FAILED), (2, Status.INACCURATE), (3, Status.INACCURATE)]
)
def test_a_failed_level_holds_or_falls_back_to_the_level_above(sinusoid, level, status):
    inst = off_trocar_state(sinusoid)  # so that every level's qdot is not zero
    solvers = [FailingAt() for _ in lex.LEVELS]
    for solver in solvers:
        solver.level = lex.LEVELS[level - 1]
    step = lex.cascade(inst, solvers, sinusoid.weights, lex.DEFAULT_EPS, 1e-3, "lex:test")
    assert step.status is status
    assert step.reason.startswith(f"lex:test: level {level} ({lex.LEVELS[level - 1]}) failed: ")
    assert "infeasible box" in step.reason
    assert len(step.info["levels"]) == level
    if level == 1:
        assert not step.qdot.any()
    else:  # the previous level's answer, which keeps the tasks above it
        assert (
            step.info["level"] == level - 1
            and np.linalg.norm(step.qdot) > 0
            and step.iterations > 0
        )
        assert step.info["rcm_residual"] < 1e-9
        expected = lex.LEVELS[level - 2]
        assert (
            step.info["levels"][-2]["level"] == expected
            and step.info["levels"][-2]["status"] == "solved"
        )


# ------------------------------------------------------------------ equal to condensed where
# feasible
@pytest.fixture(scope="module")
def nominal_states(sinusoid):
    """Five states on the trocar along the nominal sinusoid (a rollout at 50 ms), 2 s apart."""
    return trocar_rollout(sinusoid, 200, 0.05)[::40]


def largest_difference_from_condensed(condensed: qpbench.Problem, states, eps: float) -> float:
    """max |qdot_lex - qdot_condensed|_inf over ``states`` (every solve solved; level 1 exact)."""
    cascade = cascade_backend(condensed, eps=eps)
    reference = qpbench.backend("daqp-native", preset="high")
    reference.reset(condensed, condensed.q0)
    worst = 0.0
    for q, t in states:
        inst = condensed.instance(q, t)
        step, ref = cascade.step(inst, 1e-3), reference.step(inst, 1e-3)
        assert step.status is Status.SOLVED and ref.status is Status.SOLVED, (
            step.reason or ref.reason
        )
        assert step.info["levels"][0]["task_residual"] < 1e-12
        worst = max(worst, float(np.abs(step.qdot - ref.qdot).max()))
    return worst


def test_where_both_tasks_hold_the_cascade_is_the_condensed_optimum(sinusoid, nominal_states):
    """The difference is the bias that eps gives w2*, ~ eps |qdot| / sigma_min(J_T)^2.

    Measured 52 eps rad/s along the path (|qdot| <= 0.22 rad/s), so at most
    1e3 eps is asserted, and it scales with eps.
    """
    condensed = sinusoid.with_formulation("condensed")
    worst = largest_difference_from_condensed(condensed, nominal_states, lex.DEFAULT_EPS)
    assert worst <= 1e3 * lex.DEFAULT_EPS
    coarse = largest_difference_from_condensed(condensed, nominal_states, 100 * lex.DEFAULT_EPS)
    assert 50 < coarse / worst < 200


# ------------------------------------------------------------------ names and settings
def test_the_native_cascades_are_listed_and_any_qp_backend_resolves():
    registry = qpbench.registry()
    assert [n for n in registry.names() if n.startswith("lex:")] == [f"lex:{n}" for n in NATIVE]
    assert {f"lex:{n}" for n in NATIVE} <= set(parse_solvers("all"))
    assert (
        registry.resolve("lex:osqp")
        == registry.resolve("lex:qpsolvers:osqp")
        == "lex:qpsolvers:osqp"
    )
    assert parse_solvers("lex:osqp,lex:qpsolvers:osqp,lex:daqp-native") == [
        "lex:qpsolvers:osqp",
        "lex:daqp-native",
    ]
    backend = qpbench.backend("lex:osqp", warm_start=True)
    assert (
        backend.name == "lex:qpsolvers:osqp"
        and backend.kind == "lexicographic"
        and not backend.is_qp
    )
    assert [b.name for b in backend.levels] == ["qpsolvers:osqp"] * 3 and backend.levels[
        0
    ].settings["warm_start"]
    assert KINDS["lexicographic"]
    assert backend.accuracy == qpbench.backend("qpsolvers:osqp").accuracy


@pytest.mark.parametrize(
    "name,message",
    [
        ("lex:nullspace", "backend 'lex:nullspace': 'nullspace' is not a QP backend"),
        ("lex:vprnn", "backend 'lex:vprnn': 'vprnn' is not a QP backend"),
        ("lex:unknown", "backend 'lex:unknown': unknown backend 'unknown'"),
        (
            "lex:daqp-compiled",
            "backend 'lex:daqp-compiled': 'daqp-compiled' is a compiled tick of (22)",
        ),
        ("lex:lex:daqp-native", "'lex:daqp-native' is not a QP backend"),
    ],
)
def test_a_name_that_is_no_cascade_is_a_one_line_error(name, message):
    with pytest.raises(ValueError) as error:
        qpbench.registry().resolve(name)
    assert message in str(error.value) and "\n" not in str(error.value)
    result = CliRunner().invoke(cli, ["run", "sinusoid", "--solver", name, "--duration", "0.01"])
    assert (
        result.exit_code == 2
        and message in result.output
        and len(result.output.strip().splitlines()) == 1
    ), result.output


def test_settings_go_to_the_levels_and_unknown_ones_are_refused(sinusoid):
    backend = qpbench.backend("lex:daqp-native", preset="high", eps=1e-8, options={"iter_limit": 1})
    assert backend.settings["eps"] == 1e-8
    assert all(b.preset == "high" and b.options["iter_limit"] == 1 for b in backend.levels)
    with pytest.raises(
        ValueError,
        match=(
            r"backend 'lex:daqp-native': unknown settings \['bogus'\]; "
            r"known: acceleration_bounds, eps, options"
        ),
    ):
        qpbench.backend("lex:daqp-native", bogus=1)
    with pytest.raises(
        ValueError, match=r"backend 'daqp-native': unknown solver option\(s\) \['iter_lmt'\]"
    ):
        qpbench.backend("lex:daqp-native", options={"iter_lmt": 1})
    for bad in (0.0, -1.0, "small", float("nan")):
        with pytest.raises(ValueError, match="setting eps must be a positive number"):
            qpbench.backend("lex:daqp-native", eps=bad)
    result = CliRunner().invoke(
        cli, ["run", "sinusoid", "--solver", "lex:daqp-native", "--set", "options.iter_lmt=1"]
    )
    assert (
        result.exit_code == 2
        and "iter_lmt" in result.output
        and len(result.output.strip().splitlines()) == 1
    )


def test_list_shows_the_cascades_in_their_group():
    result = CliRunner().invoke(cli, ["list"], env={"COLUMNS": "250"})
    assert result.exit_code == 0
    lines = result.output.split("backends")[1].splitlines()
    start = next(i for i, line in enumerate(lines) if KINDS["lexicographic"] in line)
    group = "\n".join(lines[start : start + len(NATIVE) + 1])  # and DAQP's hierarchy, daqp-hqp
    assert all(f"lex:{n}" in group for n in NATIVE) and "daqp-hqp" in group


# ------------------------------------------------------------------ closed loops
def test_the_nominal_sinusoid_runs_as_with_daqp_native(sinusoid):
    """Both tasks hold along the nominal sinusoid, so the cascade's command is (22)'s.

    Up to ~1e-6 rad/s a tick (test above); over 1000 ticks of 1 ms that
    moves the tip by < 1e-6 rad/s x 1 s x ~1 m = 1 µm.
    """
    lex_alone = qpbench.backend("lex:daqp-native", acceleration_bounds=False)
    cascade = qpbench.run(sinusoid, lex_alone, plant="dynamic", duration=1.0).summary
    plain = qpbench.run(sinusoid, "daqp-native", plant="dynamic", duration=1.0).summary
    assert cascade["failures"] == plain["failures"] == 0
    for key in ("tip_rms_mm", "tip_max_mm", "rcm_rms_mm", "rcm_max_mm"):
        assert abs(cascade[key] - plain[key]) < 1e-3, key
    assert cascade["rcm_max_mm"] < 0.01 and cascade["tip_rms_mm"] < 0.01


@pytest.fixture(scope="module")
def fast():
    return qpbench.load_problem(FAST)


def held_ticks(result) -> int:
    return int(np.count_nonzero(result.series["status"] == 2))


def test_on_the_fast_sinusoid_the_cascade_never_holds_and_keeps_the_rcm_where_the_plant_follows(
    fast,
):
    """Kinematic plant: RCM max <= 1 mm with no held tick; daqp-native holds.

    The kinematic plant: the joints do what is commanded.
    """
    cascade = qpbench.run(fast, "lex:daqp-native", plant="kinematic", duration=2.0)
    plain = qpbench.run(fast, "daqp-native", plant="kinematic", duration=2.0)
    assert held_ticks(cascade) == 0 and cascade.summary["rcm_max_mm"] <= 1.0
    assert (
        held_ticks(plain) > 100
    )  # (22) is infeasible whenever the target is faster than the box allows


def test_on_the_fast_sinusoid_the_dynamic_plant_never_holds(fast):
    """The dynamic plant: no held tick either.

    And a smaller RCM error than daqp-native's (docs/backends.md).
    """
    cascade = qpbench.run(fast, "lex:daqp-native", plant="dynamic", duration=2.0)
    plain = qpbench.run(fast, "daqp-native", plant="dynamic", duration=2.0)
    assert held_ticks(cascade) == 0 and held_ticks(plain) > 100
    assert cascade.summary["rcm_max_mm"] < plain.summary["rcm_max_mm"]


def test_issue_acceptance_rcm_within_1_mm_on_the_fast_sinusoid_dynamic_plant(fast):
    """With its default acceleration bounds the cascade keeps the trocar.

    On the dynamic plant too.
    """
    cascade = qpbench.run(fast, "lex:daqp-native", plant="dynamic", duration=2.0)
    assert (
        held_ticks(cascade) == 0
        and cascade.summary["rcm_max_mm"] <= 1.0
        and cascade.summary["safe"]
    )
    assert cascade.summary["accel_max"] <= fast.qdd_max.max() * (
        1 + 1e-6
    )  # DAQP's primal tolerance


def test_without_acceleration_bounds_the_plant_lags_and_the_shaft_leaves_the_trocar(fast):
    """The failure mode the bounds remove.

    Commands jumping by up to ~43 rad/s^2, joints lagging (docs/backends.md).
    """
    alone = qpbench.run(
        fast,
        qpbench.backend("lex:daqp-native", acceleration_bounds=False),
        plant="dynamic",
        duration=2.0,
    )
    assert (
        held_ticks(alone) == 0 and alone.summary["rcm_max_mm"] > 10.0 and not alone.summary["safe"]
    )
