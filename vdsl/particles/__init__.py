"""Particles: sets of points with attributes, and appendix A's child algorithms (docs/particles.md).

`random.py` (counter-based per-child random numbers), `expr.py` (attribute expressions over
NumPy arrays), `methods.py` (the algorithms, vectorised over guides), `build.py` (declarations ->
attribute tables: files, Python arrays, children).
"""
