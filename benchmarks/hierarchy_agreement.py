"""How close DAQP's hierarchical QP (``daqp-hqp``) comes to the cascade ``lex:daqp-native``.

Measured per ``rho_soft``.

Along a closed loop of the cascade (preset ``high``) on each scenario, every
instance is solved again by ``daqp.solve`` with the hierarchy's data
(``qpbench.backends.hierarchy``) at several values of DAQP's ``rho_soft``; printed per
scenario and value: the median and largest |dqdot| (rad/s), DAQP's exit flags
and the ticks whose tip residual is worse than the cascade's by more than
1e-6.  Then, on two scenarios, what a persistent warm-started ``daqp.Model``
gains over cold ``daqp.solve`` (iterations, DAQP's own time).  The tables of
``docs/backends.md`` ("the strict priorities in one DAQP call") come from it::

    python benchmarks/hierarchy_agreement.py            # about 4 min on 2 cores
    python benchmarks/hierarchy_agreement.py --ticks 500 --scenarios fast
"""

from __future__ import annotations

import argparse
from importlib import metadata

import daqp
import numpy as np

import qpbench
from qpbench.backends import hierarchy
from qpbench.sim.harness import simulate
from qpbench.experiments.environment import cpu_model
from qpbench.sim.plants import make_plant

RHO_SOFT = (1e-6, 1e-7, 1e-8, 1e-9)
SCENARIOS = (
    "fast",
    "unreachable",
    "start_moving",
    "sinusoid",
    "near_limit",
    "singular",
    "noise",
    "random_start:1",
    "random_start:2",
    "random_start:3",
)


def reference_states(spec: str, ticks: int) -> tuple[qpbench.Problem, list]:
    """The cascade's closed loop on ``spec``: its instances and steps.

    ``spec`` is ``name`` or ``name:seed``.
    """
    name, _, seed = spec.partition(":")
    problem = qpbench.load_problem(name, seed=int(seed or 0))
    cascade = qpbench.backend("lex:daqp-native", preset="high")
    states, solve = [], cascade.solve

    def spy(inst, dt):
        step = solve(inst, dt)
        states.append((inst, step))
        return step

    cascade.solve = spy
    simulate(problem, cascade, make_plant("dynamic", problem), ticks)
    return problem, states


def agreement(problem: qpbench.Problem, states: list, rho: float) -> str:
    """One line: |dqdot| median and max, exit flags, ticks with a worse tip residual."""
    backend = qpbench.backend("daqp-hqp")
    backend.reset(problem, problem.q0)
    diffs, flags, worse = [], {}, 0
    for inst, reference in states:
        H, f, A, b, lo, hi = backend.levels(inst)
        data = hierarchy.daqp_data(H, f, A, b, lo, hi)
        x, _, flag, _ = daqp.solve(
            *data[:5], np.zeros(data.bupper.size, dtype=np.intc), data.break_points, rho_soft=rho
        )
        flags[flag] = flags.get(flag, 0) + 1
        diffs.append(float(np.abs(x - reference.qdot).max()))
        worse += hierarchy.task_residuals(A, b, x)[0] > reference.info["tip_residual"] + 1e-6
    return (
        f"rho_soft {rho:g}: |dqdot| median {np.median(diffs):.1e} max {max(diffs):.1e}; "
        f"exit flags {dict(sorted(flags.items()))}; worse tip {worse}"
    )


def warm_start(name: str, ticks: int) -> str:
    """Cold ``daqp.solve`` against a persistent ``daqp.Model``.

    Along ``daqp-hqp``'s own closed loop.
    """
    problem = qpbench.load_problem(name, formulation="hierarchy")
    backend = qpbench.backend("daqp-hqp")
    states, solve = [], backend.solve
    backend.solve = lambda inst, dt: states.append(inst) or solve(inst, dt)
    simulate(problem, backend, make_plant("dynamic", problem), ticks)
    model, cold, warm = None, [], []
    for inst in states:
        data = hierarchy.daqp_data(*backend.levels(inst))
        sense = np.zeros(data.bupper.size, dtype=np.intc)
        _, _, _, info = daqp.solve(*data[:5], sense, data.break_points, **hierarchy.DAQP_TUNED)
        cold.append((info["iterations"], 1e6 * (info["setup_time"] + info["solve_time"])))
        if model is None:
            model = daqp.Model()
            model.settings = dict(hierarchy.DAQP_TUNED)
            model.setup(*data[:5], sense.copy(), data.break_points)
        else:
            model.update(H=data.H, f=data.f, A=data.A, bupper=data.bupper, blower=data.blower)
        _, _, _, info = model.solve()
        warm.append((info["iterations"], 1e6 * info["solve_time"]))
    (ci, cu), (wi, wu) = np.median(cold, axis=0), np.median(warm, axis=0)
    return (
        f"{name}: iterations median cold {ci:g}, warm {wi:g}; DAQP us median cold {cu:.2f}, warm "
        f"{wu:.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2500)
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    args = parser.parse_args()
    print(f"CPU: {cpu_model()}; daqp {metadata.version('daqp')}")
    for spec in args.scenarios.split(","):
        problem, states = reference_states(spec, args.ticks)
        for rho in RHO_SOFT:
            print(f"{spec}: {agreement(problem, states, rho)}", flush=True)
    for name in ("sinusoid", "fast"):
        print(warm_start(name, min(args.ticks, 2000)), flush=True)


if __name__ == "__main__":
    main()
