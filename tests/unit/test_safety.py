"""Safety metrics on hand-built series, and the warnings they raise.

``qpbench.sim.safety``; the keys are defined in ``docs/harness.md``, "Safety keys".
"""

from __future__ import annotations

import numpy as np
import pytest

from qpbench.sim.safety import (
    COMMAND_TOLERANCE,
    SAFETY_KEYS,
    JointLimits,
    command_acceleration,
    command_excess,
    measured_excess,
    rcm_threshold,
    safety_metrics,
    warnings_of,
)

DT = 0.001
#: Two joints: angles in [-1, 2] rad (range 3 rad), speeds up to 1 and 2 rad/s, accelerations up
#: to 11 rad/s^2.
LIMITS = JointLimits(
    q_min=np.array([-1.0, -1.0]),
    q_max=np.array([2.0, 2.0]),
    qd_max=np.array([1.0, 2.0]),
    qdd_max=np.array([11.0, 11.0]),
)


def series(n: int = 100):
    """A quiet run of n ticks: small errors, no held tick, a constant command well inside the
    limits, tracked."""
    qdot = np.full((n, 2), 0.01)
    return {
        "tip_err": np.full(n, 0.5),
        "rcm_err": np.full(n, 0.1),
        "held": np.zeros(n, bool),
        "torque_saturated": np.zeros(n, bool),
        "q": np.zeros((n, 2)),
        "qdot": qdot.copy(),
        "qdot_cmd": qdot,
        "limits": LIMITS,
        "dt": DT,
    }


def summary_of(s: dict, **thresholds) -> dict:
    """The safety keys with the metric keys the warnings quote (as a run's summary has them)."""
    return {
        **safety_metrics(**s, **thresholds),
        "backend": "x",
        "tip_max_mm": float(s["tip_err"].max()),
        "rcm_max_mm": float(s["rcm_err"].max()),
    }


def test_a_quiet_run_is_safe_and_its_keys_are_the_documented_ones():
    out = safety_metrics(**series())
    assert set(out) == set(SAFETY_KEYS)
    assert out["safe"] is True
    assert out["rcm_breach_s"] == 0.0 and out["rcm_breach_first_s"] is None
    assert out["held_ticks"] == 0 and out["torque_saturated_ticks"] == 0
    assert out["command_violations"] == out["measured_violations"] == out["limit_violations"] == 0
    assert out["accel_max"] == 0.01 / DT  # the first tick starts from rest
    assert out["accel_max_ratio"] == pytest.approx(10.0 / 11.0) and out["accel_violations"] == 0
    assert out["measured_limit_pct"] == 1.0
    assert warnings_of(summary_of(series())) == []


def test_breaches_are_timed_from_their_first_tick():
    s = series()
    s["rcm_err"][30:45] = 2.5  # 15 ticks above 1 mm from t = 0.030 s
    s["tip_err"][10:12] = 6.0  # 2 ticks above 5 mm
    s["held"][50] = True
    s["qdot_cmd"][70:73, 1] = 2.1  # joint 2 commanded 0.1 rad/s beyond its 2 rad/s
    s["torque_saturated"][[5, 6, 90]] = True
    out = safety_metrics(**s)
    assert out["rcm_breach_s"] == 15 * DT and out["rcm_breach_first_s"] == 0.030
    assert out["tip_breach_s"] == 2 * DT and out["tip_breach_first_s"] == 0.010
    assert out["held_ticks"] == 1 and out["held_first_s"] == 0.050
    assert out["command_violations"] == 3 and out["command_violation_first_s"] == 0.070
    assert out["command_excess_max"] == pytest.approx(0.1)
    assert out["torque_saturated_ticks"] == 3
    assert out["safe"] is False
    lines = warnings_of({**summary_of(s), "first_failure": "primal infeasible (t = 0.050 s)"})
    assert [n.unsafe for n in lines] == [True, True, True, False, False]
    assert lines[0].text.startswith(
        "RCM error above 1 mm for 0.015 s from t = 0.030 s (max 2.5 mm)"
    )
    assert "1 tick held" in lines[1].text and "primal infeasible" in lines[1].text
    assert lines[2].text.startswith(
        "3 ticks with a command beyond a joint limit from t = 0.070 s (worst excess 0.1"
    )
    assert lines[2].text.endswith("the controller's")
    assert lines[3].text.startswith("tip error above 5 mm for 0.002 s from t = 0.010 s (max 6 mm)")
    assert lines[4].text.startswith(
        "commanded acceleration above the robot's limit on 2 ticks from t = 0.070 s"
    )


def test_each_breach_alone_makes_a_run_unsafe_but_a_tip_breach_does_not():
    for key, index, value in (
        ("rcm_err", 40, 1.01),
        ("held", 99, True),
        ("qdot_cmd", (40, 0), 1.0 + 2e-6),
    ):
        s = series()
        s[key][index] = value
        assert safety_metrics(**s)["safe"] is False, key
    s = series()
    s["tip_err"][:] = 50.0
    assert safety_metrics(**s)["safe"] is True


def test_thresholds_come_from_the_scenario():
    s = series()
    s["rcm_err"][:] = 0.8
    assert safety_metrics(**s)["safe"] is True
    strict = safety_metrics(**s, rcm_mm=0.5)
    assert (
        strict["safe"] is False
        and strict["rcm_breach_s"] == 100 * DT
        and strict["rcm_safety_mm"] == 0.5
    )


def test_the_rcm_threshold_counts_beyond_the_formulations_radius():
    """``vfi`` (radius r): a breach is an error above r + rcm_mm, the key ``rcm_safety_mm``."""
    assert rcm_threshold(1.0) == 1.0 and rcm_threshold(1.0, 0.5) == 1.5
    s = series()
    s["rcm_err"][:] = 1.8  # within r = 1 mm + 1 mm, beyond 1 mm
    assert safety_metrics(**s)["safe"] is False
    tolerant = safety_metrics(**s, rcm_radius_mm=1.0)
    assert tolerant["safe"] is True and tolerant["rcm_breach_s"] == 0.0
    assert (tolerant["rcm_safety_mm"], tolerant["rcm_radius_mm"]) == (2.0, 1.0)
    s["rcm_err"][50:] = 2.1
    breached = safety_metrics(**s, rcm_radius_mm=1.0)
    assert breached["safe"] is False and breached["rcm_breach_first_s"] == 50 * DT
    assert "above 2 mm" in warnings_of(summary_of(s, rcm_radius_mm=1.0))[0].text


def test_command_acceleration_is_the_largest_joint_change_per_second():
    qdot = np.array([[0.0, 0.1], [0.02, 0.1], [0.02, -0.1]])
    np.testing.assert_allclose(command_acceleration(qdot, 0.01), [10.0, 2.0, 20.0])


# ---------------------------------------------------- the command's limits against the plant's


def test_a_measured_overshoot_of_002_percent_is_the_plants_not_a_violation():
    """The fast-circle case of issue 21: commands at the limit, MuJoCo's speed 4e-4 rad/s
    (0.02 %) beyond it on 128 ticks."""
    s = series(400)
    s["qdot_cmd"][:, 1] = np.minimum(
        np.arange(400) * 11.0 * DT, 2.0
    )  # ramps at 11 rad/s^2 to the 2 rad/s limit
    s["qdot"][:, 1] = s["qdot_cmd"][:, 1]
    s["qdot"][200:328, 1] = 2.0 + 4e-4
    out = safety_metrics(**s)
    assert out["command_violations"] == 0 and out["accel_violations"] == 0
    assert out["measured_violations"] == 0 and out["limit_violations"] == 0 and out["safe"] is True
    assert out["measured_excess_max"] == pytest.approx(4e-4) and out[
        "measured_excess_pct"
    ] == pytest.approx(0.02)
    assert out["limit_violation_max"] == pytest.approx(
        4e-4
    )  # the worst raw excess, within tolerance or not


def test_a_command_beyond_the_limit_is_a_violation_whatever_the_plant_does():
    s = series()
    s["qdot_cmd"][60, 0] = (
        -1.0 - 2 * COMMAND_TOLERANCE
    )  # the plant did not follow: measured stays at 0.01
    out = safety_metrics(**s)
    assert (
        out["command_violations"] == 1 and out["measured_violations"] == 0 and out["safe"] is False
    )
    assert out["limit_violations"] == 1 and out["limit_violation_first_s"] == 0.060
    s["qdot_cmd"][60, 0] = -1.0 - 0.5 * COMMAND_TOLERANCE  # a solver's rounding at an active bound
    assert safety_metrics(**s)["command_violations"] == 0


def test_the_commanded_motion_is_checked_against_the_position_limits():
    """Crossing a limit within the period is the command's; a joint the plant carried out is
    not, unless the command pushes it further."""
    q = np.array([[1.9995, 0.0], [2.01, 0.0], [2.01, 0.0], [-0.9995, 0.0]])
    qdot = np.array(
        [[1.0, 0.0], [-0.5, 0.0], [0.5, 0.0], [-0.2, 0.0]]
    )  # crosses, comes back, pushes out, stays in
    np.testing.assert_allclose(command_excess(q, qdot, LIMITS, DT)[[0, 2]], [5e-4, 5e-4], rtol=1e-9)
    assert command_excess(q, qdot, LIMITS, DT)[1] < 0 and command_excess(q, qdot, LIMITS, DT)[3] < 0


def test_the_measured_tolerance_is_relative_to_each_limit():
    """1 % of joint 1's 1 rad/s is 0.01 rad/s, of joint 2's 2 rad/s 0.02 rad/s, of an angle's
    3 rad range 0.03 rad."""
    s = series()
    s["qdot"][10, 0] = 1.0099
    s["qdot"][11, 1] = -2.0199
    s["q"][12, 0] = -1.0299
    assert safety_metrics(**s)["measured_violations"] == 0
    s["qdot"][20, 0] = 1.0101
    s["qdot"][21, 1] = 2.0201
    s["q"][22, 1] = -1.0301
    out = safety_metrics(**s)
    assert out["measured_violations"] == 3 and out["measured_violation_first_s"] == 0.020
    assert out["measured_excess_max"] == pytest.approx(0.0301) and out[
        "measured_excess_pct"
    ] == pytest.approx(1.01)
    assert (
        out["safe"] is True and out["command_violations"] == 0
    )  # the plant's: the commands stayed inside
    assert safety_metrics(**s, measured_limit_pct=2.0)["measured_violations"] == 0
    absolute, relative = measured_excess(s["q"][20:23], s["qdot"][20:23], LIMITS)
    np.testing.assert_allclose(absolute, [0.0101, 0.0201, 0.0301], rtol=1e-9)
    np.testing.assert_allclose(relative, [0.0101, 0.01005, 0.0301 / 3], rtol=1e-9)


def test_a_measured_overshoot_beyond_the_tolerance_is_warned_as_the_plants():
    s = series()
    s["qdot"][30:35, 1] = 2.1  # 5 % beyond joint 2's limit, commands inside every limit
    s["torque_saturated"][30:35] = True
    summary = summary_of(s)
    (line,) = warnings_of(summary)
    assert not line.unsafe and summary["safe"] is True
    assert line.text.startswith(
        "measured joint state beyond a limit by more than 1 % on 5 ticks from t = 0.030 s "
        "(worst 5 %, 0.1 rad/s or rad): the plant's overshoot, the commands within every limit"
    )
    assert line.text.endswith("the run is not unsafe for it")


# ---------------------------------------------------------------- tip and acceleration


def test_a_lagging_tip_is_warned_but_not_unsafe():
    s = series(5000)
    s["tip_err"][160:4360] = np.linspace(6.0, 65.0, 4200)
    summary = summary_of(s)
    (line,) = warnings_of(summary)
    assert summary["safe"] is True and not line.unsafe
    assert line.text == (
        "tip error above 5 mm for 4.200 s from t = 0.160 s (max 65 mm): the tip lags, "
        "the run is not unsafe for it"
    )
    assert "tip error above 10 mm" in warnings_of(summary_of(s, tip_mm=10.0))[0].text


def test_an_acceleration_beyond_the_robots_limit_is_flagged():
    s = series()
    s["qdot_cmd"][50:, 0] = 0.05  # a step of 0.04 rad/s in 1 ms: 40 rad/s^2 against 11
    out = summary_of(s)
    assert (
        out["accel_violations"] == 1
        and out["accel_violation_first_s"] == 0.050
        and out["safe"] is True
    )
    assert out["accel_max"] == pytest.approx(40.0) and out["accel_max_ratio"] == pytest.approx(
        40.0 / 11.0
    )
    (line,) = warnings_of(out)
    assert not line.unsafe and line.text.startswith(
        "commanded acceleration above the robot's limit on 1 tick from t = 0.050 s "
        "(max 40 rad/s^2, 3.64x"
    )
    s["qdot_cmd"][50:, 0] = (
        0.01 + 11.0 * DT + 0.5 * COMMAND_TOLERANCE
    )  # at the bound, within the solver's rounding
    assert safety_metrics(**s)["accel_violations"] == 0


def test_a_hold_and_a_robot_without_acceleration_limits_are_not_acceleration_violations():
    s = series()
    s["qdot_cmd"][:, 1] = np.minimum(np.arange(100) * 0.01, 0.5)  # 10 rad/s^2 up to 0.5 rad/s
    s["held"][99] = True
    s["qdot_cmd"][99] = (
        0.0  # the harness's hold: 0.5 rad/s to rest in a tick, counted in held_ticks
    )
    out = safety_metrics(**s)
    assert (
        out["accel_violations"] == 0
        and out["accel_max"] == pytest.approx(10.0)
        and out["held_ticks"] == 1
    )
    s["held"][99] = False  # a controller's own stop is an acceleration beyond the limit
    assert safety_metrics(**s)["accel_violations"] == 1
    s["limits"] = JointLimits(LIMITS.q_min, LIMITS.q_max, LIMITS.qd_max, np.full(2, np.inf))
    out = safety_metrics(**s)
    assert (
        out["accel_violations"] == 0
        and out["accel_max_ratio"] is None
        and out["accel_max"] == pytest.approx(500.0)
    )


def test_old_summaries_give_their_old_lines():
    """A summary written before the command and the plant were told apart: its
    limit_violations are the measured state's."""
    old = {
        "backend": "x",
        "safe": False,
        "limit_violations": 128,
        "limit_violation_max": 4e-4,
        "limit_violation_first_s": 0.5,
        "rcm_breach_s": 0.0,
        "held_ticks": 0,
    }
    (line,) = warnings_of(old)
    assert line.unsafe and line.text.startswith(
        "128 ticks beyond a joint limit from t = 0.500 s (worst excess 0.0004 rad/s or rad;"
    )
    assert warnings_of({"backend": "x", "limit_violations": 3})[0].text.startswith(
        "3 ticks beyond a joint limit ("
    )
