"""A small low-level fmpy driver for one FMU instance (tests, debugging, simple masters).

    h = FmuHarness("models/JournalBearing.fmu")
    h.initialize(clearance=170e-6)            # -> status (0 ok .. 4 fatal), never raises
    h.set(r_y=-50e-6); h.get("F_x", "F_y")
    status = h.step(0.0, 1e-3); h.messages    # [(status, category, text), ...]

Every FMI call returns its status instead of raising fmpy's FMICallException;
log messages of the instance are collected in ``messages``.
"""
from __future__ import annotations

import ctypes
import math
import shutil

__all__ = ["FmuHarness"]

_LOGGERS = []  # keep ctypes callbacks alive for the process lifetime


def collecting_callbacks(on_message):
    """fmi2CallbackFunctions whose logger calls ``on_message(status, category, message)`` (decoded);
    the structure is kept alive for the life of the process (the FMU holds pointers into it)."""
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)

    def log(env, name, status, category, message):
        on_message(int(status), category.decode() if category else None,
                   message.decode(errors="replace") if message else "")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    libc = ctypes.CDLL(None)
    libc.calloc.restype = ctypes.c_void_p
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, s: libc.calloc(n, s))
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: None)
    _LOGGERS.append(cb)
    return cb


class FmuHarness:
    def __init__(self, fmu_path, instance_name="instance", logging_on=True, unzip_dir=None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = str(fmu_path)
        self.md = read_model_description(self.path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self._owns_dir = unzip_dir is None
        self.unzip_dir = extract(self.path) if unzip_dir is None else unzip_dir
        self.messages: list[tuple[int, str | None, str]] = []
        self.last_status = 0

        self._callbacks = cb = collecting_callbacks(
            lambda status, category, message: self.messages.append((status, category, message)))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)

    # every call returns the FMI status (0..4)
    def _call(self, f, *args):
        from fmpy.fmi1 import FMICallException

        try:
            out = f(*args)
            self.last_status = 0
            return 0, out
        except FMICallException as e:
            self.last_status = e.status
            return e.status, None

    def initialize(self, start_time=0.0, **values) -> int:
        st, _ = self._call(self.fmu.setupExperiment, None, start_time)
        st = max(st, self._call(self.fmu.enterInitializationMode)[0])
        if values:
            st = max(st, self.set(**values))
        return max(st, self._call(self.fmu.exitInitializationMode)[0])

    def set(self, **values) -> int:
        status = 0
        for name, value in values.items():
            v = self.vars[name]
            if v.type == "Real":
                st, _ = self._call(self.fmu.setReal, [v.valueReference], [float(value)])
            elif v.type == "Integer":
                st, _ = self._call(self.fmu.setInteger, [v.valueReference], [int(value)])
            else:
                st, _ = self._call(self.fmu.setBoolean, [v.valueReference], [bool(value)])
            status = max(status, st)
        return status

    def get(self, *names):
        vals = []
        for name in names:
            v = self.vars[name]
            f = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger}.get(v.type, self.fmu.getBoolean)
            st, out = self._call(f, [v.valueReference])
            vals.append(out[0] if out is not None else math.nan)
        return vals[0] if len(vals) == 1 else vals

    def outputs(self) -> dict:
        names = [n for n, v in self.vars.items() if v.causality == "output"]
        return dict(zip(names, self.get(*names))) if len(names) > 1 else {names[0]: self.get(names[0])}

    def step(self, t, dt) -> int:
        return self._call(self.fmu.doStep, t, dt)[0]

    def get_state(self):
        return self._call(self.fmu.getFMUstate)[1]

    def set_state(self, state) -> int:
        return self._call(self.fmu.setFMUstate, state)[0]

    def free_state(self, state) -> int:
        return self._call(self.fmu.freeFMUstate, state)[0]

    def serialize(self, state) -> bytes:
        return bytes(self._call(self.fmu.serializeFMUstate, state)[1])

    def deserialize(self, data: bytes):
        return self._call(self.fmu.deSerializeFMUstate, bytes(data))[1]

    def close(self):
        from fmpy.fmi1 import FMICallException

        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()
        if self._owns_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
