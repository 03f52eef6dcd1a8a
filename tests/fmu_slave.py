"""An FMU's co-simulation slave, instantiated and initialised at t = 0 (FMPy), for the tests that step one."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def start_slave(path: Path, name: str) -> tuple[Any, Any]:
    """(the slave, its model description) of the FMU at `path`, FMI 2 or 3 as the FMU declares, out of
    initialisation mode; `name` is the instance's."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    description = read_model_description(str(path))
    version = int(description.fmiVersion[0])
    fmu = (FMU2Slave if version == 2 else FMU3Slave)(
        guid=description.guid, unzipDirectory=extract(str(path)),
        modelIdentifier=description.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    if version == 2:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    else:
        fmu.enterInitializationMode(startTime=0.0)
    fmu.exitInitializationMode()
    return fmu, description
