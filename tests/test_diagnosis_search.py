"""The global multi-start search (diagnosis/search.py).

Fabricated objectives (no bearing solve) with two basins, where a local fit from the default start ends in
the wrong one: the search must find the global basin and report both. Then one small real case: a tilt
whose direction is far from where a single local fit from the default start goes, coarse mesh, few speeds.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize

from rotorbearing.diagnosis.search import Polar, Size, Space, cluster, global_search

# two wells in ln(p): a shallow one at p = 0.05 (value 1) and the global one at p = 20 (value 0)
SHALLOW, DEEP = 0.05, 20.0


def _wells(p):
    u = math.log(max(p, 1e-12))
    return min(1.0 + (u - math.log(SHALLOW)) ** 2, (u - math.log(DEEP)) ** 2)


def _brief_fit(task, rng):
    """A few iterations of a local method from the start (what a brief LM fit is to the real problem)."""
    u0 = math.log(task["start"]["p"])
    r = scipy.optimize.minimize(lambda u: _wells(math.exp(u[0])), [u0], method="Nelder-Mead",
                                options=dict(maxiter=task["max_iter"]))
    return dict(x={"p": float(math.exp(r.x[0]))}, fun=float(r.fun), evaluations=int(r.nfev), bearing_solves=0)


def _refine(task, rng):
    r = scipy.optimize.minimize(lambda u: _wells(math.exp(u[0])), [math.log(task["start"]["p"])],
                                method="Nelder-Mead", options=dict(xatol=1e-8, fatol=1e-12))
    return dict(x={"p": float(math.exp(r.x[0]))}, fun=float(r.fun), evaluations=int(r.nfev), bearing_solves=0)


def test_size_search_finds_global_basin_and_reports_both():
    # a local fit from a small start ends in the shallow well: the trap the search must escape
    trapped = _refine({"start": {"p": 0.01}}, None)
    assert abs(math.log(trapped["x"]["p"] / SHALLOW)) < 0.01 and trapped["fun"] == pytest.approx(1.0, abs=1e-6)

    space = Space((Size("p", 1e-3, 1e3, n=7),))
    res = global_search(_brief_fit, _refine, {"max_iter": 40}, space, n_refine=2)
    assert res.success
    assert abs(math.log(res.x["p"] / DEEP)) < 1e-3 and res.fun < 1e-8
    assert len(res.basins) == 2
    centres = sorted(b.x["p"] for b in res.basins)
    assert abs(math.log(centres[0] / SHALLOW)) < 0.2 and abs(math.log(centres[1] / DEEP)) < 0.2
    assert res.n_starts == 7 and res.n_fits == 7 and sum(b.n_members for b in res.basins) == 7
    assert res.n_refined == 2 and res.best is res.basins[0]



def _brief_fit_misranking(task, rng):
    """A brief fit on a proxy that ranks the two wells the wrong way round (what the coarse model with the
    corrections frozen without the candidate did to a near-limit tilt's directions): same minima, the
    depths swapped."""
    def proxy(p):
        u = math.log(max(p, 1e-12))
        return min((u - math.log(SHALLOW)) ** 2, 1.0 + (u - math.log(DEEP)) ** 2)

    r = scipy.optimize.minimize(lambda u: proxy(math.exp(u[0])), [math.log(task["start"]["p"])],
                                method="Nelder-Mead", options=dict(maxiter=task["max_iter"]))
    return dict(x={"p": float(math.exp(r.x[0]))}, fun=float(r.fun), evaluations=int(r.nfev), bearing_solves=0)


def test_screening_reranks_basins_that_the_coarse_proxy_misranks():
    """With one basin to refine, the coarse ranking alone refines the proxy's best (the shallow well of the
    true objective); screening every basin by one refinement stage ranks them on the true objective and the
    global well wins. The refinement stage resumes from the screening's result."""
    space = Space((Size("p", 1e-3, 1e3, n=7),))
    seen = []

    def refine(task, rng):
        seen.append((task.get("cycles"), task.get("resume") is not None))
        return _refine(task, rng)

    coarse_only = global_search(_brief_fit_misranking, refine, {"max_iter": 40, "cycles": 3}, space, n_refine=1,
                                n_screen=0)
    assert abs(math.log(coarse_only.x["p"] / SHALLOW)) < 1e-3 and coarse_only.fun == pytest.approx(1.0, abs=1e-6)
    assert seen == [(3, False)]  # the base task's cycles, all in one stage
    seen.clear()
    screened = global_search(_brief_fit_misranking, refine, {"max_iter": 40, "cycles": 3}, space, n_refine=1,
                             n_screen=4)
    assert abs(math.log(screened.x["p"] / DEEP)) < 1e-3 and screened.fun < 1e-8
    assert len(screened.basins) == 2 and all(b.screened_fun is not None for b in screened.basins)
    assert screened.n_refined == 1 and screened.best.refined_fun < 1e-8
    assert seen == [(1, False), (1, False), (2, True)]

# a polar pair with the tilt's symmetry: f(t) = f(-t); global well at direction 100 deg, a shallow one at
# 10 deg (both mod 180), magnitude 1.5 in both
TRUE_DIR, FALSE_DIR, MAG = math.radians(100.0), math.radians(10.0), 1.5


def _polar_objective(v):
    m = math.hypot(*v)
    phi = math.atan2(v[1], v[0])

    def well(centre, depth):
        d = (phi - centre + math.pi / 2) % math.pi - math.pi / 2  # direction difference mod pi
        return depth + (d / 0.3) ** 2 + (math.log(max(m, 1e-9) / MAG) / 0.3) ** 2

    return min(well(TRUE_DIR, 0.0), well(FALSE_DIR, 2.0))


def _polar_fit(task, rng, opts=None):
    s = task["start"]
    r = scipy.optimize.minimize(_polar_objective, [s["tx"], s["ty"]], method="Nelder-Mead",
                                options=opts or dict(maxiter=task["max_iter"]))
    return dict(x={"tx": float(r.x[0]), "ty": float(r.x[1])}, fun=float(r.fun), evaluations=int(r.nfev),
                bearing_solves=0)


def _polar_refine(task, rng):
    return _polar_fit(task, rng, dict(xatol=1e-9, fatol=1e-12))


def test_polar_search_covers_the_circle_and_respects_the_symmetry():
    ax = Polar("tx", "ty", 0.5, 3.0, n_magnitudes=2, n_directions=7, period=math.pi)
    starts = ax.starts()
    assert len(starts) == 14
    # 7 directions over the full circle are 7 distinct directions mod pi, pi/7 apart
    dirs = sorted({round(math.atan2(s["ty"], s["tx"]) % math.pi, 9) for s in starts})
    assert len(dirs) == 7 and np.allclose(np.diff(dirs), math.pi / 7)
    # t and -t are one point
    assert ax.distance({"tx": 1.0, "ty": 0.2}, {"tx": -1.0, "ty": -0.2}) < 1e-12

    # a local fit from the default start direction (0 deg) ends in the shallow basin at 10 deg
    trapped = _polar_refine({"start": {"tx": 1.0, "ty": 0.0}}, None)
    assert ax.distance(trapped["x"], {"tx": MAG * math.cos(FALSE_DIR), "ty": MAG * math.sin(FALSE_DIR)}) < 0.1

    res = global_search(_polar_fit, _polar_refine, {"max_iter": 60}, Space((ax,)), n_refine=2)
    m, phi = ax.polar(res.x)
    assert abs(m - MAG) < 1e-3 and abs(phi - TRUE_DIR) < 1e-3 and res.fun < 1e-8
    found = sorted(round(math.degrees(ax.polar(b.x)[1])) for b in res.basins)
    assert len(res.basins) == 2 and abs(found[0] - 10) <= 3 and abs(found[1] - 100) <= 3


def test_cluster_groups_within_radius_best_first():
    pts = [0.0, 0.5, 5.0, 5.4, 0.9]
    vals = [3.0, 1.0, 0.5, 2.0, 4.0]
    basins = cluster(pts, vals, lambda a, b: abs(a - b), radius=1.0)
    assert basins == [(2, [2, 3]), (1, [1, 0, 4])]


def test_search_reports_starts_without_solution():
    def fit(task, rng):
        if task["start"]["p"] > 10:
            return dict(x=None, fun=math.inf, evaluations=1, bearing_solves=3)
        return _brief_fit(task, rng)

    res = global_search(fit, _refine, {"max_iter": 40}, Space((Size("p", 1e-3, 1e3, n=7),)), n_refine=1)
    # 1e3 and 1e2 have no solution here; the other starts still find both wells
    assert res.n_starts == 7 and res.n_fits == 5 and res.bearing_solves == 6
    assert res.success and abs(math.log(res.x["p"] / DEEP)) < 1e-3


def test_a_task_that_raises_fails_the_search_and_is_not_counted_as_a_dead_start():
    """A start without an end point returns x=None (counted above); a task that raises (a defect: bad
    inputs, a bug, a model error that is not a missing equilibrium) must stop the search with its error."""
    def broken_fit(task, rng):
        if task["start"]["p"] > 10:
            raise KeyError("no such parameter")
        return _brief_fit(task, rng)

    with pytest.raises(RuntimeError, match=r"(?s)search start task.*KeyError"):
        global_search(broken_fit, _refine, {"max_iter": 40}, Space((Size("p", 1e-3, 1e3, n=7),)), n_refine=1)

    def broken_refine(task, rng):
        raise TypeError("not plain data")

    with pytest.raises(RuntimeError, match=r"(?s)search (refine|screen) task.*TypeError"):
        global_search(_brief_fit, broken_refine, {"max_iter": 40}, Space((Size("p", 1e-3, 1e3, n=7),)), n_refine=1)


def test_dead_start_errors_are_the_models_no_solution_errors_only():
    from rotorbearing.diagnosis.search import DEAD_START_ERRORS
    from rotorbearing.diagnosis.effects import EquilibriumFailure

    assert EquilibriumFailure in DEAD_START_ERRORS
    assert not any(issubclass(e, (KeyError, TypeError, AttributeError, NameError)) for e in DEAD_START_ERRORS)


def _small_real_baseline(path, effect, misalignment_m, seed):
    """A folder of ``effect`` (equilibria and coefficients, no orbit, 6 speeds, data on 24 x 4) and its
    calibrated baseline on 16 x 3 with a 24 x 4 correction, as the diagnosis makes it: (problem, baseline fit)."""
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.decide import _initial_theta
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations
    from rotorbearing.virtual_rig import generate

    generate(path, effect=effect, misalignment_m=misalignment_m, seed=seed, speeds=(3, 6, 10, 20, 40, 100),
             orbit=False, mesh=(24, 4))
    folder = read_folder(path)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig, mesh=(16, 3), fine_mesh=(24, 4), check_mesh=None)
    base = problem.fit((), _initial_theta(obs, folder.rig), max_iter=15, covariance=False)
    problem = problem.with_corrections(problem.corrections_at(base.theta, base.lin, ()))
    return problem, problem.fit((), base.theta, max_iter=6, covariance=False)


def test_real_tilt_far_from_the_default_start_lands_in_the_truths_basin(tmp_path):
    """A 1.6 mrad tilt at 125 degrees (the default starts of a local fit lie at 0-90 degrees): equilibria and
    coefficients only (no orbit), 6 speeds, data on a 24 x 4 mesh, search on 16 x 3 with a 24 x 4
    correction (so the refined basins are compared on the data's own model)."""
    from rotorbearing.diagnosis.search import SPACES, search_candidate

    m, phi = 1.6e-3, math.radians(125.0)
    truth = {"tilt_x": m * math.cos(phi), "tilt_y": m * math.sin(phi)}
    problem, base = _small_real_baseline(
        tmp_path, {"angular_misalignment": {"tilt_x_rad": truth["tilt_x"], "tilt_y_rad": truth["tilt_y"]}},
        (-0.15e-3, 0.07e-3), seed=11)

    res = search_candidate(problem, tmp_path, (), "angular_misalignment", base.theta)
    space = SPACES["angular_misalignment"]
    assert res.success, res.message
    assert space.distance(res.x, truth) <= 1.0, (space.polar(res.x), res.summary())
    assert res.fun < base.chi2 / 5
    assert res.n_starts == len(space.starts()) and res.bearing_solves > 0


def test_start_strategies_are_named_and_cover_the_same_space():
    """The grid is the axes' own starts; the Halton strategy places as many points in the same bounds, over
    the full circle of directions, reproducibly for a seed; an unknown name lists the valid ones; a strategy
    registered under a new name is used by the search."""
    from rotorbearing.diagnosis import search

    space = Space((Polar("tx", "ty", 0.5, 3.0, n_magnitudes=2, n_directions=7, period=math.pi), Size("p", 1e-3, 1e3, n=3)))
    assert search.start_points(space, "grid") == space.starts()
    pts = search.start_points(space, "halton", seed=4)
    assert len(pts) == len(space.starts()) == 42
    assert pts == search.start_points(space, "halton", seed=4) != search.start_points(space, "halton", seed=5)
    mags = [math.hypot(p["tx"], p["ty"]) for p in pts]
    assert min(mags) >= 0.5 and max(mags) <= 3.0 and all(1e-3 <= p["p"] <= 1e3 for p in pts)
    quadrants = {int((math.atan2(p["ty"], p["tx"]) % (2 * math.pi)) // (math.pi / 2)) for p in pts}
    assert quadrants == {0, 1, 2, 3}
    assert len(search.start_points(space, "halton", n=5)) == 5
    with pytest.raises(ValueError, match="unknown start strategy 'sobolev'; valid: grid, halton"):
        search.start_points(space, "sobolev")
    with pytest.raises(ValueError, match="at least one start"):
        search.start_points(space, "halton", n=0)

    # the two-well objective of test_size_search...: the Halton starts find the deep well too
    res = global_search(_brief_fit, _refine, {"max_iter": 40}, Space((Size("p", 1e-3, 1e3, n=7),)), n_refine=2,
                        strategy="halton", strategy_options=dict(seed=1))
    assert res.n_starts == 7 and abs(math.log(res.x["p"] / DEEP)) < 1e-3

    def only_shallow(space_, n=None, seed=0):
        return [{"p": 0.01}]

    search.register_start_strategy("only_shallow", only_shallow)
    try:
        with pytest.raises(ValueError, match="already registered"):
            search.register_start_strategy("only_shallow", only_shallow)
        res = global_search(_brief_fit, _refine, {"max_iter": 40}, Space((Size("p", 1e-3, 1e3, n=7),)),
                            n_refine=1, strategy="only_shallow")
        assert res.n_starts == 1 and abs(math.log(res.x["p"] / SHALLOW)) < 1e-3  # one start: trapped, as it must be
    finally:
        search.START_STRATEGIES.pop("only_shallow")


def test_search_spaces_are_read_from_the_registry_at_call_time():
    """An effect's search axes live in its registry entry (effects.SearchAxis): a registered effect with
    axes is searched, from the grid its axes describe, and is gone again once unregistered."""
    from rotorbearing import effects as registry
    from rotorbearing.diagnosis.search import SPACES, space_for

    assert "third_harmonic_excitation" not in SPACES  # linear: no search
    toy = registry.Effect(
        name="toy_film_temperature",
        parameters=(registry.Parameter("factor_toy", "1", 1.0, lower=0.0, lower_open=True, model_name="factor_toy",
                                       fd_step=1e-3, search_bounds=(0.3, 3.0)),),
        observables=("coefficients",), description="a toy entry for this test",
        search=(registry.SearchAxis("size", ("factor_toy",), 0.5, 2.0, n=4),))
    with registry.registered(toy):
        assert "toy_film_temperature" in SPACES
        starts = space_for("toy_film_temperature").starts()
        np.testing.assert_allclose([s["factor_toy"] for s in starts], np.geomspace(0.5, 2.0, 4))
    assert "toy_film_temperature" not in SPACES
    tilt = space_for("angular_misalignment").starts()
    # the direction axis covers the full circle (issue 13): 7 directions 2 pi k / 7 at each magnitude
    angles = sorted({round(math.atan2(s["tilt_y"], s["tilt_x"]) % (2 * math.pi), 9) for s in tilt})
    np.testing.assert_allclose(angles, 2 * math.pi * np.arange(7) / 7, atol=1e-8)
    with pytest.raises(registry.EffectError, match="0 < low < high"):
        registry.SearchAxis("size", ("p",), 2.0, 1.0)
    with pytest.raises(registry.EffectError, match="takes 2 names"):
        registry.SearchAxis("direction", ("x",), 1e-4, 1e-3, n_directions=4)


def test_real_large_groove_pressure_far_from_the_baseline_lands_in_the_truths_basin(tmp_path):
    """A 0.6 bar groove pressure with the misalignment near the wall (0.97 of the clearance): the baseline's
    misalignment collapses towards the centre to mimic the pressure, so the truth's basin lies ~150 um from
    every start's misalignment, while a basin on the plateau where the film is full at every speed (the
    pressure no longer acts) lies close. Each start's profile of the misalignment and the fine stage's fits
    must run to convergence (search.PROFILE_MAX_ITER, FINE_FIT_MAX_ITER) for the two to be ranked right;
    with 3 steps each the search ended at the 10 bar bound here. Equilibria and coefficients only, 6 speeds,
    data on 24 x 4, search on 16 x 3 with a 24 x 4 correction."""
    from rotorbearing.diagnosis.search import SPACES, search_candidate

    truth = {"pressure": 6.0e4}
    problem, base = _small_real_baseline(tmp_path, {"groove_pressure": {"pressure_Pa": truth["pressure"]}},
                                         (-0.148e-3, 0.074e-3), seed=12)

    res = search_candidate(problem, tmp_path, (), "groove_pressure", base.theta)
    space = SPACES["groove_pressure"]
    assert res.success, res.message
    assert space.distance(res.x, truth) <= 1.0, (res.x, res.summary())
    assert res.fun < base.chi2 / 20, res.summary()
