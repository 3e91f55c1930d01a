"""Bearing study: mesh convergence (docs/mesh_convergence.md) and the bearing benchmark.

`rotorbearing bench bearing` prints, measured side by side in one run, the time of a
force evaluation and of an (F, K_f, D_f) evaluation on the paper's 16 x 3 mesh along a
realistic orbit (warm-started), against the floor of one dense LU factor-and-solve of
the same free system.
"""
from __future__ import annotations

import importlib.util
import sys
import time

import numpy as np
from scipy.linalg import lapack

from ..bearing import JournalBearing
from ..rig import TABLE_1

MESHES = ((16, 3), (32, 6), (64, 12), (128, 24))
ECCENTRICITIES = (0.2, 0.6, 0.9)


def _state(eps, clearance):
    """Journal below centre, rotated by a typical attitude angle."""
    angle = -np.pi / 2 + 0.6
    return eps * clearance * np.array([np.cos(angle), np.sin(angle)])


def mesh_convergence(rig=TABLE_1, speed_rps=21.0, meshes=MESHES, eccentricities=ECCENTRICITIES):
    """Force magnitude, attitude and mean coefficients per mesh, with errors relative to the finest."""
    omega = 2 * np.pi * speed_rps
    rows = []
    for eps in eccentricities:
        results = {}
        for n_c, n_a in meshes:
            jb = JournalBearing.from_rig(rig, n_circumferential=n_c, n_axial=n_a)
            res = jb.evaluate(_state(eps, jb.clearance), [0.0, 0.0], omega)
            results[(n_c, n_a)] = res
        finest = results[meshes[-1]]
        for mesh, res in results.items():
            rows.append(dict(eps=eps, mesh=f"{mesh[0]}x{mesh[1]}", force_N=float(np.hypot(*res.force)),
                             force_err=float(np.linalg.norm(res.force - finest.force) / np.hypot(*finest.force)),
                             K_err=float(np.abs(res.stiffness - finest.stiffness).max() / np.abs(finest.stiffness).max()),
                             D_err=float(np.abs(res.damping - finest.damping).max() / np.abs(finest.damping).max())))
    return rows


def mesh_convergence_markdown(rows, speed_rps=21.0) -> str:
    lines = [
        "# Mesh convergence of the bearing model",
        "",
        f"Table 1 bearing (R2 = 50 mm, c = 170 um, L = 20 mm), {speed_rps} rev/s, journal at the given",
        "eccentricity ratio (attitude 0.6 rad from straight down). Errors are relative to the finest mesh",
        "(128 x 24): |F - F_ref| / |F_ref| and max-entry errors of K_f and D_f relative to their largest entry.",
        "Regenerate with `rotorbearing mesh-study`.",
        "",
        "| eps | mesh | abs(F) [N] | force error | K_f error | D_f error |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['eps']} | {r['mesh']} | {r['force_N']:.4g} | {r['force_err']:.2e} | {r['K_err']:.2e} | {r['D_err']:.2e} |")
    return "\n".join(lines) + "\n"


def _orbit(clearance, n=400, speed_rps=21.0):
    """A realistic unbalance orbit: ellipse of 20 x 12 um around an eccentric equilibrium."""
    omega = 2 * np.pi * speed_rps
    t = np.linspace(0, 2 / speed_rps, n)
    centre = _state(0.5, clearance)
    r = centre[:, None] + np.array([20e-6 * np.cos(omega * t), 12e-6 * np.sin(omega * t)])
    v = np.array([-20e-6 * omega * np.sin(omega * t), 12e-6 * omega * np.cos(omega * t)])
    return r.T, v.T, omega


def _time_per_call(fn, n):
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - start) / n


def bench_bearing(rig=TABLE_1, n=400, out=sys.stdout) -> dict:
    jb = JournalBearing.from_rig(rig)
    r, v, omega = _orbit(jb.clearance, n)
    jb.evaluate(r[0], v[0], omega)  # warm start and caches
    t_force = _time_per_call(lambda i: jb.evaluate(r[i], v[i], omega, linearize=False), n)
    t_full = _time_per_call(lambda i: jb.evaluate(r[i], v[i], omega), n)
    # the floor: one dense LU factor-and-solve of the same free system
    ops = jb.ops
    e_x, e_y, _ = jb._eccentricity_at_points(r[0], np.zeros(2))
    kin = jb._kinematics(e_x, e_y, v[0], omega)
    A, b = ops.free_system(ops.element_poiseuille(ops.poiseuille_coefficient(kin.h, jb.density, jb.viscosity)),
                           ops.element_rhs(kin, jb.density), None)
    t_lu = _time_per_call(lambda i: lapack.dgesv(A, b), n * 5)
    iterations = np.mean([jb.evaluate(r[i], v[i], omega, linearize=False).lcp.iterations for i in range(n)])
    try:
        from threadpoolctl import threadpool_info

        blas = ", ".join(f"{p['internal_api']} {p['num_threads']} thread(s)" for p in threadpool_info()
                         if p.get("user_api") == "blas")
    except ImportError:
        blas = "threadpoolctl not installed (BLAS threads as set by OPENBLAS_NUM_THREADS etc.)"
    ross = ("not installable beside us: ROSS 3.x needs Python >= 3.13, this is "
            f"{sys.version_info.major}.{sys.version_info.minor}") if importlib.util.find_spec("ross") is None else \
        "installed, but the side-by-side ROSS run is not implemented yet"
    report = dict(free_unknowns=int(ops.n_free), force_us=t_force * 1e6, force_K_D_us=t_full * 1e6,
                  dense_lu_us=t_lu * 1e6, force_over_lu=t_force / t_lu, full_over_lu=t_full / t_lu,
                  mean_lcp_iterations=float(iterations), blas=blas, ross=ross)
    print(f"bearing benchmark, {rig.description or 'rig'}: 16 x 3 mesh, {ops.n_free} free unknowns, "
          f"{n} states along a 21 rev/s orbit (warm-started)", file=out)
    print(f"  BLAS: {blas}", file=out)
    print(f"  force evaluation           {t_force * 1e6:9.1f} us   ({t_force / t_lu:5.1f} x LU floor)", file=out)
    print(f"  force + K_f + D_f          {t_full * 1e6:9.1f} us   ({t_full / t_lu:5.1f} x LU floor)", file=out)
    print(f"  dense LU factor+solve      {t_lu * 1e6:9.1f} us   (the floor)", file=out)
    print(f"  mean LCP pivoting steps    {iterations:9.2f}", file=out)
    print(f"  ROSS fluid-film bearing:   {ross}", file=out)
    return report
