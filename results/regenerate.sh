#!/usr/bin/env bash
# Regenerate every committed reference result, then the README's recommendation table
# (about 2.5 hours on a shared 2-core AMD EPYC VM; the sweeps take most of it):
#   bash results/regenerate.sh
# The result folders keep what the report needs: compare folders whole; stress folders
# without their series and report.html; sweep folders without runs/ (prune_* below).
set -euo pipefail
cd "$(dirname "$0")/.."
C="--solvers all --jobs 1 --series-every 10 --mu-gain all --rerun"
qpbench compare sinusoid $C --out results/sinusoid-projected
qpbench compare sinusoid $C --formulation paper --out results/sinusoid-paper
qpbench compare circle $C --out results/circle-projected
qpbench compare sinusoid_offset $C --out results/sinusoid_offset-projected
# vfi: the QP backends (the backends of equality tasks refuse it)
qpbench compare sinusoid --solvers daqp-native,daqp-compiled,osqp-native,proxsuite-native,clarabel-native,qpsolvers:daqp,qpsolvers:osqp,qpsolvers:proxqp,qpsolvers:clarabel,qpsolvers:piqp,qpsolvers:quadprog --jobs 1 --series-every 10 --formulation vfi --out results/sinusoid-vfi --mu-gain all --rerun
qpbench bench sinusoid --instances 200 --out results/bench-sinusoid

# per-tick timings, one file per formulation (what the recommendation reads)
COLUMNS=160 qpbench perf sinusoid --ticks 2000 --json results/perf-sinusoid.json | tee results/perf-sinusoid.txt
qpbench perf sinusoid --formulation hierarchy --solvers daqp-hqp-compiled,daqp-hqp --ticks 2000 --json results/perf-sinusoid-hierarchy.json
qpbench perf sinusoid --formulation soft --solvers daqp-native,daqp-compiled,daqp-hqp-compiled,lex:daqp-native --ticks 2000 --json results/perf-sinusoid-soft.json
qpbench perf sinusoid --formulation vfi --solvers daqp-native,daqp-compiled --ticks 2000 --json results/perf-sinusoid-vfi.json

# the stress suite in projected, soft, hierarchy and vfi, with the plant floors (about 35 minutes)
qpbench stress --solvers daqp-native,daqp-compiled,daqp-hqp,daqp-hqp-compiled,lex:daqp-native,osqp-native,proxsuite-native,clarabel-native,qpsolvers:daqp,nullspace,vprnn,rnn --out results/stress --jobs 1 --series-every 50 --rerun
for d in results/stress/*/; do rm -rf "$d"series "$d"report.html "$d"fig4_trajectory.png "$d"fig8_joint_angles.png "$d"latency.png "$d"pareto.png; done
qpbench report results/stress

# 1000 random starts per controller (about 10 to 20 minutes each on one core)
S="qpbench sweep random_start --seeds 1000 --duration 5 --workers 1"
$S --solvers daqp-hqp-compiled,daqp-hqp --formulation hierarchy --out results/sweep-random_start-hierarchy
$S --solvers daqp-native --formulation soft --out results/sweep-random_start-soft
$S --solvers daqp-native --formulation vfi --out results/sweep-random_start-vfi
$S --solvers daqp-compiled --out results/sweep-random_start-compiled
$S --solvers daqp-native,vprnn,nullspace --out results/sweep-random_start
qpbench sweep random_start --seeds 200 --duration 5 --workers 1 --solvers lex:daqp-native --out results/sweep-random_start
rm -rf results/sweep-random_start*/runs

python -m qpbench.report.recommendation README.md results
