#!/usr/bin/env python
"""Build OcvirkBearing.fmu with pythonfmu:  python examples/ocvirk_bearing/build.py [--out DIR]"""
import argparse
from pathlib import Path

from pythonfmu.builder import FmuBuilder

HERE = Path(__file__).resolve().parent


def build(out_dir=HERE) -> Path:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return Path(FmuBuilder.build_FMU(HERE / "OcvirkBearing.py", dest=str(out_dir)))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(HERE))
    print(f"built: {build(parser.parse_args().out)}")
