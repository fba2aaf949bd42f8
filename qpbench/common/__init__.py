"""What every layer shares: atomic result files and JSON, one clock.

Files and JSON: :mod:`.files`; the clock: :mod:`.timing`.

The bottom layer: it imports nothing of qpbench.  Everything above may import it.
"""
