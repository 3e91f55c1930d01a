"""Model B: the elastic rotor (paper, section 4, eq. 19), reduced to twelve RITZ modes.

    M q'' + C q = T_1^T F_f,1 + T_2^T F_f,2 + T_d^T F_ext          (eq. 19)

The paper describes the elastic deformation "by a set of mode shapes (Ritz
ansatz)" that come "from a finite element discretization of the rotor by using
Bernoulli beam elements", without damping or gyroscopic effects. The paper's
``C (q - q_bar)`` is this ``C q`` (``q`` measured from the undeformed shaft, as
``r`` in eq. 14); an equilibrium offset ``q_bar`` belongs to the code that
linearises about it (eq. 20), not to the structure.

Finite element model (one bending plane; x-z and y-z are identical and uncoupled)
---------------------------------------------------------------------------------
* Euler-Bernoulli beam, Hermite cubic elements, 2 DOF per node: deflection
  ``w`` and slope ``w' = dw/dz`` (``dx/dz`` in the x-z plane, ``dy/dz`` in the
  y-z plane -- slopes, not rotation angles, so both planes carry the same sign
  convention and a journal at axial position ``z_b`` moves by ``w + z_b w'``).
  Consistent mass matrix, no shear, no rotary inertia of the shaft section.
* Shaft: steel, ``rig.shaft_diameter_m`` x ``rig.shaft_length_m`` (15 mm x 0.60 m),
  ``E = rig.shaft_youngs_modulus_Pa``, ``rho = rig.shaft_material_density_kg_per_m3``.
* Rigid disk at mid-span carrying the rest of the rotor mass,
  ``m_d = rig.rotor_mass_kg - m_shaft`` (5 kg - 0.83 kg = 4.17 kg). The paper gives
  no disk dimensions, so the disk is taken as a steel sleeve on the shaft whose
  outer surface is the journal: outer radius = bearing radius - radial clearance,
  inner radius = shaft radius, length chosen so that its mass is ``m_d``
  (about 70 mm, which covers both 20 mm bearings centred at +-15 mm). Transverse
  rotary inertia about its centre: ``m_d ((R_o^2 + R_i^2)/4 + L_d^2/12)``.
  The shaft nodes inside the disk are slaved to the disk centre (rigid body:
  ``w_i = w_c + (z_i - z_c) w'_c``, ``w'_i = w'_c``), so the shaft inside the disk
  does not bend and its mass moves with the disk.
* Supports at both ends: the "stiff roller bearings" of section 3 fix the
  deflection. Their angular restraint is unknown, see below.
* Journals: the rigid disk spans both bearings, so bearing ``k``'s journal centre
  is ``w_c + z_k w'_c`` with ``z_k = rig.bearing_axial_positions_m[k]``.

Why a rotational end spring, tuned to 38.6 Hz
---------------------------------------------
Table 1 gives the dry first bending frequency (38.6 Hz, identified by
operational modal analysis) and a Laval stiffness ``c = 295 kN/m``, which is
simply ``m (2 pi f)^2`` with the whole 5 kg. A beam with the real, distributed
mass cannot match both: part of the shaft's mass does not move with the disk,
so the modal mass is below 5 kg and at 38.6 Hz the static stiffness at the disk
must be below 295 kN/m. Nor does either textbook support fit: with pinned ends
the model's first frequency is 30.3 Hz, with clamped ends 61.2 Hz.
The measured frequency is the primary fact, so each end support gets a
rotational spring ``k_t`` (same at both ends), found with ``scipy.optimize.brentq``
so that the first bending frequency of the full FE model is exactly
``rig.first_bending_frequency_dry_Hz``. For Table 1 and the default mesh (24
elements) this gives ``k_t`` = 2019 N m/rad (about 2.3 EI/L), first frequencies
38.6, 246.7 and 732.0 Hz per plane, and a static stiffness at the disk of
270.7 kN/m, 8.2 % below the Laval 295 kN/m: the first mode's modal mass seen at
the disk is 4.60 kg, not 5 kg (``4.60 kg * (2 pi 38.6 Hz)^2 = 270.7 kN/m``).
Matching 295 kN/m instead would put the first frequency at 40.3 Hz.

Modal reduction: "twelve RITZ modes"
------------------------------------
Twelve modal coordinates *in all*: the 6 lowest mass-normalised modes of the
bending plane, used once for the x-z plane and once for the y-z plane,
``q = (q_x,1..q_x,6, q_y,1..q_y,6)``. Hence ``M = I`` and
``C = diag(omega_1^2..omega_6^2, omega_1^2..omega_6^2)``; the port matrices are
``T = [[phi^T, 0], [0, phi^T]]`` with ``phi`` the journal's (or disk's) row of the
mode shapes. ``n_modes`` is that total and must be even.
The 12-mode model has exactly the full model's 6 lowest frequencies per plane;
its static compliance at the disk is 6.1e-7 (relative) below the full FE
model's (modal truncation error, default mesh): a central load excites almost
only the first symmetric mode. At a journal the error is 1.1e-6, and for a
tilting load (opposite forces at the two journals) 1.2e-4. The six frequencies
per plane are 38.6, 246.7 (disk tilting), 732.0, 849.5, 2250.0 and 2309.4 Hz.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import scipy.linalg
import scipy.optimize

from ..rig import TABLE_1, RigParameters
from .structural import StructuralModel

__all__ = [
    "beam_section",
    "hermite_beam_element",
    "assemble_beam",
    "shaft_mesh",
    "RigidDisk",
    "steel_disk",
    "ShaftPlaneFE",
    "rotor_plane_fe",
    "tune_end_rotational_stiffness",
    "ElasticRotor",
]


def _positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


# --------------------------------------------------------------------------- beam FE
def beam_section(diameter_m: float, youngs_modulus_Pa: float, density_kg_per_m3: float) -> tuple[float, float]:
    """Bending stiffness ``EI`` [N m^2] and mass per length ``rho A`` [kg/m] of a solid circular shaft."""
    d = _positive("shaft_diameter_m", diameter_m)
    E = _positive("shaft_youngs_modulus_Pa", youngs_modulus_Pa)
    rho = _positive("shaft_material_density_kg_per_m3", density_kg_per_m3)
    area = math.pi * d**2 / 4
    second_moment = math.pi * d**4 / 64
    return E * second_moment, rho * area


def hermite_beam_element(EI: float, rhoA: float, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and consistent mass matrix of a Hermite cubic Euler-Bernoulli element.

    DOF order ``(w_1, w'_1, w_2, w'_2)``.
    """
    l = _positive("element length", length_m)
    K = EI / l**3 * np.array(
        [
            [12, 6 * l, -12, 6 * l],
            [6 * l, 4 * l**2, -6 * l, 2 * l**2],
            [-12, -6 * l, 12, -6 * l],
            [6 * l, 2 * l**2, -6 * l, 4 * l**2],
        ]
    )
    M = rhoA * l / 420 * np.array(
        [
            [156, 22 * l, 54, -13 * l],
            [22 * l, 4 * l**2, 13 * l, -3 * l**2],
            [54, 13 * l, 156, -22 * l],
            [-13 * l, -3 * l**2, -22 * l, 4 * l**2],
        ]
    )
    return K, M


def assemble_beam(z_nodes_m: Sequence[float], EI: float, rhoA: float) -> tuple[np.ndarray, np.ndarray]:
    """Free-free stiffness and mass matrices of a uniform beam on nodes ``z_nodes_m``.

    DOF ``2 i`` is the deflection, ``2 i + 1`` the slope at node ``i``.
    """
    z = np.asarray(z_nodes_m, dtype=float)
    if z.ndim != 1 or z.size < 2 or np.any(np.diff(z) <= 0):
        raise ValueError(f"z_nodes_m must be at least two strictly increasing positions, got {z}")
    n = 2 * z.size
    K = np.zeros((n, n))
    M = np.zeros((n, n))
    for e, length in enumerate(np.diff(z)):
        Ke, Me = hermite_beam_element(EI, rhoA, length)
        sl = slice(2 * e, 2 * e + 4)
        K[sl, sl] += Ke
        M[sl, sl] += Me
    return K, M


def shaft_mesh(shaft_length_m: float, n_elements: int, breakpoints_m: Sequence[float] = ()) -> np.ndarray:
    """Nodes from 0 to ``shaft_length_m`` with a node at every breakpoint.

    The ``n_elements`` elements are shared among the segments between breakpoints
    in proportion to their lengths (at least one per segment).
    """
    L = _positive("shaft_length_m", shaft_length_m)
    if isinstance(n_elements, bool) or not isinstance(n_elements, (int, np.integer)):
        raise ValueError(f"n_elements must be an integer, got {n_elements!r}")
    points = np.unique(np.concatenate([[0.0, L], np.asarray(breakpoints_m, dtype=float)]))
    if points[0] < 0 or points[-1] > L:
        raise ValueError(f"breakpoints must lie on the shaft [0, {L}], got {list(breakpoints_m)}")
    points = points[np.concatenate([[True], np.diff(points) > 1e-12 * L])]
    segments = np.diff(points)
    if n_elements < segments.size:
        raise ValueError(f"n_elements = {n_elements} is fewer than the {segments.size} segments between breakpoints")
    # largest-remainder allocation with at least one element per segment
    share = segments / L * n_elements
    counts = np.maximum(1, np.floor(share).astype(int))
    while counts.sum() < n_elements:
        counts[np.argmax(share - counts)] += 1
    while counts.sum() > n_elements:
        candidates = np.where(counts > 1)[0]
        counts[candidates[np.argmin((share - counts)[candidates])]] -= 1
    nodes = [np.linspace(a, b, c + 1)[:-1] for a, b, c in zip(points[:-1], points[1:], counts)]
    return np.concatenate(nodes + [[L]])


# --------------------------------------------------------------------------- rigid disk
@dataclass(frozen=True)
class RigidDisk:
    """Rigid disk at axial position ``centre_m`` (from the left shaft end)."""

    mass_kg: float
    transverse_inertia_kg_m2: float
    length_m: float
    centre_m: float
    outer_radius_m: float = float("nan")
    inner_radius_m: float = float("nan")

    def __post_init__(self):
        _positive("disk mass_kg", self.mass_kg)
        if not (self.transverse_inertia_kg_m2 >= 0):
            raise ValueError(f"disk transverse_inertia_kg_m2 must be >= 0, got {self.transverse_inertia_kg_m2}")
        _positive("disk length_m", self.length_m)


def steel_disk(rig: RigParameters = TABLE_1) -> RigidDisk:
    """The rigid disk of the elastic rotor: rest of the rotor mass as a steel sleeve.

    Outer radius = journal radius (bearing radius - radial clearance), inner radius
    = shaft radius, length such that its mass is ``rotor_mass_kg - shaft mass``,
    centred at mid-span. See the module docstring.
    """
    _, rhoA = beam_section(rig.shaft_diameter_m, rig.shaft_youngs_modulus_Pa, rig.shaft_material_density_kg_per_m3)
    shaft_mass = rhoA * _positive("shaft_length_m", rig.shaft_length_m)
    rotor_mass = _positive("rotor_mass_kg", rig.rotor_mass_kg)
    mass = rotor_mass - shaft_mass
    if mass <= 0:
        raise ValueError(
            f"rotor_mass_kg = {rotor_mass} must exceed the shaft's own mass {shaft_mass:.4g} kg (no mass left for the disk)"
        )
    r_out = _positive("bearing_radius_m - radial_clearance_m", rig.bearing_radius_m - rig.radial_clearance_m)
    r_in = rig.shaft_diameter_m / 2
    if r_out <= r_in:
        raise ValueError(f"journal radius {r_out} m must exceed the shaft radius {r_in} m")
    rho = rig.shaft_material_density_kg_per_m3
    length = mass / (rho * math.pi * (r_out**2 - r_in**2))
    inertia = mass * ((r_out**2 + r_in**2) / 4 + length**2 / 12)
    return RigidDisk(mass, inertia, length, rig.shaft_length_m / 2, r_out, r_in)


# --------------------------------------------------------------------------- one bending plane
class ShaftPlaneFE:
    """Full (unreduced) FE model of one bending plane.

    Beam on ``z_nodes_m`` with deflection fixed at both ends, a rotational spring
    ``end_rotational_stiffness_N_m_per_rad`` at each end (0 = pinned,
    ``inf`` = clamped) and an optional rigid disk (nodes inside it slaved to its
    centre, which must be a node).

    Attributes: ``K``, ``M`` (constrained, ``n_dof x n_dof``); ``K_free``,
    ``M_free`` (free-free, no supports or springs, after the disk constraint);
    ``node_map`` (``2 n_nodes x n_dof``: constrained DOFs -> all nodal DOFs) and
    ``free_node_map`` (same for the free-free DOFs).
    """

    def __init__(
        self,
        z_nodes_m: Sequence[float],
        EI: float,
        rhoA: float,
        end_rotational_stiffness_N_m_per_rad: float = 0.0,
        disk: RigidDisk | None = None,
    ):
        self.z_nodes_m = np.asarray(z_nodes_m, dtype=float)
        self.EI, self.rhoA = _positive("EI", EI), _positive("rhoA", rhoA)
        k_t = float(end_rotational_stiffness_N_m_per_rad)
        if not (k_t >= 0):
            raise ValueError(f"end_rotational_stiffness_N_m_per_rad must be >= 0 (or inf), got {k_t}")
        self.end_rotational_stiffness_N_m_per_rad = k_t
        self.disk = disk
        K0, M0 = assemble_beam(self.z_nodes_m, self.EI, self.rhoA)
        n_nodes = self.z_nodes_m.size

        # rigid disk: slave nodes inside it to the centre node
        T = self._rigid_disk_map(n_nodes)
        K_free, M_free = T.T @ K0 @ T, T.T @ M0 @ T
        if disk is not None:
            jc = self._master_index(2 * self._disk_node)
            M_free[jc, jc] += disk.mass_kg
            M_free[jc + 1, jc + 1] += disk.transverse_inertia_kg_m2
        self.K_free, self.M_free, self.free_node_map = K_free, M_free, T

        # end supports: deflection fixed, slope restrained by k_t (fixed if infinite)
        ends = [0, n_nodes - 1]
        fixed = [self._master_index(2 * i) for i in ends]
        K = K_free.copy()
        for i in ends:
            j = self._master_index(2 * i + 1)
            if math.isinf(k_t):
                fixed.append(j)
            else:
                K[j, j] += k_t
        keep = np.setdiff1d(np.arange(K.shape[0]), fixed)
        self.K = K[np.ix_(keep, keep)]
        self.M = M_free[np.ix_(keep, keep)]
        self.node_map = T[:, keep]
        self.n_dof = keep.size

    # -- construction helpers
    def _rigid_disk_map(self, n_nodes: int) -> np.ndarray:
        z = self.z_nodes_m
        n_all = 2 * n_nodes
        self._disk_node = None
        slaved = np.zeros(n_nodes, dtype=bool)
        if self.disk is not None:
            d = self.disk
            tol = 1e-9 * (z[-1] - z[0])
            hits = np.where(np.abs(z - d.centre_m) <= tol)[0]
            if hits.size != 1:
                raise ValueError(f"the disk centre {d.centre_m} m must be a mesh node")
            self._disk_node = int(hits[0])
            slaved = np.abs(z - d.centre_m) <= d.length_m / 2 + tol
            slaved[self._disk_node] = False
            if slaved[0] or slaved[-1]:
                raise ValueError(f"the disk (length {d.length_m} m at {d.centre_m} m) must not reach the shaft ends")
        masters = [dof for dof in range(n_all) if not slaved[dof // 2]]
        self._masters = {dof: j for j, dof in enumerate(masters)}
        T = np.zeros((n_all, len(masters)))
        for dof, j in self._masters.items():
            T[dof, j] = 1.0
        if self._disk_node is not None:
            jw, jt = self._master_index(2 * self._disk_node), self._master_index(2 * self._disk_node + 1)
            for i in np.where(slaved)[0]:
                T[2 * i, jw] = 1.0
                T[2 * i, jt] = z[i] - z[self._disk_node]
                T[2 * i + 1, jt] = 1.0
        return T

    def _master_index(self, node_dof: int) -> int:
        return self._masters[node_dof]

    # -- output rows
    def deflection_row(self, z_m: float, free: bool = False) -> np.ndarray:
        """Row ``e`` with ``e @ u`` = deflection at axial position ``z_m`` (Hermite interpolation)."""
        return self._interpolation_row(z_m, free, slope=False)

    def slope_row(self, z_m: float, free: bool = False) -> np.ndarray:
        """Row ``e`` with ``e @ u`` = slope ``dw/dz`` at axial position ``z_m``."""
        return self._interpolation_row(z_m, free, slope=True)

    def _interpolation_row(self, z_m: float, free: bool, slope: bool) -> np.ndarray:
        z = self.z_nodes_m
        if not (z[0] <= z_m <= z[-1]):
            raise ValueError(f"axial position {z_m} m is off the shaft [{z[0]}, {z[-1]}]")
        e = int(np.clip(np.searchsorted(z, z_m, side="right") - 1, 0, z.size - 2))
        l = z[e + 1] - z[e]
        s = (z_m - z[e]) / l
        if slope:
            N = np.array([6 * s**2 - 6 * s, l * (3 * s**2 - 4 * s + 1), 6 * s - 6 * s**2, l * (3 * s**2 - 2 * s)]) / l
        else:
            N = np.array([1 - 3 * s**2 + 2 * s**3, l * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3, l * (s**3 - s**2)])
        node_map = self.free_node_map if free else self.node_map
        return N @ node_map[2 * e : 2 * e + 4]

    def journal_row(self, axial_offset_m: float) -> np.ndarray:
        """Deflection of the rigid disk at ``axial_offset_m`` from its centre: ``w_c + z w'_c``."""
        if self.disk is None:
            raise ValueError("this plane model has no disk")
        zc = self.disk.centre_m
        return self.deflection_row(zc) + axial_offset_m * self.slope_row(zc)

    # -- analysis
    def eigen(self, n_modes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Lowest ``n_modes`` circular frequencies [rad/s] and mass-normalised modes (columns).

        Solved as ``M x = mu K x`` for the largest ``mu = 1/omega^2``: the lowest
        frequencies are then accurate to round-off although ``omega_max/omega_min``
        of a fine mesh is large. Sign convention: the deflection nearest the left
        shaft end (z = 0) is positive.
        """
        n = self.n_dof if n_modes is None else n_modes
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= self.n_dof:
            raise ValueError(f"number of modes per plane must be an integer in [1, {self.n_dof}], got {n!r}")
        mu, x = scipy.linalg.eigh(self.M, self.K, subset_by_index=[self.n_dof - n, self.n_dof - 1])
        mu, x = mu[::-1], x[:, ::-1]  # x^T K x = 1, x^T M x = mu
        phi = x / np.sqrt(mu)
        deflections = self.node_map[0::2] @ phi
        first = np.argmax(np.abs(deflections) > 1e-6 * np.abs(deflections).max(axis=0), axis=0)
        signs = np.sign(deflections[first, np.arange(n)])
        return 1.0 / np.sqrt(mu), phi * signs

    def frequencies_Hz(self, n_modes: int = 1) -> np.ndarray:
        """Lowest ``n_modes`` eigenfrequencies [Hz]."""
        return self.eigen(n_modes)[0] / (2 * np.pi)

    def static_deflection(self, load_row: np.ndarray, force_N: float = 1.0) -> np.ndarray:
        """Static DOFs under a force ``force_N`` applied through ``load_row`` (virtual work)."""
        return np.linalg.solve(self.K, force_N * np.asarray(load_row))

    def compliance(self, row: np.ndarray) -> float:
        """Static compliance ``e K^-1 e^T`` [m/N] for a force at and deflection of ``row``."""
        return float(row @ np.linalg.solve(self.K, row))


def rotor_plane_fe(
    rig: RigParameters = TABLE_1, end_rotational_stiffness_N_m_per_rad: float = 0.0, n_elements: int = 24
) -> ShaftPlaneFE:
    """One bending plane of the elastic rotor of ``rig``: shaft + rigid steel disk."""
    EI, rhoA = beam_section(rig.shaft_diameter_m, rig.shaft_youngs_modulus_Pa, rig.shaft_material_density_kg_per_m3)
    disk = steel_disk(rig)
    zc = disk.centre_m
    bearings = [zc + z for z in rig.bearing_axial_positions_m]
    for z in rig.bearing_axial_positions_m:
        if abs(z) > disk.length_m / 2:
            raise ValueError(
                f"bearing axial position {z} m lies off the rigid disk (half length {disk.length_m / 2:.4g} m)"
            )
    z_nodes = shaft_mesh(rig.shaft_length_m, n_elements, [zc - disk.length_m / 2, zc, zc + disk.length_m / 2, *bearings])
    return ShaftPlaneFE(z_nodes, EI, rhoA, end_rotational_stiffness_N_m_per_rad, disk)


def tune_end_rotational_stiffness(
    make_plane: Callable[[float], ShaftPlaneFE], target_frequency_Hz: float
) -> float:
    """End rotational spring [N m/rad] giving first bending frequency ``target_frequency_Hz``.

    ``make_plane(k_t)`` builds the plane model; the root is found by ``brentq``
    in ``log10(k_t)``. Raises ValueError if the target lies outside the range
    spanned by pinned (``k_t = 0``) and clamped (``k_t = inf``) ends.
    """
    target = _positive("target_frequency_Hz", target_frequency_Hz)
    f_pinned = make_plane(0.0).frequencies_Hz(1)[0]
    f_clamped = make_plane(math.inf).frequencies_Hz(1)[0]
    if not f_pinned < target < f_clamped:
        raise ValueError(
            f"first bending frequency {target} Hz cannot be reached by end rotational springs: "
            f"pinned ends give {f_pinned:.4g} Hz, clamped ends {f_clamped:.4g} Hz"
        )
    plane = make_plane(0.0)
    scale = plane.EI / (plane.z_nodes_m[-1] - plane.z_nodes_m[0])  # natural unit of k_t

    def residual(log10_k: float) -> float:
        return make_plane(scale * 10.0**log10_k).frequencies_Hz(1)[0] - target

    lo, hi = -6.0, 6.0
    while residual(lo) > 0:
        lo -= 4.0
    while residual(hi) < 0:
        hi += 4.0
    log10_k = scipy.optimize.brentq(residual, lo, hi, xtol=1e-13, rtol=1e-14)
    return float(scale * 10.0**log10_k)


# --------------------------------------------------------------------------- model B
def _two_plane_ports(row: np.ndarray) -> np.ndarray:
    n = row.size
    T = np.zeros((2, 2 * n))
    T[0, :n] = row
    T[1, n:] = row
    return T


class ElasticRotor(StructuralModel):
    """Elastic rotor, eq. (19), reduced to ``n_modes`` Ritz modes (12 in all by default).

    Parameters
    ----------
    rig : RigParameters
        rig parameters (default Table 1).
    n_modes : int
        modal coordinates in all (even: ``n_modes // 2`` per bending plane).
    n_elements : int
        beam elements along the whole shaft.
    end_rotational_stiffness_N_m_per_rad : float or None
        rotational spring at each end support; None = tune it so that the first
        bending frequency is ``target_frequency_Hz``.
    target_frequency_Hz : float or None
        default ``rig.first_bending_frequency_dry_Hz``.

    Besides the :class:`StructuralModel` interface: ``plane`` (full FE model of
    one plane, :class:`ShaftPlaneFE`), ``disk`` (:class:`RigidDisk`),
    ``shaft_mass_kg``, ``end_rotational_stiffness_N_m_per_rad``,
    ``omega_rad_per_s`` and ``mode_shapes`` of one plane, and :meth:`full_model`.
    """

    def __init__(
        self,
        rig: RigParameters = TABLE_1,
        n_modes: int = 12,
        n_elements: int = 24,
        end_rotational_stiffness_N_m_per_rad: float | None = None,
        target_frequency_Hz: float | None = None,
    ):
        self.rig = rig
        beam_section(rig.shaft_diameter_m, rig.shaft_youngs_modulus_Pa, rig.shaft_material_density_kg_per_m3)

        def make_plane(k_t: float) -> ShaftPlaneFE:
            return rotor_plane_fe(rig, k_t, n_elements)

        if end_rotational_stiffness_N_m_per_rad is None:
            target = rig.first_bending_frequency_dry_Hz if target_frequency_Hz is None else target_frequency_Hz
            end_rotational_stiffness_N_m_per_rad = tune_end_rotational_stiffness(make_plane, target)
        self.end_rotational_stiffness_N_m_per_rad = float(end_rotational_stiffness_N_m_per_rad)
        self.plane = make_plane(self.end_rotational_stiffness_N_m_per_rad)
        self.disk = self.plane.disk
        self.shaft_mass_kg = self.plane.rhoA * rig.shaft_length_m

        n_available = 2 * self.plane.n_dof
        if (
            isinstance(n_modes, bool)
            or not isinstance(n_modes, (int, np.integer))
            or not 1 <= n_modes <= n_available
            or n_modes % 2
        ):
            raise ValueError(
                f"n_modes must be an even integer in [2, {n_available}] (half per bending plane), got {n_modes!r}"
            )
        self.n_modes = int(n_modes)
        self.omega_rad_per_s, self.mode_shapes = self.plane.eigen(self.n_modes // 2)

        self._journal_rows = [self.plane.journal_row(z) for z in rig.bearing_axial_positions_m]
        self._disk_row = self.plane.journal_row(0.0)
        phi = self.mode_shapes
        w2 = self.omega_rad_per_s**2
        super().__init__(
            mass_matrix=np.eye(self.n_modes),
            stiffness_matrix=np.diag(np.concatenate([w2, w2])),
            bearing_ports=[_two_plane_ports(row @ phi) for row in self._journal_rows],
            disk_port=_two_plane_ports(self._disk_row @ phi),
        )

    def full_model(self) -> StructuralModel:
        """The unreduced FE model in both planes (DOFs: x plane, then y plane)."""
        K, M = self.plane.K, self.plane.M
        return StructuralModel(
            mass_matrix=scipy.linalg.block_diag(M, M),
            stiffness_matrix=scipy.linalg.block_diag(K, K),
            bearing_ports=[_two_plane_ports(row) for row in self._journal_rows],
            disk_port=_two_plane_ports(self._disk_row),
        )

    @property
    def static_compliance_truncation_error(self) -> float:
        """Relative error of the reduced model's static disk compliance vs the full FE model."""
        full = self.plane.compliance(self._disk_row)
        return float(self.static_compliance_at_disk()[0, 0] / full - 1.0)

    def __repr__(self) -> str:
        return (
            f"ElasticRotor(n_modes={self.n_modes}, n_dof_per_plane={self.plane.n_dof}, "
            f"k_t={self.end_rotational_stiffness_N_m_per_rad:.4g} N m/rad, "
            f"f1={self.first_bending_frequency_Hz:.4g} Hz)"
        )
