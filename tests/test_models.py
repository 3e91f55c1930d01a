"""Tests of the monolithic models A1, A2, B1, B2 and the physics of experiments 1 and 2.

Every assertion is against an independent fact: the force balance re-evaluated with a fresh
bearing, the algebraic frequency response of eqs. 18 / 20 built here from fresh K_f, D_f, the
static compliance of the rotor, finite differences, the amplitude scaling of a linearisation, or
synthetic data with a known misalignment -- never against numbers printed by the code under test.
"""
import math

import numpy as np
import pytest

from rotorbearing.bearing import JournalBearing
from rotorbearing.experiments import (equilibrium_curve, identify_misalignment, mean_coefficients, orbit_deviation,
                                      orbit_harmonics, orbit_metrics)
from rotorbearing.models import (EquilibriumError, OrbitODE, RotorBearingSystem, build_bearings, equilibrium,
                                 build_model, harmonic_response, integrate_orbit, simulate_orbit,
                                 transient_revolutions)
from rotorbearing.rig import TABLE_1
from rotorbearing.rotors import ElasticRotor, LavalRotor

RIG = TABLE_1
A_PAPER = np.array([-0.15e-3, 0.07e-3])  # the paper's identified misalignment
W21 = 2 * math.pi * 21.0


def fresh_bearing(k=0):
    return JournalBearing.from_rig(RIG, z_offset=RIG.bearing_axial_positions_m[k])


@pytest.fixture(scope="module")
def elastic_rotor():
    return ElasticRotor(RIG)


# ------------------------------------------------------------------ equilibrium (eq. 15)
def test_laval_equilibrium_satisfies_eq15_to_round_off():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=21.0).system()
    eq = equilibrium(system)
    r = eq.disk_position
    F = fresh_bearing().force(r, [0.0, 0.0], W21, A_PAPER)
    c = RIG.shaft_stiffness_N_per_m
    assert np.linalg.norm(c * r - 2 * F) <= 1e-11 * np.linalg.norm(c * r)
    assert np.allclose(eq.journal_positions[0], r) and np.allclose(eq.journal_positions[1], r)


def test_laval_equilibrium_approaches_bearing_centre_with_speed():
    speeds = [3, 5, 10, 21, 40, 70, 100, 200]
    curve = equilibrium_curve(RIG, A_PAPER, speeds, "A")
    dist = np.hypot(*(curve.positions - A_PAPER).T)
    assert np.all(np.diff(dist) < 0)
    # at 3 rev/s the journal still hangs near the undeformed position r = 0 (e = -a ...)
    assert dist[0] > 0.6 * np.hypot(*A_PAPER)
    # relative curve: zero at the reference speed (100 rev/s)
    assert np.allclose(curve.relative_positions[speeds.index(100)], 0.0, atol=1e-18)
    assert curve.reference_speed_rps == RIG.reference_speed_rps


def test_equilibrium_continuation_and_guess_agree():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=10.0).system()
    cold = equilibrium(system)
    system.omega = 2 * math.pi * 11.0
    warm_guess = cold.q
    e11 = equilibrium(system, warm_guess)
    e11_cold = equilibrium(build_model(RIG, "laval", A_PAPER, speed_rps=11.0).system())
    assert np.allclose(e11.q, e11_cold.q, rtol=0, atol=1e-12 * RIG.radial_clearance_m)
    assert e11.iterations <= cold.iterations


def test_elastic_equilibrium_force_balance(elastic_rotor):
    system = build_model(RIG, elastic_rotor, A_PAPER, speed_rps=21.0).system()
    eq = equilibrium(system)
    forces = [fresh_bearing(k).force(r, [0.0, 0.0], W21, A_PAPER) for k, r in enumerate(eq.journal_positions)]
    C = elastic_rotor.stiffness_matrix
    f = sum(T.T @ F for T, F in zip(elastic_rotor.bearing_ports, forces))
    assert np.linalg.norm(C @ eq.q - f) <= 1e-10 * np.linalg.norm(f)
    # journals symmetric about the disk, identical bearings: no net moment, so the disk deflects
    # by the static disk compliance times the total bearing force
    r_disk = elastic_rotor.static_compliance_at_disk() @ (forces[0] + forces[1])
    assert np.allclose(eq.disk_position, r_disk, rtol=0, atol=1e-9 * RIG.radial_clearance_m)
    assert np.allclose(eq.journal_positions[0], eq.journal_positions[1], rtol=0, atol=1e-12 * RIG.radial_clearance_m)


def test_misalignment_sensitivity_matches_finite_differences():
    speeds = [5.0, 21.0, 100.0]
    curve = equilibrium_curve(RIG, A_PAPER, speeds, "A")
    h = 1e-9
    for j in range(2):
        da = np.zeros(2)
        da[j] = h
        up = equilibrium_curve(RIG, A_PAPER + da, speeds, "A").relative_positions
        dn = equilibrium_curve(RIG, A_PAPER - da, speeds, "A").relative_positions
        fd = (up - dn) / (2 * h)
        assert np.allclose(curve.sensitivity[:, :, j], fd, rtol=0, atol=1e-5)


def test_mean_coefficients_follow_the_data_contract():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=30.0).system()
    eq = equilibrium(system)
    res = fresh_bearing().evaluate(eq.disk_position, [0, 0], 2 * math.pi * 30, A_PAPER)
    Kf, Df = res.stiffness, res.damping
    curve = equilibrium_curve(RIG, A_PAPER, [30.0], "A")
    assert curve.K[0] == pytest.approx((Kf[0, 0] + Kf[1, 1]) / 2, rel=1e-8)
    assert curve.k[0] == pytest.approx((Kf[0, 1] + Kf[1, 0]) / 2, rel=1e-8, abs=1e-8 * abs(Kf).max())
    assert curve.D[0] == pytest.approx((Df[0, 0] + Df[1, 1]) / 2, rel=1e-8)
    assert curve.d[0] == pytest.approx((Df[0, 1] + Df[1, 0]) / 2, rel=1e-8, abs=1e-8 * abs(Df).max())
    assert mean_coefficients(np.array([[1, 2], [3, 4]]), np.array([[5, 6], [7, 8]])) == (2.5, 2.5, 6.5, 6.5)


# ------------------------------------------------------------------ experiment 1: identification
def test_identify_misalignment_recovers_known_a_from_noise_free_data():
    speeds = [3, 5, 8, 12, 21, 35, 50, 70, 100]
    synthetic = equilibrium_curve(RIG, A_PAPER, speeds, "A").relative_positions
    fit = identify_misalignment(RIG, speeds, synthetic)
    assert fit.success
    assert np.hypot(*(fit.a - A_PAPER)) < 0.1e-6
    assert np.all(fit.ci95 < 1e-9)  # noise-free: the residual variance vanishes


def test_identify_misalignment_interval_covers_truth_with_noise():
    speeds = [3, 4, 5, 7, 10, 15, 21, 30, 40, 50, 60, 70, 80, 90, 100]
    truth = equilibrium_curve(RIG, A_PAPER, speeds, "A").relative_positions
    rng = np.random.default_rng(7)
    noise = 0.5e-6
    fit = identify_misalignment(RIG, speeds, truth + rng.normal(0.0, noise, truth.shape), noise)
    assert np.all(np.abs(fit.a - A_PAPER) < 3 * fit.ci95_known_noise)
    assert 0.5 * noise < fit.sigma < 1.5 * noise
    assert np.all(fit.ci95 > 0)


# ------------------------------------------------------------------ dynamics
def test_nonlinear_jacobian_matches_finite_differences():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=21.0).system()
    eq = equilibrium(system)
    ode = OrbitODE(system, eq, None, linear=False)
    y = np.array([2e-6, -3e-6, 1e-4, 2e-4])
    J = ode.jac(0.0, y)
    fd = np.empty((4, 4))
    for j, h in enumerate([1e-9, 1e-9, 1e-7, 1e-7]):
        e = np.zeros(4)
        e[j] = h
        fd[:, j] = (ode.rhs(0.0, y + e) - ode.rhs(0.0, y - e)) / (2 * h)
    assert np.allclose(J, fd, rtol=1e-5, atol=1e-5 * np.abs(J[2:]).max())


def _closed_form_harmonics(rotor, eq_positions, omega, n_ports):
    """Forward/backward 1X amplitudes of the disk from eq. 18 / 20 solved algebraically, with fresh K_f, D_f."""
    n = rotor.n_q
    Kq, Dq = np.zeros((n, n)), np.zeros((n, n))
    for k, (T, r) in enumerate(zip(rotor.bearing_ports, eq_positions)):
        res = fresh_bearing(k).evaluate(r, [0, 0], omega, A_PAPER)
        Kq += T.T @ res.stiffness @ T
        Dq += T.T @ res.damping @ T
    Z = rotor.stiffness_matrix + Kq - omega**2 * rotor.mass_matrix + 1j * omega * Dq
    F_hat = RIG.unbalance_kg_m * omega**2 * np.array([1.0, -1.0j])  # (cos, sin) = Re((1, -i) e^{i W t})
    X = rotor.disk_port @ np.linalg.solve(Z, rotor.disk_port.T @ F_hat)
    forward = (X[0] + 1j * X[1]) / 2
    backward = (np.conj(X[0]) + 1j * np.conj(X[1])) / 2
    return forward, backward


@pytest.mark.parametrize("model", ["A2", "B2"])
def test_linear_orbit_equals_closed_form_frequency_response(model, elastic_rotor):
    rotor = LavalRotor(RIG) if model == "A2" else elastic_rotor
    orbit = simulate_orbit(model, RIG, A_PAPER, 21.0, rotor=rotor, atol_rel=1e-9, rtol=1e-9, n_revolutions_record=1)
    f, b = _closed_form_harmonics(rotor, orbit.equilibrium.journal_positions, W21, rotor.n_bearings)
    h = orbit_harmonics(orbit.times, orbit.disk, W21, orders=(1, 2, 3))
    scale = abs(f) + abs(b)
    assert abs(h[1][0] - f) < 1e-4 * scale
    assert abs(h[1][1] - b) < 1e-4 * scale
    assert abs(h["mean"] - complex(*orbit.equilibrium.disk_position)) < 1e-4 * scale
    # linear model: no higher harmonics
    assert max(abs(h[n][i]) for n in (2, 3) for i in (0, 1)) < 1e-4 * scale
    # pointwise: the whole recorded revolution, t = 0 with the unbalance along +x
    z_cf = complex(*orbit.equilibrium.disk_position) + f * np.exp(1j * W21 * orbit.times) + b * np.exp(-1j * W21 * orbit.times)
    z = orbit.disk[:, 0] + 1j * orbit.disk[:, 1]
    assert np.max(np.abs(z - z_cf)) < 1e-4 * scale


def test_default_tolerances_give_a_steady_orbit():
    orbit = simulate_orbit("A2", RIG, A_PAPER, 21.0)
    assert orbit.periodicity_error < 1e-3
    f, b = _closed_form_harmonics(LavalRotor(RIG), orbit.equilibrium.journal_positions, W21, 2)
    assert orbit_metrics(orbit).semi_major == pytest.approx(abs(f) + abs(b), rel=1e-3)
    assert orbit_metrics(orbit).semi_minor == pytest.approx(abs(abs(f) - abs(b)), rel=1e-3)


def test_nonlinear_minus_linear_orbit_scales_with_amplitude_squared():
    """A1 - A2 is O(U^2) (the linearisation is exact to first order), so relative to the orbit O(U).

    Only while the orbit stays inside one cavitation branch: F_f is piecewise smooth (the film
    rupture line jumps from node to node of the 16 x 3 mesh); at 21 rev/s with the paper's a the
    clean O(U) scaling holds up to U ~ 4e-5 kg m (semi-major axis ~1.2 um) and breaks by 8e-5.
    """
    rel = []
    system = build_model(RIG, "laval", A_PAPER, speed_rps=21.0).system()
    eq = equilibrium(system)
    for U in (5e-6, 2e-5):
        rig = RIG.replace(unbalance_kg_m=U)
        kw = dict(system=system, eq=eq, start="harmonic", n_revolutions_transient=4, n_revolutions_record=1,
                  rtol=1e-9, atol_rel=1e-10, samples_per_revolution=64)
        o1 = simulate_orbit("A1", rig, A_PAPER, 21.0, **kw)
        o2 = simulate_orbit("A2", rig, A_PAPER, 21.0, **kw)
        rel.append(orbit_deviation(o2, o1, remove_mean=False))
    assert rel[0] < 1e-3  # A2 = A1 for a small unbalance
    assert rel[1] / rel[0] == pytest.approx(4.0, rel=0.02)


def test_transient_estimate_and_orbit_time_base():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=21.0).system()
    eq = equilibrium(system)
    n = transient_revolutions(system, eq)
    assert 1 < n < 20
    orbit = simulate_orbit("A2", RIG, A_PAPER, 21.0, system=system, eq=eq, n_revolutions_record=2,
                           samples_per_revolution=32)
    period = 1 / 21.0
    assert orbit.times[0] == 0.0
    assert np.allclose(np.diff(orbit.times), period / 32, rtol=1e-9)
    assert orbit.times.size == 64 and orbit.times[-1] < 2 * period


def test_orbit_metrics_of_a_known_ellipse():
    w = 2 * math.pi * 10
    t = np.arange(200) / 200 / 10
    f, b, f3 = 3e-6 * np.exp(0.4j), 1e-6 * np.exp(-1.1j), 0.2e-6 * np.exp(0.3j)
    z = (1e-5 + 2e-5j) + f * np.exp(1j * w * t) + b * np.exp(-1j * w * t) + f3 * np.exp(-3j * w * t)
    xy = np.column_stack([z.real, z.imag])
    m = orbit_metrics(t, xy, w)
    assert m.semi_major == pytest.approx(4e-6, rel=1e-12)
    assert m.semi_minor == pytest.approx(2e-6, rel=1e-12)
    assert m.backward[3] == pytest.approx(f3, rel=1e-12)
    assert abs(m.forward[3]) < 1e-18 and m.whirl == "forward"
    assert np.allclose(m.mean, [1e-5, 2e-5])
    # major axis direction: where |z - z0| of the 1X ellipse is largest (mod pi)
    theta = np.linspace(0, 2 * np.pi, 200001)
    e1 = f * np.exp(1j * theta) + b * np.exp(-1j * theta)
    angle = np.angle(e1[np.argmax(np.abs(e1))])
    assert abs(np.angle(np.exp(2j * (angle - m.major_axis_angle_rad)))) < 1e-4
    assert orbit_deviation((t, xy), (t, xy), w) == 0.0


def test_bad_inputs():
    with pytest.raises(ValueError):
        simulate_orbit("C1", RIG, A_PAPER)
    with pytest.raises(ValueError):
        equilibrium_curve(RIG, A_PAPER, [-1.0])
    with pytest.raises(ValueError):
        identify_misalignment(RIG, [3.0, 100.0], np.zeros((3, 2)))


# ------------------------------------------------------------------ the one builder and Newton
def test_newton_reports_non_convergence_with_the_residual():
    system = build_model(RIG, "laval", A_PAPER, speed_rps=21.0).system()
    with pytest.raises(EquilibriumError, match=r"did not converge in 1 iterations \(\|R\| = [0-9.e+-]+ N"):
        equilibrium(system, max_iter=1)
    eq = equilibrium(system)  # the same system converges with the default budget
    assert eq.residual_norm <= 1e-9 * eq.force_scale


def test_mirror_shortcut_for_mirrored_bearings_keeps_the_force_balance():
    # groove pressure on the edges facing the disk: the bearings at +-z are mirror images, one is
    # evaluated for both; the force balance holds with two fresh bearings evaluated separately
    groove = {"groove_pressure": {"pressure_Pa": 5e4}}
    bearings = build_bearings(RIG, groove, mesh=(16, 3))
    system = RotorBearingSystem(LavalRotor(RIG), bearings, A_PAPER, W21)
    assert system.force_sources == (0, 0)
    eq = equilibrium(system)
    z = RIG.bearing_axial_positions_m
    fresh = [JournalBearing.from_rig(RIG, z_offset=z[0], p_end_2=5e4), JournalBearing.from_rig(RIG, z_offset=z[1], p_end_1=5e4)]
    F = sum(b.evaluate(eq.q, np.zeros(2), W21, A_PAPER, linearize=False).force for b in fresh)
    c = RIG.shaft_stiffness_N_per_m
    np.testing.assert_allclose(c * eq.q, F, rtol=1e-8, atol=1e-9 * np.linalg.norm(F))
    tilted = build_bearings(RIG, {"angular_misalignment": {"tilt_x_rad": 1e-3, "tilt_y_rad": 0.0}}, mesh=(16, 3))
    assert RotorBearingSystem(LavalRotor(RIG), tilted, A_PAPER, W21).force_sources == (0, 1)


def test_builder_mirror_shortcut_agrees_with_every_effects_declaration():
    """Two routes to the same fact: the registry's ``mirror_symmetric`` declaration of every registered effect
    and the builder's structural check of the bearings it built (RotorBearingSystem.force_sources)."""
    from rotorbearing import effects as registry

    for effect in registry.REGISTRY.values():
        for p in effect.parameters:
            lo, hi = p.search_bounds
            value = 0.25 * lo + 0.75 * hi if lo is not None and hi is not None else p.neutral + 1.0
            model = build_model(RIG, "laval", A_PAPER, {effect.name: {p.name: value}}, mesh=(8, 2))
            declared = effect.mirror_symmetric(model.effects[effect.name])
            assert (model.system().force_sources == (0, 0)) == declared, (effect.name, p.name, value)


def test_builder_rejects_bad_input_naming_the_value():
    with pytest.raises(ValueError, match="rotor must be one of .*'flexible'"):
        build_model(RIG, "flexible")
    with pytest.raises(ValueError, match="fluid must be one of .*'quadratic'"):
        build_model(RIG, fluid="quadratic")
    with pytest.raises(ValueError, match="unknown effect 'wear'|'wear'"):
        build_model(RIG, effects={"wear": {}})
    with pytest.raises(ValueError, match="factor must be > 0, got -1"):
        build_model(RIG, effects={"viscosity_change": {"factor": -1.0}})
    with pytest.raises(ValueError, match="speed_rps must be finite"):
        build_model(RIG, speed_rps=float("nan"))


def test_builder_disk_force_carries_the_effects_force_into_model_a2():
    """Model A2 (linear) with the registry's backward 3X force: the steady orbit is the 1X unbalance response
    plus the algebraic 3X response of eq. 18, (c + K - (3 Omega)^2 m + 3 i Omega D) r3 = F3 (second method)."""
    force = {"third_harmonic_excitation": {"backward_amplitude_N": 3.0, "backward_phase_rad": 0.4}}
    model = build_model(RIG, "laval", A_PAPER, force, mesh=(16, 3), speed_rps=21.0, fluid="linearized")
    system = model.system()
    eq = equilibrium(system)
    res = simulate_orbit("A2", RIG, A_PAPER, system=system, eq=eq, effects=force, samples_per_revolution=64)
    W = system.omega
    q1 = harmonic_response(system, eq, RIG.unbalance_kg_m * W**2 * np.array([1.0, -1.0j]))
    rotor = system.rotor
    Z3 = rotor.stiffness_matrix + eq.stiffness_q - (3 * W) ** 2 * rotor.mass_matrix + 3j * W * eq.damping_q
    # x + i y = Fb e^{-i(3 W t + phi)}  <=>  (x, y) = Re(Fb e^{-i phi} (1, -i) e^{-3 i W t}) = Re(conj(..) e^{3 i W t})
    F3 = np.conj(3.0 * np.exp(-0.4j) * np.array([1.0, -1.0j]))
    q3 = np.linalg.solve(Z3, F3)
    t = res.times
    expected = eq.q + np.real(np.outer(np.exp(1j * W * t), q1) + np.outer(np.exp(3j * W * t), q3))
    amp3 = np.abs(q3).max()
    assert amp3 > 1e-8  # the 3X part is resolved (a fraction of a um) ...
    np.testing.assert_allclose(res.disk, expected, rtol=0, atol=5e-4 * amp3)  # ... and it is the algebraic one
    no_force = simulate_orbit("A2", RIG, A_PAPER, system=system, eq=eq, samples_per_revolution=64)
    assert np.abs(res.disk - no_force.disk).max() > 0.5 * amp3  # without the effect the 3X part is missing
    # the same effect given by its one non-neutral parameter, the model built by simulate_orbit itself
    built = simulate_orbit("A2", RIG, A_PAPER, effects={"third_harmonic_excitation": {"backward_amplitude_N": 3.0}},
                           mesh=(16, 3), samples_per_revolution=64)
    built_expected = simulate_orbit("A2", RIG, A_PAPER, system=system, eq=eq, samples_per_revolution=64,
                                    effects={"third_harmonic_excitation": {"backward_amplitude_N": 3.0,
                                                                           "backward_phase_rad": 0.0}})
    np.testing.assert_allclose(built.disk, built_expected.disk, rtol=0, atol=1e-3 * amp3)


@pytest.mark.parametrize("fluid", ["nonlinear", "linearized"])
def test_orbit_state_origin_does_not_change_the_orbit(fluid):
    """The same ODE in two coordinates: state measured from the equilibrium (models A/B) or absolute
    (origin 0, the virtual rig's truth orbit). Both orbits agree to the integration tolerance."""
    model = build_model(RIG, "laval", A_PAPER, mesh=(16, 3), speed_rps=21.0, fluid=fluid)
    system = model.system()
    eq = equilibrium(system)
    period = 1 / 21.0
    t = 2 * period + period * np.arange(32) / 32
    orbits = []
    for origin in (None, np.zeros(2)):
        ode = model.orbit_ode(system, eq, origin=origin)
        sol = integrate_orbit(ode, (0.0, t[-1]), t)  # rtol 1e-6: measured 1e-6 .. 2e-6 of the orbit size apart
        orbits.append(ode.q0 + sol.y[:2].T)
    size = np.ptp(orbits[0], axis=0).max()
    assert size > 1e-6  # a real orbit ...
    np.testing.assert_allclose(orbits[1], orbits[0], rtol=0, atol=1e-4 * size)  # ... the same in both


def test_periodic_orbit_equals_the_time_integration_after_its_transient():
    """Trigonometric collocation and Radau solve the same A1 equations by different methods: with a tilt
    (no mirror shortcut, both films evaluated) and a 3X force next to the unbalance, the collocated
    periodic orbit agrees with a tight time integration's last revolution (long transient, decay 1e-9),
    each harmonic (1X, 2X, 3X, forward and backward) and the mean, to a small fraction of the orbit."""
    from rotorbearing.harmonics import orbit_harmonics
    from rotorbearing.models import periodic_orbit, unbalance_force

    effects = {"angular_misalignment": dict(tilt_x_rad=0.0, tilt_y_rad=2e-3)}
    rig = RIG.replace(unbalance_kg_m=1.5e-5)

    def third(t):
        f = 0.3 * np.exp(3j * W21 * t) - 3.0 * np.exp(-3j * W21 * t)
        return np.array([f.real, f.imag])

    system = build_model(rig, "laval", A_PAPER, effects=effects, speed_rps=21.0).system()
    assert system.force_sources == (0, 1)
    eq = equilibrium(system)
    F = unbalance_force(rig, W21, third)
    po = periodic_orbit(system, eq, F, samples_per_revolution=64)
    assert po.n_bearing_evaluations == 2 * 64 * po.iterations and po.iterations <= 6
    td = simulate_orbit("A1", rig, A_PAPER, 21.0, system=system, eq=eq, n_revolutions_record=1,
                        samples_per_revolution=64, extra_force=third, transient_decay=1e-9, rtol=1e-9, atol_rel=1e-10)
    assert np.allclose(td.times, po.times, rtol=0, atol=1e-12)
    h_po = orbit_harmonics(po.times, po.disk, W21, (1, 2, 3))
    h_td = orbit_harmonics(td.times, td.disk, W21, (1, 2, 3))
    size = abs(h_td[1][0]) + abs(h_td[1][1]) + abs(h_td[3][0]) + abs(h_td[3][1])
    assert abs(h_td[2][0]) + abs(h_td[2][1]) > 1e-3 * size  # a nonlinear 2X to compare, not zero on both sides
    for n in (1, 2, 3):
        for a, b in zip(h_po[n], h_td[n]):
            assert abs(a - b) < 5e-4 * size, (n, abs(a - b) / size)  # measured: <= 1.2e-4
    assert abs(h_po["mean"] - h_td["mean"]) < 5e-4 * size


def test_system_at_another_speed_and_misalignment_equals_a_new_system():
    """RotorBearingSystem.at moves a system to another speed and misalignment: the same forces, K, D and mirror
    shortcut as the constructor's system, bit for bit; bad values named."""
    from rotorbearing.models import RotorBearingSystem, build_bearings
    from rotorbearing.rig import TABLE_1
    from rotorbearing.rotors import LavalRotor

    rotor = LavalRotor(TABLE_1)
    moved = RotorBearingSystem(rotor, build_bearings(TABLE_1), (0.0, 0.0), 10.0).at(120.0, (-20e-6, 10e-6))
    fresh = RotorBearingSystem(rotor, build_bearings(TABLE_1), (-20e-6, 10e-6), 120.0)
    assert moved.force_sources == fresh.force_sources and moved.n_force_evaluations == 0
    q = np.array([30e-6, -60e-6])
    for a, b in zip(moved.bearing_results(q), fresh.bearing_results(q)):
        assert np.array_equal(a.force, b.force) and np.array_equal(a.stiffness, b.stiffness)
        assert np.array_equal(a.damping, b.damping)
    with pytest.raises(ValueError, match="misalignment_m"):
        moved.at(120.0, (np.nan, 0.0))
    with pytest.raises(ValueError, match="omega"):
        moved.at(np.inf, (0.0, 0.0))
