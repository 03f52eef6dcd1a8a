"""FMU target: the controller and the plant as FMI 2.0 / 3.0 Co-Simulation FMUs."""
