#!/usr/bin/env python
"""Build OcvirkBearing.fmu with pythonfmu:  python examples/ocvirk_bearing/build.py [--out DIR]"""
import argparse
import zipfile
from pathlib import Path

import pythonfmu
from pythonfmu.builder import FmuBuilder, get_lib_extension, get_platform

HERE = Path(__file__).resolve().parent


def build(out_dir=HERE) -> Path:
    """Build the FMU and check that it holds a binary for this platform.

    pythonfmu silently writes an FMU without ``binaries/`` when the pythonfmu it imports has none, e.g.
    the copy inside another FMU's ``resources/`` that a Python host left on ``sys.path``."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fmu = Path(FmuBuilder.build_FMU(HERE / "OcvirkBearing.py", dest=str(out_dir)))
    expected = f"binaries/{get_platform()}/OcvirkBearing.{get_lib_extension()}"
    with zipfile.ZipFile(fmu) as z:
        if expected not in z.namelist():
            raise RuntimeError(f"{fmu}: pythonfmu wrote no {expected}; the pythonfmu imported from "
                               f"{Path(pythonfmu.__file__).parent} "
                               "has no platform binary")
    return fmu


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(HERE))
    print(f"built: {build(parser.parse_args().out)}")
