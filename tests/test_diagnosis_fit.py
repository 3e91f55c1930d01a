"""diagnosis/fit.py: the fit is scipy.optimize.least_squares, and corrections and sigmas are values.

One small noise-level folder without orbit (four speeds), small meshes: a few seconds.
"""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def problem_and_start(tmp_path_factory):
    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.decide import _initial_theta
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations
    from rotorbearing.virtual_rig import generate

    out = tmp_path_factory.mktemp("fit") / "f"
    generate(out, seed=5, mesh=(24, 4), speeds=(3, 8, 30, 100), orbit=False)
    folder = read_folder(out)
    obs = build_observations(folder)
    problem = Problem(obs, folder.rig, mesh=(16, 3), fine_mesh=(24, 4), check_mesh=(20, 4))
    return problem, _initial_theta(obs, folder.rig)


def test_fit_reports_least_squares_termination(problem_and_start):
    """A one-step budget from the data-derived start ends before convergence (success False, status 0, as
    least_squares says); with a budget the same fit converges (status > 0) to a lower chi^2, and agrees with
    Nelder-Mead on the same chi^2."""
    import scipy.optimize

    problem, start = problem_and_start
    brief = problem.fit((), start, max_iter=1, covariance=False)
    assert not brief.success and brief.status == 0 and "budget" in brief.message
    full = problem.fit((), start, max_iter=30)
    assert full.success and full.status > 0, full.message
    assert full.chi2 < brief.chi2
    assert full.cov is not None and np.all(np.diag(full.cov) > 0)

    def chi2(x_um):  # a second method, free of derivatives (the objective is smooth only to the Newton tolerance)
        return float(problem.evaluate({"a_x": x_um[0] * 1e-6, "a_y": x_um[1] * 1e-6}, ()).chi2)

    ref = scipy.optimize.minimize(chi2, [start["a_x"] * 1e6, start["a_y"] * 1e6], method="Nelder-Mead",
                                  options=dict(xatol=1e-3, fatol=1e-3, maxiter=400))
    ref.x = ref.x * 1e-6
    assert full.chi2 == pytest.approx(ref.fun, abs=0.05)
    se = full.stderr()
    assert abs(full.theta["a_x"] - ref.x[0]) < 0.2 * se["a_x"] and abs(full.theta["a_y"] - ref.x[1]) < 0.2 * se["a_y"]


def test_corrections_are_values_passed_to_the_fit(problem_and_start):
    from rotorbearing.diagnosis.fit import Corrections

    problem, start = problem_and_start
    base = problem.fit((), start, max_iter=10, covariance=False)
    before = problem.corrections
    assert not np.any(before.corr)
    c = problem.corrections_at(base.theta, base.lin, ())
    assert isinstance(c, Corrections) and np.any(c.corr) and problem.corrections is before  # nothing changed
    with pytest.raises(ValueError):
        c.corr[0] = 1.0  # read-only
    f = problem.fit((), base.theta, max_iter=4, covariance=False, corrections=c)
    assert f.corrections is c and problem.corrections is before
    # the same as fitting the problem that holds them; different from fitting without them
    g = problem.with_corrections(c).fit((), base.theta, max_iter=4, covariance=False)
    # (to the Newton tolerance: the model's equilibria start from its previous solution)
    assert g.chi2 == pytest.approx(f.chi2, abs=1e-4)
    assert all(abs(g.theta[k] - f.theta[k]) < 1e-9 for k in f.theta)
    assert problem.fit((), base.theta, max_iter=4, covariance=False).chi2 != pytest.approx(f.chi2, abs=1e-6)
    with pytest.raises(ValueError, match="corrections for 3 observations"):
        problem.with_corrections(Corrections.zero(3))


def test_mesh_uncertainty_returns_a_new_problem(problem_and_start):
    problem, start = problem_and_start
    base = problem.fit((), start, max_iter=10, covariance=False)
    sigma_before = problem.obs.sigma_model.copy()
    n_before = problem.nfev
    widened, grown = problem.with_mesh_uncertainty(base.theta)
    np.testing.assert_array_equal(problem.obs.sigma_model, sigma_before)  # the caller's objective is unchanged
    assert np.all(widened.obs.sigma_model >= sigma_before)
    assert grown == bool(np.any(widened.obs.sigma_model > sigma_before))
    widened.fit((), base.theta, max_iter=1, covariance=False)
    assert problem.nfev > n_before  # derived problems count into the same evaluation counter


@pytest.fixture(scope="module")
def shipped_problem():
    from pathlib import Path

    from rotorbearing.datafolder import read_folder
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.gap import build_observations

    folder = read_folder(Path(__file__).resolve().parents[1] / "models" / "rig_paper_synthetic")
    return Problem(build_observations(folder), folder.rig, fine_mesh=None)


@pytest.mark.parametrize("effects, theta", [
    ((), {}),
    (("angular_misalignment", "third_harmonic_excitation"), dict(tilt_x=2e-4, tilt_y=2e-3)),
    (("viscosity_change", "groove_pressure"), dict(factor=1.1, pressure=3e4)),
])
def test_jacobian_from_the_equilibria_agrees_with_full_finite_differences(shipped_problem, effects, theta):
    """The fits' Jacobian from one Newton step per column and speed (implicit function theorem, then the
    secant K, D at the stepped equilibrium) against the finite difference of full solves (Newton to its
    tolerance at every column): a second method. Both are one-sided differences of the same step, so they
    differ by O(step) (measured up to 8 % of a column's norm where a cavitation boundary moves, most
    columns < 2 %); every observation kind (equilibria, K, k, D, d, orbit harmonics with the linear
    amplitudes solved at each point) is in the rows."""
    problem = shipped_problem
    theta = dict(a_x=-150e-6, a_y=70e-6, **theta)
    J_sens, names = problem.parameter_jacobian(effects, theta)
    J_full, names_full = problem.parameter_jacobian(effects, theta, sensitivities=False)
    assert names == names_full and J_sens.shape == J_full.shape == (problem.obs.n, len(names))
    for j, name in enumerate(names):
        norm = np.linalg.norm(J_full[:, j])
        assert norm > 0
        assert np.linalg.norm(J_sens[:, j] - J_full[:, j]) < 0.12 * norm, name
        kinds = {k for k, row in zip(problem.obs.kind, J_full[:, j]) if row != 0}
        assert {"eq", "coef", "orbit"} <= kinds


def test_correction_cycles_approach_the_fine_models_own_fit(problem_and_start):
    """The coarse model plus frozen fine-minus-coarse corrections, refreshed cycle after cycle
    (search.corrected_fit), against a second method: the same fit on the fine mesh itself (no corrections).
    The cycles converge linearly (each move a fraction of the one before), towards the fine model's own
    optimum: three cycles end closer than one and with nearly its chi^2. The fixed point is not that optimum
    exactly (there the coarse model's slopes, not the fine one's, are zero against the data): measured
    0.68 SE away on this four-speed folder, chi^2 13.97 against 13.43."""
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.search import corrected_fit

    problem, start = problem_and_start
    coarse = problem.fit((), start, max_iter=15, covariance=False)
    fine_problem = Problem(problem.obs, problem.rig, mesh=(24, 4), fine_mesh=None, linearization="tangent")
    fine = fine_problem.fit((), coarse.theta, max_iter=15, covariance=True)
    se = fine.stderr()

    def distance(f, g):
        return max(abs(f.theta[k] - g.theta[k]) / se[k] for k in ("a_x", "a_y"))

    fits = [coarse]
    for _ in range(3):
        fits.append(corrected_fit(problem, (), fits[-1], cycles=1, max_iter=6, covariance=False))
    moves = [distance(a, b) for a, b in zip(fits[1:], fits[2:])]
    assert moves[1] < 0.7 * moves[0], moves  # linear convergence
    assert distance(fits[3], fine) < distance(fits[1], fine) - 0.1, [distance(f, fine) for f in fits]
    assert distance(fits[3], fine) < 1.0
    assert fine.chi2 - 0.1 < fits[3].chi2 < fine.chi2 + 1.0, (fits[3].chi2, fine.chi2)
    # the same three cycles in one call
    three = corrected_fit(problem, (), coarse, cycles=3, max_iter=6, covariance=False, stop_early=False)
    assert distance(three, fits[3]) < 1e-3


def test_broyden_update_satisfies_the_secant_condition_and_leaves_other_directions():
    """Broyden's rank-one update: J_new dx = dz exactly (the secant condition), and J_new v = J v for every v
    orthogonal to dx in the metric scaled by the fit's x_scale; a zero step changes nothing."""
    from rotorbearing.diagnosis.fit import broyden_update

    rng = np.random.default_rng(1)
    J = rng.normal(size=(7, 3))
    scale = np.array([0.4e-6, 0.4e-6, 1e-4])
    dx = rng.normal(size=3) * scale
    dz = rng.normal(size=7)
    Jn = broyden_update(J, dx, dz, scale)
    np.testing.assert_allclose(Jn @ dx, dz, rtol=1e-12, atol=1e-12 * np.abs(dz).max())
    s = dx / scale
    v_scaled = np.cross(s, rng.normal(size=3))  # orthogonal to s in scaled variables
    v = v_scaled * scale
    np.testing.assert_allclose(Jn @ v, J @ v, rtol=1e-10, atol=1e-10 * np.abs(J @ v).max())
    assert broyden_update(J, np.zeros(3), dz, scale) is J
    # on a linear map z = A x, updates along the steps of a sequence make J exact on their span
    A = rng.normal(size=(7, 3))
    Jk = np.zeros((7, 3))
    for dx_k in np.eye(3) * scale:
        Jk = broyden_update(Jk, dx_k, A @ dx_k, scale)
    np.testing.assert_allclose(Jk, A, rtol=1e-12, atol=1e-12 * np.abs(A).max())


def test_broyden_fit_reaches_the_full_jacobian_fits_minimum(problem_and_start, monkeypatch):
    """A fit with Broyden updates between finite-difference Jacobians (the search's brief fits) converges to
    the same minimum as the fit with a finite-difference Jacobian at every step (a second method of the same
    least-squares problem), with fewer finite-difference Jacobians than steps; its covariance comes from a
    finite-difference Jacobian, never from an updated one (the same standard errors)."""
    from rotorbearing.diagnosis import fit as fit_module

    problem, start = problem_and_start
    monkeypatch.setattr(fit_module, "JACOBIAN", "difference")  # Broyden against finite differences
    full = problem.fit((), start, max_iter=30)
    calls = {"n": 0}
    fd = fit_module.finite_difference_jacobian

    def counting(*args, **kwargs):
        calls["n"] += 1
        return fd(*args, **kwargs)

    monkeypatch.setattr(fit_module, "finite_difference_jacobian", counting)
    broyden = problem.fit((), start, max_iter=30, jacobian_updates="broyden")
    assert broyden.success and broyden.status > 0, broyden.message
    # fewer finite-difference Jacobians than accepted steps (a restart from a full one wherever least_squares
    # declared convergence on an updated one, and the covariance's)
    assert 2 <= calls["n"] < broyden.iterations
    se = full.stderr()
    assert broyden.chi2 == pytest.approx(full.chi2, abs=0.05)
    for name in ("a_x", "a_y"):
        assert abs(broyden.theta[name] - full.theta[name]) < 0.2 * se[name]
        assert broyden.stderr()[name] == pytest.approx(se[name], rel=0.05)
    with pytest.raises(ValueError, match="jacobian_updates"):
        problem.fit((), start, jacobian_updates="bfgs")


def test_mesh_uncertainty_bounds_the_fine_mesh_error_just_short_of_a_full_film(tmp_path):
    """A groove pressure of 0.6 bar at 15 rev/s (misalignment (-150, 70) um): the fine mesh (64x12) and the
    coarser check mesh (48x8) see a full film, whose mean direct stiffness K = (Kxx + Kyy) / 2 is zero by
    symmetry (a full film's force is normal to the eccentricity, so the stiffness has no trace); a much finer
    mesh (192x24) resolves a small cavitated zone and gives K of several % of |k|. The stated model sigma
    (floor and mesh uncertainty from both check meshes) must bound the fine mesh's error against that
    reference in K and k; the coarser check mesh alone did not (the 4.1 sigma K cell of tuning folder 7108).
    The check meshes' one-solve transfer of the fine equilibria agrees with the check mesh's own Newton."""
    from rotorbearing.datafolder import mean_coefficients, read_folder
    from rotorbearing.diagnosis.effects import DiagnosisModel
    from rotorbearing.diagnosis.fit import CHECK_MESHES, Problem
    from rotorbearing.diagnosis.gap import build_observations
    from rotorbearing.virtual_rig import generate

    a, pressure, speed = (-150e-6, 70e-6), 60000.0, 15.0
    # the data's values set only the floor here (1.5 % of hypot(K, k)): a coarse truth mesh is enough
    generate(tmp_path / "f", effect="groove_pressure", params={"pressure_Pa": pressure}, misalignment_m=a,
             seed=1, mesh=(16, 3), speeds=(speed,), orbit=False)
    folder = read_folder(tmp_path / "f")
    obs = build_observations(folder)
    theta = {"a_x": a[0], "a_y": a[1], "pressure": pressure}
    both, _ = Problem(obs, folder.rig, check_mesh=CHECK_MESHES).with_mesh_uncertainty(theta)

    fine_state = both.fine.solve(theta, obs.speeds_needed())
    r, omega = fine_state.r[speed], 2 * np.pi * speed

    def coefficients(model, state=None):
        if state is None:
            _, K, D = model.fluid(theta, r, omega)
        else:
            K, D = state.K[speed], state.D[speed]
        return dict(zip("KkDd", mean_coefficients(0.5 * K, 0.5 * D)))

    fine = coefficients(both.fine, fine_state)
    coarser = coefficients(both.checks[0], both.checks[0].transferred_state(fine_state))
    reference = coefficients(DiagnosisModel(folder.rig, (192, 24)))
    assert abs(fine["K"]) < 1e-6 * abs(fine["k"])  # a full film on the fine mesh
    assert reference["K"] > 0.05 * abs(reference["k"])  # a cavitated zone the fine mesh misses
    for name in ("K", "k"):
        i = obs.observable.index(name)
        error = abs(fine[name] - reference[name])
        assert error <= both.obs.sigma_model[i], (name, error, both.obs.sigma_model[i])
        if name == "K":  # the coarser check mesh's bound alone
            coarser_bound = max(obs.sigma_model[i], abs(fine[name] - coarser[name]))
            assert error > 2 * coarser_bound, (error, coarser_bound)

    finer = both.checks[-1]
    transferred = finer.transferred_state(fine_state)
    own = finer.solve(theta, obs.speeds_needed())
    for s in own.r:
        assert np.linalg.norm(transferred.r[s] - own.r[s]) < 0.01e-6  # m: 1 % of the position noise
    own_c, transferred_c = coefficients(finer, own), coefficients(finer, transferred)
    for name in "KkDd":
        assert abs(transferred_c[name] - own_c[name]) < 0.05 * abs(fine[name] - own_c[name]) + 1e-3 * abs(own_c["k"])


def test_corrected_fit_returns_the_fine_models_chi2_at_its_point(problem_and_start):
    """With the managed fine stage (search.FINE_STAGE "managed"), the chi^2 of corrected_fit's result is the fine
    model's at the returned point, against a second method:
    the fine mesh's own model (no corrections) evaluated there; and the fine chi^2 of the accepted points
    decreases along the cycles (the acceptance test of diagnosis/cycles.py)."""
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.search import corrected_fit

    problem, start = problem_and_start
    coarse = problem.fit((), start, max_iter=15, covariance=False)
    trace = []
    f = corrected_fit(problem, (), coarse, cycles=3, max_iter=6, covariance=True, trace=trace, stage="managed")
    fine_problem = Problem(problem.obs, problem.rig, mesh=(24, 4), fine_mesh=None, linearization="tangent")
    own = fine_problem.evaluate(f.theta, ())
    assert f.chi2 == pytest.approx(own.chi2, rel=1e-6, abs=1e-6)
    values = trace[0].values
    assert values[-1] == pytest.approx(f.chi2, rel=1e-9) and all(b < a for a, b in zip(values, values[1:]))
    # the stale corrections' chi^2 of a plain refit from there is not the fine model's at its own point
    refit = problem.fit((), coarse.theta, max_iter=6, covariance=False,
                        corrections=problem.corrections_at(coarse.theta, coarse.lin, ()))
    assert refit.chi2 != pytest.approx(fine_problem.evaluate(refit.theta, ()).chi2, abs=1e-3)
    assert f.cov is not None and np.all(np.diag(f.cov) > 0)


def test_first_order_corrections_give_the_fine_models_slopes(problem_and_start):
    """Problem.first_order_corrections at a point: the corrected model's parameter Jacobian there (full solves)
    against a second method, the fine mesh's own model's Jacobian at the same point and steps; with the
    zeroth-order corrections alone it is the coarse model's, which differs by much more. Values at the point
    are unchanged by the slopes (Corrections.at is corr there), and the slopes are zero-cost to drop."""
    from rotorbearing.diagnosis.fit import Problem

    problem, start = problem_and_start
    coarse = problem.fit((), start, max_iter=15, covariance=False)
    zeroth = problem.corrections_at(coarse.theta, coarse.lin, ())
    first = problem.first_order_corrections(coarse.theta, coarse.lin, (), base=zeroth)
    assert first.slope_names == ("a_x", "a_y") and first.slopes.shape == (problem.obs.n, 2)
    assert np.array_equal(first.at(coarse.theta), zeroth.corr) and first.zeroth().slopes is None
    fine_problem = Problem(problem.obs, problem.rig, mesh=(24, 4), fine_mesh=None, linearization="tangent")
    J_fine, _ = fine_problem.parameter_jacobian((), coarse.theta, sensitivities=False)
    J_first, _ = problem.with_corrections(first).parameter_jacobian((), coarse.theta, sensitivities=False)
    J_zeroth, _ = problem.with_corrections(zeroth).parameter_jacobian((), coarse.theta, sensitivities=False)
    gap_first = np.linalg.norm(J_first - J_fine)
    gap_zeroth = np.linalg.norm(J_zeroth - J_fine)
    assert gap_first < 0.01 * np.linalg.norm(J_fine), (gap_first, gap_zeroth)
    assert gap_zeroth > 10 * gap_first, (gap_first, gap_zeroth)


def test_first_order_managed_cycles_end_at_the_fine_models_own_fit(problem_and_start):
    """The fixed point of the correction cycles against a second method, the fine mesh's own fit: with
    first-order corrections (stage "firstorder") three managed cycles end within 0.1 SE of it, at its chi^2;
    with zeroth-order ones (stage "managed") the cycles stop short (J_C^T r = 0, not J_F^T r = 0), measured
    0.73 SE away after three cycles and 0.68 SE after ten on this folder."""
    from rotorbearing.diagnosis.fit import Problem
    from rotorbearing.diagnosis.search import corrected_fit

    problem, start = problem_and_start
    coarse = problem.fit((), start, max_iter=15, covariance=False)
    fine_problem = Problem(problem.obs, problem.rig, mesh=(24, 4), fine_mesh=None, linearization="tangent")
    fine = fine_problem.fit((), coarse.theta, max_iter=30, covariance=True)
    se = fine.stderr()

    def distance(f):
        return max(abs(f.theta[k] - fine.theta[k]) / se[k] for k in ("a_x", "a_y"))

    first = corrected_fit(problem, (), coarse, cycles=3, max_iter=6, covariance=False, stop_early=False,
                          stage="firstorder")
    zeroth = corrected_fit(problem, (), coarse, cycles=3, max_iter=6, covariance=False, stop_early=False,
                           stage="managed")
    assert distance(first) < 0.1, distance(first)
    assert distance(zeroth) > 0.3, distance(zeroth)
    # the fine model's chi^2 at the point (to its Newton tolerance: the equilibria start elsewhere)
    assert first.chi2 == pytest.approx(fine_problem.evaluate(first.theta, ()).chi2, abs=1e-3)
    assert first.chi2 < fine.chi2 + 0.01 < zeroth.chi2


def test_broyden_slopes_reproduce_the_corrections_change_and_keep_the_other_directions(problem_and_start):
    """Problem.updated_slopes (the first-order stage's slopes by one Broyden update). Laws of the update: the
    updated first-order corrections at the new point, extrapolated back to the old one, give the old point's
    corrections exactly (the secant condition), and across the step (orthogonal to it in the parameters scaled
    by their finite-difference steps) the slopes stay the old ones. Against a second method, the full
    first-order slopes at both ends (one fine correction per parameter each): on a fine model with secant K, D
    (smooth) the updated slope along the step is their mean to within 0.1 sigma over the observations (the
    change of a smooth function over a short step); on the tangent one (node-line jumps) it is not, by more."""
    from rotorbearing.diagnosis.fit import Problem

    problem, start = problem_and_start
    coarse = problem.fit((), start, max_iter=15, covariance=False)
    x0 = dict(coarse.theta)
    step = np.array([2e-6, -1e-6])
    x1 = {**x0, "a_x": x0["a_x"] + step[0], "a_y": x0["a_y"] + step[1]}
    misfit = {}
    for linearization in ("secant", "tangent"):
        p = Problem(problem.obs, problem.rig, mesh=(16, 3), fine_mesh=(24, 4), check_mesh=(20, 4),
                    fine_linearization=linearization)
        first = p.first_order_corrections(x0, coarse.lin, ())
        c1 = p.corrections_at(x1, coarse.lin, ())
        updated = p.updated_slopes(first, c1, x1, coarse.lin)
        assert updated.slope_names == first.slope_names and np.array_equal(updated.corr, c1.corr)
        np.testing.assert_allclose(updated.at(x0), first.corr, rtol=0, atol=1e-12 * np.max(np.abs(first.corr)))
        s = step / np.array([4e-7, 4e-7])
        across = np.array([-s[1], s[0]]) * 4e-7  # orthogonal to s in scaled parameters, back in metres
        np.testing.assert_allclose(updated.slopes @ across, first.slopes @ across, rtol=1e-10,
                                   atol=1e-12 * np.max(np.abs(first.slopes @ across)))
        full = p.first_order_corrections(x1, coarse.lin, (), base=c1)
        w = 1.0 / problem.obs.sigma
        misfit[linearization] = np.linalg.norm(w * (updated.slopes @ step - 0.5 * (first.slopes + full.slopes) @ step))
    assert misfit["secant"] < 0.1 < misfit["tangent"], misfit
