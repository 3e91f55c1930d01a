"""Model-based diagnosis of a rig measurement folder (issue 5).

    from rotorbearing.diagnosis import diagnose
    result = diagnose("path/to/folder", out_dir="diag")    # writes diagnosis.json, diagnosis.md, plots
    result.verdict.status, result.verdict.effects, result.baseline["misalignment_m"]
    result.to_json()                                       # the content of diagnosis.json

    rotorbearing diagnose DATA_DIR --out DIR
    rotorbearing blind-benchmark --cases N --seed S --out DIR

Pipeline (:mod:`.decide`): calibrate the baseline (parallel misalignment a, unbalance magnitude/phase as a
nuisance), map the gap (:mod:`.gap`), try each candidate effect implemented in the model
(:mod:`.effects`, :mod:`.fit`), stepwise selection with backward elimination (:mod:`.selection`), a
description of what remains (:mod:`.remaining`), report (:mod:`.report`). The folder's truth.json is never opened.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .._blas import limit_blas_threads  # one BLAS thread (ROTORBEARING_BLAS_THREADS overrides)

__all__ = ["diagnose", "stderr_progress", "main_diagnose", "main_blind_benchmark", "limit_blas_threads"]


def stderr_progress(prefix="diagnosis"):
    """A log function that writes one plain line per diagnosis step to stderr, with the elapsed time."""
    t0 = time.perf_counter()

    def say(*parts):
        print(f"{prefix} [{time.perf_counter() - t0:6.1f} s] " + " ".join(str(p) for p in parts), file=sys.stderr,
              flush=True)

    return say


def diagnose(data_dir, out_dir=None, *, plots=True, log=None, **options):
    """Diagnose the measurement folder ``data_dir``; write the report to ``out_dir`` if given. Returns
    the :class:`~rotorbearing.diagnosis.result.DiagnosisResult`.

    ``log``: a function called with one line per step (baseline, every candidate, every added or dropped
    effect); None (default) writes those lines to stderr (:func:`stderr_progress`), False is silent.
    """
    from ..datafolder import read_folder
    from .decide import run_diagnosis
    from .report import write_report

    limit_blas_threads()
    if log is None:
        log = stderr_progress()
    folder = read_folder(data_dir)
    result, internals = run_diagnosis(folder, log=log or None, **options)
    if out_dir is not None:
        result = write_report(out_dir, result, internals, plots=plots)
    return result


def diagnose_parser() -> argparse.ArgumentParser:
    """The parser of `rotorbearing diagnose`."""
    p = argparse.ArgumentParser(prog="rotorbearing diagnose", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                description="Diagnose a rig measurement folder: baseline calibration, gap map, "
                                            "candidate effects, verdict (writes diagnosis.json, diagnosis.md, plots).")
    p.add_argument("data_dir", help="measurement folder (docs/rig-data-format.md); its truth.json is never read")
    p.add_argument("--out", required=True, help="output folder (created; an existing one gets its files replaced)")
    p.add_argument("--mesh", default="16x3", help="fit mesh NCxNA: circumferential x axial 8-node elements, "
                                                  "with a frozen correction to the fine mesh")
    p.add_argument("--fine-mesh", default="64x12", help="correction mesh NCxNA, or 'none' (no correction)")
    p.add_argument("--no-plots", action="store_true", help="write diagnosis.json and diagnosis.md only")
    p.add_argument("--quiet", action="store_true", help="no progress line per step")
    return p


def main_diagnose(argv=None) -> int:
    from ..datafolder import DataFolderError

    p = diagnose_parser()
    ns = p.parse_args(argv)

    def mesh(text):
        if text.lower() == "none":
            return None
        try:
            a, b = (int(v) for v in text.lower().split("x"))
        except ValueError:
            p.error(f"mesh {text!r}: expected NCxNA, e.g. 64x12")
        return (a, b)

    t0 = time.perf_counter()
    try:
        res = diagnose(ns.data_dir, ns.out, plots=not ns.no_plots, log=False if ns.quiet else print,
                       mesh=mesh(ns.mesh), fine_mesh=mesh(ns.fine_mesh))
    except DataFolderError as exc:
        print(f"rotorbearing diagnose: error: {exc}", file=sys.stderr)
        return 2
    v = res.verdict
    print(f"status: {v.status}; effects: {', '.join(v.effects) or '-'}")
    print(v.summary)
    print(f"wrote {Path(ns.out) / 'diagnosis.json'} and diagnosis.md ({time.perf_counter() - t0:.1f} s)")
    return 0


def main_blind_benchmark(argv=None) -> int:
    from .blind import main as _main

    limit_blas_threads()
    return _main(argv)
