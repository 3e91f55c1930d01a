"""The 8-node serendipity quadrilateral (Q8) on the reference square [-1, 1]^2.

Local node order: corners (-1,-1), (1,-1), (1,1), (-1,1), then mid-sides
(0,-1), (1,0), (0,1), (-1,0).  xi runs along the circumferential coordinate y,
eta along the axial coordinate z.
"""
from __future__ import annotations

import numpy as np

NODE_XI = np.array([-1.0, 1.0, 1.0, -1.0, 0.0, 1.0, 0.0, -1.0])
NODE_ETA = np.array([-1.0, -1.0, 1.0, 1.0, -1.0, 0.0, 1.0, 0.0])
CORNERS = slice(0, 4)


def shape_functions(xi, eta):
    """Q8 shape functions N (..., 8) and their derivatives dN/dxi, dN/deta."""
    xi = np.asarray(xi, dtype=float)[..., None]
    eta = np.asarray(eta, dtype=float)[..., None]
    xi_i, eta_i = NODE_XI, NODE_ETA
    corner = (xi_i != 0) & (eta_i != 0)
    mid_xi = xi_i == 0  # mid-side nodes on the edges eta = +-1
    # corners: 1/4 (1 + xi xi_i)(1 + eta eta_i)(xi xi_i + eta eta_i - 1)
    n_c = 0.25 * (1 + xi * xi_i) * (1 + eta * eta_i) * (xi * xi_i + eta * eta_i - 1)
    dxi_c = 0.25 * xi_i * (1 + eta * eta_i) * (2 * xi * xi_i + eta * eta_i)
    deta_c = 0.25 * eta_i * (1 + xi * xi_i) * (xi * xi_i + 2 * eta * eta_i)
    # mid-sides with xi_i = 0: 1/2 (1 - xi^2)(1 + eta eta_i)
    n_mx = 0.5 * (1 - xi**2) * (1 + eta * eta_i)
    dxi_mx = -xi * (1 + eta * eta_i)
    deta_mx = 0.5 * (1 - xi**2) * eta_i
    # mid-sides with eta_i = 0: 1/2 (1 + xi xi_i)(1 - eta^2)
    n_me = 0.5 * (1 + xi * xi_i) * (1 - eta**2)
    dxi_me = 0.5 * xi_i * (1 - eta**2)
    deta_me = -eta * (1 + xi * xi_i)
    N = np.where(corner, n_c, np.where(mid_xi, n_mx, n_me))
    dN_dxi = np.where(corner, dxi_c, np.where(mid_xi, dxi_mx, dxi_me))
    dN_deta = np.where(corner, deta_c, np.where(mid_xi, deta_mx, deta_me))
    return N, dN_dxi, dN_deta


def gauss_square(order: int = 3):
    """Tensor Gauss-Legendre rule on [-1, 1]^2: points (xi, eta) and weights."""
    if order < 1:
        raise ValueError(f"quadrature order must be >= 1, got {order}")
    g, w = np.polynomial.legendre.leggauss(order)
    xi, eta = np.meshgrid(g, g, indexing="xy")
    weights = np.outer(w, w)
    return xi.ravel(), eta.ravel(), weights.ravel()
