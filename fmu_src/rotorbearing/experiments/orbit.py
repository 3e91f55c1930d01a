"""Experiment 2 (paper, section 5): rotor orbit at unbalance, 21 rev/s, models A1, A2, B1, B2.

* :func:`run_orbit_models` runs the four monolithic models through :func:`..models.simulate_orbit`
  (one shared system and equilibrium per rotor: A1/A2 share the LAVAL one, B1/B2 the elastic one).
* the orbit's harmonics, ellipse metrics and deviation come from :mod:`rotorbearing.harmonics`
  (re-exported here).
* :func:`runtime_table`: model, run time, time relative to A1 (the paper's Table 2).
"""
from __future__ import annotations

from ..harmonics import OrbitMetrics, orbit_deviation, orbit_harmonics, orbit_metrics, resample_revolution
from ..models import MODEL_NAMES, build_model, equilibrium, model_spec, simulate_orbit
from ..rig import TABLE_1, RigParameters

__all__ = ["OrbitMetrics", "orbit_harmonics", "orbit_metrics", "orbit_deviation", "run_orbit_models",
           "runtime_table", "resample_revolution"]


def run_orbit_models(rig: RigParameters = TABLE_1, misalignment_m=(0.0, 0.0), speed_rps: float | None = None,
                     models=MODEL_NAMES, **options) -> dict:
    """Run the models (default all four) at ``speed_rps`` (default ``rig.orbit_speed_rps``, 21 rev/s).

    Returns ``{name: OrbitResult}``; ``options`` go to :func:`simulate_orbit` (e.g.
    ``n_revolutions_transient``, ``start``, ``samples_per_revolution``). A1/A2 share one LAVAL system
    and equilibrium, B1/B2 one elastic system; the equilibrium is outside the timed run.
    """
    speed = rig.orbit_speed_rps if speed_rps is None else float(speed_rps)
    bearing_options = options.pop("bearing_options", {})
    shared: dict = {}
    results = {}
    for name in models:
        name = str(name).upper()
        letter = name[0]
        if letter not in shared:
            system = build_model(rig, model_spec(name)[0], misalignment_m, speed_rps=speed, **bearing_options).system()
            shared[letter] = (system, equilibrium(system))
        system, eq = shared[letter]
        results[name] = simulate_orbit(name, rig, misalignment_m, speed, system=system, eq=eq, **options)
    return results


def runtime_table(results: dict, reference: str = "A1") -> list[dict]:
    """Rows {model, run_time_s, relative_time, nfev, njev, n_bearing_evaluations} (relative to ``reference``)."""
    ref = results[reference].run_time_s if reference in results else None
    rows = []
    for name, res in results.items():
        rows.append(dict(model=name, run_time_s=res.run_time_s,
                         relative_time=(res.run_time_s / ref) if ref else float("nan"),
                         nfev=res.nfev, njev=res.njev, n_bearing_evaluations=res.n_bearing_evaluations,
                         n_revolutions=res.n_revolutions_transient + res.n_revolutions_record))
    return rows
