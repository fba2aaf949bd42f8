"""Backend plugins, one module per file, installed as ``qpbench.solvers``.

See ``docs/adding-a-backend.md``.

Each module declares ``PROVIDES`` (and optionally ``ALIASES``) as literals and
defines ``BACKENDS``; :mod:`qpbench.backends.registry` reads the declarations
without importing, then imports each module.  A plugin imports
:mod:`qpbench.backends` and :mod:`qpbench.model`, never another plugin.
"""
