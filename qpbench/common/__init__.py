"""What every layer shares: atomic result files and JSON, one clock, the words of verdicts.

Files, JSON and CSV: :mod:`.files`; the clock: :mod:`.timing`; the words of every verdict
(safe/UNSAFE, not converged, agree/disagree/not judged): :mod:`.verdicts`.

The bottom layer: it imports nothing of qpbench.  Everything above may import it.
"""
