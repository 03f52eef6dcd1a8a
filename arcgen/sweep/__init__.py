"""Monte-Carlo robustness sweeps of the simulated rig on Dask, and gain tuning over them.

Modules: `distributions` (the `--vary NAME=DIST` texts; the NAMEs are `arcgen.sim.rig`'s),
`draws` (draw k's parameters and noise seed from (seed, k) alone), `loop` (the closed loop of one batch, keeping only what the metrics need), `batch` (one batch
of draws as one vectorised simulation: the unit of work of a Dask task), `execute` (schedulers:
synchronous, threads, processes, a `distributed.LocalCluster`, or a running `dask scheduler`),
`sweep` (a whole sweep), `outputs` (runs.csv, summary.json), `figures`, `report`, `tune`
(a scipy optimiser over log-gains, each candidate a sweep; the gains go into the model file's own
text through arcgen.hydraulics.model_text). The commands are arcgen.cli.sweep's.
"""
