"""The Python backend: `<name>.py`, a scalar step on `math` and a batch step on numpy."""
