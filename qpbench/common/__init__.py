"""What every layer shares: atomic result files and JSON (:mod:`.files`), one clock (:mod:`.timing`).

The bottom layer: it imports nothing of qpbench.  Everything above may import it.
"""
