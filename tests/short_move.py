"""A short reference trajectory for tests that simulate whole experiments."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_move_csv(path: Path) -> Path:
    """A 20 mm move in 0.5 s, then 0.3 s at rest (columns t, x)."""
    t = np.arange(801) * 1e-3
    x = 0.01 * (1.0 - np.cos(np.pi * np.minimum(t, 0.5) / 0.5))
    path.write_text("t,x\n" + "".join(f"{a:.3f},{b:.9f}\n" for a, b in zip(t, x)), encoding="utf-8")
    return path
