"""Galerkin assembly of the Reynolds equation (paper eqs. 1, 3, 13) on a Q8 film mesh.

Weak form of eq. (1) for constant density rho and viscosity eta, test function w,
periodic in y and with prescribed pressure at both axial ends:

    int  rho h^3/(12 eta) grad p . grad w  dOmega
        = int  rho h (v1 + v2)/2 dw/dy  dOmega  -  int  rho dh/dt w  dOmega

which gives A(q) P = b(q, q') (eq. 3 without the expansion term, which the
cavitation LCP takes care of).  N is the consistent mass matrix int N_i N_j and
W(q) the force matrix of eq. (13): F_journal = -int p n1 dOmega = W P.

Everything that does not depend on the state (shape functions at the quadrature
points, element kernels, index maps) is built once here; an evaluation only
computes point values and scatters them with ``np.bincount``.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .element import gauss_square, shape_functions
from .mesh import FilmMesh


DENSE_LIMIT = 1500  # free nodes up to which A_ff is dense (the paper's 16 x 3 mesh has 112)


class ReynoldsOperators:
    """State-independent pieces of the assembly, for one mesh and one set of end pressures."""

    def __init__(self, mesh: FilmMesh, quadrature_order: int = 3, zero_pressure_nodes=None):
        self.mesh = mesh
        xi, eta, weights = gauss_square(quadrature_order)
        N, dN_dxi, dN_deta = shape_functions(xi, eta)
        # the structured mesh has identical rectangles: one Jacobian for all elements
        self.N = N  # (nq, 8)
        self.dN_dy = dN_dxi * (2.0 / mesh.dy)
        self.dN_dz = dN_deta * (2.0 / mesh.dz)
        self.weights = weights * (mesh.dy * mesh.dz / 4.0)  # Gauss weight times det J
        # Poiseuille kernel G[q, i, j] = (dNi/dy dNj/dy + dNi/dz dNj/dz) w_q
        self.G = (
            self.dN_dy[:, :, None] * self.dN_dy[:, None, :] + self.dN_dz[:, :, None] * self.dN_dz[:, None, :]
        ) * self.weights[:, None, None]
        self.G_flat = self.G.reshape(len(weights), 64)
        # quadrature points in the film
        y_q = mesh.element_origin_y[:, None] + (xi[None, :] + 1.0) * mesh.dy / 2
        z_q = mesh.element_origin_z[:, None] + (eta[None, :] + 1.0) * mesh.dz / 2
        phi_q = y_q / mesh.radius
        self.z_q = z_q  # (ne, nq)
        self.cos_phi = np.cos(phi_q)
        self.sin_phi = np.sin(phi_q)
        # node sets: Dirichlet at both axial ends, the rest is free
        n = mesh.n_nodes
        self.end_1 = mesh.end_nodes(1)
        self.end_2 = mesh.end_nodes(2)
        dirichlet = np.zeros(n, bool)
        dirichlet[self.end_1] = dirichlet[self.end_2] = True
        if zero_pressure_nodes is not None:
            dirichlet[zero_pressure_nodes] = True
        self.free = np.flatnonzero(~dirichlet)
        self.dirichlet = np.flatnonzero(dirichlet)
        self.n_free = self.free.size
        free_index = -np.ones(n, dtype=np.int64)
        free_index[self.free] = np.arange(self.n_free)
        self.free_index = free_index
        rows = np.repeat(mesh.elements, 8, axis=1).ravel()  # entry (e, i, j) -> node of i
        cols = np.tile(mesh.elements, (1, 8)).ravel()  # -> node of j
        fr, fc = free_index[rows], free_index[cols]
        self._ff = (fr >= 0) & (fc >= 0)
        self._ff_flat = fr[self._ff] * self.n_free + fc[self._ff]
        self._fd = (fr >= 0) & (fc < 0)
        self._fd_row = fr[self._fd]
        self._fd_col_node = cols[self._fd]
        self._elements_flat = mesh.elements.ravel()
        self.mass_matrix = self._assemble_full(
            np.broadcast_to(np.einsum("q,qi,qj->ij", self.weights, N, N).ravel(), (mesh.n_elements, 64))
        )

    # -- scatter helpers ---------------------------------------------------------------
    def _assemble_full(self, element_matrices):
        """Sparse (CSR) global matrix on all nodes from element matrices (ne, 64)."""
        n = self.mesh.n_nodes
        rows = np.repeat(self.mesh.elements, 8, axis=1).ravel()
        cols = np.tile(self.mesh.elements, (1, 8)).ravel()
        return sp.coo_matrix((np.ravel(element_matrices), (rows, cols)), shape=(n, n)).tocsr()

    def scatter_vector(self, element_vectors):
        """Sum element vectors (ne, 8) into a nodal vector."""
        return np.bincount(self._elements_flat, weights=np.ravel(element_vectors), minlength=self.mesh.n_nodes)

    # -- eq. (3): A(q) and b(q, q') ------------------------------------------------------
    def poiseuille_coefficient(self, h, density, viscosity):
        return density * h**3 / (12.0 * viscosity)

    def element_poiseuille(self, k_q):
        """Element Poiseuille matrices (ne, 64) from the point coefficient rho h^3 / (12 eta)."""
        return k_q @ self.G_flat

    def element_rhs(self, kin, density):
        """Element load vectors (ne, 8): Couette and squeeze terms of eq. (1)."""
        couette = (density * 0.5) * kin.h * kin.v1 * self.weights
        squeeze = -density * kin.dh_dt * self.weights
        return couette @ self.dN_dy + squeeze @ self.N

    def free_system(self, element_A, element_b, p_dirichlet):
        """A_ff and b_f - A_fd p_d on the free nodes."""
        nf = self.n_free
        if nf <= DENSE_LIMIT:
            A_ff = np.bincount(self._ff_flat, weights=element_A.ravel()[self._ff], minlength=nf * nf).reshape(nf, nf)
        else:
            A_ff = sp.csr_matrix((element_A.ravel()[self._ff], (self._ff_flat // nf, self._ff_flat % nf)),
                                 shape=(nf, nf))
        b = self.scatter_vector(element_b)[self.free]
        if p_dirichlet is not None:
            b -= np.bincount(
                self._fd_row, weights=element_A.ravel()[self._fd] * p_dirichlet[self._fd_col_node], minlength=nf
            )
        return A_ff, b

    def full_matrices(self, kin, density, viscosity):
        """The paper's A(q), b(q, q') and W(q) on all nodes (for inspection and tests)."""
        k_q = self.poiseuille_coefficient(kin.h, density, viscosity)
        A = self._assemble_full(self.element_poiseuille(k_q))
        b = self.scatter_vector(self.element_rhs(kin, density))
        W = np.vstack([self.scatter_vector(-(kin.normal_x * self.weights) @ self.N),
                       self.scatter_vector(-(kin.normal_y * self.weights) @ self.N)])
        return A, b, W

    # -- eq. (13): force ---------------------------------------------------------------------
    def pressure_at_points(self, P_nodes):
        return P_nodes[self.mesh.elements] @ self.N.T  # (ne, nq)

    def force(self, p_q, normal_x, normal_y):
        """F = -int p n1 dOmega on the journal (eq. 13), from point pressures."""
        wp = p_q * self.weights
        return np.array([-(wp * normal_x).sum(), -(wp * normal_y).sum()])
