"""``python -m qpbench.cli``: the ``qpbench`` command."""

import sys

from qpbench.cli import main

sys.exit(main())
