"""The FMUs under an FMI importer's and an attacker's calls: saved states, linking, step sizes, bounds.

- States (`fmi2SetFMUstate` / `fmi2DeSerializeFMUstate` and their FMI 3 names, through FMPy's
  low-level slaves): a state of another model (every arcgen controller's state has the same size),
  all-NaN bytes, a flipped byte, and bytes forged with a valid token and checksum but values outside
  the state's bounds are refused with fmiError and a logged message; a state saved before an error
  restores the instance after it (FMI 2.0 §2.1.3, FMI 3.0 the same).
- Linking: the sources of the controller, the plant and a second controller compile, with the
  standard `FMIx_FUNCTION_PREFIX`, into one program with the system C compiler; every external
  symbol carries its FMU's model identifier, and the program gives the same numbers as FMPy.
- Step size: a communication step of n·Ts runs the controller n times on held inputs
  (`simulate_fmu(output_interval=1e-3)` on a 0.5 ms controller); 1.5·Ts is refused with a message.
- Bounds: θ0, θ̂ and xv declare min/max, the plant FMU's default substeps is its header's, the
  binaries load on glibc's base symbol version, and `validate_fmu` finds no problem in any of them.
"""

from __future__ import annotations

import ctypes
import json
import platform
import re
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

import arcgen
from arcgen.codegen.backends.fmu.backend import C_FLAGS, VERSIONS, fmi_headers
from arcgen.targets.mcu.rows import COLUMNS, input_rows
from arcgen.hydraulics.pipeline import build
from arcgen.hydraulics.model import load_model
from arcgen.hydraulics.plantgen import build_plant

fmpy = pytest.importorskip("fmpy", reason="needs FMPy: pip install fmpy==0.3.32")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,  # noqa: E402
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "examples" / "swing_arm.yaml"
THETA = tuple(f"theta{i}" for i in range(1, 7))
TS = 1e-3  # swing_arm's sample period
FAST_TS = 5e-4  # fast_arm's

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (cc)")


# -- builds ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def specs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """swing_arm, and fast_arm: the same arm under another name with Ts = 0.5 ms."""
    text = MODEL.read_text()
    assert "name: swing_arm\n" in text and 'Ts: "1 ms"' in text
    fast = tmp_path_factory.mktemp("fast") / "fast_arm.yaml"
    fast.write_text(text.replace("name: swing_arm\n", "name: fast_arm\n")
                    .replace('Ts: "1 ms"', 'Ts: "0.5 ms"'))
    return {"swing_arm": load_model(MODEL), "fast_arm": load_model(fast)}


@pytest.fixture(scope="module")
def folders(specs, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], Path]:
    """(kind, FMI version) -> build folder holding <name>.fmu; kinds swing_arm, fast_arm, float
    (swing_arm in float), plant (swing_arm_plant)."""
    out = {}
    for version in VERSIONS:
        for name, spec in specs.items():
            out[name, version] = build(spec, tmp_path_factory.mktemp(f"{name}{version}"), fmu=version).path
        out["float", version] = build(specs["swing_arm"], tmp_path_factory.mktemp(f"float{version}"),
                                      precision="float", fmu=version).path
        out["plant", version] = build_plant(specs["swing_arm"], tmp_path_factory.mktemp(f"plant{version}"),
                                            fmu=version)
    return out


def fmu_path(folders, kind: str, version: int) -> Path:
    folder = folders[kind, version]
    return folder / f"{folder.name}.fmu"


# -- a low-level slave that keeps the FMU's log messages -----------------------------------------------


# instance name -> its messages (FMPy's FMI 2 logger proxy is one per process: one logger for all)
_LOGS: dict[str, list[str]] = {}
_NAMES = iter(range(1_000_000))


def _log_fmi2(env, instance, status, category, message) -> None:
    _LOGS[instance.decode()].append(message.decode())


class Slave:
    """FMPy's FMU2Slave / FMU3Slave with the log messages collected, and the calls these tests make."""

    def __init__(self, path: Path, name: str = "instance") -> None:
        description = read_model_description(str(path))
        self.version = int(description.fmiVersion[0])
        self.vr = {v.name: v.valueReference for v in description.modelVariables}
        name = f"{name}{next(_NAMES)}"
        self.messages = _LOGS[name] = []
        cls = FMU2Slave if self.version == 2 else FMU3Slave
        self.fmu = cls(guid=description.guid, unzipDirectory=extract(str(path)),
                       modelIdentifier=description.coSimulation.modelIdentifier, instanceName=name)
        if self.version == 2:
            from fmpy.logging import addLoggerProxy

            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(_log_fmi2)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
            addLoggerProxy(ctypes.byref(self.callbacks))  # formats the message's "%s" arguments
            self.fmu.instantiate(callbacks=self.callbacks)
        else:
            self.fmu.instantiate(logMessage=lambda env, status, category, message:
                                 self.messages.append(message.decode()))

    def initialize(self, **parameters: float) -> Slave:
        if self.version == 2:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=0.0)
        if parameters:
            self.set(list(parameters), list(parameters.values()))
        self.fmu.exitInitializationMode()
        return self

    def get(self, names) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs)

    def set(self, names, values) -> None:
        vrs = [self.vr[n] for n in names]
        (self.fmu.setReal if self.version == 2 else self.fmu.setFloat64)(vrs, [float(v) for v in values])

    def get_int(self, name: str) -> int:
        vrs = [self.vr[name]]
        return (self.fmu.getInteger(vrs) if self.version == 2 else self.fmu.getInt32(vrs))[0]

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(t, h)

    def save(self):
        return self.fmu.getFMUState()

    def serialize(self, state) -> bytes:
        return self.fmu.serializeFMUState(state)

    def deserialize(self, data: bytes):
        return self.fmu.deSerializeFMUstate(data) if self.version == 2 else self.fmu.deserializeFMUState(data)

    def restore(self, state) -> None:
        self.fmu.setFMUState(state)

    def refuses(self, call, *args) -> str:
        """Calls `call(*args)`, which must fail with fmiError; returns the message it logged."""
        before = len(self.messages)
        with pytest.raises(FMICallException) as failure:
            call(*args)
        assert failure.value.status == 3, failure.value  # fmi2Error / fmi3Error
        assert len(self.messages) > before, "refused without a logged message"
        return self.messages[-1]

    def close(self) -> None:
        self.fmu.freeInstance()


def _bits(value: float) -> str:
    return np.float64(value).tobytes().hex()


def _drive(slave: Slave, rows: np.ndarray, first: int, last: int, Ts: float) -> list[str]:
    """Rows first..last-1 applied one per step of Ts; xv, θ̂ and status after each, as bits."""
    out = []
    for k in range(first, last):
        slave.set(COLUMNS, rows[k])
        slave.step(k * Ts, Ts)
        out += [_bits(v) for v in slave.get(["xv", *THETA])] + [str(slave.get_int("status"))]
    return out


def _fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for byte in data:
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def _forge(serialized: bytes, old: float, new: float, occurrences: int = 1) -> bytes:
    """The serialized state with the first of the `occurrences` of the double `old` replaced by `new`
    and the checksum (the FNV-1a 64 of every byte before it, the last 8 bytes, see the FMI glue)
    recomputed: what an attacker who read the sources writes."""
    pattern = struct.pack("<d", old)
    assert serialized[:-8].count(pattern) == occurrences, "the value to replace must be found"
    body = serialized[:-8].replace(pattern, struct.pack("<d", new), 1)
    return body + struct.pack("<Q", _fnv1a64(body))


# -- item 8: saved states are checked ------------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_of_another_model_of_the_same_size_is_refused_in_memory_and_serialized(
        specs, folders, version: int) -> None:
    rows = input_rows(specs["swing_arm"])
    ours = Slave(fmu_path(folders, "swing_arm", version), "ours").initialize()
    other = Slave(fmu_path(folders, "fast_arm", version), "other").initialize()
    _drive(ours, rows, 0, 5, TS)
    _drive(other, rows, 0, 5, FAST_TS)
    own = ours.serialize(ours.save())
    foreign_state = other.save()
    foreign = other.serialize(foreign_state)
    assert len(foreign) == len(own)  # the size alone cannot tell them apart
    message = ours.refuses(ours.deserialize, foreign)
    assert "not a state of this FMU" in message, message
    message = ours.refuses(ours.restore, foreign_state)
    assert "not a state of this FMU" in message, message
    # nor a state of the same model from the FMU of the other FMI version
    twin = Slave(fmu_path(folders, "swing_arm", 5 - version), "twin").initialize()
    message = ours.refuses(ours.deserialize, twin.serialize(twin.save()))
    assert "not a state of this FMU" in message, message
    for slave in (ours, other, twin):
        slave.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_all_nan_bytes_a_flipped_byte_and_a_wrong_size_are_refused(specs, folders, version: int) -> None:
    rows = input_rows(specs["swing_arm"])
    slave = Slave(fmu_path(folders, "swing_arm", version)).initialize()
    _drive(slave, rows, 0, 5, TS)
    state = slave.save()
    in_memory = slave.save()  # a second copy, corrupted below where the FMU keeps it
    good = slave.serialize(state)
    assert len(good) % 8 == 0
    nan = np.full(len(good) // 8, np.nan).tobytes()
    assert "not a state of this FMU" in slave.refuses(slave.deserialize, nan)
    for position in (len(good) // 2, len(good) - 20):  # inside the variables, and near the end
        flipped = bytearray(good)
        flipped[position] ^= 0x40
        assert "checksum" in slave.refuses(slave.deserialize, bytes(flipped))
    assert "size" in slave.refuses(slave.deserialize, good[:-8])
    assert "size" in slave.refuses(slave.deserialize, good + b"\0" * 8)
    # the same through a state in memory: a byte flipped, then all NaN
    value = ctypes.c_ubyte.from_address(in_memory.value + len(good) // 2)
    value.value ^= 0x40
    assert "checksum" in slave.refuses(slave.restore, in_memory)
    ctypes.memmove(in_memory.value, nan, len(nan))
    assert "not a state of this FMU" in slave.refuses(slave.restore, in_memory)
    slave.fmu.freeFMUState(in_memory)
    # the refusals left the instance in its error state; its own state restores it, and replays
    slave.restore(slave.deserialize(good))
    first = _drive(slave, rows, 5, 12, TS)
    slave.restore(state)
    assert _drive(slave, rows, 5, 12, TS) == first
    slave.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_forged_state_with_a_valid_token_and_checksum_but_values_outside_its_bounds_is_refused(
        specs, folders, version: int) -> None:
    rows = input_rows(specs["swing_arm"])
    slave = Slave(fmu_path(folders, "swing_arm", version)).initialize()
    _drive(slave, rows, 0, 5, TS)
    good = slave.serialize(slave.save())
    xv, theta1, theta2 = slave.get(["xv", "theta1", "theta2"])
    status = slave.get_int("status")  # read now: a refused state leaves the instance in its error state
    assert theta1 != slave.get(["theta1_0"])[0]  # adapted: its bytes differ from θ0's
    step = arcgen.load(folders["swing_arm", version], backend="c")
    (xv_raw,) = slave.get(["xv_raw"])
    assert xv == xv_raw  # not saturated: xv occurs twice, the output first, then the diagnostic
    cases = [(theta1, np.nan, "theta1", 1), (theta1, 2.0 * step.theta_max[0], "theta1", 1),
             (theta2, -1e300, "theta2", 1), (xv, 1e300, "xv", 2), (xv, np.nan, "xv", 2)]
    for old, new, name, occurrences in cases:
        message = slave.refuses(slave.deserialize, _forge(good, old, new, occurrences))
        assert name in message and "outside" in message, message
    time_forged = _forge(good, 4 * TS + TS, np.inf)  # the time after the step from t = 4 Ts
    assert "time" in slave.refuses(slave.deserialize, time_forged)
    # the status: the variables' last field (an int and 4 bytes of padding before the checksum);
    # garbage bits are refused
    body = bytearray(good[:-8])
    assert body[-8:-4] == struct.pack("<i", status)
    body[-8:-4] = struct.pack("<i", -2013235812)
    message = slave.refuses(slave.deserialize, bytes(body) + struct.pack("<Q", _fnv1a64(bytes(body))))
    assert "status" in message, message
    # the unforged bytes are still accepted, and end the error state the refusals left
    slave.restore(slave.deserialize(good))
    assert slave.get(["xv", "theta1", "theta2"]) == [xv, theta1, theta2]
    slave.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_state_saved_before_an_error_restores_the_instance_after_it(specs, folders, version: int) -> None:
    """FMI 2.0 §2.1.3 (FMI 3.0 the same): after fmiError an importer may restore a state saved
    before; the instance then goes on as if the error had not happened."""
    rows = input_rows(specs["swing_arm"])
    path = fmu_path(folders, "swing_arm", version)
    reference = Slave(path, "reference").initialize()
    expected = _drive(reference, rows, 0, 20, TS)
    slave = Slave(path).initialize()
    _drive(slave, rows, 0, 10, TS)
    state = slave.save()
    serialized = slave.serialize(state)
    slave.refuses(slave.step, 10 * TS, 1.5 * TS)  # an error: a step that is no multiple of Ts
    message = slave.refuses(slave.step, 10 * TS, TS)  # the instance is in its error state now
    name = "fmi2SetFMUstate" if version == 2 else "fmi3SetFMUState"
    assert "error state" in message and name in message and "Reset" in message, message
    assert "only" not in message, message
    # a bad state does not lift the error; a good one does
    slave.refuses(slave.deserialize, np.full(len(serialized) // 8, np.nan).tobytes())
    slave.refuses(slave.step, 10 * TS, TS)
    slave.restore(state)
    assert _drive(slave, rows, 10, 20, TS) == expected[len(expected) // 2:]
    # and again through the serialized bytes, deserialized while in the error state
    slave.refuses(slave.step, 20 * TS, 0.5 * TS)
    slave.restore(slave.deserialize(serialized))
    assert _drive(slave, rows, 10, 20, TS) == expected[len(expected) // 2:]
    for s in (slave, reference):
        s.close()


# -- item 9: two FMUs' sources link into one program -----------------------------------------------------


MAIN_FMI2 = r"""
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list args;
    (void)env; (void)status; (void)category;
    va_start(args, message);
    fprintf(stderr, "%s: ", name);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define DECLARE(p) \
    fmi2InstantiateTYPE p##fmi2Instantiate; fmi2SetupExperimentTYPE p##fmi2SetupExperiment; \
    fmi2EnterInitializationModeTYPE p##fmi2EnterInitializationMode; \
    fmi2ExitInitializationModeTYPE p##fmi2ExitInitializationMode; fmi2DoStepTYPE p##fmi2DoStep; \
    fmi2GetRealTYPE p##fmi2GetReal; fmi2SetRealTYPE p##fmi2SetReal; fmi2FreeInstanceTYPE p##fmi2FreeInstance;
@DECLARE@

#define OPEN(p, c, guid) do { \
    c = p##fmi2Instantiate(#p, fmi2CoSimulation, guid, "", &callbacks, fmi2False, fmi2False); \
    if (c == NULL || p##fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK \
        || p##fmi2EnterInitializationMode(c) != fmi2OK || p##fmi2ExitInitializationMode(c) != fmi2OK) return 1; \
} while (0)
#define CHECK(call) do { if ((call) != fmi2OK) return 2; } while (0)

int main(void)
{
    const fmi2CallbackFunctions callbacks = { logger, calloc, free, NULL, NULL };
    const fmi2ValueReference ctl_in[8] = { @CTL_IN@ }, plant_out[4] = { @PLANT_OUT@ };
    const fmi2ValueReference xv = @XV@, cmd = @CMD@, fast_xv = @FAST_XV@;
    fmi2Component ctl, plant, fast;
    fmi2Real u[8], y[4], v, w;
    int k;
    OPEN(@CTL@_, ctl, "@CTL_GUID@");
    OPEN(@PLANT@_, plant, "@PLANT_GUID@");
    OPEN(@FAST@_, fast, "@FAST_GUID@");
    for (k = 0; k < @STEPS@; ++k) {
        CHECK(@PLANT@_fmi2GetReal(plant, plant_out, 4, y));
        u[0] = 0.01; u[1] = 0.0; u[2] = 0.0; u[3] = 0.0;
        u[4] = y[0]; u[5] = y[1]; u[6] = y[2]; u[7] = y[3];
        CHECK(@CTL@_fmi2SetReal(ctl, ctl_in, 8, u));
        CHECK(@CTL@_fmi2DoStep(ctl, k * @TS@, @TS@, fmi2True));
        CHECK(@CTL@_fmi2GetReal(ctl, &xv, 1, &v));
        CHECK(@FAST@_fmi2SetReal(fast, ctl_in, 8, u));
        CHECK(@FAST@_fmi2DoStep(fast, 2 * k * @FAST_TS@, @FAST_TS@, fmi2True));
        CHECK(@FAST@_fmi2DoStep(fast, (2 * k + 1) * @FAST_TS@, @FAST_TS@, fmi2True));
        CHECK(@FAST@_fmi2GetReal(fast, &fast_xv, 1, &w));
        CHECK(@PLANT@_fmi2SetReal(plant, &cmd, 1, &v));
        CHECK(@PLANT@_fmi2DoStep(plant, k * @TS@, @TS@, fmi2True));
        printf("%a %a %a\n", v, w, y[0]);
    }
    @CTL@_fmi2FreeInstance(ctl);
    @PLANT@_fmi2FreeInstance(plant);
    @FAST@_fmi2FreeInstance(fast);
    return 0;
}
"""

MAIN_FMI3 = r"""
#include <stdio.h>
#include <stdlib.h>
#include "fmi3FunctionTypes.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env; (void)status; (void)category;
    fprintf(stderr, "%s\n", message);
}

#define DECLARE(p) \
    fmi3InstantiateCoSimulationTYPE p##fmi3InstantiateCoSimulation; \
    fmi3EnterInitializationModeTYPE p##fmi3EnterInitializationMode; \
    fmi3ExitInitializationModeTYPE p##fmi3ExitInitializationMode; fmi3DoStepTYPE p##fmi3DoStep; \
    fmi3GetFloat64TYPE p##fmi3GetFloat64; fmi3SetFloat64TYPE p##fmi3SetFloat64; \
    fmi3FreeInstanceTYPE p##fmi3FreeInstance;
@DECLARE@

#define OPEN(p, c, token) do { \
    c = p##fmi3InstantiateCoSimulation(#p, token, "", fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, \
                                       NULL, logger, NULL); \
    if (c == NULL || p##fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK \
        || p##fmi3ExitInitializationMode(c) != fmi3OK) return 1; \
} while (0)
#define CHECK(call) do { if ((call) != fmi3OK) return 2; } while (0)
#define STEP(p, c, t, h) CHECK(p##fmi3DoStep(c, t, h, fmi3True, &event, &stop, &early, &last))

int main(void)
{
    const fmi3ValueReference ctl_in[8] = { @CTL_IN@ }, plant_out[4] = { @PLANT_OUT@ };
    const fmi3ValueReference xv = @XV@, cmd = @CMD@, fast_xv = @FAST_XV@;
    fmi3Instance ctl, plant, fast;
    fmi3Float64 u[8], y[4], v, w, last;
    fmi3Boolean event, stop, early;
    int k;
    OPEN(@CTL@_, ctl, "@CTL_GUID@");
    OPEN(@PLANT@_, plant, "@PLANT_GUID@");
    OPEN(@FAST@_, fast, "@FAST_GUID@");
    for (k = 0; k < @STEPS@; ++k) {
        CHECK(@PLANT@_fmi3GetFloat64(plant, plant_out, 4, y, 4));
        u[0] = 0.01; u[1] = 0.0; u[2] = 0.0; u[3] = 0.0;
        u[4] = y[0]; u[5] = y[1]; u[6] = y[2]; u[7] = y[3];
        CHECK(@CTL@_fmi3SetFloat64(ctl, ctl_in, 8, u, 8));
        STEP(@CTL@_, ctl, k * @TS@, @TS@);
        CHECK(@CTL@_fmi3GetFloat64(ctl, &xv, 1, &v, 1));
        CHECK(@FAST@_fmi3SetFloat64(fast, ctl_in, 8, u, 8));
        STEP(@FAST@_, fast, 2 * k * @FAST_TS@, @FAST_TS@);
        STEP(@FAST@_, fast, (2 * k + 1) * @FAST_TS@, @FAST_TS@);
        CHECK(@FAST@_fmi3GetFloat64(fast, &fast_xv, 1, &w, 1));
        CHECK(@PLANT@_fmi3SetFloat64(plant, &cmd, 1, &v, 1));
        STEP(@PLANT@_, plant, k * @TS@, @TS@);
        printf("%a %a %a\n", v, w, y[0]);
    }
    @CTL@_fmi3FreeInstance(ctl);
    @PLANT@_fmi3FreeInstance(plant);
    @FAST@_fmi3FreeInstance(fast);
    return 0;
}
"""

LINK_STEPS = 300


def _fmpy_loop(paths: dict[str, Path], steps: int) -> list[str]:
    """The program's loop through FMPy, each FMU its own shared library: its lines, in C's %a."""
    ctl, plant, fast = (Slave(paths[k], k).initialize() for k in ("ctl", "plant", "fast"))
    lines = []
    for k in range(steps):
        y = plant.get(["x", "v", "P1", "P2"])
        u = [0.01, 0.0, 0.0, 0.0, *y]
        ctl.set(COLUMNS, u)
        ctl.step(k * TS, TS)
        (v,) = ctl.get(["xv"])
        fast.set(COLUMNS, u)
        fast.step(2 * k * FAST_TS, FAST_TS)
        fast.step((2 * k + 1) * FAST_TS, FAST_TS)
        (w,) = fast.get(["xv"])
        plant.set(["xv_cmd"], [v])
        plant.step(k * TS, TS)
        lines.append(" ".join(float(x).hex() for x in (v, w, y[0])))
    for s in (ctl, plant, fast):
        s.close()
    return lines


def _c_hex(text: str) -> str:
    """C's %a as Python's float.hex (0x1.8p+1, 0x0p+0 -> 0x0.0p+0)."""
    return " ".join(float.fromhex(x).hex() for x in text.split())


@pytest.mark.parametrize("version", VERSIONS)
def test_the_sources_of_two_controllers_and_a_plant_link_into_one_program(folders, version: int,
                                                                         tmp_path: Path) -> None:
    paths = {"ctl": fmu_path(folders, "swing_arm", version), "plant": fmu_path(folders, "plant", version),
             "fast": fmu_path(folders, "fast_arm", version)}
    descriptions = {k: read_model_description(str(p)) for k, p in paths.items()}
    ids = {k: d.coSimulation.modelIdentifier for k, d in descriptions.items()}
    vrs = {k: {v.name: v.valueReference for v in d.modelVariables} for k, d in descriptions.items()}
    flags = [f for f in C_FLAGS if f not in ("-shared", "-fPIC", "-fvisibility=hidden")]
    objects = []
    for key, path in paths.items():
        source = tmp_path / ids[key]
        with zipfile.ZipFile(path) as archive:
            for name in archive.namelist():
                if name.startswith("sources/"):
                    source.mkdir(exist_ok=True)
                    (source / name[len("sources/"):]).write_bytes(archive.read(name))
        for c_file in sorted(source.glob("*.c")):
            obj = tmp_path / f"{ids[key]}__{c_file.stem}.o"
            subprocess.run(["cc", *flags, f"-DFMI{version}_FUNCTION_PREFIX={ids[key]}_", "-isystem",
                            str(fmi_headers()), "-I", str(source), "-c", "-o", str(obj), str(c_file)],
                           check=True, capture_output=True, text=True)
            table = subprocess.run(["nm", "-g", "--defined-only", "-P", str(obj)], check=True,
                                   capture_output=True, text=True).stdout
            defined = [line.split()[0] for line in table.splitlines() if line.strip()]
            assert defined, obj
            foreign = [s for s in defined if not s.startswith(f"{ids[key]}_")]
            assert foreign == [], f"{path.name}: {c_file.name} defines unprefixed symbols {foreign}"
            objects.append(str(obj))
    main = MAIN_FMI2 if version == 2 else MAIN_FMI3
    declare = " ".join(f"DECLARE({i}_)" for i in ids.values())
    values = {
        "DECLARE": declare, "CTL": ids["ctl"], "PLANT": ids["plant"], "FAST": ids["fast"],
        "CTL_GUID": descriptions["ctl"].guid, "PLANT_GUID": descriptions["plant"].guid,
        "FAST_GUID": descriptions["fast"].guid,
        "CTL_IN": ", ".join(str(vrs["ctl"][c]) for c in COLUMNS),
        "PLANT_OUT": ", ".join(str(vrs["plant"][n]) for n in ("x", "v", "P1", "P2")),
        "XV": str(vrs["ctl"]["xv"]), "FAST_XV": str(vrs["fast"]["xv"]), "CMD": str(vrs["plant"]["xv_cmd"]),
        "TS": repr(TS), "FAST_TS": repr(FAST_TS), "STEPS": str(LINK_STEPS),
    }
    assert vrs["fast"] == vrs["ctl"]  # the second controller has the same variables
    for key, value in values.items():
        main = main.replace(f"@{key}@", value)
    (tmp_path / "main.c").write_text(main)
    program = tmp_path / "program"
    linked = subprocess.run(["cc", "-std=c99", "-O2", "-isystem", str(fmi_headers()), "-o", str(program),
                             str(tmp_path / "main.c"), *objects, "-lm"], capture_output=True, text=True)
    assert linked.returncode == 0, linked.stderr
    run = subprocess.run([str(program)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    got = [_c_hex(line) for line in run.stdout.splitlines()]
    assert got == _fmpy_loop(paths, LINK_STEPS)
    assert float.fromhex(got[-1].split()[2]) > 0.005  # the plant moved toward the 1 cm reference


# -- item 10: a communication step of n·Ts ---------------------------------------------------------------


def _table(rows: np.ndarray, interval: float) -> np.ndarray:
    table = np.zeros(len(rows), dtype=[("time", np.float64)] + [(c, np.float64) for c in COLUMNS])
    table["time"] = np.arange(len(rows)) * interval
    for i, column in enumerate(COLUMNS):
        table[column] = rows[:, i]
    return table


@pytest.mark.parametrize("version", VERSIONS)
def test_simulate_fmu_with_an_output_interval_of_1ms_runs_a_half_millisecond_controller_twice_per_step(
        specs, folders, version: int) -> None:
    folder = folders["fast_arm", version]
    rows = input_rows(specs["fast_arm"])
    step = arcgen.load(folder, backend="c")
    assert step.Ts == FAST_TS
    interval = 2 * FAST_TS
    result = simulate_fmu(str((folder / "fast_arm.fmu").resolve()), start_time=0.0,
                          stop_time=len(rows) * interval, output_interval=interval,
                          input=_table(rows, interval), output=["xv", "status", *THETA])
    assert len(result) == len(rows) + 1
    theta = step.theta0
    expected, got = [], []
    for k, row in enumerate(rows):
        status = 0
        for _ in range(2):  # two controller steps on the held inputs
            r = step.step(row[:4], row[4:], theta)
            theta, status = r.theta_next, status | r.status
        expected.append((_bits(r.xv), status, *(_bits(v) for v in theta)))
        got.append((_bits(result["xv"][k + 1]), int(result["status"][k + 1]),
                    *(_bits(result[t][k + 1]) for t in THETA)))
    assert got == expected


@pytest.mark.parametrize("version", VERSIONS)
def test_a_step_of_n_periods_equals_n_steps_of_one_and_the_rounding_of_a_masters_step_is_tolerated(
        specs, folders, version: int) -> None:
    rows = input_rows(specs["swing_arm"])
    path = fmu_path(folders, "swing_arm", version)
    single, multiple = Slave(path, "single").initialize(), Slave(path, "multiple").initialize()
    t = 0.0
    for k, n in enumerate((2, 3, 1, 5, 2, 7)):
        status = 0
        for i in range(n):
            single.set(COLUMNS, rows[k])
            single.step(t + i * TS, TS)
            status |= single.get_int("status")
        multiple.set(COLUMNS, rows[k])
        h = (t + n * TS) - t  # as a master computes it: n*Ts up to rounding
        if k == 3:
            h *= 1 + 1e-9
        multiple.step(t, h)
        outputs = ["xv", *THETA]
        assert [_bits(v) for v in multiple.get(outputs)] == [_bits(v) for v in single.get(outputs)]
        assert multiple.get_int("status") == status
        t += n * TS
    if version == 3:
        assert multiple.get(["time"]) == [t]
    for s in (single, multiple):
        s.close()


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("factor", [1.5, 0.5, 2.0 + 1e-4])
def test_a_step_that_is_no_whole_multiple_of_Ts_is_refused_with_a_logged_message(folders, version: int,
                                                                                  factor: float) -> None:
    slave = Slave(fmu_path(folders, "swing_arm", version)).initialize()
    message = slave.refuses(slave.step, 0.0, factor * TS)
    assert "communication step size %.17g s" % (factor * TS) in message, message
    assert "whole multiple" in message and "Ts = 0.001 s" in message, message
    slave.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_the_model_description_says_which_step_sizes_the_controller_takes(folders, version: int) -> None:
    description = read_model_description(str(fmu_path(folders, "swing_arm", version)))
    assert "whole multiple n*Ts" in description.description, description.description
    assert description.defaultExperiment.stepSize == "0.001"


# -- item 14: bounds, the plant's substeps, glibc, validation ------------------------------------------


@pytest.mark.parametrize("kind", ["swing_arm", "float"])
@pytest.mark.parametrize("version", VERSIONS)
def test_theta0_the_estimates_and_xv_declare_their_bounds_as_min_and_max(folders, kind: str,
                                                                         version: int) -> None:
    step = arcgen.load(folders[kind, version], backend="c")
    description = read_model_description(str(fmu_path(folders, kind, version)))
    variables = {v.name: v for v in description.modelVariables}
    for i, name in enumerate(THETA):
        lo, hi = float(step.theta_min[i]), float(step.theta_max[i])
        for declared in (variables[f"{name}_0"], variables[name]):
            assert (float(declared.min), float(declared.max)) == (lo, hi), declared.name
    assert (float(variables["xv"].min), float(variables["xv"].max)) == (-step.xv_max, step.xv_max)
    assert (int(variables["status"].min), int(variables["status"].max)) == (0, 63)


@pytest.mark.parametrize("version", VERSIONS)
def test_the_estimates_stay_within_their_declared_bounds_in_a_float_build(specs, folders,
                                                                          version: int) -> None:
    """θ0 at a bound: in float the nearest float of 0.94873 is below it; the FMU rounds it inward as
    the C step's bounds are, so θ̂ is within the declared [min, max] from the start."""
    step = arcgen.load(folders["float", version], backend="c")
    lo = float(step.theta_min[0])
    assert float(np.float32(lo)) < lo  # the case: rounding to nearest leaves the bound
    slave = Slave(fmu_path(folders, "float", version)).initialize(theta1_0=lo)
    assert slave.get(["theta1"])[0] >= lo
    rows = input_rows(specs["swing_arm"])
    for k in range(20):
        slave.set(COLUMNS, rows[k])
        slave.step(k * TS, TS)
        theta = slave.get(THETA)
        assert all(float(a) <= v <= float(b) for a, v, b in zip(step.theta_min, theta, step.theta_max))
    slave.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_the_plant_fmu_declares_the_stroke_and_its_default_substeps_is_the_headers(specs, folders,
                                                                                   version: int) -> None:
    folder = folders["plant", version]
    header = (folder / f"{folder.name}.h").read_text()
    (substeps,) = re.findall(r"^ \*   substeps = (\d+)$", header, flags=re.M)
    assert int(substeps) == json.loads((folder / "manifest.json").read_text())["truth"]["substeps"]
    description = read_model_description(str(fmu_path(folders, "plant", version)))
    variables = {v.name: v for v in description.modelVariables}
    assert variables["substeps"].start == substeps
    assert int(variables["substeps"].min) == 1
    assert (float(variables["x0"].min), float(variables["x0"].max)) == tuple(specs["swing_arm"].plant.stroke)
    slave = Slave(fmu_path(folders, "plant", version))
    assert slave.get_int("substeps") == int(substeps)  # the binary's default, not only the XML's
    slave.close()


def _glibc_versions(binary: bytes, tmp_path: Path) -> set[tuple[int, ...]]:
    path = tmp_path / "binary.so"
    path.write_bytes(binary)
    table = subprocess.run(["objdump", "-T", str(path)], check=True, capture_output=True, text=True).stdout
    return {tuple(int(p) for p in v.split(".")) for v in re.findall(r"\(GLIBC_([0-9.]+)\)", table)}


@pytest.mark.parametrize("kind", ["swing_arm", "float", "plant"])
@pytest.mark.parametrize("version", VERSIONS)
def test_the_binaries_need_only_glibcs_base_symbol_versions(folders, kind: str, version: int,
                                                           tmp_path: Path) -> None:
    """glibc 2.29 gave exp and pow new symbol versions: a binary linked to them does not load on an
    older system (RHEL 8 has 2.28); the FMU's binary asks for the base versions."""
    base = {"x86_64": (2, 2, 5), "aarch64": (2, 17)}[platform.machine()]
    with zipfile.ZipFile(fmu_path(folders, kind, version)) as archive:
        (binary,) = [n for n in archive.namelist() if n.startswith("binaries/")]
        versions = _glibc_versions(archive.read(binary), tmp_path)
    assert versions == {base}, versions


@pytest.mark.parametrize("kind", ["swing_arm", "float", "fast_arm", "plant"])
@pytest.mark.parametrize("version", VERSIONS)
def test_every_fmu_validates_with_fmpy_without_problems(folders, kind: str, version: int) -> None:
    assert validate_fmu(str(fmu_path(folders, kind, version))) == []
