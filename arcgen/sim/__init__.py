"""Closed-loop simulation of the generated controllers against a nonlinear cylinder."""
