"""The Python around the diagnosis's bearing calls, before and after branch diagfast, side by side in one
process: one fit of the shipped folder (tilt, coarse model, 3 accepted steps with the covariance) with

* "before": a RotorBearingSystem built for every Newton and secant call, the effects' key recomputed from the
  registry each time, and ``JournalBearing.forces`` validating every state on its own (the earlier code,
  restored here by monkeypatching);
* "after": today's memos (``DiagnosisModel.system``, ``DiagnosisModel._effects_key``) and the batch validated
  once.

Both must give the same numbers bit for bit and the same bearing solves; CPU seconds by time.process_time,
the two alternated ``REPEAT`` times on fresh models (the minimum of each is printed, with the load).

    python examples/bench_python_overhead.py [REPEAT]
"""
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from rotorbearing.bearing import JournalBearing
from rotorbearing.datafolder import read_folder
from rotorbearing.diagnosis import limit_blas_threads
from rotorbearing.diagnosis.effects import DiagnosisModel
from rotorbearing.diagnosis.fit import Problem
from rotorbearing.diagnosis.gap import build_observations

FOLDER = Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic"
THETA = dict(a_x=-150e-6, a_y=70e-6, tilt_x=1e-4, tilt_y=2e-3)


def _system_before(self, theta, omega):
    return self._model(theta)[0].system(omega, (theta["a_x"], theta["a_y"]))


def _effects_key_before(self, theta):
    effects = self.effect_parameters(theta)
    return tuple((name, tuple(p.values())) for name, p in effects.items())


def _forces_before(self, r_points, v_points, omega, a=(0.0, 0.0)):
    import numpy as np

    r_points = np.asarray(r_points, dtype=float).reshape(-1, 2)
    v_points = np.asarray(v_points, dtype=float).reshape(-1, 2)
    out = np.empty((r_points.shape[0], 2))
    for i, (r, v) in enumerate(zip(r_points, v_points)):
        r_, v_, omega_, a_ = self._validated(r, v, omega, a)
        _, e0 = self._check_film(r_, a_)
        out[i] = self._run_compiled_kernel(e0, v_, omega_, False)[5]
    return out


@contextmanager
def before():
    saved = DiagnosisModel.system, DiagnosisModel._effects_key, JournalBearing.forces
    DiagnosisModel.system, DiagnosisModel._effects_key, JournalBearing.forces = (
        _system_before, _effects_key_before, _forces_before)
    try:
        yield
    finally:
        DiagnosisModel.system, DiagnosisModel._effects_key, JournalBearing.forces = saved


def one_fit(obs, rig):
    problem = Problem(obs, rig, fine_mesh=None, check_mesh=None)
    t0 = time.process_time()
    f = problem.fit(("angular_misalignment",), THETA, max_iter=3, covariance=True)
    return time.process_time() - t0, problem.bearing_solves, (f.chi2, tuple(f.theta.values()), f.cov.tobytes())


def main(repeat=3):
    limit_blas_threads()
    folder = read_folder(FOLDER)
    obs = build_observations(folder)
    one_fit(obs, folder.rig)  # kernels loaded, caches warm
    print(f"load average before {os.getloadavg()}")
    rows = {"before": [], "after": []}
    for _ in range(repeat):
        with before():
            rows["before"].append(one_fit(obs, folder.rig))
        rows["after"].append(one_fit(obs, folder.rig))
    b, a = min(r[0] for r in rows["before"]), min(r[0] for r in rows["after"])
    same = all(r[2] == rows["before"][0][2] for r in rows["before"] + rows["after"])
    solves = {k: {r[1] for r in v} for k, v in rows.items()}
    print(f"fit (tilt, 3 steps + covariance): before {b:.2f} s CPU, after {a:.2f} s CPU ({b / a:.2f}x); "
          f"all runs: before {[round(r[0], 2) for r in rows['before']]}, after {[round(r[0], 2) for r in rows['after']]}")
    print(f"bearing solves {solves}; identical results: {same}; load average after {os.getloadavg()}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
