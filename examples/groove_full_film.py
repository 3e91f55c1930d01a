"""The groove pressure above which the film is full at every speed of the rig (the plateau of the groove
pressure: a full film's pressure plus a uniform one solves the same Reynolds equation, and a uniform
pressure carries no force, so any larger pressure changes nothing).

    .venv/bin/python examples/groove_full_film.py [--mesh 64x12] [--misalignment-m AX AY] [P_Pa ...]

For each groove pressure, every speed of the virtual rig's default list: the equilibrium of the Laval rotor
(model A) on the rig's bearings with that pressure, and the number of cavitated nodes of each bearing
there (0 at every speed: the film is full at every speed, the pressure lies on its plateau).
"""
from __future__ import annotations

import argparse

import numpy as np

from rotorbearing.models import build_model, equilibrium
from rotorbearing.rig import TABLE_1

SPEEDS_RPS = (3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 60, 70, 80, 90, 100)


def cavitated_nodes(pressure_Pa, misalignment_m, mesh, speeds_rps=SPEEDS_RPS):
    """{speed: cavitated nodes summed over both bearings} at each speed's equilibrium."""
    model = build_model(TABLE_1, "laval", misalignment_m, {"groove_pressure": {"pressure_Pa": pressure_Pa}}, mesh)
    out, q = {}, None
    for s in sorted(speeds_rps):
        eq = equilibrium(model.system(2 * np.pi * s), q)
        q = eq.q
        out[s] = int(sum(np.count_nonzero(~res.lcp.active_set) for res in eq.bearing_results))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pressures", nargs="*", type=float,
                    default=[0, 2e4, 4e4, 6e4, 8e4, 1e5, 1.5e5, 2e5, 3e5, 5e5, 1e6])
    ap.add_argument("--mesh", default="64x12")
    ap.add_argument("--misalignment-m", nargs=2, type=float, default=(-150e-6, 70e-6))
    a = ap.parse_args()
    mesh = tuple(int(v) for v in a.mesh.split("x"))
    print(f"mesh {mesh}, misalignment {a.misalignment_m} m; cavitated nodes (both bearings) per speed")
    for p in a.pressures:
        cav = cavitated_nodes(p, tuple(a.misalignment_m), mesh)
        worst = max(cav, key=cav.get)
        print(f"{p / 1e5:6.3f} bar: full at every speed: {all(v == 0 for v in cav.values())}; "
              f"speeds with cavitation {[s for s, v in cav.items() if v]} (most at {worst} rev/s: {cav[worst]} nodes)",
              flush=True)


if __name__ == "__main__":
    main()
