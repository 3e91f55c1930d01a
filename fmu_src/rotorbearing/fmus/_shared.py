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
import urllib.parse
from pathlib import Path

__all__ = ["Header", "attach"]


class Header(ctypes.Structure):
    _fields_ = [("time", ctypes.c_double),           # the doStep's current time, written by the shim
                ("step", ctypes.c_double),           # and its step size
                ("inputs_changed", ctypes.c_int),    # the shim set held inputs: read them, then clear
                ("outputs_current", ctypes.c_int)]   # the held outputs are those of the held inputs


def _binaries(model_identifier: str, resources) -> list:
    """Candidates for ``binaries/linux64/<model>.so`` of the FMU instance being constructed: beside
    the ``resources`` folder pythonfmu gives the slave (each extraction of an FMU is loaded as a
    library of its own), then beside the folder this bundled package copy was imported from."""
    if not sys.platform.startswith("linux"):
        return []
    folders = []
    if resources:
        text = str(resources)
        text = text[len("file://"):] if text.startswith("file://") else text
        folders += [Path(text), Path(urllib.parse.unquote(text))]
    folders.append(Path(os.path.abspath(__file__)).parents[2])  # resources/<bundle>/fmus/_shared.py
    found = []
    for folder in folders:
        path = folder.parent / "binaries" / "linux64" / f"{model_identifier}.so"
        if folder.name == "resources" and path.is_file() and path not in found:
            found.append(path)
    return found


def attach(model_identifier: str, resources, input_vrs, output_vrs, refresh, step):
    """Register the buffer with the shim of the FMU being instantiated; ``(header, values)`` or None.

    ``refresh()`` and ``step()`` are bound methods of the slave returning the shim's int code (bit 0:
    failed, bit 1: messages logged); the slave must keep them alive (the shim borrows them)."""
    if os.environ.get("ROTORBEARING_SHIM_BUFFER", "on") == "off":
        return None
    vrs = list(input_vrs) + list(output_vrs)
    vr_array = (ctypes.c_uint * max(len(vrs), 1))(*vrs)
    for path in _binaries(model_identifier, resources):
        try:  # only a binary the host already loaded: never load a second copy
            lib = ctypes.CDLL(str(path), mode=os.RTLD_NOW | os.RTLD_NOLOAD)
            fn = lib.rotorbearing_shim_attach
        except (OSError, AttributeError):  # not loaded, or pythonfmu's own binary
            continue
        fn.restype = ctypes.c_void_p
        fn.argtypes = [ctypes.c_size_t, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        address = fn(len(input_vrs), len(output_vrs), vr_array, id(refresh), id(step))
        if address:  # else: that library is not the one instantiating in this thread
            header = Header.from_address(address)
            values = (ctypes.c_double * len(vrs)).from_address(address + ctypes.sizeof(Header))
            return header, values
    return None
