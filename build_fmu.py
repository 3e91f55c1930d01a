#!/usr/bin/env python
"""Build the FMUs into models/ (idempotent; prints what it built).

    python build_fmu.py [--out models] [--force]

Same as ``rotorbearing.fmus.build_all(out_dir="models")``.  Built FMUs are build
output (models/*.fmu is git-ignored).
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "fmu_src"))

from rotorbearing.fmus import build_all  # noqa: E402
from rotorbearing.experiments.rig_system import write_system_ssp  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "models"), help="output folder")
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    build_all(args.out, force=args.force)
    write_system_ssp(args.out)  # models/RotorBearingSystem.ssp (rotor + two bearings, SSP 1.0)


if __name__ == "__main__":
    main()
