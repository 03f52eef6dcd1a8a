"""Closed-loop simulation of the generated controllers against a nonlinear cylinder.

Modules: `trajectory` (references), `plant` (the true cylinder, (1)–(3)), `sensors`,
`controllers` (generated ARC/DRC through `arcgen.load`), `pid` (the PIV&F motion controller),
`tuning` (its gains), `closed_loop` (the sampled loop), `experiments` (the paper's §4),
`figures`, `report` and `cli` (`arcgen sim`).
"""
