"""The generic co-simulation master: any FMUs connected in an SSP (``rotorbearing cosim SYSTEM.ssp``).

    run = run_system("models/RotorBearingSystem.ssp", stop_time=0.1, step=1e-4, method="gs")
    run.success, run.message, run.time, run["rotor.disk_x"]; run.to_csv("result.csv")

It knows the FMUs only through their model descriptions (fmpy) and the SSD; the roles come from
the connections and the port convention of ``docs/fmu_interface.md``:

* a **bearing link** is a component B whose outputs ``F_x, F_y, K_ij, D_ij`` (ij = xx, xy, yx,
  yy) feed a component R's inputs ``F{k}_x, F{k}_y, K{k}_ij, D{k}_ij``, while R's outputs
  ``r{k}_x, r{k}_y, v{k}_x, v{k}_y`` feed B's inputs ``r_x, r_y, v_x, v_y``.  B's outputs are
  algebraic in its inputs (read after setting them, no doStep needed); R integrates
  ``F - K (r - r0) - D (v - v0)`` within a step (``K = -dF/dr``, ``D = -dF/dv``, interface
  Jacobians);
* every other component is stepped like R, with its inputs from the values at the start of the
  step.

Methods: ``"gs"`` Gauss-Seidel with interface Jacobians (R's outputs -> B's inputs -> B's F, K, D
-> R's inputs -> R doStep); ``"jacobi"`` the same with K = D = 0 passed (explicit, zero-order
hold); ``"iterated"`` GS plus ``iterations`` corrections per step with rollback: B is evaluated at
the end state, R rolled back and the step repeated with half the defect between B's force and the
linearised force added to F.

Output grid and decoupled systems: rows are recorded at ``output_start + j * output_interval``
(default: every step).  A rotor whose Integer parameter ``fluid_model`` is 2 reads its bearing
inputs at the first step only and integrates its frozen linear model exactly over any step; when
every stepped component is such a rotor and none is fed by another, the system is *decoupled*
(:meth:`Master.decoupled`): after the first step nothing couples the components, so the master
steps from output time to output time, its bearings are evaluated once and stepped once, at the
end.

Failures: a doStep returning fmi2Discard/fmi2Error or a bearing with non-finite outputs rolls the
stepped components back (when they can get/set their state) and retries with half the step, up
to ``max_halvings`` times.  If it still fails the run stops: ``success`` is False, ``message``
says time, component and the FMU's message, and the CSV written from it starts with an
``# INCOMPLETE`` comment.  Bad systems (missing FMU, unknown variable, wrong causality or type,
an incomplete bearing link) raise :class:`~.ssp.SspError` before any FMU is instantiated.

Start: ``start="ssp"`` uses the SSP's values; ``start="equilibrium"`` finds the static equilibrium
through FMI calls alone: Newton on the journal positions, each step done by the rotor itself
(input ``settle`` = true: doStep solves ``C q = sum T_k^T (F_k - K_k (T_k q - r0_k))``) with the
bearings' F and K at zero journal velocity.  No convergence -> :class:`EquilibriumError`.
"""
from __future__ import annotations

import ctypes
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .ssp import SspError, SystemSpec, check_system, read_ssp

__all__ = ["METHODS", "START_MODES", "BEARING_OUTPUTS", "STATE_PORTS", "BearingLink", "CosimFailure", "CosimError",
           "EquilibriumError", "CosimRun", "Master", "run_system", "bearing_links"]

METHODS = ("gs", "jacobi", "iterated")
START_MODES = ("ssp", "equilibrium")
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
_IJ = ("xx", "xy", "yx", "yy")
#: bearing outputs of the port convention, in the order F (2), K (4), D (4)
BEARING_OUTPUTS = ("F_x", "F_y") + tuple(f"K_{ij}" for ij in _IJ) + tuple(f"D_{ij}" for ij in _IJ)
#: (rotor output pattern, bearing input) of the journal state
STATE_PORTS = (("r{k}_x", "r_x"), ("r{k}_y", "r_y"), ("v{k}_x", "v_x"), ("v{k}_y", "v_y"))
SETTLE_INPUT = "settle"


def rotor_input(bearing_output: str, k: int) -> str:
    """``F_x`` -> ``F{k}_x``, ``K_xy`` -> ``K{k}_xy`` (the rotor input fed by a bearing output)."""
    head, _, tail = bearing_output.partition("_")
    return f"{head}{k}_{tail}"


# ----------------------------------------------------------------------------- roles
@dataclass(frozen=True)
class BearingLink:
    """Bearing component ``bearing`` feeding port ``k`` of component ``rotor``."""

    bearing: str
    rotor: str
    k: int

    @property
    def rotor_inputs(self) -> list:
        return [rotor_input(o, self.k) for o in BEARING_OUTPUTS]

    @property
    def rotor_outputs(self) -> list:
        return [r.format(k=self.k) for r, _ in STATE_PORTS]

    @property
    def bearing_inputs(self) -> list:
        return [b for _, b in STATE_PORTS]


def bearing_links(connections) -> list:
    """The bearing links of a connection list (see the module docstring); incomplete links raise."""
    present = set(connections)
    links = []
    for sc, sv, ec, ev in connections:
        m = re.fullmatch(r"F(\d+)_x", ev)
        if sv == "F_x" and m:
            links.append(BearingLink(bearing=sc, rotor=ec, k=int(m.group(1))))
    for link in links:
        needed = [(link.bearing, o, link.rotor, rotor_input(o, link.k)) for o in BEARING_OUTPUTS]
        needed += [(link.rotor, r.format(k=link.k), link.bearing, b) for r, b in STATE_PORTS]
        for c in needed:
            if c not in present:
                raise SspError(f"bearing link {link.bearing} -> {link.rotor} port {link.k}: connection "
                               f"{c[0]}.{c[1]} -> {c[2]}.{c[3]} is missing (port convention, docs/fmu_interface.md)")
    seen = {}
    for link in links:
        if link.bearing in seen:
            raise SspError(f"bearing {link.bearing} feeds two rotor ports ({seen[link.bearing]} and "
                           f"{link.rotor} port {link.k}); one link per bearing instance")
        seen[link.bearing] = f"{link.rotor} port {link.k}"
    return links


# ----------------------------------------------------------------------------- results
@dataclass
class CosimFailure:
    time: float
    component: str
    status: str
    message: str

    def __str__(self):
        return f"t = {self.time!r} s, component {self.component}: {self.status}: {self.message}"


class CosimError(RuntimeError):
    def __init__(self, failure: CosimFailure, result=None):
        super().__init__(str(failure))
        self.failure, self.result = failure, result


class EquilibriumError(CosimError):
    """The static equilibrium was not found (never returned as a result)."""


@dataclass
class CosimRun:
    """Time series of every output (``values["component.variable"]``) and how the run went."""

    success: bool
    message: str
    time: np.ndarray
    values: dict
    method: str
    step: float
    n_steps: int = 0
    n_rejected: int = 0
    n_stepped: int = 0  # doStep calls of the stepped (non-bearing) components, repeats included
    n_bearing_evaluations: int = 0  # output reads of bearing instances
    n_rollbacks: int = 0
    decoupled: bool = False  # stepped from output time to output time (Master.decoupled)
    run_time_s: float = 0.0
    failure: CosimFailure | None = None
    equilibrium: dict | None = None
    messages: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.success

    def __getitem__(self, name) -> np.ndarray:
        return self.values[name]

    @property
    def columns(self) -> list:
        return list(self.values)

    def xy(self, component: str, x: str, y: str) -> np.ndarray:
        """(n, 2) array of two outputs of one component."""
        return np.column_stack([self.values[f"{component}.{x}"], self.values[f"{component}.{y}"]])

    def to_csv(self, path) -> Path:
        """``time`` and one column per output; an incomplete run starts with ``# INCOMPLETE: ...``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = ",".join(["time", *self.values])
        data = np.column_stack([self.time, *self.values.values()]) if len(self.time) else np.zeros((0, 1 + len(self.values)))
        with open(path, "w") as fh:
            if not self.success:
                fh.write(f"# INCOMPLETE: {self.message}\n")
            fh.write(header + "\n")
            np.savetxt(fh, data, delimiter=",", fmt="%.17g")
        return path


# ----------------------------------------------------------------------------- one FMU instance
_CALLBACKS = []  # ctypes callbacks stay alive for the process (the FMUs hold pointers into them)
_EXTRACTED: dict = {}  # extracted FMUs, kept for the process (pythonfmu FMUs share one interpreter)


def _callbacks(on_message):
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                           fmi2CallbackLoggerTYPE)

    def log(env, name, status, category, message):
        on_message(int(status), message.decode(errors="replace") if message else "")

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(log)
    libc = ctypes.CDLL(None)
    libc.calloc.restype = ctypes.c_void_p
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, s: libc.calloc(n, s))
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: None)
    _CALLBACKS.append(cb)
    return cb


def _extract(path) -> str:
    from fmpy import extract

    key = str(Path(path).resolve())
    if key not in _EXTRACTED:
        _EXTRACTED[key] = extract(key)
    return _EXTRACTED[key]


class _Instance:
    """One FMU instance: statuses instead of exceptions, its log, outputs read in one call per type.

    The calls of a step (the Real outputs' fmi2GetReal, a component's connected Real inputs'
    fmi2SetReal, fmi2DoStep) go straight to the FMU's C functions (fmpy's ctypes bindings, its
    ``dll``) with value-reference and value arrays made once (fmpy's ``FMU2Slave.getReal`` /
    ``setReal`` build both per call and raise on statuses above fmi2Warning: the same statuses are
    returned here, and values read with such a status are NaN, as before)."""

    def __init__(self, name, path, variables, logging_on=True):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.name = name
        self.vars = variables
        md = read_model_description(str(path), validate=False)
        if md.coSimulation is None:
            raise SspError(f"component {name}: {Path(path).name} is not a co-simulation FMU")
        self.can_rollback = bool(md.coSimulation.canGetAndSetFMUstate)
        self.messages: list = []
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=_extract(path),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=_callbacks(lambda s, m: self.messages.append((s, m))), loggingOn=logging_on)
        self.outputs = {t: [n for n, v in variables.items() if v.causality == "output" and v.type == t]
                        for t in ("Real", "Integer", "Boolean")}
        self.output_vrs = {t: [variables[n].valueReference for n in names] for t, names in self.outputs.items()}
        self.out: dict = {}
        self._getters = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}
        self._setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                         "String": self.fmu.setString}
        dll, self._component = self.fmu.dll, self.fmu.component
        self._get_real, self._set_real, self._do_step = dll.fmi2GetReal, dll.fmi2SetReal, dll.fmi2DoStep
        real_out = self.output_vrs["Real"]
        self._real_out_vrs = (ctypes.c_uint * max(len(real_out), 1))(*real_out)
        self._real_out_values = (ctypes.c_double * max(len(real_out), 1))()
        self._real_feeds: dict = {}  # names of Real inputs -> (value references, values) arrays

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true); its status."""
        return int(self._do_step(self._component, t, h, 1))

    def set_reals(self, names: tuple, values) -> int:
        """fmi2SetReal of the Real inputs ``names`` (a tuple, the same one each time) in one call."""
        arrays = self._real_feeds.get(names)
        if arrays is None:
            vrs = [self.vars[n].valueReference for n in names]
            arrays = self._real_feeds[names] = ((ctypes.c_uint * len(vrs))(*vrs), (ctypes.c_double * len(vrs))())
        vrs, buffer = arrays
        buffer[:] = values
        return int(self._set_real(self._component, vrs, len(names), buffer))

    def call(self, f, *args):
        from fmpy.fmi1 import FMICallException

        try:
            return 0, f(*args)
        except FMICallException as e:
            return int(e.status), None

    def message(self, since=0) -> str:
        msgs = [m for s, m in self.messages[since:] if s >= 1]
        return msgs[-1] if msgs else ""

    def set(self, values: dict) -> int:
        """Set variables by name (any type); the worst status."""
        by_type: dict = {}
        for n, v in values.items():
            t = self.vars[n].type
            t = "Integer" if t == "Enumeration" else t
            by_type.setdefault(t, ([], []))
            by_type[t][0].append(self.vars[n].valueReference)
            by_type[t][1].append({"Real": float, "Integer": int, "Boolean": bool, "String": str}[t](v))
        status = 0
        for t, (vrs, vals) in by_type.items():
            status = max(status, self.call(self._setters[t], vrs, vals)[0])
        return status

    def read(self) -> int:
        """Read every output into ``self.out``; the worst status (non-finite Reals: at least Discard)."""
        status = 0
        for t, vrs in self.output_vrs.items():
            if not vrs:
                continue
            if t == "Real":
                st = int(self._get_real(self._component, self._real_out_vrs, len(vrs), self._real_out_values))
                vals = self._real_out_values[:len(vrs)] if st <= 1 else None
            else:
                st, vals = self.call(self._getters[t], vrs)
            status = max(status, st)
            names = self.outputs[t]
            if vals is None:
                vals = [math.nan] * len(names)
            self.out.update(zip(names, vals))
            if t == "Real" and not all(math.isfinite(x) for x in vals):
                status = max(status, 2)
        return status

    def free(self):
        for f in (self.fmu.terminate, self.fmu.freeInstance):
            try:
                f()
            except Exception:
                pass


# ----------------------------------------------------------------------------- the master
class Master:
    """The instantiated system and the methods that run it (see the module docstring)."""

    def __init__(self, system, *, logging_on: bool = True):
        self.spec: SystemSpec = system if isinstance(system, SystemSpec) else read_ssp(system)
        spec = self.spec
        self.variables = check_system(spec)
        self.links = bearing_links(spec.connections)
        self.bearings = [link.bearing for link in self.links]
        self.stepped = [c for c in spec.components if c not in self.bearings]
        # connections grouped by end component: (end var, start comp, start var)
        self.feeds: dict = {c: [] for c in spec.components}
        for sc, sv, ec, ev in spec.connections:
            self.feeds[ec].append((ev, sc, sv))
        self._kd_inputs = {(link.rotor, n) for link in self.links for n in link.rotor_inputs[2:]}
        self._real_feeds: dict = {}  # (component, zero_kd) -> (Real input names, their sources)
        self.instances: dict = {}
        self.t = spec.start_time
        self.equilibrium = None
        try:
            for comp, path in spec.components.items():
                self.instances[comp] = _Instance(comp, path, self.variables[comp], logging_on)
            for comp, inst in self.instances.items():
                self._check(inst, inst.call(inst.fmu.setupExperiment, None, self.t)[0], "fmi2SetupExperiment")
                self._check(inst, inst.call(inst.fmu.enterInitializationMode)[0], "fmi2EnterInitializationMode")
                self._check(inst, inst.set(spec.parameters.get(comp, {})), "setting the SSP's parameter values")
                self._check(inst, inst.call(inst.fmu.exitInitializationMode)[0], "fmi2ExitInitializationMode")
        except Exception:
            self.close()
            raise
        # rotors that declare (fluid_model = 2) to read their bearing inputs at the first step only
        self.frozen_rotors = {c for c in self.stepped
                              if self.variables[c].get("fluid_model") is not None
                              and self.variables[c]["fluid_model"].type == "Integer"
                              and spec.parameters.get(c, {}).get("fluid_model",
                                                                  _start(self.variables[c]["fluid_model"])) == 2}
        self.n_bearing_evaluations = 0
        self._frozen_done = False

    def _check(self, inst, status, what, t=None):
        if status >= 2:
            raise CosimError(CosimFailure(self.t if t is None else t, inst.name, _STATUS.get(status, str(status)),
                                          f"{what}: {inst.message() or 'no message'}"))

    # ------------------------------------------------------------------ data flow
    def _feed(self, comp, zero_kd=False, extra=None) -> int:
        """Set ``comp``'s connected inputs from the current outputs of their start components."""
        inst = self.instances[comp]
        plan = self._real_feeds.get((comp, zero_kd), False)
        if plan is False:
            plan = self._real_feeds[(comp, zero_kd)] = self._feed_plan(comp, zero_kd)
        if plan and not extra:  # every connected input is a Real: one fmi2SetReal, arrays made once
            names, sources = plan
            insts = self.instances
            return inst.set_reals(names, [0.0 if sc is None else insts[sc].out[sv] for sc, sv in sources])
        vals = {}
        for ev, sc, sv in self.feeds[comp]:
            vals[ev] = 0.0 if zero_kd and (comp, ev) in self._kd_inputs else self.instances[sc].out[sv]
        if extra:
            vals.update(extra)
        return inst.set(vals) if vals else 0

    def _feed_plan(self, comp, zero_kd):
        """(input names, (start component or None for a zeroed K, D input, its output)) if every input
        fed to ``comp`` is a Real, else None (the general path of :meth:`_Instance.set`)."""
        feeds = self.feeds[comp]
        variables = self.variables[comp]
        if not feeds or any(variables[ev].type != "Real" for ev, _, _ in feeds):
            return None
        sources = tuple((None, None) if zero_kd and (comp, ev) in self._kd_inputs else (sc, sv) for ev, sc, sv in feeds)
        return tuple(ev for ev, _, _ in feeds), sources

    def _evaluate_bearings(self, skip=()) -> tuple:
        """Feed and read every bearing; (worst status, component, message)."""
        worst, who, msg = 0, "", ""
        for b in self.bearings:
            if b in skip:
                continue
            inst = self.instances[b]
            n0 = len(inst.messages)
            st = max(self._feed(b), inst.read())
            self.n_bearing_evaluations += 1
            if st >= 2 and st > worst:
                worst, who, msg = st, b, inst.message(n0) or "non-finite outputs"
        return worst, who, msg

    def set_inputs(self, values: dict) -> None:
        """Override inputs, e.g. ``{"bearing_1": {"omega": 2 * pi * 50}}`` (kept until changed)."""
        for comp, vals in values.items():
            for name in vals:
                v = self.variables[comp].get(name)
                if v is None or v.causality not in ("input", "parameter"):
                    raise SspError(f"set_inputs: {comp}.{name} is not an input of component {comp}")
            self._check(self.instances[comp], self.instances[comp].set(vals), "setting inputs")

    # ------------------------------------------------------------------ equilibrium
    def find_equilibrium(self, *, tol_m: float = 1e-13, max_iter: int = 60, max_damping: int = 30) -> dict:
        """Static equilibrium through FMI calls alone (see the module docstring); returns
        ``{"component.variable": value}`` of the journal positions and bearing forces there."""
        rotors = sorted({link.rotor for link in self.links})
        if not rotors:
            raise SspError("--start equilibrium needs at least one bearing link (docs/fmu_interface.md)")
        for r in rotors:
            v = self.variables[r].get(SETTLE_INPUT)
            if v is None or v.causality != "input" or v.type != "Boolean":
                raise SspError(f"--start equilibrium: component {r} has no Boolean input {SETTLE_INPUT!r} "
                               f"(docs/fmu_interface.md); start it from the SSP's values instead")
        insts = [self.instances[r] for r in rotors]
        for inst in insts:
            self._check(inst, inst.read(), "reading outputs")

        def positions():
            return np.array([self.instances[lk.rotor].out[n] for lk in self.links for n in lk.rotor_outputs[:2]])

        def evaluate():
            worst, who, msg = 0, "", ""
            for link in self.links:
                inst = self.instances[link.bearing]
                r = self.instances[link.rotor].out
                n0 = len(inst.messages)
                vals = dict(zip(link.bearing_inputs, [r[n] for n in link.rotor_outputs[:2]] + [0.0, 0.0]))
                st = max(inst.set(vals), inst.read())
                self.n_bearing_evaluations += 1
                if st >= 2 and st > worst:
                    worst, who, msg = st, link.bearing, inst.message(n0) or "non-finite outputs"
            return worst, who, msg

        st, who, msg = evaluate()
        if st >= 2:
            raise EquilibriumError(CosimFailure(self.t, who, _STATUS[st], f"equilibrium start: {msg}"))
        x = positions()
        step = self.spec.step_size
        history = []
        for it in range(1, max_iter + 1):
            saved = {r: i.call(i.fmu.getFMUstate)[1] if i.can_rollback else None for r, i in zip(rotors, insts)}
            for damping in range(max_damping + 1):
                scale = 4.0 ** damping  # larger passed K = shorter Newton step (damped Newton)
                for r, inst in zip(rotors, insts):
                    vals = {SETTLE_INPUT: True}
                    for link in (lk for lk in self.links if lk.rotor == r):
                        b = self.instances[link.bearing].out
                        for o, i in zip(BEARING_OUTPUTS, link.rotor_inputs):
                            vals[i] = b[o] * (scale if o[0] == "K" else 1.0) if o[0] != "D" else 0.0
                    self._check(inst, inst.set(vals), "equilibrium: setting inputs")
                    n0 = len(inst.messages)
                    st = inst.call(inst.fmu.doStep, self.t, step, True)[0]
                    if st >= 2:
                        raise EquilibriumError(CosimFailure(self.t, r, _STATUS[st], f"equilibrium step: "
                                                            f"{inst.message(n0) or 'doStep failed'}"))
                    self._check(inst, inst.read(), "equilibrium: reading outputs")
                st, who, msg = evaluate()
                if st < 2:
                    break
                if any(s is None for s in saved.values()):
                    raise EquilibriumError(CosimFailure(self.t, who, _STATUS[st], f"equilibrium: Newton step left "
                                                        f"the admissible range ({msg}) and the rotor cannot roll back"))
                for r, inst in zip(rotors, insts):
                    inst.call(inst.fmu.setFMUstate, saved[r])
                    inst.read()
            else:
                raise EquilibriumError(CosimFailure(self.t, who, _STATUS[st], f"equilibrium: no admissible "
                                                    f"damped Newton step after {max_damping} reductions ({msg})"))
            for r, inst in zip(rotors, insts):
                if saved[r] is not None:
                    inst.call(inst.fmu.freeFMUstate, saved[r])
            x_new = positions()
            move = float(np.max(np.abs(x_new - x)))
            history.append(move)
            x = x_new
            if move <= tol_m and damping == 0:
                break
        else:
            raise EquilibriumError(CosimFailure(self.t, ",".join(rotors), "Error",
                                                f"equilibrium: Newton did not converge in {max_iter} steps "
                                                f"(last journal moves {history[-3:]} m, tolerance {tol_m} m)"))
        for inst in insts:
            self._check(inst, inst.set({SETTLE_INPUT: False}), "equilibrium: clearing settle")
        eq = {f"{lk.rotor}.{n}": self.instances[lk.rotor].out[n] for lk in self.links for n in lk.rotor_outputs[:2]}
        eq.update({f"{lk.bearing}.{o}": self.instances[lk.bearing].out[o] for lk in self.links for o in ("F_x", "F_y")})
        eq["iterations"] = it
        self.equilibrium = eq
        return eq

    # ------------------------------------------------------------------ run
    def decoupled(self) -> bool:
        """True when nothing couples the components after the first step: every stepped component
        is a frozen rotor (``fluid_model`` = 2) and none takes an input from another stepped
        component.  Such a rotor integrates its frozen linear model exactly over any step
        (docs/fmu_interface.md), so the step is only the output grid."""
        stepped = set(self.stepped)
        return bool(stepped) and stepped <= self.frozen_rotors and not any(
            sc in stepped for c in stepped for _, sc, _ in self.feeds[c])

    def run(self, stop_time: float | None = None, step: float | None = None, method: str = "gs", *,
            output_interval: float | None = None, output_start: float | None = None, rollback: bool = True,
            iterations: int = 1, max_halvings: int = 8, progress: bool | None = None) -> CosimRun:
        """Run from the current time to ``stop_time`` (default: the SSP's) with step ``step``.

        Outputs are recorded at ``output_start + j * output_interval`` and at the stop time
        (default: every step from the current time on, which is also recorded); steps are
        shortened to land on them.  A :meth:`decoupled` system steps from output time to output
        time directly (one doStep up to ``output_start``), saves no state for rollback (halving an
        exact step cannot change it) and feeds its rotors once, at the first step."""
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        stop = self.spec.stop_time if stop_time is None else float(stop_time)
        h_nom = self.spec.step_size if step is None else float(step)
        if not (h_nom > 0 and math.isfinite(h_nom)):
            raise ValueError(f"step must be a positive number of seconds, got {h_nom!r}")
        if not stop > self.t:
            raise ValueError(f"stop time {stop!r} s must be after the current time {self.t!r} s")
        dt_out = h_nom if output_interval is None else float(output_interval)
        if not (dt_out > 0 and math.isfinite(dt_out)):
            raise ValueError(f"output_interval must be a positive number of seconds, got {output_interval!r}")
        t_out0 = self.t if output_start is None else float(output_start)
        if not (math.isfinite(t_out0) and self.t <= t_out0 <= stop):
            raise ValueError(f"output_start {output_start!r} s must lie between the current time {self.t!r} s "
                             f"and the stop time {stop!r} s")
        insts = self.instances
        stepped = [insts[c] for c in self.stepped]
        zero_kd = method == "jacobi"
        decoupled = self.decoupled()
        use_rollback = (rollback or method == "iterated") and all(i.can_rollback for i in stepped) and not decoupled
        n_iter = iterations if method == "iterated" and not decoupled else 0
        counters = dict(n_steps=0, n_rejected=0, n_stepped=0, n_rollbacks=0)
        n_eval0 = self.n_bearing_evaluations
        names = [(c, n) for c, i in insts.items() for t in ("Real", "Integer", "Boolean") for n in i.outputs[t]]
        rows, times = [], []
        failure = None
        wall0 = time.perf_counter()

        # frozen (linearized) rotors read their bearing inputs at the first step only: their
        # bearings are evaluated once (their outputs are then the frozen values)
        frozen_bearings = {lk.bearing for lk in self.links if lk.rotor in self.frozen_rotors}
        skip = frozen_bearings if self._frozen_done else set()
        feed_rotors = not (decoupled and self._frozen_done)

        t = t_run0 = self.t
        eps = 1e-12 * max(abs(stop), h_nom)
        for inst in stepped:
            st = inst.read()
            if st >= 2:
                failure = CosimFailure(t, inst.name, _STATUS[st], inst.message() or "outputs not readable")
        if failure is None:
            st, who, msg = self._evaluate_bearings(skip)
            if st >= 2:
                failure = CosimFailure(t, who, _STATUS[st], msg)
        if failure is None and t_out0 <= t + eps:
            times.append(t)
            rows.append([insts[c].out[n] for c, n in names])
        if frozen_bearings:
            self._frozen_done = True
            skip = frozen_bearings
        j_out = 0 if t_out0 > t + eps else 1
        t_next = min(t_out0 + j_out * dt_out, stop)  # next output time

        h = math.inf if decoupled else h_nom
        halvings, k_step = 0, 0
        bar = None
        show = progress if progress is not None else None
        if show is not False:
            try:
                from tqdm import tqdm

                bar = tqdm(total=stop - t, unit="s", desc=f"cosim {self.spec.name} {method}", delay=0 if show else 2.0,
                           file=sys.stderr, leave=False, bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<{remaining}]")
            except Exception:
                bar = None
        while failure is None and t < stop - eps:
            h_try = min(h, t_next - t)
            start_out = {c: dict(insts[c].out) for c in self.spec.components}
            saved = {c: insts[c].call(insts[c].fmu.getFMUstate)[1] for c in self.stepped} if use_rollback else {}
            extra: dict = {}
            fail_here = None
            for it in range(n_iter + 1):
                if feed_rotors:
                    for c in self.stepped:
                        self._feed(c, zero_kd, extra.get(c))
                for inst in stepped:
                    n0 = len(inst.messages)
                    st = inst.do_step(t, h_try)
                    counters["n_stepped"] += 1
                    if st >= 2:
                        fail_here = CosimFailure(t, inst.name, _STATUS.get(st, str(st)), inst.message(n0) or "doStep failed")
                        break
                    st = inst.read()
                    if st >= 2:
                        fail_here = CosimFailure(t + h_try, inst.name, _STATUS[st], inst.message(n0) or "non-finite outputs")
                        break
                if fail_here is None:
                    st, who, msg = self._evaluate_bearings(skip)
                    if st >= 2:
                        fail_here = CosimFailure(t + h_try, who, _STATUS[st], msg)
                if fail_here is not None or it == n_iter:
                    break
                extra = self._corrections(start_out)
                for c in self.stepped:
                    insts[c].call(insts[c].fmu.setFMUstate, saved[c])
                counters["n_rollbacks"] += 1
            if fail_here is not None:
                if use_rollback and halvings < max_halvings:
                    for c in self.stepped:
                        insts[c].call(insts[c].fmu.setFMUstate, saved[c])
                        insts[c].call(insts[c].fmu.freeFMUstate, saved[c])
                        insts[c].out.update(start_out[c])
                    for b in self.bearings:
                        insts[b].out.update(start_out[b])
                        self._feed(b)  # the bearings' inputs back at the start state
                    counters["n_rollbacks"] += 1
                    counters["n_rejected"] += 1
                    halvings += 1
                    h = h_try / 2
                    continue
                failure = fail_here
                break
            feed_rotors = not decoupled
            for c in self.stepped:
                if use_rollback:
                    insts[c].call(insts[c].fmu.freeFMUstate, saved[c])
            for b in self.bearings:  # algebraic, but their time stays in step with the system
                if b in skip and decoupled:
                    continue  # not read again: brought to the stop time in one doStep below
                failure = self._step_bearing(b, t, h_try)
                if failure is not None:
                    break
            if failure is not None:
                break
            t = t + h_try
            if abs(t - t_next) < eps:
                t = t_next
            elif abs(t - round(t / h_nom) * h_nom) < eps:
                t = round(t / h_nom) * h_nom
            counters["n_steps"] += 1
            k_step += 1
            if t >= t_next - eps:
                times.append(t)
                rows.append([insts[c].out[n] for c, n in names])
                j_out += 1
                t_next = min(t_out0 + j_out * dt_out, stop)
            if halvings and h < h_nom:  # grow back after a success
                h = min(2 * h, h_nom)
                halvings -= 1
            if bar is not None and k_step % 50 == 0:
                bar.update(t - t_run0 - bar.n)
        if bar is not None:
            bar.close()
        if decoupled and failure is None and t > t_run0:
            for b in sorted(skip):
                failure = self._step_bearing(b, t_run0, t - t_run0)
                if failure is not None:
                    break
        self.t = t
        data = np.array(rows, dtype=float).reshape(len(rows), len(names))
        values = {f"{c}.{n}": data[:, j] for j, (c, n) in enumerate(names)}
        msgs = [(c, s, m) for c, i in insts.items() for s, m in i.messages if s >= 2]
        if failure is None:
            message = f"complete: {counters['n_steps']} steps to t = {t:.6g} s"
        else:
            message = f"failed at {failure}; results up to t = {times[-1] if times else self.t:.6g} s only"
        return CosimRun(success=failure is None, message=message, time=np.array(times), values=values, method=method,
                        step=h_nom, run_time_s=time.perf_counter() - wall0, failure=failure,
                        equilibrium=self.equilibrium, messages=msgs, decoupled=decoupled,
                        n_bearing_evaluations=self.n_bearing_evaluations - n_eval0, **counters)

    def _step_bearing(self, b, t, h) -> CosimFailure | None:
        inst = self.instances[b]
        n0 = len(inst.messages)
        st = inst.do_step(t, h)
        if st >= 2:
            return CosimFailure(t, b, _STATUS.get(st, str(st)), inst.message(n0) or "doStep failed")
        return None

    def _corrections(self, start_out) -> dict:
        """Rotor input overrides for the iterated method: F + half the nonlinearity defect at the end."""
        extra: dict = {}
        for lk in self.links:
            b0, r0, r1 = start_out[lk.bearing], start_out[lk.rotor], self.instances[lk.rotor].out
            b1 = self.instances[lk.bearing].out
            K = np.array([b0[f"K_{ij}"] for ij in _IJ]).reshape(2, 2)
            D = np.array([b0[f"D_{ij}"] for ij in _IJ]).reshape(2, 2)
            rn = lk.rotor_outputs
            dr = np.array([r1[rn[0]] - r0[rn[0]], r1[rn[1]] - r0[rn[1]]])
            dv = np.array([r1[rn[2]] - r0[rn[2]], r1[rn[3]] - r0[rn[3]]])
            lin = np.array([b0["F_x"], b0["F_y"]]) - K @ dr - D @ dv
            corr = np.array([b0["F_x"], b0["F_y"]]) + 0.5 * (np.array([b1["F_x"], b1["F_y"]]) - lin)
            extra.setdefault(lk.rotor, {}).update({lk.rotor_inputs[0]: corr[0], lk.rotor_inputs[1]: corr[1]})
        # the bearing outputs fed to the rotor are those of the start of the step
        for lk in self.links:
            b0 = start_out[lk.bearing]
            for o, i in zip(BEARING_OUTPUTS[2:], lk.rotor_inputs[2:]):
                extra[lk.rotor][i] = b0[o]
        return extra

    def close(self):
        for inst in self.instances.values():
            inst.free()
        self.instances = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _start(variable):
    """Start value of an fmpy ScalarVariable as a Python number."""
    s = variable.start
    if s is None:
        return None
    try:
        return int(s) if variable.type in ("Integer", "Enumeration") else float(s)
    except (TypeError, ValueError):
        return s


def run_system(system, stop_time: float | None = None, step: float | None = None, method: str = "gs",
               start: str = "ssp", out=None, *, progress: bool | None = None, **kwargs) -> CosimRun:
    """Instantiate the system (an ``.ssp`` path or a :class:`~.ssp.SystemSpec`), start it
    (``"ssp"`` or ``"equilibrium"``), run it, write ``out`` (CSV) if given, close it."""
    if start not in START_MODES:
        raise ValueError(f"start must be one of {START_MODES}, got {start!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    with Master(system) as m:
        if start == "equilibrium":
            m.find_equilibrium()
        res = m.run(stop_time, step, method, progress=progress, **kwargs)
    if out is not None:
        res.to_csv(out)
    return res
