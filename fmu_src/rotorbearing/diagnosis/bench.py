"""`rotorbearing bench diagnosis`: seconds and bearing solves of one diagnosis, per bearing kernel and path.

Each diagnosis runs in a fresh interpreter of its own (the bearing kernel is chosen per process with
``ROTORBEARING_KERNEL``, the reuse of warm starts with ``ROTORBEARING_DIAGNOSIS_REUSE``, the fits' Jacobian
with ``ROTORBEARING_DIAGNOSIS_SENSITIVITIES`` or ``ROTORBEARING_JACOBIAN``, the orbit correction with ``ROTORBEARING_ORBIT_METHOD``, the
search's brief fits' Jacobian updates with ``ROTORBEARING_SEARCH_JACOBIAN``; "old path" is the diagnosis
without the first three and with full finite-difference Jacobians in the search; "search with Broyden": the
option ``ROTORBEARING_SEARCH_JACOBIAN=broyden``), one after the other on the same folder, so the printed ratios are measured
side by side in one run. Nothing here is asserted: speed targets are read off this output.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

__all__ = ["bench_diagnosis"]

_ONE_DIAGNOSIS = """
import json, resource, sys, time
from rotorbearing.diagnosis import diagnose
t0 = time.perf_counter()
r = diagnose(sys.argv[1], None, plots=False, log=False)
usage = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps(dict(wall_s=time.perf_counter() - t0, cpu_s=usage.ru_utime + usage.ru_stime,
                      diagnosis_s=r.runtime_s, bearing_solves=r.bearing_solves,
                      model_evaluations=r.model_evaluations, status=r.verdict.status, effects=r.verdict.effects)))
"""


#: (label, bearing kernel, reuse of warm starts[, further environment]) of every row, the first the reference
#: of the ratios; "Jacobian from equilibria": the option ROTORBEARING_DIAGNOSIS_SENSITIVITIES=1; "before
#: 2026-12-18": the orbit correction by a time-domain run (docs/performance.md, "Diagnosis"); "difference
#: Jacobian": ROTORBEARING_JACOBIAN=difference, the fits' Jacobian by differences of full solves (before 2026-12-25)
PATHS = (("compiled", "compiled", True),
         ("compiled, difference Jacobian", "compiled", True, dict(ROTORBEARING_JACOBIAN="difference")),
         ("compiled, search with Broyden", "compiled", True, dict(ROTORBEARING_SEARCH_JACOBIAN="broyden")),
         ("compiled, Jacobian from equilibria", "compiled", True,
          dict(ROTORBEARING_DIAGNOSIS_SENSITIVITIES="1", ROTORBEARING_JACOBIAN="difference")),
         ("compiled, before 2026-12-18", "compiled", True, dict(ROTORBEARING_ORBIT_METHOD="time-domain")),
         ("compiled, old path", "compiled", False,
          dict(ROTORBEARING_DIAGNOSIS_SENSITIVITIES="0", ROTORBEARING_ORBIT_METHOD="time-domain",
               ROTORBEARING_SEARCH_JACOBIAN="full", ROTORBEARING_JACOBIAN="difference")),
         ("numpy", "numpy", True))


def _one(folder, kernel: str, reuse: bool = True, extra_env: dict | None = None) -> dict:
    env = dict(os.environ, ROTORBEARING_KERNEL=kernel, ROTORBEARING_BLAS_THREADS="1", OPENBLAS_NUM_THREADS="1",
               ROTORBEARING_DIAGNOSIS_REUSE="1" if reuse else "0", **(extra_env or {}))
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.run([sys.executable, "-c", _ONE_DIAGNOSIS, str(folder)], capture_output=True, text=True,
                              env=env, cwd=cwd)
    if proc.returncode != 0:
        return dict(error=proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_diagnosis(folders, paths=PATHS, out=sys.stdout) -> list[dict]:
    """Diagnose each folder once per path (label, kernel, reuse; fresh process each); print seconds, bearing
    solves, verdicts, and every row's time relative to the first path's."""
    rows = []
    print(f"diagnosis benchmark, one core per diagnosis, load average before {os.getloadavg()}", file=out, flush=True)
    print(f"{'folder':30} {'path':34} {'diagnosis [s]':>13} {'CPU [s]':>8} {'bearing solves':>15}  verdict",
          file=out, flush=True)
    for folder in folders:
        done = []
        name = os.path.basename(os.path.normpath(str(folder)))[:30]
        for label, kernel, reuse, *extra in paths:
            r = _one(folder, kernel, reuse, extra[0] if extra else None)
            rows.append(dict(folder=str(folder), path=label, kernel=kernel, reuse=reuse, **r))
            if "error" in r:
                print(f"{name:30} {label:34} failed: {r['error']}", file=out, flush=True)
                continue
            done.append((label, r))
            print(f"{name:30} {label:34} {r['diagnosis_s']:13.1f} {r['cpu_s']:8.1f} {r['bearing_solves']:15d}  "
                  f"{r['status']} ({', '.join(r['effects']) or '-'})", file=out, flush=True)
        for label, r in done[1:]:
            ref_label, ref = done[0]
            same = (ref["status"], sorted(ref["effects"])) == (r["status"], sorted(r["effects"]))
            print(f"{'':30} {label} / {ref_label}: time {r['diagnosis_s'] / ref['diagnosis_s']:.2f}x, solves "
                  f"{r['bearing_solves'] / max(ref['bearing_solves'], 1):.2f}x; same verdict: {same}", file=out, flush=True)
    print(f"load average after {os.getloadavg()}; target: median <= 20 s per diagnosis (issue 14)", file=out)
    return rows
