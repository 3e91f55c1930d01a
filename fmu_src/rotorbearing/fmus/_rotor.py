"""Common part of the rotor FMUs (LavalRotor.fmu, ElasticRotor.fmu): ports, fluid models, integrator.

Both rotor FMUs wrap a :class:`~..rotors.StructuralModel` ``M q'' + C q = f`` and expose the
SAME ports, so a master swaps one for the other without changing a connection:

* outputs ``r{k}_x, r{k}_y, v{k}_x, v{k}_y`` (k = 1, 2): position / velocity of bearing k's
  journal centre (``T_k q``, ``T_k q'``), depending on the state only;
* inputs ``F{k}_x, F{k}_y`` (fluid force on journal k), ``K{k}_ij`` = -dF_i/dr_j and
  ``D{k}_ij`` = -dF_i/dv_j (the JournalBearing FMU's outputs), ``omega`` (rad/s) and
  ``F_ext_x, F_ext_y`` (external force on the disk);
* outputs ``disk_x, disk_y, disk_v_x, disk_v_y`` (disk centre);
* parameters ``unbalance_kg_m``, ``unbalance_phase_rad`` (the unbalance force
  ``m_u e_u omega^2 (cos phi, sin phi)``, ``phi' = omega``, ``phi(t_start) = unbalance_phase_rad``,
  is added internally on the disk) and the Integer parameter ``fluid_model``
  (1 = nonlinear, 2 = linearized);
* input ``settle`` (Boolean, default false): while true, ``fmi2DoStep`` replaces the dynamics by
  the static balance of the linearised bearing force (one Newton step of the equilibrium, see
  below) -- the hook a master uses to find the static equilibrium through FMI calls alone.

Defaults are the rig of Table 1 (:data:`..rig.TABLE_1`): ``omega`` = 2 pi 21 rev/s and the rig's
unbalance, so an FMU wired by hand without parameters behaves like the rig.

Fluid models
------------
``fluid_model = 1``, nonlinear (models A1/B1): in each communication step [t, t+h] the rotor integrates

    M q'' + C q = sum_k T_k^T F_k(t) + T_d^T (F_ext + F_unb(t)),
    F_k(t) = F0_k - K_k (T_k q - r0_k) - D_k (T_k q' - v0_k),

with F0, K, D the inputs and (r0, v0) the journal state at the start of the step (the rotor's
outputs the bearing was evaluated at): the bearing's linearisation is the interface Jacobian,
so the coupling is linearly implicit and large communication steps stay stable. A master that
passes K = D = 0 gets plain explicit (zero-order-hold) coupling.

``fluid_model = 2``, linearized (models A2/B2, eqs. 16, 18, 20): F0, K, D and the journal state (r0, v0) are
captured once, from the inputs present at the first ``fmi2DoStep`` after initialisation (i.e.
the values set in initialisation mode unless the master changed them before the first step;
the master starts the rotor at the equilibrium ``r0 = r_bar``, ``v0 = 0``), and later force
inputs are ignored.  The capture is part of the FMU state.  Steps with ``settle`` true capture
nothing (the capture happens at the first dynamic step).

Settle (static) step
--------------------
With ``settle`` true a step solves ``C q = sum_k T_k^T (F_k - K_k (T_k q - r0_k)) + T_d^T F_ext``
for q (no inertia, no damping, no unbalance) and sets ``q' = 0``; the unbalance angle does not
advance.  Fed with a bearing's F and K at the current journal position and zero velocity, this
is exactly one Newton step of the static equilibrium (eq. 15).

Integrator: exact (matrix exponential)
--------------------------------------
Within a step the system above is linear with constant coefficients plus the harmonic
unbalance.  The unbalance is generated exactly by the oscillator ``(c, s)' = omega (-s, c)``,
so with ``X = (q, q', cos phi, sin phi, 1)`` the step is ``X(t+h) = expm(A h) X(t)`` with
the matrix exponential by scaling and squaring with the [13/13] Pade approximant (Higham 2005;
:func:`expm`, agrees with ``scipy.linalg.expm`` to 1e-15 at a small fraction of its cost for these
small matrices: docs/performance.md, "Small measurements behind design choices") -- exact for the linearised force (no truncation error, unconditionally
stable, also for the elastic rotor's 2.3 kHz modes at millisecond steps).  Velocities are scaled
by the highest natural frequency inside ``A`` to keep its entries balanced.  For
``"linearized"`` the propagator is cached per (h, omega).
"""
from __future__ import annotations

import math

import numpy as np

from ..rig import TABLE_1
from ._framework import FmuSlave, Variable, input_, output, parameter

__all__ = ["expm", "FLUID_MODELS", "FLUID_MODEL_CODES", "RotorDynamics", "RotorSlaveBase", "port_variables"]

FLUID_MODELS = ("nonlinear", "linearized")
#: the Integer parameter ``fluid_model``: code -> fluid model
FLUID_MODEL_CODES = {1: "nonlinear", 2: "linearized"}
N_BEARINGS = 2
_IJ = ("xx", "xy", "yx", "yy")


_B13 = (64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800., 129060195264000.,
        10559470521600., 670442572800., 33522128640., 1323241920., 40840800., 960960., 16380., 182., 1.)
_THETA13 = 5.371920351148152


def expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential: scaling and squaring with the [13/13] Pade approximant (Higham 2005)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    norm = float(np.linalg.norm(A, 1))
    s = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > 0 else 0
    A = A / 2.0**s
    b = _B13
    eye = np.eye(n)
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A2 @ A4
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
    V = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E


def port_variables() -> tuple[Variable, ...]:
    """The ports shared by both rotor FMUs (inputs, outputs, fluid model, unbalance)."""
    v: list[Variable] = []
    for k in range(1, N_BEARINGS + 1):
        v += [output(f"r{k}_x", "m", f"position x of bearing {k}'s journal centre (inertial frame)", depends_on=()),
              output(f"r{k}_y", "m", f"position y of bearing {k}'s journal centre (inertial frame)", depends_on=()),
              output(f"v{k}_x", "m/s", f"velocity x of bearing {k}'s journal centre", depends_on=()),
              output(f"v{k}_y", "m/s", f"velocity y of bearing {k}'s journal centre", depends_on=())]
    for k in range(1, N_BEARINGS + 1):
        v += [input_(f"F{k}_x", 0.0, "N", f"fluid force of bearing {k} on its journal, x"),
              input_(f"F{k}_y", 0.0, "N", f"fluid force of bearing {k} on its journal, y")]
        v += [input_(f"K{k}_{ij}", 0.0, "N/m", f"bearing {k} stiffness -dF_{ij[0]}/dr_{ij[1]} (interface Jacobian)")
              for ij in _IJ]
        v += [input_(f"D{k}_{ij}", 0.0, "N.s/m", f"bearing {k} damping -dF_{ij[0]}/dv_{ij[1]} (interface Jacobian)")
              for ij in _IJ]
    v += [input_("omega", 2 * math.pi * TABLE_1.orbit_speed_rps, "rad/s", "rotor angular speed (drives the unbalance)"),
          input_("F_ext_x", 0.0, "N", "external force on the disk centre, x"),
          input_("F_ext_y", 0.0, "N", "external force on the disk centre, y"),
          output("disk_x", "m", "disk centre position x (inertial frame)", depends_on=()),
          output("disk_y", "m", "disk centre position y (inertial frame)", depends_on=()),
          output("disk_v_x", "m/s", "disk centre velocity x", depends_on=()),
          output("disk_v_y", "m/s", "disk centre velocity y", depends_on=()),
          input_("settle", False, None, "true: doStep solves the static balance with the linearised bearing force "
                 "(one Newton step of the equilibrium; no inertia, no unbalance) instead of integrating", type=bool),
          parameter("unbalance_kg_m", TABLE_1.unbalance_kg_m, "kg.m",
                    "unbalance m_u e_u at the disk: force m_u e_u omega^2 (cos phi, sin phi)"),
          parameter("unbalance_phase_rad", 0.0, "rad", "unbalance angle phi at the start time (phi' = omega)"),
          parameter("fluid_model", 1, None, "1 = nonlinear (A1/B1: bearing F, K, D inputs used every step), "
                    "2 = linearized (A2/B2: F, K, D and the journal state frozen at the first step)", type=int)]
    return tuple(v)


class RotorDynamics:
    """Internal state and exact step of a rotor FMU (independent of FMI)."""

    def __init__(self, structure, fluid_model: str, q0, qd0, unbalance_kg_m: float, phase0: float):
        if fluid_model not in FLUID_MODELS:
            raise ValueError(f"fluid_model must be one of {FLUID_MODELS}, got {fluid_model!r}")
        if not unbalance_kg_m >= 0:
            raise ValueError(f"unbalance_kg_m must be >= 0, got {unbalance_kg_m!r}")
        self.structure = structure
        self.fluid_model = fluid_model
        self.unbalance_kg_m = float(unbalance_kg_m)
        n = structure.n_q
        self.n = n
        self.M_inv = np.linalg.inv(structure.mass_matrix)
        self.C = np.array(structure.stiffness_matrix)
        self.T = [np.array(T) for T in structure.bearing_ports]
        if len(self.T) != N_BEARINGS:
            raise ValueError(f"rotor must have {N_BEARINGS} bearings, has {len(self.T)}")
        self.Td = np.array(structure.disk_port)
        # dynamic state (get_state / set_state)
        self.q = np.array(q0, dtype=float).reshape(n)
        self.qd = np.array(qd0, dtype=float).reshape(n)
        self.phase = float(phase0)
        self.frozen = None  # linearized: dict(F, K, D, r0, v0) captured at the first step
        self.n_steps = 0
        self._cache: dict = {}

    # ---- state
    def get_state(self):
        return dict(q=self.q, qd=self.qd, phase=self.phase, frozen=self.frozen, n_steps=self.n_steps)

    def set_state(self, s):
        self.q, self.qd, self.phase = s["q"], s["qd"], s["phase"]
        self.frozen, self.n_steps = s["frozen"], s["n_steps"]

    # ---- ports
    def outputs(self) -> dict:
        out = {}
        for k, T in enumerate(self.T, start=1):
            r, v = T @ self.q, T @ self.qd
            out.update({f"r{k}_x": r[0], f"r{k}_y": r[1], f"v{k}_x": v[0], f"v{k}_y": v[1]})
        d, dv = self.Td @ self.q, self.Td @ self.qd
        out.update(disk_x=d[0], disk_y=d[1], disk_v_x=dv[0], disk_v_y=dv[1])
        return {k: float(v) for k, v in out.items()}

    @staticmethod
    def bearing_inputs(u) -> tuple[list, list, list]:
        F = [np.array([u[f"F{k}_x"], u[f"F{k}_y"]]) for k in range(1, N_BEARINGS + 1)]
        K = [np.array([u[f"K{k}_{ij}"] for ij in _IJ]).reshape(2, 2) for k in range(1, N_BEARINGS + 1)]
        D = [np.array([u[f"D{k}_{ij}"] for ij in _IJ]).reshape(2, 2) for k in range(1, N_BEARINGS + 1)]
        return F, K, D

    # ---- integration
    def _propagator(self, F, K, D, r0, v0, F_ext, omega, h):
        n = self.n
        Kt = sum(T.T @ Kk @ T for T, Kk in zip(self.T, K))
        Dt = sum(T.T @ Dk @ T for T, Dk in zip(self.T, D))
        f0 = sum(T.T @ (Fk + Kk @ r + Dk @ v) for T, Fk, Kk, Dk, r, v in zip(self.T, F, K, D, r0, v0))
        f0 = f0 + self.Td.T @ F_ext
        amp = self.unbalance_kg_m * omega**2
        Ks = self.M_inv @ (self.C + Kt)
        # velocity scale: the highest natural frequency (balances the matrix entries)
        s = math.sqrt(max(float(np.max(np.abs(np.diag(Ks)))), 1.0))
        m = 2 * n + 3
        A = np.zeros((m, m))
        A[:n, n:2 * n] = np.eye(n) * s            # q' = s w   (w = q'/s)
        A[n:2 * n, :n] = -Ks / s                  # w' = q''/s
        A[n:2 * n, n:2 * n] = -self.M_inv @ Dt
        A[n:2 * n, 2 * n:2 * n + 2] = (self.M_inv @ self.Td.T) * amp / s
        A[n:2 * n, 2 * n + 2] = self.M_inv @ f0 / s
        A[2 * n, 2 * n + 1] = -omega
        A[2 * n + 1, 2 * n] = omega
        return expm(A * h), s

    def settle(self, u) -> None:
        """Static balance with the linearised bearing force (see the module docstring)."""
        F, K, _ = self.bearing_inputs(u)
        F_ext = np.array([u["F_ext_x"], u["F_ext_y"]], dtype=float)
        J = self.C + sum(T.T @ Kk @ T for T, Kk in zip(self.T, K))
        f = sum(T.T @ (Fk + Kk @ (T @ self.q)) for T, Fk, Kk in zip(self.T, F, K)) + self.Td.T @ F_ext
        q = np.linalg.solve(J, f)
        if not np.all(np.isfinite(q)):
            raise ValueError("settle: the static balance C + sum T^T K T is singular for the given K inputs")
        self.q, self.qd = q, np.zeros(self.n)

    def step(self, u, h: float) -> None:
        """Advance (q, q', phi) over one communication step of length ``h`` (state unchanged on error)."""
        if not (h > 0 and math.isfinite(h)):
            raise ValueError(f"communication step must be > 0, got {h!r}")
        if u.get("settle"):
            self.settle(u)
            return
        omega = float(u["omega"])
        F_ext = np.array([u["F_ext_x"], u["F_ext_y"]], dtype=float)
        frozen = self.frozen
        if self.fluid_model == "linearized":
            if frozen is None:
                F, K, D = self.bearing_inputs(u)
                frozen = dict(F=F, K=K, D=D, r0=[T @ self.q for T in self.T], v0=[T @ self.qd for T in self.T])
            key = (h, omega, F_ext.tobytes())
            prop = self._cache.get(key)
            if prop is None:
                if len(self._cache) > 64:
                    self._cache.clear()
                prop = self._cache[key] = self._propagator(frozen["F"], frozen["K"], frozen["D"], frozen["r0"],
                                                           frozen["v0"], F_ext, omega, h)
        else:
            F, K, D = self.bearing_inputs(u)
            prop = self._propagator(F, K, D, [T @ self.q for T in self.T], [T @ self.qd for T in self.T],
                                    F_ext, omega, h)
        Phi, s = prop
        n = self.n
        X = np.concatenate([self.q, self.qd / s, [math.cos(self.phase), math.sin(self.phase), 1.0]])
        Xn = Phi @ X
        q, qd = Xn[:n], Xn[n:2 * n] * s
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            raise ValueError(f"the rotor state became non-finite over a step of {h!r} s")
        # commit
        self.q, self.qd = q, qd
        self.phase = self.phase + omega * h
        self.frozen = frozen
        self.n_steps += 1


class RotorSlaveBase(FmuSlave):
    """Shared FMI part of the rotor slaves: outputs, advance."""

    def structure(self, p):  # pragma: no cover - abstract
        """The core StructuralModel for the parameter dict."""
        raise NotImplementedError

    def initial_state(self, structure, p):  # pragma: no cover - abstract
        """(q0, qd0) for the parameter dict."""
        raise NotImplementedError

    def build_model(self, p):
        s = self.structure(p)
        q0, qd0 = self.initial_state(s, p)
        code = p["fluid_model"]
        if code not in FLUID_MODEL_CODES:
            raise ValueError(f"fluid_model must be 1 (nonlinear) or 2 (linearized), got {code!r}")
        return RotorDynamics(s, FLUID_MODEL_CODES[code], q0, qd0, p["unbalance_kg_m"], p["unbalance_phase_rad"])

    def compute_outputs(self, model, u, t):
        return model.outputs()

    def advance(self, model, u, t, dt):
        model.step(u, dt)
