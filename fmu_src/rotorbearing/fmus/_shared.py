"""The Real buffer an FMU's shim shares with its slave (``fmus/_shim.py``, point 6).

A slave constructed inside an FMU whose binary is the shim attaches its Real inputs and Real
outputs once (:func:`attach`); the shim then answers ``fmi2SetReal`` / ``fmi2GetReal`` of those
variables from the buffer and calls the slave's ``refresh`` / ``step`` methods itself, without
pythonfmu. Anywhere else (no shim, the slave built in-process, another platform) :func:`attach`
returns None and every call goes through pythonfmu as before; ``ROTORBEARING_SHIM_BUFFER=off`` in
the environment makes it do so in an FMU too (the tests compare both paths).

The buffer's layout is the shim's ``Shared``: :class:`Header` followed by the values, slots
``[0, n_inputs)`` the inputs and ``[n_inputs, n)`` the outputs, in the order given to :func:`attach`.
"""
from __future__ import annotations

import ctypes
import os
import sys
from pathlib import Path

__all__ = ["Header", "attach"]


class Header(ctypes.Structure):
    _fields_ = [("time", ctypes.c_double),           # the doStep's current time, written by the shim
                ("step", ctypes.c_double),           # and its step size
                ("inputs_changed", ctypes.c_int),    # the shim set held inputs: read them, then clear
                ("outputs_current", ctypes.c_int)]   # the held outputs are those of the held inputs


def _binary(model_identifier: str) -> Path | None:
    """``binaries/linux64/<model>.so`` of the FMU this bundled package copy lives in, else None."""
    resources = Path(os.path.abspath(__file__)).parents[2]  # resources/<bundle>/fmus/_shared.py
    if resources.name != "resources" or not sys.platform.startswith("linux"):
        return None
    path = resources.parent / "binaries" / "linux64" / f"{model_identifier}.so"
    return path if path.is_file() else None


def attach(model_identifier: str, input_vrs, output_vrs, refresh, step):
    """Register the buffer with the shim of the FMU being instantiated; ``(header, values)`` or None.

    ``refresh()`` and ``step()`` are bound methods of the slave returning the shim's int code (bit 0:
    failed, bit 1: messages logged); the slave must keep them alive (the shim borrows them)."""
    path = _binary(model_identifier)
    if path is None or os.environ.get("ROTORBEARING_SHIM_BUFFER", "on") == "off":
        return None
    try:  # only the binary the host already loaded: never load a second copy
        lib = ctypes.CDLL(str(path), mode=os.RTLD_NOW | os.RTLD_NOLOAD)
        fn = lib.rotorbearing_shim_attach
    except (OSError, AttributeError):  # not loaded under this name, or pythonfmu's own binary
        return None
    fn.restype = ctypes.c_void_p
    fn.argtypes = [ctypes.c_size_t, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    vrs = list(input_vrs) + list(output_vrs)
    vr_array = (ctypes.c_uint * max(len(vrs), 1))(*vrs)
    address = fn(len(input_vrs), len(output_vrs), vr_array, id(refresh), id(step))
    if not address:  # not inside this shim's fmi2Instantiate / fmi2Reset
        return None
    header = Header.from_address(address)
    values = (ctypes.c_double * len(vrs)).from_address(address + ctypes.sizeof(Header))
    return header, values
