"""Command line: `rotorbearing build | reproduce | bench | cosim | mesh-study | virtual-rig | diagnose | blind-benchmark`.

Every path and option is checked before any work starts; a bad one (or a measurement folder
that breaks the data contract) gives one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .outputs import UsageError, check_input_folder, check_output_file, check_output_folder
from .rig import RigDataError

FORMATTER = argparse.ArgumentDefaultsHelpFormatter


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rotorbearing")
    except PackageNotFoundError:  # running from a source tree that was never installed
        from . import __version__

        return __version__


def cmd_build(args):
    check_output_folder(args.out)
    from .experiments.rig_system import write_system_ssp
    from .fmus._build import build_all

    build_all(out_dir=args.out, force=args.force)
    write_system_ssp(args.out)


def cmd_bench(args):
    if args.data is not None:
        check_input_folder(args.data)
    if args.what == "bearing":
        from .studies.bearing_study import bench_bearing

        bench_bearing(ross_python=args.ross_python)
        if not args.no_fmu:
            from .fmus.overhead import bench_fmu_overhead, print_fmu_overhead

            print_fmu_overhead(bench_fmu_overhead(baseline_fmu=args.baseline_fmu))
    elif args.what == "experiments":
        from .experiments.bench import bench_experiments

        bench_experiments(args.data)
    elif args.what == "diagnosis":
        from .diagnosis.bench import bench_diagnosis
        from .experiments.reproduce import SHIPPED_FOLDER

        bench_diagnosis([args.data or SHIPPED_FOLDER])
    elif args.what == "sweep":
        from .experiments.sweeps import bench_sweep

        bench_sweep()
        if args.blind_cases:
            from .diagnosis.blind import bench_blind

            bench_blind(args.blind_cases)


def cmd_mesh_study(args):
    check_output_file(args.out)
    from .outputs import atomic_write_text
    from .studies.bearing_study import mesh_convergence, mesh_convergence_markdown

    text = mesh_convergence_markdown(mesh_convergence())
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, text)
    print(text)


def cmd_reproduce(args):
    check_output_folder(args.out)
    if args.data is not None:
        check_input_folder(args.data)
    from .experiments.reproduce import reproduce

    reproduce(data_dir=args.data, out_dir=args.out, diagnose=not args.no_diagnosis)


def cmd_cosim(args):
    """Run any FMUs connected in an SSP with the generic master; CSV of every output."""
    check_output_file(args.out)
    from .cosim.master import CosimError, run_system
    from .cosim.ssp import SspError

    try:
        res = run_system(args.system, stop_time=args.stop_time, step=args.step, method=args.method,
                         start=args.start, out=args.out, progress=None, output_interval=args.output_interval)
    except (SspError, CosimError, ValueError) as e:
        print(f"rotorbearing cosim: error: {e}", file=sys.stderr)
        return 2
    print(f"{args.system}: {res.message}; {len(res.time)} rows, {len(res.values)} outputs -> {args.out} "
          f"({res.run_time_s:.2f} s)")
    return 0 if res.success else 1


def _precheck_paths(argv, data_positional=False, rescore_reads_out=False):
    """Check --out (and a DATA_DIR positional) of a command that parses its own arguments."""
    if "-h" in argv or "--help" in argv:
        return
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--out")
    p.add_argument("--rescore", action="store_true")
    if data_positional:
        p.add_argument("data_dir", nargs="?")
    ns, _ = p.parse_known_args(argv)
    if data_positional and ns.data_dir is not None:
        check_input_folder(ns.data_dir, "DATA_DIR")
    if ns.out is not None:
        if rescore_reads_out and ns.rescore:
            check_input_folder(ns.out, "--out")
        else:
            check_output_folder(ns.out)


def cmd_virtual_rig(argv):
    _precheck_paths(argv)
    from .virtual_rig import main_virtual_rig

    return main_virtual_rig(argv)


def cmd_diagnose(argv):
    _precheck_paths(argv, data_positional=True)
    from .diagnosis import main_diagnose

    return main_diagnose(argv)


def cmd_blind_benchmark(argv):
    _precheck_paths(argv, rescore_reads_out=True)
    from .diagnosis import main_blind_benchmark

    return main_blind_benchmark(argv)


# commands that parse their own arguments (their --help lists their options)
PASSTHROUGH = {
    "virtual-rig": (cmd_virtual_rig, "write a synthetic measurement folder (--help for options)"),
    "diagnose": (cmd_diagnose, "diagnose the sim-to-real gap of a measurement folder (--help)"),
    "blind-benchmark": (cmd_blind_benchmark, "score the diagnosis on generated folders with hidden effects (--help)"),
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rotorbearing", description=__doc__, formatter_class=FORMATTER)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("build", help="build models/*.fmu (and the SSP of the coupled system)", formatter_class=FORMATTER)
    p.add_argument("--out", default="models", help="folder for the FMUs and the SSP file")
    p.add_argument("--force", action="store_true", help="rebuild even the FMUs that are up to date")
    p.set_defaults(func=cmd_build)
    p = sub.add_parser("reproduce", help="build FMUs, run experiments 1 and 2, write the report",
                       formatter_class=FORMATTER)
    p.add_argument("--data", default=None, help="measurement folder (docs/rig-data-format.md; SI units; its noise "
                                                "levels are rig.json's noise_position_m and noise_coefficient_rel); "
                                                "None: the shipped synthetic folder models/rig_paper_synthetic")
    p.add_argument("--out", default="results", help="output folder for report.md, figures, CSV and summary.json "
                                                    "(created; existing files of the same name are replaced)")
    p.add_argument("--no-diagnosis", action="store_true", help="skip the diagnosis of the sim-to-real gap "
                                                               "(about half of the run time)")
    p.set_defaults(func=cmd_reproduce)
    p = sub.add_parser("bench", help="benchmarks (print, never assert)", formatter_class=FORMATTER)
    p.add_argument("what", choices=["bearing", "experiments", "diagnosis", "sweep"], help="what to time")
    p.add_argument("--data", default=None, help="measurement folder for `bench experiments` and `bench diagnosis` "
                                                "(None: the shipped synthetic folder)")
    p.add_argument("--blind-cases", type=int, default=0, metavar="N",
                   help="`bench sweep`: also time the blind benchmark on N cases with 2 and 1 workers (0: skip)")
    p.add_argument("--ross-python", default=None,
                   help="`bench bearing`: interpreter with ROSS 3.1 to compare with (None: skip ROSS)")
    p.add_argument("--no-fmu", action="store_true", help="`bench bearing`: skip the FMU cycle and instantiation")
    p.add_argument("--baseline-fmu", default=None, metavar="FMU",
                   help="`bench bearing`: a JournalBearing.fmu of another build (e.g. main's) to time side by side")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("cosim", help="run any FMUs connected in an SSP (generic master; CSV of every output)",
                       formatter_class=FORMATTER)
    p.add_argument("system", help="SYSTEM.ssp (or a directory with SystemStructure.ssd)")
    p.add_argument("--stop-time", type=float, default=None, help="s (None: the SSP's DefaultExperiment)")
    p.add_argument("--step", type=float, default=None, help="communication step, s (None: the SSP's)")
    p.add_argument("--method", choices=["gs", "jacobi", "iterated"], default="gs",
                   help="Gauss-Seidel with interface Jacobians, zero-order hold, or iterated")
    p.add_argument("--start", choices=["ssp", "equilibrium"], default="ssp", help="initial state")
    p.add_argument("--output-interval", type=float, default=None,
                   help="s between recorded rows (None: every step); a decoupled system steps at it")
    p.add_argument("--out", default="result.csv", help="CSV file of every output")
    p.set_defaults(func=cmd_cosim)
    p = sub.add_parser("mesh-study", help="mesh convergence table of the bearing model", formatter_class=FORMATTER)
    p.add_argument("--out", default="docs/mesh_convergence.md", help="markdown file to write")
    p.set_defaults(func=cmd_mesh_study)
    for name, (_, help_text) in PASSTHROUGH.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = argv[0] if argv else None
    try:
        if command in PASSTHROUGH:
            return PASSTHROUGH[command][0](argv[1:]) or 0
        args = _parser().parse_args(argv)
        return args.func(args) or 0
    except (UsageError, RigDataError) as exc:  # RigDataError covers DataFolderError: file, row and column
        print(f"rotorbearing {command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
