"""The shipped robots: URDFs, robot data (``*.toml``), their generators and what those share.

What the generators share: ``urdf``, ``gains``.

``docs/robots.md``.  Used to regenerate the models, not at run time (a run reads the URDF and the
TOML).
"""
