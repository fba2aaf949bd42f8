#!/usr/bin/env bash
# Regenerate every committed reference result (about 20 minutes on 2 cores):
#   bash results/regenerate.sh
set -euo pipefail
cd "$(dirname "$0")/.."
qpbench compare sinusoid --solvers all --jobs 1 --series-every 10 --out results/sinusoid-projected --mu-gain all --rerun
qpbench compare sinusoid --solvers all --jobs 1 --series-every 10 --formulation paper --out results/sinusoid-paper --mu-gain all --rerun
qpbench compare circle --solvers all --jobs 1 --series-every 10 --out results/circle-projected --mu-gain all --rerun
qpbench bench sinusoid --instances 200 --out results/bench-sinusoid
COLUMNS=160 qpbench perf sinusoid --ticks 2000 --json results/perf-sinusoid.json | tee results/perf-sinusoid.txt
qpbench compare sinusoid_offset --solvers all --jobs 1 --series-every 10 --out results/sinusoid_offset-projected --mu-gain all --rerun
# vfi: the QP backends (the backends of equality tasks refuse it) and rnn
qpbench compare sinusoid --solvers daqp-native,daqp-compiled,osqp-native,proxsuite-native,clarabel-native,qpsolvers:daqp,qpsolvers:osqp,qpsolvers:proxqp,qpsolvers:clarabel,qpsolvers:piqp,qpsolvers:quadprog --jobs 1 --series-every 10 --formulation vfi --out results/sinusoid-vfi --mu-gain all --rerun
