"""The timing case of `arcgen identify`: seven logs of 15-27 s at 1 kHz from a simulated rig.

    .venv/bin/python examples/identify/timing.py [OUT_DIR]

Simulates the rig of the tests' `identify_rig` (seed 4, logged at 1 kHz with 5 % jitter), writes
the logs, runs `arcgen identify ... --report` on them and prints the wall time of each part and the
error of each estimate against the rig's truth. Not part of `make test` (it takes about a minute).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from identify_rig import chirp, moves, pulses, random_rig, record, truth, write_log  # noqa: E402

from arcgen.hydraulics.model import load_model  # noqa: E402

MODEL = ROOT / "examples" / "identify" / "arm.yaml"


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    rig = random_rig(4)
    rig = dataclasses.replace(rig, rate=1000.0, jitter=0.05, plant=dataclasses.replace(rig.plant, substeps=2))
    programs = [moves("m05", 0.05, 0.5, positions=(-0.15, 0.15, -0.15, 0.15), dwell=0.3),
                moves("m10", 0.1, 1.0, positions=(-0.15, 0.15, -0.15, 0.15, -0.15, 0.15), dwell=1.0),
                moves("m20", 0.2, 2.0, positions=(-0.15, 0.15) * 5, dwell=0.8),
                moves("m30", 0.3, 3.0, positions=(-0.15, 0.15) * 6, dwell=1.0),
                chirp("chirp", 15.0), pulses("pulses", 15.0),
                moves("m15", 0.15, 3.0, positions=(-0.1, 0.1) * 6, dwell=1.0)]
    geometry = load_model(MODEL, allow_identify=True).plant
    mark = time.perf_counter()
    logs = [write_log(out / f"{p.name}.csv", c) for p, c in zip(programs, record(rig, geometry, programs))]
    print(f"rig: {len(logs)} logs of {', '.join(f'{p.duration:.1f}' for p in programs)} s "
          f"simulated in {time.perf_counter() - mark:.1f} s")
    identified = out / "arm_identified.yaml"
    mark = time.perf_counter()
    subprocess.run([str(Path(sys.executable).parent / "arcgen"), "identify", str(MODEL), *map(str, logs),
                    "--out", str(identified), "--report", str(out / "report")], check=True)
    print(f"arcgen identify: {time.perf_counter() - mark:.1f} s wall")
    plant = load_model(identified).plant
    true = truth(rig)
    for key in ("kq1", "kq2", "beta_e", "m", "b", "Fc"):
        print(f"  {key}: {getattr(plant, key):.5g} (true {true[key]:.5g}, {100 * (getattr(plant, key) / true[key] - 1):+.1f} %)")
    print(f"  valve: {plant.valve_bandwidth:.3g} Hz (true {true['valve_hz']:.3g} Hz)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("identify_timing"))
