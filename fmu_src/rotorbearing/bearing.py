"""Journal-bearing force model: Reynolds FE + LCP cavitation + misalignment (paper section 2).

    from rotorbearing import JournalBearing
    jb = JournalBearing(radius=0.05, clearance=170e-6, length=0.02, viscosity=0.021, density=880)
    res = jb.evaluate(r=[0, -50e-6], v=[0, 0], omega=2 * np.pi * 21, a=[0, 0])
    res.force, res.stiffness, res.damping

Eccentricity (paper: _B e = r - a), extended by an angular misalignment:
    e(z) = r - a + tilt * (z_offset + z),   z in [-L/2, L/2] along the bearing,
with tilt = (tilt_x, tilt_y) the slope of the journal axis relative to the bearing axis.
Force (eq. 13), linearisation (eqs. 16, 17): K_f = -dF/dr, D_f = -dF/dr' with the
cavitation set frozen at the solution (exact derivatives of the active branch).

Two implementations of one evaluation, selected by ``kernel``: "numpy" (the reference,
vectorised numpy/scipy in :mod:`.reynolds.assembly` and :mod:`.reynolds.lcp`) and
"compiled" (:mod:`.reynolds.kernel`, numba; the free system in envelope storage).  The default
uses the compiled kernel where it applies (lcp_method "bpp") and numba is installed
(``ROTORBEARING_KERNEL=numpy`` switches the default off process-wide).
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass

import numpy as np

from ._blas import limit_blas_threads
from .kinematics import film_kinematics
from .reynolds import compiled
from .reynolds.assembly import ReynoldsOperators
from .reynolds.lcp import LCPResult, SubsetFactor, solve_lcp
from .reynolds.mesh import structured_film_mesh
from .rig import TABLE_1, RigParameters

__all__ = ["JournalBearing", "BearingResult", "BearingInputError", "KERNELS"]

KERNELS = ("numpy", "compiled")

#: whether :meth:`JournalBearing.forces` solves its states in one compiled-kernel call (default; the same
#: numbers bit for bit); ``ROTORBEARING_FORCES_ONE_CALL=0`` (or setting this False) gives one kernel call per
#: state, the earlier path, for side-by-side benchmarks (examples/bench_secant_velocity_reuse.py)
FORCES_ONE_CALL = os.environ.get("ROTORBEARING_FORCES_ONE_CALL", "1").strip().lower() not in ("0", "false", "no", "off")

_COMPLEX_STEP = 1e-30  # relative to the clearance; complex-step derivatives have no cancellation error


class BearingInputError(ValueError):
    """Input outside the model's domain (the message names the value and the limit)."""


@dataclass
class BearingResult:
    """Output of :meth:`JournalBearing.evaluate` (SI units)."""

    force: np.ndarray  # (2,) fluid force on the journal, N (eq. 13)
    stiffness: np.ndarray | None  # (2, 2) K_f = -dF/dr, N/m (eq. 17)
    damping: np.ndarray | None  # (2, 2) D_f = -dF/dv, N s/m (eq. 17)
    eccentricity_ratio: float  # |e| / clearance at the bearing's mid-plane
    h_min: float  # minimum film thickness over the whole film, m
    p_max: float  # peak pressure, Pa
    pressure: np.ndarray  # nodal pressure on all nodes, Pa
    lcp: LCPResult


def _vector2(name, value):
    """Two finite floats from a length-2 sequence (the fast path of :func:`_finite_vector`)."""
    try:
        x, y = value
        x, y = float(x), float(y)
    except (TypeError, ValueError):
        x, y = _finite_vector(name, value)
        return float(x), float(y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise BearingInputError(f"{name} must be finite, got {[x, y]}")
    return x, y


def _finite_vector(name, value, size=2):
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise BearingInputError(f"{name} must have {size} components, got {arr.size}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise BearingInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _state_points(r_points, v_points):
    """Journal positions and velocities of several states as two (n, 2) float arrays of one shape."""
    r_points = np.asarray(r_points, dtype=float).reshape(-1, 2)
    v_points = np.asarray(v_points, dtype=float).reshape(-1, 2)
    if r_points.shape != v_points.shape:
        raise BearingInputError(f"r_points and v_points differ in shape: {r_points.shape}, {v_points.shape}")
    return r_points, v_points


class JournalBearing:
    """One hydrodynamic journal bearing (Reynolds FE, Q8 elements, Reynolds cavitation as LCP).

    Parameters carry the bearing FMU's names: radius (bearing shell radius R2, m),
    clearance (radial, m; journal radius R1 = R2 - clearance), length (m), viscosity
    (Pa s), density (kg/m^3), n_circumferential x n_axial elements (16 x 3 as in the
    paper), tilt_x, tilt_y (rad) and z_offset (m) for angular misalignment, p_end_1,
    p_end_2 (Pa) the prescribed pressure at the axial ends z = -L/2 and z = +L/2.
    film_start_angle (rad, optional, for comparisons with Raimondi & Boyd): also
    prescribe p = 0 on the axial node line at that angle (their film starts at h_max).
    kernel: "numpy" (reference) or "compiled" (numba, lcp_method "bpp", any mesh); None picks
    "compiled" where it applies and numba is installed.
    """

    PARAMETERS = ("radius", "clearance", "length", "viscosity", "density", "n_circumferential", "n_axial",
                  "tilt_x", "tilt_y", "z_offset", "p_end_1", "p_end_2", "lcp_method", "film_start_angle", "kernel")

    def __init__(self, *, radius=TABLE_1.bearing_radius_m, clearance=TABLE_1.radial_clearance_m,
                 length=TABLE_1.bearing_length_m, viscosity=TABLE_1.viscosity_Pa_s,
                 density=TABLE_1.density_kg_per_m3, n_circumferential=16, n_axial=3, tilt_x=0.0, tilt_y=0.0,
                 z_offset=0.0, p_end_1=0.0, p_end_2=0.0, lcp_method="bpp", film_start_angle=None, kernel=None, **unknown):
        if unknown:
            raise BearingInputError(f"unknown option(s) {sorted(unknown)}; known: {list(self.PARAMETERS)}")
        limit_blas_threads()
        for name, value in (("radius", radius), ("clearance", clearance), ("length", length),
                            ("viscosity", viscosity), ("density", density)):
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value <= 0:
                raise BearingInputError(f"{name} must be a finite number > 0, got {value!r}")
        if clearance >= radius:
            raise BearingInputError(f"clearance = {clearance} m must be smaller than radius = {radius} m")
        for name, value in (("tilt_x", tilt_x), ("tilt_y", tilt_y), ("z_offset", z_offset),
                            ("p_end_1", p_end_1), ("p_end_2", p_end_2)):
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
                raise BearingInputError(f"{name} must be a finite number, got {value!r}")
        for name, value in (("p_end_1", p_end_1), ("p_end_2", p_end_2)):
            if value < 0:
                raise BearingInputError(f"{name} = {value} Pa must be >= 0 (gauge pressure above cavitation)")
        if lcp_method not in ("bpp", "pgs"):
            raise BearingInputError(f"lcp_method must be 'bpp' or 'pgs', got {lcp_method!r}")
        try:
            mesh = structured_film_mesh(n_circumferential, n_axial, radius, length)
        except ValueError as exc:
            raise BearingInputError(str(exc)) from None
        self.radius, self.clearance, self.length = float(radius), float(clearance), float(length)
        self.viscosity, self.density = float(viscosity), float(density)
        self.tilt = np.array([tilt_x, tilt_y], dtype=float)
        self.z_offset = float(z_offset)
        self.p_end = (float(p_end_1), float(p_end_2))
        self.lcp_method = lcp_method
        self.journal_radius = self.radius - self.clearance
        self.mesh = mesh
        zero_nodes = None
        if film_start_angle is not None:  # Raimondi & Boyd's p = 0 on one axial line (for comparisons)
            gap = np.angle(np.exp(1j * (mesh.node_phi - film_start_angle)))
            zero_nodes = np.flatnonzero(np.abs(gap) < 1e-9)
            if zero_nodes.size == 0:
                raise BearingInputError(f"film_start_angle = {film_start_angle} rad is not on a node line of the mesh")
        self.film_start_angle = film_start_angle
        self.ops = ReynoldsOperators(mesh, zero_pressure_nodes=zero_nodes)
        self.p_dirichlet = np.zeros(mesh.n_nodes)
        self.p_dirichlet[self.ops.end_1] = self.p_end[0]
        self.p_dirichlet[self.ops.end_2] = self.p_end[1]
        self._has_end_pressure = any(p != 0 for p in self.p_end)
        self.warm_start: np.ndarray | None = None  # active set of the last solve
        self.n_velocity_backsubstitutions = 0  # see forces_at_velocities
        self.n_velocity_fallbacks = 0
        self.kernel = self._choose_kernel(kernel)
        if self.kernel == "compiled":  # the module itself is looked up per call: it does not pickle
            self._kernel_arrays = compiled.kernel_arrays(self.ops, mesh.elements, self.p_dirichlet)
            # 1.0 on each film end's nodes: the end pressures' direction in force_derivatives
            self._end_indicators = tuple(np.isin(np.arange(mesh.n_nodes), nodes).astype(float)
                                         for nodes in (self.ops.end_1, self.ops.end_2))

    def _choose_kernel(self, kernel):
        applicable = self.lcp_method == "bpp"
        if kernel is None:
            if os.environ.get("ROTORBEARING_KERNEL", "").strip().lower() == "numpy" or not applicable:
                return "numpy"
            return "compiled" if compiled.available() else "numpy"
        if kernel not in KERNELS:
            raise BearingInputError(f"kernel must be one of {list(KERNELS)} or None, got {kernel!r}")
        if kernel == "compiled" and not applicable:
            raise BearingInputError(
                f"kernel='compiled' needs lcp_method='bpp' (got {self.lcp_method!r}); use kernel='numpy'")
        if kernel == "compiled":
            try:
                compiled.load_kernel()
            except (ImportError, OSError) as exc:
                raise BearingInputError(f"kernel='compiled' is not available here: {exc}") from None
        return kernel

    @classmethod
    def from_rig(cls, rig: RigParameters, **options) -> "JournalBearing":
        return cls(**rig.bearing_kwargs(), **options)

    @property
    def parameters(self) -> dict:
        return dict(radius=self.radius, clearance=self.clearance, length=self.length, viscosity=self.viscosity,
                    density=self.density, n_circumferential=self.mesh.n_circumferential, n_axial=self.mesh.n_axial,
                    tilt_x=float(self.tilt[0]), tilt_y=float(self.tilt[1]), z_offset=self.z_offset,
                    p_end_1=self.p_end[0], p_end_2=self.p_end[1], lcp_method=self.lcp_method, kernel=self.kernel)

    # -- state for FMU get/set state ---------------------------------------------------------
    def get_state(self):
        return None if self.warm_start is None else self.warm_start.copy()

    def set_state(self, state):
        self.warm_start = None if state is None else np.array(state, dtype=bool)

    # -- kinematics ------------------------------------------------------------------------------
    def _eccentricity_at_points(self, r, a):
        e0 = r - a + self.tilt * self.z_offset
        return e0[0] + self.tilt[0] * self.ops.z_q, e0[1] + self.tilt[1] * self.ops.z_q, e0

    def _check_film(self, r, a):
        """h_min = c - max |e(z)| over the bearing (|e(z)| is convex in z: its max is at an end).

        r, a: (x, y) pairs; returns h_min and the mid-plane eccentricity e0 = r - a + tilt z_offset.
        """
        tx, ty = float(self.tilt[0]), float(self.tilt[1])
        e0 = (r[0] - a[0] + tx * self.z_offset, r[1] - a[1] + ty * self.z_offset)
        half = self.length / 2
        e_max = max(math.hypot(e0[0] - tx * half, e0[1] - ty * half), math.hypot(e0[0] + tx * half, e0[1] + ty * half))
        h_min = self.clearance - e_max
        if h_min <= 0:
            raise BearingInputError(
                f"film thickness <= 0: eccentricity |e| = {e_max:.6g} m (r - a = {[r[0] - a[0], r[1] - a[1]]} m, "
                f"tilt = {self.tilt.tolist()} rad) reaches the clearance {self.clearance:.6g} m"
            )
        return h_min, e0

    def _kinematics(self, e_x, e_y, v, omega):
        return film_kinematics(e_x, e_y, v[0], v[1], omega, self.ops.cos_phi, self.ops.sin_phi,
                               self.journal_radius, self.radius)

    def _validated(self, r, v, omega, a):
        """(x, y) float pairs r, v, a and a float omega; BearingInputError names a bad value."""
        r = _vector2("r", r)
        v = _vector2("v", v)
        a = _vector2("a", a)
        omega = float(omega)
        if not math.isfinite(omega):
            raise BearingInputError(f"omega must be finite, got {omega}")
        return r, v, omega, a

    # -- the model ---------------------------------------------------------------------------------
    def assemble(self, r, v, omega, a=(0.0, 0.0)):
        """The paper's discrete operators on all nodes: A(q), b(q, q'), N, W(q) (eqs. 3 and 13)."""
        r, v, omega, a = self._validated(r, v, omega, a)
        self._check_film(r, a)
        e_x, e_y, _ = self._eccentricity_at_points(np.array(r), np.array(a))
        kin = self._kinematics(e_x, e_y, np.array(v), omega)
        A, b, W = self.ops.full_matrices(kin, self.density, self.viscosity)
        return A, b, self.ops.mass_matrix, W

    def evaluate(self, r, v, omega, a=(0.0, 0.0), linearize=True) -> BearingResult:
        """Fluid force (eq. 13) and, if ``linearize``, K_f and D_f (eq. 17) at journal state (r, v).

        r, v: journal centre position (m) and velocity (m/s) in the bearing frame; omega:
        journal speed (rad/s); a: parallel misalignment, the bearing centre (m).
        """
        r, v, omega, a = self._validated(r, v, omega, a)
        h_min, e0 = self._check_film(r, a)
        if self.kernel == "compiled":
            return self._evaluate_compiled(e0, v, omega, h_min, linearize)
        return self._evaluate_numpy(np.array(r), np.array(v), omega, np.array(a), h_min, e0, linearize)

    def _start_set(self):
        """A copy of the warm-start cavitation set for the kernel (all nodes free without one): the kernel pivots
        in place, and a failed solve keeps the old set."""
        n_free = self.ops.n_free
        if self.warm_start is None:
            return np.zeros(n_free, dtype=bool)
        if self.warm_start.shape != (n_free,):
            raise ValueError(f"warm-start active set has shape {self.warm_start.shape}, expected ({n_free},)")
        return self.warm_start.copy()

    def _run_compiled_kernel(self, e0, v, omega, linearize):
        """One call of the compiled kernel from the warm-start set (eqs. 3, 13, 17); the set is updated
        only when the LCP converged. Returns the kernel's outputs after its status, and the new set."""
        active = self._start_set()
        kernel = compiled.load_kernel()
        status, iterations, murty, P, P_free, w_free, force, dF = kernel.evaluate(
            e0[0], e0[1], float(self.tilt[0]), float(self.tilt[1]), v[0], v[1], omega, self.journal_radius,
            self.radius, self.density, self.viscosity, *self._kernel_arrays, active, bool(linearize))
        if status != kernel.STATUS_OK:
            raise RuntimeError(f"cavitation LCP failed: no convergence in {iterations} pivoting steps")
        self.warm_start = active
        return iterations, murty, P, P_free, w_free, force, dF, active

    def _evaluate_compiled(self, e0, v, omega, h_min, linearize):
        iterations, murty, P, P_free, w_free, force, dF, active = self._run_compiled_kernel(e0, v, omega, linearize)
        lcp = LCPResult(P_free, w_free, active.copy(), iterations, True, "converged", murty, "bpp", None)
        stiffness = damping = None
        if linearize:
            stiffness = -dF[:2].T  # K[i, j] = -dF_i/dr_j
            damping = -dF[2:].T
        return BearingResult(force=force, stiffness=stiffness, damping=damping,
                             eccentricity_ratio=math.hypot(e0[0], e0[1]) / self.clearance, h_min=h_min,
                             p_max=float(P.max()), pressure=P, lcp=lcp)

    def _evaluate_numpy(self, r, v, omega, a, h_min, e0, linearize):
        ops = self.ops
        e_x, e_y, _ = self._eccentricity_at_points(r, a)
        kin = self._kinematics(e_x, e_y, v, omega)
        k_q = ops.poiseuille_coefficient(kin.h, self.density, self.viscosity)
        element_A = ops.element_poiseuille(k_q)
        element_b = ops.element_rhs(kin, self.density)
        A_ff, b_f = ops.free_system(element_A, element_b, self.p_dirichlet if self._has_end_pressure else None)
        if self.lcp_method == "bpp":
            lcp = solve_lcp(A_ff, b_f, "bpp", active_set=self.warm_start)
        else:
            lcp = solve_lcp(A_ff, b_f, "pgs")
        if not lcp.success:
            raise RuntimeError(f"cavitation LCP failed: {lcp.message}")
        self.warm_start = lcp.active_set.copy()
        P = self.p_dirichlet.copy()
        P[ops.free] = lcp.pressure
        p_q = ops.pressure_at_points(P)
        force = ops.force(p_q, kin.normal_x, kin.normal_y)
        stiffness = damping = None
        if linearize:
            stiffness, damping = self._linearize(e_x, e_y, v, omega, P, p_q, kin, lcp, A_ff)
        return BearingResult(force=force, stiffness=stiffness, damping=damping,
                             eccentricity_ratio=math.hypot(e0[0], e0[1]) / self.clearance, h_min=h_min,
                             p_max=float(P.max()), pressure=P, lcp=lcp)

    def force(self, r, v, omega, a=(0.0, 0.0)) -> np.ndarray:
        """Only the fluid force F_f (eq. 13), N."""
        return self.evaluate(r, v, omega, a, linearize=False).force

    def forces(self, r_points, v_points, omega, a=(0.0, 0.0)) -> np.ndarray:
        """Fluid forces F_f (eq. 13) at several journal states, one after the other (each LCP warm-started
        from the previous one's set, as consecutive :meth:`force` calls): ``(n, 2)`` N, the same numbers bit
        for bit. For callers that need many force-only solves at once (the diagnosis's secant K, D).

        With the compiled kernel it is one kernel call (:func:`.reynolds.kernel.forces_at_states`) and builds
        no result objects; states at a position that comes back (the secant's velocity states) share that
        position's film, and such a state whose start set is its film's last set costs a back-substitution
        with that set's factor instead of a factorisation (counted in :attr:`n_velocity_backsubstitutions`;
        the states that started from such a factor and needed more pivoting in :attr:`n_velocity_fallbacks`)."""
        r_points, v_points = _state_points(r_points, v_points)
        if self.kernel != "compiled":
            out = np.empty((r_points.shape[0], 2))
            for i, (r, v) in enumerate(zip(r_points, v_points)):
                out[i] = self.evaluate(r, v, omega, a, linearize=False).force
            return out
        if not FORCES_ONE_CALL:  # main's path: one kernel call per state
            out = np.empty((r_points.shape[0], 2))
            if not (np.all(np.isfinite(r_points)) and np.all(np.isfinite(v_points))):
                for i, (r, v) in enumerate(zip(r_points, v_points)):  # names the first bad value, as force() would
                    r_, v_, omega_, a_ = self._validated(r, v, omega, a)
                    _, e0 = self._check_film(r_, a_)
                    out[i] = self._run_compiled_kernel(e0, v_, omega_, False)[5]
                return out
            _, _, omega_, a_ = self._validated((0.0, 0.0), (0.0, 0.0), omega, a)
            for i, (r_, v_) in enumerate(zip(r_points.tolist(), v_points.tolist())):  # float pairs, checked above
                _, e0 = self._check_film(r_, a_)
                out[i] = self._run_compiled_kernel(e0, v_, omega_, False)[5]
            return out
        e0, omega_, bad = self._mid_plane_eccentricities(r_points, v_points, omega, a)
        if bad is not None:  # the states before it are solved first, as consecutive force() calls do
            if len(e0) > 0:
                self._run_states_kernel(e0, v_points[:len(e0)], omega_)
            raise bad
        return self._run_states_kernel(e0, v_points, omega_)

    def _mid_plane_eccentricities(self, r_points, v_points, omega, a):
        """(e0 of the states up to the first bad one, omega, that state's BearingInputError or None): the
        checks of consecutive :meth:`force` calls (a non-finite value named, a closed film), once per state."""
        _, _, omega_, a_ = self._validated((0.0, 0.0), (0.0, 0.0), omega, a)
        finite = np.isfinite(r_points).all(axis=1) & np.isfinite(v_points).all(axis=1)
        e0 = np.empty_like(r_points)
        for i, r_ in enumerate(r_points.tolist()):
            try:
                if not finite[i]:
                    self._validated(r_points[i], v_points[i], omega, a)  # names the bad value, as force() would
                e0[i] = self._check_film(r_, a_)[1]
            except BearingInputError as exc:
                return e0[:i], omega_, exc
        return e0, omega_, None

    def forces_at_velocities(self, r, v_points, omega, a=(0.0, 0.0)) -> np.ndarray:
        """Fluid forces F_f (eq. 13) at one position ``r`` and several velocities (rows of ``v_points``), as
        consecutive :meth:`force` calls at (r, v_i) give them (each LCP warm-started from the previous one's
        set): ``(n, 2)`` N, the same numbers bit for bit. The film (A of eq. 3, which v does not enter) is
        assembled once; see :meth:`forces` for the back-substitution."""
        r, _, omega, a = self._validated(r, (0.0, 0.0), omega, a)
        v_points = np.asarray(v_points, dtype=float)
        if v_points.ndim != 2 or v_points.shape[1] != 2:
            raise BearingInputError(f"v_points must have shape (n, 2), got {v_points.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(v_points), axis=1))
        if bad.size:
            raise BearingInputError(f"v_points[{bad[0]}] must be finite, got {v_points[bad[0]].tolist()}")
        _, e0 = self._check_film(r, a)
        if self.kernel != "compiled":
            return np.array([self.evaluate(r, v, omega, a, linearize=False).force for v in v_points]).reshape(-1, 2)
        return self._run_states_kernel(np.tile(e0, (v_points.shape[0], 1)), v_points, omega)

    def _run_states_kernel(self, e0, v_points, omega):
        """The compiled kernel's consecutive force solves at (e0[i], v_points[i]) from the warm start; the set
        is updated to the last converged state's."""
        active = self._start_set()
        kernel = compiled.load_kernel()
        status, n_done, forces, n_back, n_fallback, iterations = kernel.forces_at_states(
            np.ascontiguousarray(e0, dtype=float), np.ascontiguousarray(v_points, dtype=float),
            float(self.tilt[0]), float(self.tilt[1]), omega, self.journal_radius, self.radius, self.density,
            self.viscosity, *self._kernel_arrays, active)
        self.n_velocity_backsubstitutions += int(n_back)
        self.n_velocity_fallbacks += int(n_fallback)
        if n_done > 0:
            self.warm_start = active  # the last converged state's set, as consecutive force() calls leave it
        if status != kernel.STATUS_OK:
            raise RuntimeError(f"cavitation LCP failed at state {n_done}: no convergence ({iterations} pivoting "
                               "steps in the call)")
        return forces

    #: the directions of :meth:`force_derivatives`, in its order (SI: m, m/s, rad, Pa s, Pa)
    DERIVATIVE_DIRECTIONS = ("r_x", "r_y", "v_x", "v_y", "tilt_x", "tilt_y", "viscosity", "p_end_1", "p_end_2")

    def force_derivatives(self, r_points, v_points, omega, a=(0.0, 0.0), directions=9, velocity=True):
        """Fluid forces F_f (eq. 13) at several journal states, as consecutive :meth:`force` calls give them,
        and at each state the derivatives of the force with the cavitation set frozen (eq. 17's linear
        algebra, the state's own final factor) along :data:`DERIVATIVE_DIRECTIONS`: the journal position and
        velocity (-K_f, -D_f), the tilt at fixed r and a (``e(z) = r - a + tilt (z_offset + z)``), the
        viscosity and the two end pressures. d/da is -d/dr. Returns ``(forces (n, 2), dF (n, 9, 2))``,
        ``dF[k, i, j] = dF_j / d direction_i``. ``directions``: how many of them are computed (4, 6, 7 or 9, in
        their order; the rows beyond are zero); ``velocity`` False leaves the velocity rows zero (not computed; the
        other rows are the same numbers). Compiled kernel only (the diagnosis's parameter sensitivities)."""
        if directions not in (4, 6, 7, 9):
            raise ValueError(f"directions must be 4, 6, 7 or 9 (the first of DERIVATIVE_DIRECTIONS), got {directions!r}")
        if self.kernel != "compiled":
            raise BearingInputError("force_derivatives needs the compiled kernel (kernel='compiled')")
        r_points, v_points = _state_points(r_points, v_points)
        e0, omega_, bad = self._mid_plane_eccentricities(r_points, v_points, omega, a)
        if bad is not None:
            raise bad
        active = self._start_set()
        kernel = compiled.load_kernel()
        status, n_done, forces, dF = kernel.derivatives_at_states(
            np.ascontiguousarray(e0), np.ascontiguousarray(v_points), float(self.tilt[0]), float(self.tilt[1]),
            omega_, self.journal_radius, self.radius, self.density, self.viscosity, *self._kernel_arrays,
            *self._end_indicators, active, int(directions), bool(velocity))
        if n_done > 0:
            self.warm_start = active
        if status != kernel.STATUS_OK:
            raise RuntimeError(f"cavitation LCP failed at state {n_done}: no convergence")
        if directions >= 6:
            dF[:, 4:6] += self.z_offset * dF[:, 0:2]  # the kernel's tilt derivative is at fixed mid-plane e0
        return forces, dF

    #: names of :meth:`evaluate_outputs`' values, in its order (the JournalBearing FMU's outputs)
    OUTPUT_NAMES = ("F_x", "F_y", "K_xx", "K_xy", "K_yx", "K_yy", "D_xx", "D_xy", "D_yx", "D_yy",
                    "eccentricity_ratio", "h_min", "p_max")

    def evaluate_outputs(self, r_x, r_y, v_x, v_y, omega, a_x=0.0, a_y=0.0) -> tuple:
        """:meth:`evaluate`'s force, K_f, D_f (eqs. 13, 17), eccentricity ratio, h_min and p_max as 13
        floats in :data:`OUTPUT_NAMES` order, the same numbers bit for bit.

        For callers whose per-call cost matters (the bearing FMU): with the compiled kernel it builds
        no result objects and copies nothing but the warm-start set.
        """
        if self.kernel != "compiled":
            res = self.evaluate((r_x, r_y), (v_x, v_y), omega, (a_x, a_y))
            return (*res.force.tolist(), *res.stiffness.ravel().tolist(), *res.damping.ravel().tolist(),
                    res.eccentricity_ratio, res.h_min, res.p_max)
        r, v, omega, a = self._validated((r_x, r_y), (v_x, v_y), omega, (a_x, a_y))
        h_min, e0 = self._check_film(r, a)
        _, _, P, _, _, force, dF, _ = self._run_compiled_kernel(e0, v, omega, True)
        (fx_rx, fy_rx), (fx_ry, fy_ry), (fx_vx, fy_vx), (fx_vy, fy_vy) = dF.tolist()  # rows d/d(r_x, r_y, v_x, v_y)
        f_x, f_y = force.tolist()
        return (f_x, f_y, -fx_rx, -fx_ry, -fy_rx, -fy_ry, -fx_vx, -fx_vy, -fy_vx, -fy_vy,
                math.hypot(e0[0], e0[1]) / self.clearance, h_min, float(P.max()))

    def _linearize(self, e_x, e_y, v, omega, P, p_q, kin, lcp, A_ff):
        """K_f, D_f (eq. 17): exact derivatives with the cavitation set frozen.

        With the set F fixed, P_F = A_FF^-1 b_F, so dP_F = A_FF^-1 (db_F - dA_F. P) and
        dF = dW P + W dP.  The point-wise derivatives of h, v1, dh/dt and n1 with respect
        to (r_x, r_y, v_x, v_y) come from a complex step through the kinematics
        (exact to round-off); the linear algebra reuses the final Cholesky factor.
        """
        ops = self.ops
        step = _COMPLEX_STEP * self.clearance
        seeds = 1j * step * np.eye(4)[:, :, None, None]  # direction d perturbs one of (rx, ry, vx, vy)
        kin_c = film_kinematics(e_x + seeds[:, 0], e_y + seeds[:, 1], v[0] + seeds[:, 2], v[1] + seeds[:, 3],
                                omega, ops.cos_phi, ops.sin_phi, self.journal_radius, self.radius)
        dk = ops.poiseuille_coefficient(kin_c.h, self.density, self.viscosity).imag / step  # (4, ne, nq)
        db_e = ops.element_rhs(kin_c, self.density).imag / step  # (4, ne, 8)
        dnx = kin_c.normal_x.imag / step
        dny = kin_c.normal_y.imag / step
        P_e = P[self.mesh.elements]  # (ne, 8)
        GP = np.einsum("qij,ej->eqi", ops.G, P_e)
        dAP_e = np.einsum("deq,eqi->dei", dk, GP)
        rhs_e = db_e - dAP_e
        F_idx = np.flatnonzero(lcp.active_set)
        dP = np.zeros((4, self.mesh.n_nodes))
        if F_idx.size:
            rhs = np.stack([ops.scatter_vector(rhs_e[d])[ops.free][F_idx] for d in range(4)], axis=1)
            # PGS returns no factor: factor the final set's matrix here
            factor = lcp.factor if lcp.factor is not None else SubsetFactor(A_ff, F_idx)
            dP[:, ops.free[F_idx]] = factor.solve(rhs).T
        dp_q = dP[:, self.mesh.elements] @ ops.N.T  # (4, ne, nq)
        w = ops.weights
        dF = np.empty((4, 2))
        dF[:, 0] = -((dnx * p_q + kin.normal_x * dp_q) * w).sum(axis=(1, 2))
        dF[:, 1] = -((dny * p_q + kin.normal_y * dp_q) * w).sum(axis=(1, 2))
        stiffness = -dF[:2].T  # K[i, j] = -dF_i/dr_j
        damping = -dF[2:].T
        return stiffness, damping

    def copy(self) -> "JournalBearing":
        return copy.deepcopy(self)
