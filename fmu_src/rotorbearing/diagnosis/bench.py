"""`rotorbearing bench diagnosis`: seconds and bearing solves of one diagnosis, per bearing kernel.

Each diagnosis runs in a fresh interpreter of its own (the bearing kernel is chosen per process with
``ROTORBEARING_KERNEL``), one after the other on the same folder, so the printed ratios are measured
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


def _one(folder, kernel: str) -> dict:
    env = dict(os.environ, ROTORBEARING_KERNEL=kernel, ROTORBEARING_BLAS_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as cwd:
        proc = subprocess.run([sys.executable, "-c", _ONE_DIAGNOSIS, str(folder)], capture_output=True, text=True,
                              env=env, cwd=cwd)
    if proc.returncode != 0:
        return dict(error=proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_diagnosis(folders, kernels=("compiled", "numpy"), out=sys.stdout) -> list[dict]:
    """Diagnose each folder once per kernel (fresh process each); print seconds, bearing solves, verdicts."""
    rows = []
    print(f"diagnosis benchmark, one core per diagnosis, load average before {os.getloadavg()}", file=out, flush=True)
    print(f"{'folder':40} {'kernel':9} {'diagnosis [s]':>13} {'CPU [s]':>8} {'bearing solves':>15}  verdict",
          file=out, flush=True)
    for folder in folders:
        by_kernel = {}
        for kernel in kernels:
            r = _one(folder, kernel)
            by_kernel[kernel] = r
            rows.append(dict(folder=str(folder), kernel=kernel, **r))
            name = os.path.basename(os.path.normpath(str(folder)))[:40]
            if "error" in r:
                print(f"{name:40} {kernel:9} failed: {r['error']}", file=out, flush=True)
                continue
            print(f"{name:40} {kernel:9} {r['diagnosis_s']:13.1f} {r['cpu_s']:8.1f} {r['bearing_solves']:15d}  "
                  f"{r['status']} ({', '.join(r['effects']) or '-'})", file=out, flush=True)
        ok = [k for k in kernels if "error" not in by_kernel[k]]
        if len(ok) == 2:
            a, b = (by_kernel[k] for k in ok)
            same = (a["status"], a["effects"]) == (b["status"], b["effects"])
            print(f"{'':40} {ok[1]}/{ok[0]} time {b['diagnosis_s'] / a['diagnosis_s']:.2f}x; same verdict: {same}",
                  file=out, flush=True)
    print(f"load average after {os.getloadavg()}; target: median <= 20 s per diagnosis (issue 14)", file=out)
    return rows
