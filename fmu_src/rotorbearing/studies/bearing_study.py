"""Bearing study: mesh convergence (docs/mesh_convergence.md) and the bearing benchmark.

`rotorbearing bench bearing` prints, measured side by side in one run (interleaved rounds,
medians): a force evaluation and an (F, K_f, D_f) evaluation on the paper's 16 x 3 mesh along
a realistic orbit (warm-started), numpy and compiled kernels, against the floor of one dense
LU factor-and-solve of the same free system; a JournalBearing.fmu set/doStep/get cycle
against a direct evaluate, and the FMU's instantiation with a cold and a warm kernel cache
(:mod:`rotorbearing.fmus.overhead`, a layer above this one); the equilibrium-and-coefficients job of ROSS's PlainJournal, and ROSS itself on it when
``--ross-python`` names an interpreter with ROSS (3.x needs Python >= 3.13).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import lapack

from ..bearing import JournalBearing
from ..rig import TABLE_1

MESHES = ((16, 3), (32, 6), (64, 12), (128, 24))
ROSS_SPEEDS_RPS = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0)  # the bearing benchmark's job against ROSS PlainJournal
ROSS_LOAD_N = 25.0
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


def _best_of(fn, n=5):
    """Best wall and best CPU seconds of ``n`` calls of ``fn()``.  On a loaded machine a short job often
    runs within one time slice while a long one never does: compare jobs of different lengths by their
    CPU time."""
    walls, cpus = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return min(walls), min(cpus)


def _equilibrium_floor(rig, rows):
    """The least work of the job: build the bearing and evaluate F, K, D once at each equilibrium."""
    jb = JournalBearing.from_rig(rig, kernel="compiled")
    for row in rows:
        jb.evaluate(row["position_m"], (0.0, 0.0), 2 * np.pi * row["speed_rps"])


def _time_per_call(fn, n):
    start = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - start) / n


def _interleaved(cases, n, rounds):
    """Median time per call (s) of each case, measured in interleaved rounds (machine load hits all alike)."""
    times = {name: [] for name in cases}
    for _ in range(rounds):
        for name, fn in cases.items():
            fn(0)
            times[name].append(_time_per_call(fn, n))
    return {name: float(np.median(t)) for name, t in times.items()}


def _lu_floor_system(jb, r, v, omega):
    """The dense free system A_ff, b_f of one state (the LU floor's input)."""
    ops = jb.ops
    e_x, e_y, _ = jb._eccentricity_at_points(np.asarray(r, float), np.zeros(2))
    kin = jb._kinematics(e_x, e_y, np.asarray(v, float), omega)
    return ops.free_system(ops.element_poiseuille(ops.poiseuille_coefficient(kin.h, jb.density, jb.viscosity)),
                           ops.element_rhs(kin, jb.density), None)


def bench_kernels(rig=TABLE_1, n=200, rounds=5) -> dict:
    """Force-only and force + K + D per evaluation, numpy and compiled kernels, against one dense LU."""
    bearings = {k: JournalBearing.from_rig(rig, kernel=k) for k in ("numpy", "compiled")}
    jb = bearings["numpy"]
    r, v, omega = _orbit(jb.clearance, n)
    A, b = _lu_floor_system(jb, r[0], v[0], omega)
    cases = {"dense LU": lambda i: lapack.dgesv(A, b)}
    for kernel, bearing in bearings.items():
        cases[f"{kernel} force"] = lambda i, bb=bearing: bb.evaluate(r[i], v[i], omega, linearize=False)
        cases[f"{kernel} F+K+D"] = lambda i, bb=bearing: bb.evaluate(r[i], v[i], omega)
    t = _interleaved(cases, n, rounds)
    iterations = float(np.mean([jb.evaluate(r[i], v[i], omega, linearize=False).lcp.iterations for i in range(n)]))
    return dict(free_unknowns=int(jb.ops.n_free), times_s=t, mean_lcp_iterations=iterations)


def _short_bearing_start(jb, omega, load_N):
    """Journal position of Ocvirk's short bearing under a vertical load (closed form; Newton's first guess).

    W = (mu omega R L^3 / (4 c^2)) eps / (1 - eps^2)^2 sqrt(pi^2 (1 - eps^2) + 16 eps^2), solved for eps
    by bisection; the journal sits at attitude psi = atan(pi sqrt(1 - eps^2) / (4 eps)) from the load line,
    ahead in the sense of rotation (+x to +y)."""
    scale = jb.viscosity * omega * jb.journal_radius * jb.length ** 3 / (4 * jb.clearance ** 2)
    lo, hi = 0.0, 0.95
    for _ in range(30):  # eps to 1e-9
        eps = 0.5 * (lo + hi)
        load = scale * eps / (1 - eps ** 2) ** 2 * math.sqrt(math.pi ** 2 * (1 - eps ** 2) + 16 * eps ** 2)
        lo, hi = (eps, hi) if load < load_N else (lo, eps)
    psi = math.atan2(math.pi * math.sqrt(1 - eps ** 2), 4 * eps)
    angle = -0.5 * math.pi + psi  # load line: straight down from the centre
    return eps * jb.clearance * np.array([math.cos(angle), math.sin(angle)])


def _predict(history, omega):
    """Next equilibrium from the last ones on the branch, in u = log(omega).

    At v = 0 the force is omega f(r), so along the branch F(r, omega) = W gives dr/du = K^-1 W: with two
    equilibria (r, dr/du) known, the cubic Hermite extrapolation; with one, the tangent."""
    u = math.log(omega)
    u1, r1, s1 = history[-1]
    if len(history) == 1:
        return r1 + s1 * (u - u1)
    u0, r0, s0 = history[-2]
    h = u1 - u0
    t = (u - u0) / h
    h00, h10, h01, h11 = 2 * t ** 3 - 3 * t ** 2 + 1, t ** 3 - 2 * t ** 2 + t, -2 * t ** 3 + 3 * t ** 2, t ** 3 - t ** 2
    return h00 * r0 + h10 * h * s0 + h01 * r1 + h11 * h * s1


def equilibrium_job(rig=TABLE_1, speeds_rps=ROSS_SPEEDS_RPS, load_N=ROSS_LOAD_N, kernel=None, counts=None):
    """ROSS PlainJournal's job on our model: equilibrium under a vertical load and the 8 coefficients at
    each speed.

    Newton on F(r) = (0, load) with the frozen-set tangent K as Jacobian, to |F - load| <= 1e-9 load;
    the coefficients are those of the converged evaluation.  The first speed starts from Ocvirk's short
    bearing, the next ones from the branch's extrapolation (:func:`_predict`); one bearing carries its
    LCP active set from evaluation to evaluation and speed to speed.  ``counts`` (a list) receives the
    evaluations per speed."""
    jb = JournalBearing.from_rig(rig, kernel=kernel)
    target = np.array([0.0, load_N])
    rows, history = [], []  # history: (log omega, r, dr/dlog omega) at the equilibria
    for speed in speeds_rps:
        omega = 2 * np.pi * speed
        r = _predict(history, omega) if history else _short_bearing_start(jb, omega, load_N)
        limit = 0.9 * jb.clearance
        if np.hypot(*r) > limit:
            r *= limit / np.hypot(*r)
        for evaluations in range(1, 51):
            res = jb.evaluate(r, (0.0, 0.0), omega)
            residual = res.force - target
            if np.abs(residual).max() <= 1e-9 * load_N:
                break
            step = np.linalg.solve(res.stiffness, residual)
            limit = 0.5 * (jb.clearance - np.hypot(*r))  # stay inside the clearance
            scale = min(1.0, limit / max(np.hypot(*step), 1e-300))
            r = r + scale * step
        else:
            raise RuntimeError(f"equilibrium under {load_N} N at {speed} rev/s not found in 50 Newton steps")
        if counts is not None:
            counts.append(evaluations)
        history.append((math.log(omega), r, np.linalg.solve(res.stiffness, target)))
        rows.append(dict(speed_rps=speed, position_m=r.tolist(), eccentricity_ratio=res.eccentricity_ratio,
                         K=res.stiffness.tolist(),
                         D=res.damping.tolist()))
    return rows


_ROSS_SCRIPT = """
import json, sys, time, warnings
try:
    import numpy as np
    import ross
    from ross.bearings.lubricants import lubricants_dict
    from ross.bearings.plain_journal import PlainJournal
except Exception as exc:
    print(json.dumps(dict(error=f"cannot import ross.PlainJournal: {type(exc).__name__}: {exc}")))
    sys.exit(0)
warnings.filterwarnings("ignore")
p = json.loads(sys.argv[1])
lubricant = dict(lubricants_dict["ISOVG32"], **p["lubricant"])
seconds, cpu = [], []
for _ in range(4):  # the first call includes ROSS's own JIT/cache loading; the best of the others is warm
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        b = PlainJournal(n=0, pad_axial_length=p["length"], journal_diameter=2 * p["journal_radius"],
                         radial_clearance=p["clearance"], n_pads=1, pad_arc=np.deg2rad(p["pad_arc_deg"]), preload=0,
                         oil_supply_temperature=p["temperature_K"], speed=np.array(p["omegas"]), fxs_load=0,
                         fys_load=-p["load_N"], lubricant=lubricant, thermal_type=None,
                         total_ex_film=p["n_circumferential"], total_ez_film=p["n_axial"])
    except Exception as exc:
        print(json.dumps(dict(error=f"PlainJournal failed: {type(exc).__name__}: {exc}", version=ross.__version__)))
        sys.exit(0)
    seconds.append(time.perf_counter() - t0)
    cpu.append(time.process_time() - c0)
print(json.dumps(dict(seconds=min(seconds[1:]), cpu_s=min(cpu[1:]), warm_calls=len(seconds) - 1, first_call_s=seconds[0], version=ross.__version__,
                      kxx=list(map(float, b.kxx)))))
"""


def run_ross(ross_python, rig=TABLE_1, speeds_rps=ROSS_SPEEDS_RPS, load_N=ROSS_LOAD_N, timeout=1800) -> dict:
    """Time ROSS's PlainJournal on the same job in another interpreter (ROSS 3.x needs Python >= 3.13).

    Returns {"seconds", "version", ...} or {"error": message}; never raises on a missing or broken ROSS.
    """
    exe = shutil.which(str(ross_python)) or str(ross_python)
    if not Path(exe).is_file():
        return dict(error=f"--ross-python {ross_python!r}: no such interpreter")
    jb = JournalBearing.from_rig(rig)
    # ROSS 3.1's PlainJournal: isothermal (thermal_type=None), one land of 358 deg (its film needs an
    # axial groove), our viscosity at both reference temperatures, its axial element count even
    params = dict(length=jb.length, journal_radius=jb.journal_radius, clearance=jb.clearance,
                  n_circumferential=jb.mesh.n_circumferential, n_axial=jb.mesh.n_axial + jb.mesh.n_axial % 2,
                  load_N=load_N, omegas=[2 * np.pi * s for s in speeds_rps], temperature_K=313.15, pad_arc_deg=358.0,
                  lubricant=dict(liquid_viscosity1=jb.viscosity, liquid_viscosity2=jb.viscosity * 0.999,
                                 liquid_density=jb.density))
    try:
        proc = subprocess.run([exe, "-c", _ROSS_SCRIPT, json.dumps(params)], capture_output=True, text=True,
                              timeout=timeout)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return dict(error=f"running {exe}: {type(exc).__name__}: {exc}")
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        return dict(error=f"{exe} exited with {proc.returncode}: {proc.stderr.strip()[-500:]}")
    try:
        return json.loads(lines[-1])
    except json.JSONDecodeError:
        return dict(error=f"{exe} printed no result: {lines[-1][:200]}")


def bench_bearing(rig=TABLE_1, n=200, rounds=5, ross_python=None, out=sys.stdout) -> dict:
    """`rotorbearing bench bearing`: the kernels against the LU floor and the ROSS job, side by side in one
    run (never asserted); the FMU cycle is :func:`rotorbearing.fmus.overhead.bench_fmu_overhead`."""
    kernels = bench_kernels(rig, n, rounds)
    t = kernels["times_s"]
    lu = t["dense LU"]
    report = dict(kernels=kernels, blas=_blas_info(), load=_load())
    print(f"bearing benchmark: {rig.description or 'rig'}", file=out)
    print(f"  16 x 3 mesh, {kernels['free_unknowns']} free unknowns, {n} states along a 21 rev/s orbit "
          f"(warm-started), median of {rounds} interleaved rounds; load average {report['load']}", file=out)
    print(f"  BLAS: {report['blas']}", file=out)
    print(f"  {'':24s} {'numpy':>18s} {'compiled':>18s}", file=out)
    for what in ("force", "F+K+D"):
        cells = [f"{t[f'{k} {what}'] * 1e6:8.1f} us {t[f'{k} {what}'] / lu:5.2f}x" for k in ("numpy", "compiled")]
        print(f"  {what + ' per evaluation':24s} {cells[0]:>18s} {cells[1]:>18s}", file=out)
    print(f"  {'dense LU factor+solve':24s} {lu * 1e6:8.1f} us (the floor)", file=out)
    print(f"  mean LCP pivoting steps  {kernels['mean_lcp_iterations']:.2f}", file=out)
    job, cpu, counts = {}, {}, {}
    for kernel in ("numpy", "compiled"):
        counts[kernel] = []
        ours = equilibrium_job(rig, kernel=kernel, counts=counts[kernel])
        job[kernel], cpu[kernel] = _best_of(lambda: equilibrium_job(rig, kernel=kernel))
    t_ours = job["compiled"]
    build, build_cpu = _best_of(lambda: JournalBearing.from_rig(rig, kernel="compiled"))
    floor, floor_cpu = _best_of(lambda: _equilibrium_floor(rig, ours))
    report.update(equilibrium_job_s=job, equilibrium_job_cpu_s=cpu, equilibrium_evaluations=counts,
                  bearing_build_s=build, equilibrium_floor_s=floor, equilibrium_floor_cpu_s=floor_cpu)
    print(f"  equilibrium under {ROSS_LOAD_N} N + 8 coefficients at {len(ROSS_SPEEDS_RPS)} speeds "
          f"(eps {ours[0]['eccentricity_ratio']:.3f} .. {ours[-1]['eccentricity_ratio']:.3f}), best of 5, wall (CPU): "
          f"numpy {job['numpy'] * 1e3:.1f} ms ({cpu['numpy'] * 1e3:.1f} ms), compiled {t_ours * 1e3:.2f} ms "
          f"({cpu['compiled'] * 1e3:.2f} ms); {sum(counts['compiled'])} evaluations {counts['compiled']}; "
          f"building the bearing {build * 1e3:.2f} ms; floor (build + one F+K+D per speed) {floor * 1e3:.2f} ms "
          f"({floor_cpu * 1e3:.2f} ms)", file=out)
    if ross_python is None:
        print("  ROSS: not run (--ross-python PATH: an interpreter with ROSS 3.1, Python >= 3.13)", file=out)
    else:
        ross = run_ross(ross_python, rig)
        report["ross"] = ross
        if "error" in ross:
            print(f"  ROSS: {ross['error']}", file=out)
        else:
            r_cpu = ross.get("cpu_s", float("nan"))
            print(f"  ROSS {ross.get('version')} PlainJournal, same job: {ross['seconds']:.3f} s warm ({r_cpu:.3f} s CPU), "
                  f"best of {ross.get('warm_calls', 1)} (first call in its process {ross.get('first_call_s', float('nan')):.2f} s)",
                  file=out)
            print(f"  ROSS / ours, CPU (wall): compiled {r_cpu / cpu['compiled']:.0f}x ({ross['seconds'] / t_ours:.0f}x), "
                  f"numpy {r_cpu / cpu['numpy']:.0f}x ({ross['seconds'] / job['numpy']:.0f}x), the floor "
                  f"{r_cpu / floor_cpu:.0f}x ({ross['seconds'] / floor:.0f}x)", file=out)
    return report


def _blas_info():
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "threadpoolctl not installed (BLAS threads as set by OPENBLAS_NUM_THREADS etc.)"
    return ", ".join(f"{p['internal_api']} {p['num_threads']} thread(s)" for p in threadpool_info()
                     if p.get("user_api") == "blas")


def _load():
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"
