"""The problem: scenario files, robots, trajectories, plant effects, initial states, (22).

Also the kinematics.

A scenario file (:mod:`.scenario`, validated against :mod:`.schema`) names a
robot (:mod:`.robots`), a trocar, a desired trajectory (:mod:`.trajectories`),
the weights of (20)-(21), plant effects (:mod:`.effects`) and seeded starts
(:mod:`.initial`).  :func:`.problem.load_problem` builds the CasADi kinematics
(:mod:`.kinematics`) and the graph of (22) in every formulation (:mod:`.qp`),
compiled once (:mod:`.codegen`), into a :class:`.problem.Problem`, whose
``instance(q, t)`` is one :class:`.problem.Instance` of the QP per control tick.

Layer: the lowest but :mod:`qpbench.common`; imports nothing else of qpbench.
"""
