"""``python -m qpbench.cli``: the ``qpbench`` command."""

from qpbench.cli import main

main()  # click exits with the command's status
