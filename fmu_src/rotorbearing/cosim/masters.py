"""Co-simulation masters for a :class:`~.system.CosimSystem`, on fmpy's low-level FMU2Slave API.

    sim = CoSimulation(system)                 # instantiate + parameters
    eq = sim.initialize()                      # equilibrium through the bearing FMUs, rotor starts there
    res = sim.run(1.0, 5e-4, method="gs")      # -> CosimResult
    sim.close()

or in one call ``simulate(system, t_end, step, method=...)``.

Methods (``method=``)
---------------------
``"gs"`` (default) Gauss-Seidel with interface Jacobians: rotor outputs r, v -> bearing inputs
    (with omega, a) -> bearing F, K, D read at once -> rotor inputs -> rotor doStep.  The rotor
    integrates the bearing force linearised about the start of the step exactly (see
    :mod:`..fmus._rotor`): linearly implicit coupling, second order, stable at large steps.
``"jacobi"`` plain Jacobi / zero-order hold: the rotor gets F only (K = D = 0 passed), i.e.
    explicit coupling -- for comparison.
``"iterated"`` GS plus ``iterations`` corrections per step with rollback (get/set FMU state):
    after a step the bearings are evaluated at the end state, the defect between their force and
    the linearised force the rotor used is measured, the rotor is rolled back and the step
    repeated with half the defect added to F (trapezoidal correction of the nonlinearity).

Errors: a Discard/Error from a doStep, or a bearing that returns NaN (journal outside the
clearance) after a step, rolls the rotor back (its FMU state saved before every step when
``rollback=True``) and retries with half the step, up to ``max_halvings`` times; the step grows
back after successes.  If it still fails the run stops: ``result.failure`` says time, FMU and
message (``strict=True`` raises :class:`CosimError` instead).  Without rollback the first failure
stops the run.

Equilibrium: :func:`equilibrium_through_fmus` -- Newton on the rotor's static balance
``C q = sum_k T_k^T F_k(T_k q)`` with the bearing FMUs' F and K outputs (set inputs, read
outputs; no doStep) and ``C``, ``T_k`` from the core rotor model matching the rotor FMU.
"""
from __future__ import annotations

import math
import shutil
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .system import BEARING_PORT, ROTOR_PORT, CosimSystem

__all__ = ["CoSimulation", "CosimResult", "CosimError", "CosimFailure", "FmuEquilibrium",
           "equilibrium_through_fmus", "simulate", "METHODS"]

METHODS = ("gs", "jacobi", "iterated")
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}

# FMUs are extracted once per process and the directories kept until exit: all pythonfmu FMUs of
# one process share one interpreter, and a bundled package imported from a directory that was
# removed cannot import its remaining modules any more.
_EXTRACTED: dict = {}


def _extract(path) -> str:
    from fmpy import extract

    key = str(path)
    if key not in _EXTRACTED:
        _EXTRACTED[key] = extract(key)
    return _EXTRACTED[key]


@dataclass
class CosimFailure:
    time: float
    fmu: str
    status: str
    message: str

    def __str__(self):
        return f"t = {self.time!r} s, FMU {self.fmu}: {self.status}: {self.message}"


class CosimError(RuntimeError):
    def __init__(self, failure: CosimFailure, result=None):
        super().__init__(str(failure))
        self.failure, self.result = failure, result


class _Instance:
    """One FMU instance: statuses instead of exceptions, collected log messages, bulk get/set."""

    def __init__(self, path, name, logging_on=True):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        from ..fmus._harness import collecting_callbacks

        self.name = name
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list = []

        cb = collecting_callbacks(lambda status, category, message: self.messages.append((status, message)))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=_extract(path),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=logging_on)
        self._vr_cache: dict = {}

    def vrs(self, names) -> list:
        key = tuple(names)
        vr = self._vr_cache.get(key)
        if vr is None:
            vr = self._vr_cache[key] = [self.vars[n].valueReference for n in names]
        return vr

    def call(self, f, *args):
        from fmpy.fmi1 import FMICallException

        try:
            return 0, f(*args)
        except FMICallException as e:
            return int(e.status), None

    def last_message(self, since=0) -> str:
        msgs = [m for s, m in self.messages[since:] if s >= 1]
        return msgs[-1] if msgs else ""

    def set_values(self, values: dict) -> int:
        reals = {n: v for n, v in values.items() if self.vars[n].type == "Real"}
        status = 0
        if reals:
            status = max(status, self.call(self.fmu.setReal, self.vrs(reals), [float(v) for v in reals.values()])[0])
        for n, v in values.items():
            t = self.vars[n].type
            if t == "Integer":
                status = max(status, self.call(self.fmu.setInteger, self.vrs([n]), [int(v)])[0])
            elif t == "Boolean":
                status = max(status, self.call(self.fmu.setBoolean, self.vrs([n]), [bool(v)])[0])
            elif t == "String":
                status = max(status, self.call(self.fmu.setString, self.vrs([n]), [str(v)])[0])
        return status

    def set_reals(self, names, values) -> int:
        return self.call(self.fmu.setReal, self.vrs(names), list(map(float, values)))[0]

    def get_reals(self, names) -> np.ndarray:
        st, out = self.call(self.fmu.getReal, self.vrs(names))
        return np.full(len(names), np.nan) if out is None else np.array(out)

    def free(self):
        from fmpy.fmi1 import FMICallException

        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass


@dataclass
class FmuEquilibrium:
    q: np.ndarray
    journal_positions: list
    disk_position: np.ndarray
    forces: list
    stiffness: list
    damping: list
    residual_norm: float  # |C q - sum T^T F|
    force_scale: float  # |C q| + |sum T^T F|
    iterations: int

    @property
    def relative_residual(self) -> float:
        return self.residual_norm / self.force_scale if self.force_scale > 0 else self.residual_norm


@dataclass
class CosimResult:
    model: str
    method: str
    step: float
    times: np.ndarray  # (n,)
    journals: np.ndarray  # (n_bearings, n, 2) journal centre positions, m
    disk: np.ndarray  # (n, 2) disk centre, m
    forces: np.ndarray  # (n_bearings, n, 2) fluid forces, N
    run_time_s: float
    n_steps: int  # accepted communication steps
    n_rejected: int  # steps retried with a halved step
    n_rotor_steps: int  # rotor doStep calls (incl. repeated/rejected ones)
    n_bearing_evaluations: int  # bearing output evaluations (per bearing instance)
    n_rollbacks: int
    equilibrium: FmuEquilibrium | None = None
    failure: CosimFailure | None = None
    messages: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.failure is None


_R_OUT = [[src.format(k=k) for src, _ in ROTOR_PORT] for k in (1, 2)]
_B_IN = [dst for _, dst in ROTOR_PORT]
_B_OUT = [src for src, _ in BEARING_PORT]
_R_IN = [[dst.format(k=k) for _, dst in BEARING_PORT] for k in (1, 2)]
_DISK = ["disk_x", "disk_y"]


class CoSimulation:
    """The instantiated system (rotor + bearings) and the masters that run it."""

    def __init__(self, system: CosimSystem, *, logging_on: bool = True):
        self.system = system
        self.bearings = [_Instance(system.fmu_path(b), b, logging_on) for b in system.bearing_names()]
        self.rotor = _Instance(system.fmu_path("rotor"), "rotor", logging_on)
        self.n_bearing_evaluations = 0
        self.equilibrium: FmuEquilibrium | None = None
        self.t = 0.0
        self._rotor_initialized = False
        self._frozen = None
        params, consts = system.parameters(), system.constant_inputs()
        for inst in self.bearings:
            self._check(inst, inst.call(inst.fmu.setupExperiment, None, 0.0)[0], "setupExperiment")
            self._check(inst, inst.call(inst.fmu.enterInitializationMode)[0], "enterInitializationMode")
            self._check(inst, inst.set_values({**params[inst.name], **consts[inst.name]}), "set parameters")
            self._check(inst, inst.call(inst.fmu.exitInitializationMode)[0], "exitInitializationMode")

    def _check(self, inst, status, what, t=0.0):
        if status >= 2:
            raise CosimError(CosimFailure(t, inst.name, _STATUS.get(status, str(status)),
                                          f"{what}: {inst.last_message() or 'no message'}"))

    # ------------------------------------------------------------------ bearings
    def evaluate_bearings(self, journal_states) -> tuple[np.ndarray, int, str]:
        """Set each bearing's (r, v); read F, K, D. Returns (n_b x 10 array, worst status, message)."""
        out = np.empty((len(self.bearings), len(_B_OUT)))
        worst, msg = 0, ""
        for k, (inst, rv) in enumerate(zip(self.bearings, journal_states)):
            n0 = len(inst.messages)
            st = inst.set_reals(_B_IN, rv)
            out[k] = inst.get_reals(_B_OUT)
            self.n_bearing_evaluations += 1
            if st >= 2 or not np.all(np.isfinite(out[k])):
                worst = max(worst, st, 2)
                msg = f"{inst.name}: {inst.last_message(n0) or 'non-finite outputs'}"
        return out, worst, msg

    # ------------------------------------------------------------------ initialisation
    def initialize(self, start="equilibrium", q0=None, qd0=None, t0: float = 0.0):
        """Start the rotor at the static equilibrium (``start="equilibrium"``), at the bearing
        centre (``"centred"``) or at ``q0``/``qd0`` (``start="q0"``); exit its initialisation."""
        system = self.system
        if start == "equilibrium":
            self.equilibrium = equilibrium_through_fmus(system, cosim=self)
            q0, qd0 = self.equilibrium.q, None
        elif start == "centred":
            q0 = system.centred_q()
        elif start != "q0":
            raise ValueError(f"start must be 'equilibrium', 'centred' or 'q0', got {start!r}")
        r = self.rotor
        self.t = float(t0)
        self._check(r, r.call(r.fmu.setupExperiment, None, self.t)[0], "setupExperiment")
        self._check(r, r.call(r.fmu.enterInitializationMode)[0], "enterInitializationMode")
        values = {**system.rotor_parameters(), **system.constant_inputs()["rotor"],
                  **system.initial_state_parameters(q0, qd0)}
        self._check(r, r.set_values(values), "set parameters")
        self._check(r, r.call(r.fmu.exitInitializationMode)[0], "exitInitializationMode")
        self._rotor_initialized = True
        return self.equilibrium

    # ------------------------------------------------------------------ run
    def _rotor_journals(self) -> np.ndarray:
        return self.rotor.get_reals(_R_OUT[0] + _R_OUT[1] + _DISK)

    def run(self, t_end: float, step: float, method: str = "gs", *, rollback: bool = True, iterations: int = 1,
            max_halvings: int = 8, record_every: int = 1, progress: bool | None = None,
            strict: bool = False, skip_linearized: bool = True) -> CosimResult:
        """Run from the current time to ``t_end`` with communication step ``step``.

        ``skip_linearized``: for ``fluid_model="linearized"`` evaluate the bearings only before the
        first step (the rotor FMU freezes those inputs); ``forces`` then holds the linearised force.
        ``progress``: None = a progress line on stderr once a run takes longer than 2 s.
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if not self._rotor_initialized:
            self.initialize()
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step!r}")
        rotor, bearings = self.rotor, self.bearings
        nb = len(bearings)
        zero_kd = method == "jacobi"
        use_rollback = rollback or method == "iterated"
        n_eval0 = self.n_bearing_evaluations
        times, journals, disk, forces = [], [], [], []
        n_steps = n_rejected = n_rotor_steps = n_rollbacks = 0
        failure = None
        wall0 = time.perf_counter()
        last_progress = wall0
        show = progress

        t = self.t
        y = self._rotor_journals()
        rv = [y[4 * k:4 * k + 4] for k in range(nb)]
        bo, st, msg = self.evaluate_bearings(rv)
        if st >= 2:
            failure = CosimFailure(t, msg.split(":")[0], _STATUS[st], msg)

        def record(t, y, bo):
            times.append(t)
            journals.append([y[4 * k:4 * k + 2] for k in range(nb)])
            disk.append(y[8:10])
            forces.append(bo[:, :2].copy())

        if failure is None:
            record(t, y, bo)
        # the linearized rotor captures F, K, D at its first step and ignores later force inputs: the
        # bearings need not be evaluated after that (their force is recorded as the linearised one)
        frozen = None
        if self.system.fluid_model == "linearized" and skip_linearized:
            if self._frozen is None and failure is None:
                self._frozen = (bo.copy(), [x.copy() for x in rv])
            frozen = self._frozen
        h_nominal = float(step)
        h = h_nominal
        halvings = 0
        eps = 1e-12 * max(abs(t_end), h_nominal)
        step_index = 0
        while failure is None and t < t_end - eps:
            h_try = min(h, t_end - t)
            # rotor inputs from the bearings (F, K, D; K = D = 0 for Jacobi)
            inputs = bo.copy()
            if zero_kd:
                inputs[:, 2:] = 0.0
            saved = rotor.call(rotor.fmu.getFMUstate)[1] if use_rollback else None
            n_iter = iterations if method == "iterated" else 0
            ok = True
            fail_here = None
            for it in range(n_iter + 1):
                for k in range(nb):
                    rotor.set_reals(_R_IN[k], inputs[k])
                n0 = len(rotor.messages)
                st = rotor.call(rotor.fmu.doStep, t, h_try, True)[0]
                n_rotor_steps += 1
                if st >= 2:
                    ok = False
                    fail_here = CosimFailure(t, "rotor", _STATUS.get(st, str(st)),
                                             rotor.last_message(n0) or "doStep failed")
                    break
                y_new = self._rotor_journals()
                rv_new = [y_new[4 * k:4 * k + 4] for k in range(nb)]
                if frozen is not None:  # linearized rotor ignores the bearings: record its frozen force
                    bo_new, st_b, msg_b = self._linearized_force(frozen, rv_new), 0, ""
                else:
                    bo_new, st_b, msg_b = self.evaluate_bearings(rv_new)
                if st_b >= 2:
                    ok = False
                    fail_here = CosimFailure(t + h_try, msg_b.split(":")[0], _STATUS[st_b], msg_b)
                    break
                if it < n_iter:  # correct F by half the nonlinearity defect at the end of the step
                    lin = np.empty((nb, 2))
                    for k in range(nb):
                        K = bo[k, 2:6].reshape(2, 2)
                        D = bo[k, 6:10].reshape(2, 2)
                        lin[k] = bo[k, :2] - K @ (rv_new[k][:2] - rv[k][:2]) - D @ (rv_new[k][2:] - rv[k][2:])
                    inputs = bo.copy()
                    inputs[:, :2] += 0.5 * (bo_new[:, :2] - lin)
                    rotor.call(rotor.fmu.setFMUstate, saved)
                    n_rollbacks += 1
            if not ok:
                if use_rollback and halvings < max_halvings:
                    rotor.call(rotor.fmu.setFMUstate, saved)
                    rotor.call(rotor.fmu.freeFMUstate, saved)
                    n_rollbacks += 1
                    n_rejected += 1
                    halvings += 1
                    h = h_try / 2
                    # the bearings were last evaluated at the rejected state: re-evaluate at t
                    bo, _, _ = self.evaluate_bearings(rv)
                    continue
                failure = fail_here
                if saved is not None:
                    rotor.call(rotor.fmu.freeFMUstate, saved)
                break
            if saved is not None:
                rotor.call(rotor.fmu.freeFMUstate, saved)
            for inst in bearings:  # algebraic, but keep their time in step with the system
                inst.call(inst.fmu.doStep, t, h_try, True)
            t = t + h_try
            if abs(t - round(t / h_nominal) * h_nominal) < eps:
                t = round(t / h_nominal) * h_nominal
            y, rv, bo = y_new, rv_new, bo_new
            n_steps += 1
            step_index += 1
            if step_index % record_every == 0 or t >= t_end - eps:
                record(t, y, bo)
            if halvings and h < h_nominal:  # grow back after a success
                h = min(2 * h, h_nominal)
                halvings = max(halvings - 1, 0)
            now = time.perf_counter()
            if (show is None and now - wall0 > 2.0) or show:
                if now - last_progress > 2.0:
                    last_progress = now
                    sys.stderr.write(f"\r[cosim {self.system.model_name} {method}] t = {t:.4f} / {t_end:g} s "
                                     f"({100 * t / t_end:5.1f} %), {n_steps} steps, {now - wall0:.1f} s wall")
                    sys.stderr.flush()
        run_time = time.perf_counter() - wall0
        if (show is None and run_time > 2.0) or show:
            sys.stderr.write("\n")
        self.t = t
        if failure is not None:
            sys.stderr.write(f"[cosim {self.system.model_name} {method}] failed: {failure}\n")
        msgs = [(inst.name, s, m) for inst in [rotor, *bearings] for s, m in inst.messages if s >= 2]
        res = CosimResult(
            model=self.system.model_name, method=method, step=h_nominal, times=np.array(times),
            journals=np.array(journals).transpose(1, 0, 2) if journals else np.zeros((nb, 0, 2)),
            disk=np.array(disk).reshape(-1, 2), forces=np.array(forces).transpose(1, 0, 2) if forces else
            np.zeros((nb, 0, 2)), run_time_s=run_time, n_steps=n_steps, n_rejected=n_rejected,
            n_rotor_steps=n_rotor_steps, n_bearing_evaluations=self.n_bearing_evaluations - n_eval0,
            n_rollbacks=n_rollbacks, equilibrium=self.equilibrium, failure=failure, messages=msgs)
        if failure is not None and strict:
            raise CosimError(failure, res)
        return res

    @staticmethod
    def _linearized_force(frozen, rv_new) -> np.ndarray:
        bo0, rv0 = frozen
        out = bo0.copy()
        for k in range(len(rv_new)):
            K, D = bo0[k, 2:6].reshape(2, 2), bo0[k, 6:10].reshape(2, 2)
            out[k, :2] = bo0[k, :2] - K @ (rv_new[k][:2] - rv0[k][:2]) - D @ (rv_new[k][2:] - rv0[k][2:])
        return out

    def close(self):
        for inst in [self.rotor, *self.bearings]:
            inst.free()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def equilibrium_through_fmus(system: CosimSystem, omega: float | None = None, *, cosim: CoSimulation | None = None,
                             q0=None, tol: float = 1e-12, max_iter: int = 50, max_step: float = 0.25,
                             max_eccentricity: float = 0.95) -> FmuEquilibrium:
    """Static equilibrium ``C q = sum_k T_k^T F_k(T_k q, 0)`` through the bearing FMUs.

    Newton with the Jacobian ``C + sum_k T_k^T K_k T_k`` (K from the bearing FMUs); journal
    updates limited to ``max_step`` clearances, and halved while a journal would leave
    ``max_eccentricity`` of the clearance or a bearing returns non-finite outputs.  ``omega``
    (rad/s) overrides the system's speed (set as the bearings' input).  ``cosim``: reuse its
    bearing instances (else a temporary :class:`CoSimulation` is made).  Converged when the
    journal update is below ``tol`` clearances and the residual below 1e-12 of the force scale.
    """
    own = cosim is None
    if own:
        cosim = CoSimulation(system)
    try:
        rotor = system.core_rotor()
        C, T = np.asarray(rotor.stiffness_matrix), [np.asarray(x) for x in rotor.bearing_ports]
        clearance = system.rig.radial_clearance_m
        a = np.array(system.misalignment_m)
        if omega is not None:
            for inst in cosim.bearings:
                inst.set_reals(["omega"], [float(omega)])
        q = system.centred_q() if q0 is None else np.asarray(q0, dtype=float).copy()

        def evaluate(q):
            states = [np.r_[Tk @ q, 0.0, 0.0] for Tk in T]
            out, st, msg = cosim.evaluate_bearings(states)
            if st >= 2:
                return None, msg
            F = [o[:2] for o in out]
            K = [o[2:6].reshape(2, 2) for o in out]
            D = [o[6:10].reshape(2, 2) for o in out]
            return (F, K, D), ""

        def ecc_ok(q):
            return all(np.hypot(*(Tk @ q - a)) < max_eccentricity * clearance for Tk in T)

        vals, msg = evaluate(q)
        if vals is None:
            raise CosimError(CosimFailure(0.0, "bearing", "Discard", f"equilibrium start: {msg}"))
        it = 0
        for it in range(1, max_iter + 1):
            F, K, D = vals
            R = C @ q - sum(Tk.T @ Fk for Tk, Fk in zip(T, F))
            J = C + sum(Tk.T @ Kk @ Tk for Tk, Kk in zip(T, K))
            dq = -np.linalg.solve(J, R)
            move = max(np.hypot(*(Tk @ dq)) for Tk in T)
            if move > max_step * clearance:
                dq *= max_step * clearance / move
                move = max_step * clearance
            lam = 1.0
            for _ in range(30):
                q_try = q + lam * dq
                if ecc_ok(q_try):
                    vals_try, msg = evaluate(q_try)
                    if vals_try is not None:
                        break
                lam /= 2
            else:
                raise CosimError(CosimFailure(0.0, "bearing", "Discard", f"equilibrium: no admissible step ({msg})"))
            q, vals = q_try, vals_try
            if lam * move < tol * clearance:
                break
        F, K, D = vals
        gen_F = sum(Tk.T @ Fk for Tk, Fk in zip(T, F))
        res = float(np.linalg.norm(C @ q - gen_F))
        scale = float(np.linalg.norm(C @ q) + np.linalg.norm(gen_F))
        return FmuEquilibrium(q=q, journal_positions=[Tk @ q for Tk in T], disk_position=rotor.disk_port @ q,
                              forces=F, stiffness=K, damping=D, residual_norm=res, force_scale=scale, iterations=it)
    finally:
        if own:
            cosim.close()


def simulate(system: CosimSystem, t_end: float, step: float, method: str = "gs", start: str = "equilibrium",
             **kwargs) -> CosimResult:
    """Instantiate, initialise (equilibrium by default), run, close."""
    with CoSimulation(system) as sim:
        sim.initialize(start)
        return sim.run(t_end, step, method, **kwargs)
