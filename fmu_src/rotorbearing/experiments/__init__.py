"""Physics of the paper's two experiments (section 5), as importable functions.

* :mod:`.equilibrium` -- experiment 1: static equilibrium curve over speed, mean bearing
  coefficients, identification of the parallel misalignment ``a`` by least squares.
* :mod:`.orbit` -- experiment 2: unbalance orbits of models A1, A2, B1, B2 at 21 rev/s,
  orbit shape metrics (forward/backward harmonics, ellipse axes), orbit deviation, run times.
"""
from .equilibrium import EquilibriumCurve, MisalignmentFit, equilibrium_curve, identify_misalignment, mean_coefficients
from .orbit import (OrbitMetrics, orbit_deviation, orbit_harmonics, orbit_metrics, run_orbit_models,
                    runtime_table)

__all__ = [
    "EquilibriumCurve",
    "MisalignmentFit",
    "equilibrium_curve",
    "identify_misalignment",
    "mean_coefficients",
    "OrbitMetrics",
    "orbit_harmonics",
    "orbit_metrics",
    "orbit_deviation",
    "run_orbit_models",
    "runtime_table",
]
