"""The plants' names and the stiff plant's stiffness, for the options of the command line.

Light on purpose: ``qpbench --help`` imports this and never MuJoCo (issue 24).
:data:`qpbench.sim.plants.PLANTS` maps the same names to the plants
(``tests/integration/test_cli_start.py`` checks that they agree).
"""

from __future__ import annotations

#: The plant names of ``--plant`` and ``qpbench.run(plant=...)``, the default first.
PLANT_NAMES = ("dynamic", "kinematic", "stiff")
#: Joint stiffness (Nm/rad, every joint) of the ``stiff`` plant: the largest the LWR4+'s joint
#: impedance controller accepts (``max_stiffness`` of the CentroEPiaggio ``kuka_lwr.urdf.xacro``,
#: the range of its FRI stiffness command; ``docs/harness.md``, *Stiff plant*).
STIFF_KP = 5000.0
