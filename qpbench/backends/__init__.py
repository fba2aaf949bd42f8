"""The backends: one interface for every way of solving (22), and what solver plugins share.

:class:`.base.Backend` (``reset``, ``step``, ``tick``) and its
:class:`.base.StepResult`; the registry of plugins (:mod:`.registry`: the
modules of ``qpbench.solvers`` and the ``qpbench.backends`` entry points);
accuracy presets and each solver's tolerance keywords (:mod:`.presets`); the
status rule of a QP answer (:mod:`.solution`); persistent QP solvers
(:mod:`.persistent`, :mod:`.sparsity`), neural dynamics (:mod:`.neural`), the
strict hierarchy (:mod:`.lexicographic`, :mod:`.hierarchy`) and the compiled
ticks (:mod:`.compiled_tick`, :mod:`.compiled`, :mod:`.controller`).

Layer: above :mod:`qpbench.model`; imports model and common only.  The solver
plugins (``solvers/``, installed as ``qpbench.solvers``) build on it.
"""
