"""OcvirkBearing: a short journal bearing (Ocvirk, half-Sommerfeld pi-film) as an FMI 2.0 co-simulation slave.

Written independently of rotorbearing (imports only numpy and pythonfmu) to show that any bearing
FMU with the ports of docs/fmu_interface.md plugs into the rotorbearing master:

    inputs   r_x, r_y [m] journal centre, v_x, v_y [m/s] its velocity, omega [rad/s] journal speed,
             a_x, a_y [m] bearing centre (parallel misalignment)
    outputs  F_x, F_y [N] fluid force on the journal, K_ij = -dF_i/dr_j [N/m],
             D_ij = -dF_i/dv_j [N s/m], eccentricity_ratio [1]
    params   radius, clearance, length [m], viscosity [Pa s]

Short-bearing Reynolds equation (no circumferential pressure flow), p = 0 at both ends and
p = max(0, p_short) (pi-film):

    int p dz = mu L^3 max(0, -S(phi)) / h(phi)^3,
    S(phi) = (omega/2) dh/dphi + dh/dt = A sin(phi) + B cos(phi),
    A = omega e_x / 2 - v_y,  B = -omega e_y / 2 - v_x,  e = r - a,
    h(phi) = c - e_x cos(phi) - e_y sin(phi),
    F = -mu R L^3 int max(0, -S)/h^3 (cos phi, sin phi) dphi.

The film is exactly the half circle where S < 0; the integrand vanishes at both of its ends, so
K and D are the integrals of the integrand's derivatives (no boundary terms).  Gauss-Legendre on
the half circle.  Outputs are algebraic in the inputs (a read after setting inputs is current).
Journal outside the clearance (|e| >= c) or non-finite inputs: the outputs are NaN and a warning
says why (a master then rejects the step).
"""
import math

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(96)
_IJ = ("xx", "xy", "yx", "yy")
_OUTPUTS = ("F_x", "F_y") + tuple("K_" + ij for ij in _IJ) + tuple("D_" + ij for ij in _IJ) + ("eccentricity_ratio",)


def short_bearing(e, v, omega, R, c, L, mu):
    """(F (2,), K (2, 2), D (2, 2)) of the short pi-film bearing at eccentricity e, velocity v."""
    ex, ey = e
    A = 0.5 * omega * ex - v[1]
    B = -0.5 * omega * ey - v[0]
    if A == 0.0 and B == 0.0:  # centred at rest: S = 0 everywhere; take the film of a tiny e along +x
        A = 1e-300
    alpha = math.atan2(B, A)
    lo, hi = math.pi - alpha, 2.0 * math.pi - alpha  # S = rho sin(phi + alpha) < 0 there
    phi = 0.5 * (hi - lo) * _NODES + 0.5 * (hi + lo)
    w = 0.5 * (hi - lo) * _WEIGHTS
    cos, sin = np.cos(phi), np.sin(phi)
    h = c - ex * cos - ey * sin
    minus_s = -(A * sin + B * cos)
    n = (cos, sin)
    k = mu * R * L**3
    F = np.array([-k * np.dot(w, minus_s / h**3 * n[i]) for i in range(2)])
    dS_de = (0.5 * omega * sin, -0.5 * omega * cos)
    K = np.array([[k * np.dot(w, (-dS_de[j] / h**3 + 3.0 * minus_s * n[j] / h**4) * n[i]) for j in range(2)]
                  for i in range(2)])
    D = np.array([[k * np.dot(w, n[j] * n[i] / h**3) for j in range(2)] for i in range(2)])
    return F, K, D


class OcvirkBearing(Fmi2Slave):
    author = "rotorbearing examples"
    description = "Short journal bearing (Ocvirk, half-Sommerfeld): force, stiffness, damping"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.r_x, self.r_y, self.v_x, self.v_y = 0.0, 0.0, 0.0, 0.0
        self.omega = 2 * math.pi * 21.0
        self.a_x, self.a_y = 0.0, 0.0
        self.radius, self.clearance, self.length, self.viscosity = 0.05, 170e-6, 0.02, 0.021
        self._key = None
        self._out = {}
        for name, desc in (("r_x", "journal centre x [m]"), ("r_y", "journal centre y [m]"),
                           ("v_x", "journal velocity x [m/s]"), ("v_y", "journal velocity y [m/s]"),
                           ("omega", "journal angular speed [rad/s]"), ("a_x", "bearing centre x [m]"),
                           ("a_y", "bearing centre y [m]")):
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        description=desc))
        for name, desc in (("radius", "bearing radius [m]"), ("clearance", "radial clearance [m]"),
                           ("length", "bearing length [m]"), ("viscosity", "oil dynamic viscosity [Pa s]")):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        initial=Fmi2Initial.exact, description=desc))
        for name in _OUTPUTS:
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        description=name, getter=lambda name=name: self._output(name)))

    def _output(self, name):
        key = (self.r_x, self.r_y, self.v_x, self.v_y, self.omega, self.a_x, self.a_y, self.radius,
               self.clearance, self.length, self.viscosity)
        if key != self._key:
            self._key = key
            self._out = self._compute()
        return self._out[name]

    def _compute(self):
        nan = {n: float("nan") for n in _OUTPUTS}
        e = (self.r_x - self.a_x, self.r_y - self.a_y)
        values = (*e, self.v_x, self.v_y, self.omega)
        if not all(math.isfinite(x) for x in values):
            self.log(f"OcvirkBearing: non-finite input {values}", Fmi2Status.warning)
            return nan
        if not (self.clearance > 0 and self.radius > self.clearance and self.length > 0 and self.viscosity > 0):
            self.log("OcvirkBearing: need radius > clearance > 0, length > 0, viscosity > 0", Fmi2Status.warning)
            return nan
        eps = math.hypot(*e) / self.clearance
        if eps >= 1.0:
            self.log(f"OcvirkBearing: journal outside the clearance, eccentricity ratio {eps:.4f} >= 1",
                     Fmi2Status.warning)
            return nan
        F, K, D = short_bearing(e, (self.v_x, self.v_y), self.omega, self.radius, self.clearance, self.length,
                                self.viscosity)
        out = {"F_x": F[0], "F_y": F[1], "eccentricity_ratio": eps}
        for i, ij in enumerate(_IJ):
            out["K_" + ij] = K[i // 2, i % 2]
            out["D_" + ij] = D[i // 2, i % 2]
        return {k: float(v) for k, v in out.items()}

    def do_step(self, current_time, step_size):
        return True  # algebraic: nothing to integrate
