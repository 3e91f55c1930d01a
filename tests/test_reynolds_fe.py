"""Reynolds FE pieces checked against independent constructions."""
import numpy as np
import pytest

from rotorbearing import JournalBearing
from rotorbearing.reynolds.assembly import ReynoldsOperators
from rotorbearing.reynolds.element import gauss_square, shape_functions
from rotorbearing.reynolds.lcp import lumped_mass_form_is_p_matrix, solve_lcp
from rotorbearing.reynolds.mesh import structured_film_mesh


def test_q8_shape_functions_partition_of_unity_and_kronecker():
    xi, eta, _ = gauss_square(4)
    N, dxi, deta = shape_functions(xi, eta)
    assert np.allclose(N.sum(axis=1), 1.0)
    assert np.allclose(dxi.sum(axis=1), 0.0) and np.allclose(deta.sum(axis=1), 0.0)
    from rotorbearing.reynolds.element import NODE_ETA, NODE_XI

    assert np.allclose(shape_functions(NODE_XI, NODE_ETA)[0], np.eye(8))


def test_q8_lumped_mass_has_negative_corners():
    """The reason we solve the nodal LCP: int N_corner = -A/12 < 0, int N_mid = A/3."""
    xi, eta, w = gauss_square(3)
    N, _, _ = shape_functions(xi, eta)
    integrals = w @ N  # reference area 4
    assert np.allclose(integrals[:4], -4 / 12) and np.allclose(integrals[4:], 4 / 3)


def _skfem_poiseuille(n_c, n_a, radius, length, coefficient):
    skfem = pytest.importorskip("skfem")
    from skfem.helpers import dot, grad

    y = np.linspace(0, 2 * np.pi * radius, n_c + 1)
    z = np.linspace(-length / 2, length / 2, n_a + 1)
    mesh = skfem.MeshQuad.init_tensor(y, z)
    basis = skfem.Basis(mesh, skfem.ElementQuadS2(), intorder=6)

    @skfem.BilinearForm
    def poiseuille(u, v, w):
        return coefficient(w.x[0], w.x[1]) * dot(grad(u), grad(v))

    return skfem.asm(poiseuille, basis).toarray(), basis.doflocs


@pytest.mark.parametrize("coefficient", [lambda y, z: 1.0 + 0 * y, lambda y, z: 2.0 + 30.0 * z + 0 * y],
                         ids=["constant", "linear-in-z"])
def test_poiseuille_matrix_equals_scikit_fem(coefficient):
    """Our periodic Q8 Poiseuille matrix = scikit-fem's ElementQuadS2 on the unrolled strip, folded."""
    n_c, n_a, radius, length = 8, 3, 0.05, 0.02
    A_skfem, doflocs = _skfem_poiseuille(n_c, n_a, radius, length, coefficient)
    mesh = structured_film_mesh(n_c, n_a, radius, length)
    ops = ReynoldsOperators(mesh)
    y_q = mesh.element_origin_y[:, None] + (gauss_square(3)[0][None, :] + 1) * mesh.dy / 2
    k_q = coefficient(y_q, ops.z_q)
    A_ours = ops._assemble_full(ops.element_poiseuille(k_q)).toarray()
    # map every skfem dof to our node by its coordinates (y modulo the circumference)
    circumference = 2 * np.pi * radius
    ours = {(round((yy % circumference) / mesh.dy * 2) % (2 * n_c), round((zz + length / 2) / mesh.dz * 2)): i
            for i, (yy, zz) in enumerate(zip(mesh.node_y, mesh.node_z))}
    fold = np.zeros((doflocs.shape[1], mesh.n_nodes))
    for d, (yy, zz) in enumerate(doflocs.T):
        key = (round(yy / mesh.dy * 2) % (2 * n_c), round((zz + length / 2) / mesh.dz * 2))
        fold[d, ours[key]] = 1.0
    A_expected = fold.T @ A_skfem @ fold
    assert np.abs(A_ours - A_expected).max() <= 1e-12 * np.abs(A_expected).max()


def _paper_free_system(r=(0.0, -100e-6), v=(2e-3, -1e-3), omega=2 * np.pi * 21):
    jb = JournalBearing()
    ops = jb.ops
    e_x, e_y, _ = jb._eccentricity_at_points(np.asarray(r), np.zeros(2))
    kin = jb._kinematics(e_x, e_y, np.asarray(v), omega)
    k_q = ops.poiseuille_coefficient(kin.h, jb.density, jb.viscosity)
    return ops.free_system(ops.element_poiseuille(k_q), ops.element_rhs(kin, jb.density), None), jb


def test_poiseuille_matrix_symmetric_positive_definite():
    (A, _), _ = _paper_free_system()
    assert np.allclose(A, A.T, rtol=0, atol=1e-12 * np.abs(A).max())
    assert np.linalg.eigvalsh(A).min() > 0


def test_bpp_agrees_with_projected_gauss_seidel_and_is_complementary():
    (A, b), _ = _paper_free_system()
    exact = solve_lcp(A, b, "bpp")
    iterative = solve_lcp(A, b, "pgs", tol=1e-14)
    assert exact.success and iterative.success
    scale = np.abs(exact.pressure).max()
    assert np.abs(exact.pressure - iterative.pressure).max() < 1e-8 * scale
    w = A @ exact.pressure - b
    assert exact.pressure.min() >= 0
    assert w.min() >= -1e-10 * np.abs(b).max()
    assert np.abs(exact.pressure * w).max() <= 1e-10 * scale * np.abs(b).max()


def test_bpp_warm_start_gives_same_solution_in_fewer_steps():
    (A, b), _ = _paper_free_system()
    cold = solve_lcp(A, b)
    warm = solve_lcp(A, b, active_set=cold.active_set)
    assert warm.iterations == 1
    assert np.array_equal(warm.pressure, cold.pressure)


def test_murty_fallback_terminates_on_adversarial_start():
    """Start from the complement of the solution set with single pivots only: Murty's rule must finish."""
    (A, b), _ = _paper_free_system()
    cold = solve_lcp(A, b)
    murty = solve_lcp(A, b, active_set=~cold.active_set, murty_only=True)
    assert murty.success and murty.murty_steps > 0
    assert np.allclose(murty.pressure, cold.pressure, rtol=0, atol=1e-9 * np.abs(cold.pressure).max())


def test_paper_lumped_form_is_not_a_p_matrix():
    """Consequence of the N^-1 form with a lumped Q8 mass: negative diagonal -> not a P-matrix."""
    jb = JournalBearing()
    A, _, N, _ = jb.assemble([0.0, -50e-6], [0.0, 0.0], 2 * np.pi * 21)
    free = jb.ops.free
    is_p, bad = lumped_mass_form_is_p_matrix(A[free][:, free], N[free][:, free])
    assert not is_p and bad.size > 0


def test_force_equals_direction_matrix_times_pressure():
    """Eq. (13): F = W(q) P with the W of the full assembly."""
    jb = JournalBearing()
    r, v, om = [30e-6, -60e-6], [1e-3, 0.0], 2 * np.pi * 21
    res = jb.evaluate(r, v, om, linearize=False)
    _, _, _, W = jb.assemble(r, v, om)
    assert np.allclose(W @ res.pressure, res.force, rtol=1e-12)
