"""Command line: `rotorbearing build | reproduce | bench | mesh-study | virtual-rig | diagnose | blind-benchmark`."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def cmd_build(args):
    from .fmus._build import build_all

    build_all(out_dir=args.out, force=args.force)


def cmd_bench(args):
    if args.what == "bearing":
        from .studies.bearing_study import bench_bearing

        bench_bearing(ross_python=args.ross_python)
        if not args.no_fmu:
            from .fmus.overhead import bench_fmu_overhead, print_fmu_overhead

            print_fmu_overhead(bench_fmu_overhead())
    elif args.what == "experiments":
        from .experiments.bench import bench_experiments

        bench_experiments(args.data)


def cmd_mesh_study(args):
    from .studies.bearing_study import mesh_convergence, mesh_convergence_markdown

    text = mesh_convergence_markdown(mesh_convergence())
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


def cmd_reproduce(args):
    from .experiments.reproduce import reproduce

    reproduce(data_dir=args.data, out_dir=args.out, diagnose=not args.no_diagnosis)


def cmd_virtual_rig(args, rest):
    from .virtual_rig import main_virtual_rig

    return main_virtual_rig(rest)


def cmd_diagnose(args, rest):
    from .diagnosis import main_diagnose

    return main_diagnose(rest)


def cmd_blind_benchmark(args, rest):
    from .diagnosis import main_blind_benchmark

    return main_blind_benchmark(rest)


# commands that parse their own arguments
PASSTHROUGH = {"virtual-rig": cmd_virtual_rig, "diagnose": cmd_diagnose, "blind-benchmark": cmd_blind_benchmark}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="rotorbearing", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="build models/*.fmu (and the SSP of the coupled system)")
    p.add_argument("--out", default="models")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=cmd_build)
    p = sub.add_parser("reproduce", help="build FMUs, run experiments 1 and 2, write the report")
    p.add_argument("--data", default=None, help="measurement folder (default: the shipped synthetic folder)")
    p.add_argument("--out", default="results")
    p.add_argument("--no-diagnosis", action="store_true", help="skip the diagnosis of the sim-to-real gap")
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser("bench", help="benchmarks (print, never assert)")
    p.add_argument("what", choices=["bearing", "experiments"])
    p.add_argument("--data", default=None, help="measurement folder for `bench experiments`")
    p.add_argument("--ross-python", default=None, help="`bench bearing`: interpreter with ROSS 3.1 to compare with")
    p.add_argument("--no-fmu", action="store_true", help="`bench bearing`: skip the FMU cycle and instantiation")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("mesh-study", help="mesh convergence table of the bearing model")
    p.add_argument("--out", default="docs/mesh_convergence.md")
    p.set_defaults(func=cmd_mesh_study)
    for name, help_text in (("virtual-rig", "write a synthetic measurement folder (--help for options)"),
                            ("diagnose", "diagnose the sim-to-real gap of a measurement folder (--help)"),
                            ("blind-benchmark", "score the diagnosis on generated folders with hidden effects (--help)")):
        sub.add_parser(name, help=help_text, add_help=False)
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in PASSTHROUGH:
        return PASSTHROUGH[argv[0]](None, argv[1:])
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    main()
