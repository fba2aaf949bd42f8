"""Safety metrics on hand-built series, and the warnings they raise (qpbench.safety, docs/harness.md)."""

from __future__ import annotations

import numpy as np

from qpbench.safety import SAFETY_KEYS, command_acceleration, safety_metrics, warnings_of

DT = 0.001


def series(n: int = 100):
    """A quiet run of n ticks: small errors, no held tick, no violation, a constant command."""
    return {
        "tip_err": np.full(n, 0.5), "rcm_err": np.full(n, 0.1), "held": np.zeros(n, bool),
        "violations": np.zeros(n, bool), "torque_saturated": np.zeros(n, bool), "qdot_cmd": np.full((n, 2), 0.01),
        "dt": DT,
    }


def test_a_quiet_run_is_safe_and_its_keys_are_the_documented_ones():
    out = safety_metrics(**series())
    assert set(out) == set(SAFETY_KEYS)
    assert out["safe"] is True
    assert out["rcm_breach_s"] == 0.0 and out["rcm_breach_first_s"] is None
    assert out["held_ticks"] == 0 and out["torque_saturated_ticks"] == 0
    assert out["accel_max"] == 0.01 / DT  # the first tick starts from rest
    assert warnings_of({**out, "rcm_max_mm": 0.1, "limit_violations": 0}) == []


def test_breaches_are_timed_from_their_first_tick():
    s = series()
    s["rcm_err"][30:45] = 2.5  # 15 ticks above 1 mm from t = 0.030 s
    s["tip_err"][10:12] = 6.0  # 2 ticks above 5 mm
    s["held"][50] = True
    s["violations"][70:73] = True
    s["torque_saturated"][[5, 6, 90]] = True
    out = safety_metrics(**s)
    assert out["rcm_breach_s"] == 15 * DT and out["rcm_breach_first_s"] == 0.030
    assert out["tip_breach_s"] == 2 * DT and out["tip_breach_first_s"] == 0.010
    assert out["held_ticks"] == 1 and out["held_first_s"] == 0.050
    assert out["limit_violation_first_s"] == 0.070
    assert out["torque_saturated_ticks"] == 3
    assert out["safe"] is False
    summary = {**out, "backend": "x", "rcm_max_mm": 2.5, "limit_violations": 3, "limit_violation_max": 0.02,
               "first_failure": "primal infeasible (t = 0.050 s)"}
    lines = warnings_of(summary)
    assert len(lines) == 3
    assert lines[0].startswith("RCM error above 1 mm for 0.015 s from t = 0.030 s (max 2.5 mm)")
    assert "1 ticks held" in lines[1] and "primal infeasible" in lines[1]
    assert "3 ticks beyond a joint limit from t = 0.070 s" in lines[2]


def test_each_breach_alone_makes_a_run_unsafe_but_a_tip_breach_does_not():
    for key, value in (("rcm_err", 1.01), ("violations", True)):
        s = series()
        s[key][40] = value
        assert safety_metrics(**s)["safe"] is False, key
    s = series()
    s["tip_err"][:] = 50.0
    assert safety_metrics(**s)["safe"] is True
    s = series()
    s["held"][99] = True
    assert safety_metrics(**s)["safe"] is False


def test_thresholds_come_from_the_scenario():
    s = series()
    s["rcm_err"][:] = 0.8
    assert safety_metrics(**s)["safe"] is True
    strict = safety_metrics(**s, rcm_mm=0.5)
    assert strict["safe"] is False and strict["rcm_breach_s"] == 100 * DT and strict["rcm_safety_mm"] == 0.5


def test_command_acceleration_is_the_largest_joint_change_per_second():
    qdot = np.array([[0.0, 0.1], [0.02, 0.1], [0.02, -0.1]])
    np.testing.assert_allclose(command_acceleration(qdot, 0.01), [10.0, 2.0, 20.0])
