"""Structured mesh of Q8 elements on the unrolled film, periodic in the circumferential direction.

The film domain is y = R2 * phi in [0, 2 pi R2) (periodic) times z in [-L/2, L/2].
Nodes sit on a "half-step" grid: column j in 0 .. 2 n_circ - 1 (y = j dy/2), row
i in 0 .. 2 n_axial (z = -L/2 + i dz/2); element centres (odd i and odd j) carry no node.
Row 0 is the axial end z = -L/2 ("end 1"), the last row the end z = +L/2 ("end 2").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .element import NODE_ETA, NODE_XI


@dataclass(frozen=True)
class FilmMesh:
    n_circumferential: int
    n_axial: int
    radius: float  # R2, the radius of the unrolled (bearing) surface
    length: float
    node_y: np.ndarray  # (n_nodes,)
    node_z: np.ndarray
    node_phi: np.ndarray
    node_row: np.ndarray  # half-step row index i
    elements: np.ndarray  # (n_elements, 8) node ids in the element's local order
    element_origin_y: np.ndarray  # (n_elements,) y of the element's lower-left corner
    element_origin_z: np.ndarray
    dy: float
    dz: float

    @property
    def n_nodes(self) -> int:
        return self.node_y.size

    @property
    def n_elements(self) -> int:
        return self.elements.shape[0]

    def end_nodes(self, end: int) -> np.ndarray:
        """Node ids of axial end 1 (z = -L/2) or end 2 (z = +L/2)."""
        row = 0 if end == 1 else 2 * self.n_axial
        return np.flatnonzero(self.node_row == row)


def structured_film_mesh(n_circumferential: int, n_axial: int, radius: float, length: float) -> FilmMesh:
    """Build the periodic n_circumferential x n_axial Q8 mesh of the film."""
    for name, n in (("n_circumferential", n_circumferential), ("n_axial", n_axial)):
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {n!r}")
    n_c, n_a = int(n_circumferential), int(n_axial)
    cols, rows = 2 * n_c, 2 * n_a + 1
    node_id = -np.ones((rows, cols), dtype=np.int64)
    ii, jj = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    has_node = ~((ii % 2 == 1) & (jj % 2 == 1))
    node_id[has_node] = np.arange(has_node.sum())
    dy = 2 * np.pi * radius / n_c
    dz = length / n_a
    node_row = ii[has_node]
    node_y = jj[has_node] * dy / 2
    node_z = -length / 2 + node_row * dz / 2

    ec, ea = np.meshgrid(np.arange(n_c), np.arange(n_a), indexing="ij")
    ec, ea = ec.ravel(), ea.ravel()
    # local node k sits at half-step offset (1 + xi_k, 1 + eta_k) from the element's corner
    col = (2 * ec[:, None] + (1 + NODE_XI.astype(int))[None, :]) % cols
    row = 2 * ea[:, None] + (1 + NODE_ETA.astype(int))[None, :]
    elements = node_id[row, col]
    assert (elements >= 0).all()
    return FilmMesh(
        n_circumferential=n_c,
        n_axial=n_a,
        radius=float(radius),
        length=float(length),
        node_y=node_y,
        node_z=node_z,
        node_phi=node_y / radius,
        node_row=node_row,
        elements=elements,
        element_origin_y=ec * dy,
        element_origin_z=-length / 2 + ea * dz,
        dy=dy,
        dz=dz,
    )
