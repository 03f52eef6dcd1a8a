"""`arcgen identify`: rig logs to a model file (the paper's system identification, §4).

Modules, in the order the command uses them: `logs` (read and check the CSV logs), `signals`
(uniform grid, Savitzky-Golay smoothing differentiator), `segments` (which samples carry
information about which parameter), `equation_error` (linear least squares on (1)-(3)),
`output_error` (simulating the measured runs, all parameters at once), `excitation` (a parameter
the logs cannot identify is refused), `rewrite` (the model file with the estimates in place),
`report` and `figures` (`--report DIR`), `plan` (`--plan`: reference trajectories to record) and
`cli`.
"""
