"""Tests of the rotor models (paper, section 4: model A eq. 14, model B eq. 19).

Every assertion is against an independent fact: closed-form beam results, an
exact (continuum) Euler-Bernoulli solution of the rotor's symmetric mode, the
rig's Table 1, mass of a steel cylinder, or the full FE model versus its modal
reduction -- never against numbers printed by the code under test.
"""
import math
import types
from dataclasses import asdict

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

from rotorbearing.rig import TABLE_1
from rotorbearing.rotors import ElasticRotor, LavalRotor, ShaftPlaneFE, StructuralModel
from rotorbearing.rotors.elastic import assemble_beam, beam_section, hermite_beam_element, rotor_plane_fe, shaft_mesh

RIG = TABLE_1
EI, RHOA = (
    RIG.shaft_youngs_modulus_Pa * math.pi * RIG.shaft_diameter_m**4 / 64,
    RIG.shaft_material_density_kg_per_m3 * math.pi * RIG.shaft_diameter_m**2 / 4,
)
L = RIG.shaft_length_m
SHAFT_MASS = RHOA * L

# modal truncation tolerances (12 modes, default mesh); measured: 6e-7, 1e-6, 1.2e-4
TOL_DISK_COMPLIANCE = 1e-5
TOL_BEARING_COMPLIANCE = 1e-5
TOL_TILT_COMPLIANCE = 1e-3


@pytest.fixture(scope="module")
def rotor():
    return ElasticRotor(RIG)


def uniform_beam(n_elements, end_rotational_stiffness):
    return ShaftPlaneFE(np.linspace(0.0, L, n_elements + 1), EI, RHOA, end_rotational_stiffness)


# ------------------------------------------------------------------ beam FE vs closed form
def test_beam_section_is_solid_circle():
    assert beam_section(RIG.shaft_diameter_m, RIG.shaft_youngs_modulus_Pa, RIG.shaft_material_density_kg_per_m3) == (
        pytest.approx(EI, rel=1e-14),
        pytest.approx(RHOA, rel=1e-14),
    )


def test_element_reproduces_rigid_body_motion_and_mass():
    K, M = hermite_beam_element(EI, RHOA, 0.1)
    translation = np.array([1.0, 0.0, 1.0, 0.0])
    rotation = np.array([-0.05, 1.0, 0.05, 1.0])  # about the element centre
    assert np.allclose(K @ translation, 0.0, atol=1e-9 * np.abs(K).max())
    assert np.allclose(K @ rotation, 0.0, atol=1e-9 * np.abs(K).max())
    assert translation @ M @ translation == pytest.approx(RHOA * 0.1, rel=1e-13)
    assert rotation @ M @ rotation == pytest.approx(RHOA * 0.1**3 / 12, rel=1e-12)


@pytest.mark.parametrize(
    "k_t, beta_L",
    [
        (0.0, [math.pi, 2 * math.pi, 3 * math.pi]),  # simply supported
        (math.inf, [4.730040745, 7.853204624, 10.99560784]),  # clamped-clamped
    ],
    ids=["simply_supported", "clamped"],
)
def test_uniform_beam_frequencies_converge_to_closed_form(k_t, beta_L):
    exact = np.array(beta_L) ** 2 * math.sqrt(EI / (RHOA * L**4)) / (2 * math.pi)
    errors = []
    for n in (12, 24):
        f = uniform_beam(n, k_t).frequencies_Hz(3)
        errors.append(np.abs(f / exact - 1))
    assert np.all(errors[1] < 1e-4)
    assert errors[1][0] < 2e-6
    # Hermite cubics: eigenvalue error O(h^4), frequency ratio ~16 per halving
    assert np.all(errors[0] / errors[1] > 10)


@pytest.mark.parametrize("k_t, denominator", [(0.0, 48), (math.inf, 192)], ids=["simply_supported", "clamped"])
def test_central_point_load_deflection(k_t, denominator):
    beam = uniform_beam(24, k_t)
    row = beam.deflection_row(L / 2)
    P = 100.0
    deflection = row @ beam.static_deflection(row, P)
    assert deflection == pytest.approx(P * L**3 / (denominator * EI), rel=1e-10)


def test_hermite_interpolation_between_nodes():
    # simply supported beam under central load: w(z) = P z (3 L^2 - 4 z^2) / (48 EI) for z <= L/2
    beam = uniform_beam(8, 0.0)
    u = beam.static_deflection(beam.deflection_row(L / 2), 1.0)
    for z in (0.01, 0.123, 0.2):  # cubic between loads: exact also between nodes
        assert beam.deflection_row(z) @ u == pytest.approx(z * (3 * L**2 - 4 * z**2) / (48 * EI), rel=1e-10)
        assert beam.slope_row(z) @ u == pytest.approx((3 * L**2 - 12 * z**2) / (48 * EI), rel=1e-10)


def test_mesh_has_nodes_at_disk_edges_and_bearings(rotor):
    z = rotor.plane.z_nodes_m
    zc, half = L / 2, rotor.disk.length_m / 2
    for point in [0.0, zc - half, zc, zc + half, L] + [zc + b for b in RIG.bearing_axial_positions_m]:
        assert np.min(np.abs(z - point)) < 1e-12
    assert z.size == 24 + 1
    assert shaft_mesh(1.0, 10).size == 11


# ------------------------------------------------------------------ the elastic rotor (model B)
def test_disk_is_the_rest_of_the_rotor_mass_as_a_steel_sleeve(rotor):
    d = rotor.disk
    assert rotor.shaft_mass_kg == pytest.approx(SHAFT_MASS, rel=1e-12)
    assert d.mass_kg == pytest.approx(RIG.rotor_mass_kg - SHAFT_MASS, rel=1e-12)
    r_out, r_in = RIG.bearing_radius_m - RIG.radial_clearance_m, RIG.shaft_diameter_m / 2
    volume = math.pi * (r_out**2 - r_in**2) * d.length_m
    assert volume * RIG.shaft_material_density_kg_per_m3 == pytest.approx(d.mass_kg, rel=1e-12)
    # the rigid disk carries both bearings completely
    for z in RIG.bearing_axial_positions_m:
        assert abs(z) + RIG.bearing_length_m / 2 <= d.length_m / 2


def test_mass_is_conserved(rotor):
    plane = rotor.plane
    T = plane.free_node_map
    z = plane.z_nodes_m
    # rigid translation: w = 1, w' = 0 at every node
    nodal = np.zeros(T.shape[0])
    nodal[0::2] = 1.0
    u = np.linalg.lstsq(T, nodal, rcond=None)[0]
    assert np.allclose(T @ u, nodal)
    assert u @ plane.M_free @ u == pytest.approx(RIG.rotor_mass_kg, rel=1e-12)
    assert np.allclose(plane.K_free @ u, 0.0, atol=1e-8 * np.abs(plane.K_free).max())
    # rigid rotation about the disk centre: shaft rho A L^3 / 12 plus the disk's transverse inertia
    d = rotor.disk
    nodal = np.zeros(T.shape[0])
    nodal[0::2], nodal[1::2] = z - L / 2, 1.0
    u = np.linalg.lstsq(T, nodal, rcond=None)[0]
    r_out, r_in = RIG.bearing_radius_m - RIG.radial_clearance_m, RIG.shaft_diameter_m / 2
    disk_inertia = d.mass_kg * ((r_out**2 + r_in**2) / 4 + d.length_m**2 / 12)
    assert u @ plane.M_free @ u == pytest.approx(RHOA * L**3 / 12 + disk_inertia, rel=1e-12)


def test_disk_is_rigid(rotor):
    # static deflection under any load: nodes inside the disk lie on a straight line with the disk slope
    plane = rotor.plane
    rng = np.random.default_rng(0)
    u = plane.static_deflection(rng.normal(size=plane.n_dof))
    z, nodal = plane.z_nodes_m, plane.node_map @ u
    zc = L / 2
    inside = np.abs(z - zc) <= rotor.disk.length_m / 2 + 1e-12
    ic = np.argmin(np.abs(z - zc))
    assert inside.sum() >= 5
    assert np.allclose(nodal[0::2][inside], nodal[2 * ic] + (z[inside] - zc) * nodal[2 * ic + 1], rtol=1e-12, atol=0)
    assert np.allclose(nodal[1::2][inside], nodal[2 * ic + 1], rtol=1e-12, atol=0)
    # and the journal of bearing k is the node at its axial position
    full = rotor.full_model()
    for k, zb in enumerate(RIG.bearing_axial_positions_m):
        ib = np.argmin(np.abs(z - (zc + zb)))
        assert full.positions(np.concatenate([u, u]))[k] == pytest.approx([nodal[2 * ib]] * 2, rel=1e-12)


def _exact_symmetric_frequency_Hz(k_t, disk_mass, disk_length, guess_Hz):
    """Continuum Euler-Bernoulli solution of the rotor's first (symmetric) mode.

    Half span 0 <= x <= a from the support to the disk edge; at x = 0: w = 0 and
    EI w'' = k_t w'; at the disk edge: w' = 0 (symmetry, rigid disk) and
    EI w''' = -m_half omega^2 w with m_half = half of disk + shaft inside it.
    """
    a = (L - disk_length) / 2
    m_half = (disk_mass + RHOA * disk_length) / 2

    def det(f_Hz):
        w = 2 * math.pi * f_Hz
        b = (RHOA * w**2 / EI) ** 0.25
        s, c, sh, ch = math.sin(b * a), math.cos(b * a), math.sinh(b * a), math.cosh(b * a)
        A = np.array(
            [
                [1.0, 0.0, 1.0, 0.0],
                [-EI * b**2, -k_t * b, EI * b**2, -k_t * b],
                [-s, c, sh, ch],
                [EI * b**3 * s + m_half * w**2 * c, -EI * b**3 * c + m_half * w**2 * s,
                 EI * b**3 * sh + m_half * w**2 * ch, EI * b**3 * ch + m_half * w**2 * sh],
            ]
        )
        A /= np.abs(A).max(axis=1, keepdims=True)
        return np.linalg.det(A)

    return brentq(det, 0.8 * guess_Hz, 1.2 * guess_Hz, xtol=1e-12)


def _exact_static_stiffness(k_t, disk_length):
    """Central load P on the rotor: guided-spring-supported half span, P/2 at the disk edge."""
    a = (L - disk_length) / 2
    F = 0.5  # half of a unit load
    c3 = -F / (6 * EI)
    c2 = F * a**2 / (4 * EI * (EI / k_t + a)) if k_t > 0 else 0.0
    c1 = 2 * EI * c2 / k_t if k_t > 0 else F * a**2 / (2 * EI)
    return 1.0 / (c1 * a + c2 * a**2 + c3 * a**3)


def test_tuned_first_bending_frequency_is_the_dry_frequency(rotor):
    target = RIG.first_bending_frequency_dry_Hz
    # independent eigen-solve of the full FE model (general, non-symmetric solver)
    eig = scipy.linalg.eigvals(rotor.plane.K, rotor.plane.M)
    f1 = math.sqrt(np.min(eig.real)) / (2 * math.pi)
    assert f1 == pytest.approx(target, rel=1e-6)
    # and the exact continuum solution with the tuned spring agrees (FE discretisation error)
    exact = _exact_symmetric_frequency_Hz(
        rotor.end_rotational_stiffness_N_m_per_rad, rotor.disk.mass_kg, rotor.disk.length_m, target
    )
    assert exact == pytest.approx(target, rel=1e-5)
    # the spring is a genuine intermediate support: between pinned and clamped
    assert 0 < rotor.end_rotational_stiffness_N_m_per_rad < math.inf
    pinned, clamped = rotor_plane_fe(RIG, 0.0), rotor_plane_fe(RIG, math.inf)
    assert pinned.frequencies_Hz(1)[0] < target < clamped.frequencies_Hz(1)[0]


@pytest.mark.parametrize("k_t", [0.0, 500.0, 5000.0])
def test_rotor_fe_matches_continuum_solution(k_t):
    plane = rotor_plane_fe(RIG, k_t)
    disk = plane.disk
    f_fe = plane.frequencies_Hz(1)[0]
    assert f_fe == pytest.approx(_exact_symmetric_frequency_Hz(k_t, disk.mass_kg, disk.length_m, f_fe), rel=1e-5)
    row = plane.journal_row(0.0)
    assert 1 / plane.compliance(row) == pytest.approx(_exact_static_stiffness(k_t, disk.length_m), rel=1e-10)


def test_static_stiffness_at_disk_is_below_laval_stiffness(rotor):
    # a beam with distributed mass: modal mass < rotor mass, so at 38.6 Hz the stiffness is below m (2 pi f)^2
    k_elastic = rotor.static_stiffness_at_disk_N_per_m
    k_exact = _exact_static_stiffness(rotor.end_rotational_stiffness_N_m_per_rad, rotor.disk.length_m)
    assert k_elastic == pytest.approx(k_exact, rel=TOL_DISK_COMPLIANCE)
    assert k_elastic < RIG.shaft_stiffness_N_per_m
    assert k_elastic > 0.85 * RIG.shaft_stiffness_N_per_m  # same order: the Laval model is a fair approximation
    # first-mode mass seen at the disk: more than what moves rigidly with it, less than the whole rotor
    modal_mass_at_disk = 1.0 / rotor.disk_port[0, 0] ** 2
    assert rotor.disk.mass_kg + RHOA * rotor.disk.length_m < modal_mass_at_disk < RIG.rotor_mass_kg


def test_tuning_converges_with_mesh(rotor):
    fine = ElasticRotor(RIG, n_elements=96)
    assert fine.end_rotational_stiffness_N_m_per_rad == pytest.approx(rotor.end_rotational_stiffness_N_m_per_rad, rel=1e-5)
    assert fine.static_stiffness_at_disk_N_per_m == pytest.approx(rotor.static_stiffness_at_disk_N_per_m, rel=1e-5)


# ------------------------------------------------------------------ modal reduction
def test_twelve_modes_in_all(rotor):
    assert rotor.n_q == 12
    assert rotor.mass_matrix.shape == rotor.stiffness_matrix.shape == (12, 12)
    assert np.allclose(rotor.mass_matrix, np.eye(12))
    assert np.allclose(rotor.stiffness_matrix, np.diag(np.diag(rotor.stiffness_matrix)))
    # mass-normalised modes of the full model
    phi = rotor.mode_shapes
    assert np.allclose(phi.T @ rotor.plane.M @ phi, np.eye(6), atol=1e-10)
    w2 = rotor.omega_rad_per_s**2
    assert np.allclose(phi.T @ rotor.plane.K @ phi, np.diag(w2), rtol=1e-9, atol=1e-9 * w2.max())


def test_reduction_reproduces_lowest_frequencies(rotor):
    full = rotor.full_model()
    assert full.n_q == 2 * rotor.plane.n_dof
    f_full = np.sort(scipy.linalg.eigvals(full.stiffness_matrix, full.mass_matrix).real)[:12]
    f_full = np.sqrt(f_full) / (2 * math.pi)
    assert np.allclose(rotor.eigenfrequencies_Hz(), f_full, rtol=1e-6)
    assert np.allclose(rotor.eigenfrequencies_Hz(), full.eigenfrequencies_Hz()[:12], rtol=1e-10)


def test_reduction_static_compliance_within_truncation_tolerance(rotor):
    full = rotor.full_model()

    def compliance(model, port):
        return port(model) @ np.linalg.solve(model.stiffness_matrix, port(model).T)

    disk = compliance(rotor, lambda m: m.disk_port)
    disk_full = compliance(full, lambda m: m.disk_port)
    assert np.allclose(np.diag(disk) / np.diag(disk_full), 1.0, rtol=0, atol=TOL_DISK_COMPLIANCE)
    assert np.diag(disk)[0] <= np.diag(disk_full)[0]  # truncation only ever removes compliance
    for k in range(2):
        c, c_full = compliance(rotor, lambda m: m.bearing_ports[k]), compliance(full, lambda m: m.bearing_ports[k])
        assert np.allclose(np.diag(c) / np.diag(c_full), 1.0, rtol=0, atol=TOL_BEARING_COMPLIANCE)

    # a tilting load (opposite forces at the two journals)
    def tilt(model):
        F = [np.array([1.0, 0.0]), np.array([-1.0, 0.0])]
        q = np.linalg.solve(model.stiffness_matrix, model.generalized_force(F))
        return model.positions(q)[0][0]

    assert tilt(rotor) / tilt(full) == pytest.approx(1.0, abs=TOL_TILT_COMPLIANCE)


def test_x_and_y_planes_are_symmetric_and_uncoupled(rotor):
    for model in (rotor, rotor.full_model()):
        n = model.n_q // 2
        for T in model.bearing_ports + [model.disk_port]:
            assert np.array_equal(T[0, :n], T[1, n:])
            assert not T[0, n:].any() and not T[1, :n].any()
        assert np.array_equal(model.stiffness_matrix[:n, :n], model.stiffness_matrix[n:, n:])
        assert np.array_equal(model.mass_matrix[:n, :n], model.mass_matrix[n:, n:])
        assert not model.stiffness_matrix[:n, n:].any() and not model.mass_matrix[:n, n:].any()
        c = model.static_compliance_at_disk()
        assert c[0, 0] == pytest.approx(c[1, 1], rel=1e-12) and abs(c[0, 1]) < 1e-12 * c[0, 0]


def test_symmetric_load_moves_both_journals_like_the_disk(rotor):
    q = np.linalg.solve(rotor.stiffness_matrix, rotor.generalized_force([np.zeros(2), np.zeros(2)], [0.0, 10.0]))
    disk = rotor.disk_position(q)
    assert disk[0] == 0 and disk[1] > 0  # +y force lifts the disk
    for p in rotor.positions(q):
        assert p == pytest.approx(disk, rel=1e-9, abs=1e-15)


def test_generalized_force_is_virtual_work(rotor):
    rng = np.random.default_rng(1)
    q = rng.normal(size=rotor.n_q)
    forces = [rng.normal(size=2) for _ in range(2)]
    F_ext = rng.normal(size=2)
    work = sum(F @ p for F, p in zip(forces, rotor.positions(q))) + F_ext @ rotor.disk_position(q)
    assert rotor.generalized_force(forces, F_ext) @ q == pytest.approx(work, rel=1e-12)
    qdd = rotor.acceleration(q, forces, F_ext)
    assert np.allclose(rotor.mass_matrix @ qdd + rotor.stiffness_matrix @ q, rotor.generalized_force(forces, F_ext))


# ------------------------------------------------------------------ the Laval rotor (model A)
def test_laval_rotor_is_eq_14():
    laval = LavalRotor(RIG)
    assert isinstance(laval, StructuralModel)
    assert laval.n_q == 2 and laval.n_bearings == 2
    assert np.array_equal(laval.mass_matrix, RIG.rotor_mass_kg * np.eye(2))
    assert np.array_equal(laval.stiffness_matrix, RIG.shaft_stiffness_N_per_m * np.eye(2))
    for T in laval.bearing_ports + [laval.disk_port]:
        assert np.array_equal(T, np.eye(2))
    r = np.array([1e-5, -2e-5])
    assert all(np.array_equal(p, r) for p in laval.positions(r))
    F1, F2, Fe = np.array([1.0, 2.0]), np.array([3.0, -4.0]), np.array([0.5, 0.25])
    expected = (F1 + F2 + Fe - RIG.shaft_stiffness_N_per_m * r) / RIG.rotor_mass_kg
    assert np.allclose(laval.acceleration(r, [F1, F2], Fe), expected, rtol=1e-14)
    # Table 1's c is the Laval identification of the dry 38.6 Hz: c = m (2 pi f)^2 (c rounded to 295 kN/m)
    assert laval.first_bending_frequency_Hz == pytest.approx(RIG.first_bending_frequency_dry_Hz, rel=2e-3)
    assert laval.static_stiffness_at_disk_N_per_m == pytest.approx(RIG.shaft_stiffness_N_per_m, rel=1e-14)


def test_matrices_are_read_only(rotor):
    with pytest.raises(ValueError):
        rotor.stiffness_matrix[0, 0] = 0.0


# ------------------------------------------------------------------ bad input
def _duck_rig(**changes):
    data = asdict(RIG)
    data.update(changes)
    return types.SimpleNamespace(**data)


@pytest.mark.parametrize("diameter", [0.0, -0.015])
def test_non_positive_diameter_raises(diameter):
    with pytest.raises(ValueError, match=str(diameter)):
        beam_section(diameter, 2.1e11, 7850.0)
    with pytest.raises(ValueError, match="shaft_diameter_m"):
        RIG.replace(shaft_diameter_m=diameter)
    with pytest.raises(ValueError, match=str(diameter)):
        ElasticRotor(_duck_rig(shaft_diameter_m=diameter))


@pytest.mark.parametrize("n_modes", [0, -2, 3, 13, 2 * 40 + 2])
def test_bad_number_of_modes_raises(rotor, n_modes):
    assert rotor.plane.n_dof == 40  # 25 nodes x 2 DOF - 2 support deflections - 8 slaved disk-node DOFs
    with pytest.raises(ValueError, match=f"got {n_modes}"):
        ElasticRotor(RIG, n_modes=n_modes, end_rotational_stiffness_N_m_per_rad=rotor.end_rotational_stiffness_N_m_per_rad)


def test_other_bad_input_raises():
    with pytest.raises(ValueError, match="n_elements = 3"):
        ElasticRotor(RIG, n_elements=3)
    with pytest.raises(ValueError, match="-1.0"):
        ShaftPlaneFE(np.linspace(0, L, 5), EI, RHOA, end_rotational_stiffness_N_m_per_rad=-1.0)
    with pytest.raises(ValueError, match="no mass left"):
        ElasticRotor(_duck_rig(rotor_mass_kg=0.5))
    with pytest.raises(ValueError, match="cannot be reached"):
        ElasticRotor(RIG, target_frequency_Hz=100.0)
    with pytest.raises(ValueError, match="rotor_mass_kg"):
        LavalRotor(_duck_rig(rotor_mass_kg=-5.0))
    with pytest.raises(ValueError, match="strictly increasing"):
        assemble_beam([0.0, 0.2, 0.1], EI, RHOA)
