"""Diagnose a folder as `rotorbearing diagnose` does and write every global search's basins to a JSON-lines file
(which candidate on top of which accepted effects, each basin's end point, its coarse, screened and refined chi^2),
to trace the selection path (docs/diagnosis.md, "2026-12-25 (branch pairpath)"). The diagnosis is unchanged: the
search function is wrapped, not replaced.

    python examples/trace_search.py FOLDER OUT_DIR TRACE.jsonl
"""
from __future__ import annotations

import json
import sys
import time


def _plain(x):
    return {k: float(v) for k, v in (x or {}).items()}


def main(folder, out_dir, trace_path):
    from rotorbearing.diagnosis import diagnose, search

    original = search.global_search
    open(trace_path, "w").close()

    def traced(fit_task, refine_task, base_task, space, **options):
        c0 = time.process_time()
        res = original(fit_task, refine_task, base_task, space, **options)
        rec = dict(effects=list(base_task["effects"]), theta=_plain(base_task["theta"]), n_starts=res.n_starts,
                   n_fits=res.n_fits, bearing_solves=res.bearing_solves, cpu_s=time.process_time() - c0,
                   best=_plain(res.x), best_fun=res.fun,
                   basins=[dict(x=_plain(b.x), fun=b.fun, members=len(b.members), screened_fun=b.screened_fun,
                                screened_x=_plain(b.screened["x"]) if b.screened else None,
                                refined_fun=b.refined_fun, refined_x=_plain(b.refined_x)) for b in res.basins])
        with open(trace_path, "a") as f:
            f.write(json.dumps(rec) + "\n")
        return res

    search.global_search = traced
    c0 = time.process_time()
    r = diagnose(folder, out_dir, plots=False)
    print(json.dumps(dict(status=r.verdict.status, effects=list(r.verdict.effects), bearing_solves=r.bearing_solves,
                          cpu_s=time.process_time() - c0)))


if __name__ == "__main__":
    main(*sys.argv[1:4])
