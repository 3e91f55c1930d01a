"""A tiny framework for thin, correct pythonfmu co-simulation slaves.

A wrapper declares its interface as a tuple of :class:`Variable` (made with
:func:`parameter`, :func:`input_`, :func:`output`) and implements two hooks:

``build_model(p)``
    return the core-model object for the parameter dict ``p`` (raise
    ``ValueError`` for invalid parameters).  Called lazily, again whenever a
    parameter changed.
``compute_outputs(model, u, t)``
    return the output values for the input dict ``u``: a dict by name, or a
    tuple of all outputs in their declared order (cheaper per call); raise
    ``ValueError`` for bad inputs.  Outputs are computed lazily on the first
    read after any input/parameter change, so a read after ``fmi2SetReal``
    returns values for those inputs, with or without a ``fmi2DoStep``.

Dynamic models (rotors) also implement ``advance(model, u, t, dt)``, which
integrates the model's internal state over one communication step (and must
leave it unchanged when it raises).

What the framework takes care of, so a wrapper does not have to:

* **FMU state**: ``fmi2GetFMUstate`` snapshots *everything* (variable values,
  the framework's bookkeeping and the model's internal state, e.g. numpy arrays
  and warm-start active sets) by deep copy; ``fmi2SetFMUstate`` restores a deep
  copy, so one saved state can be restored any number of times and a
  rolled-back ``doStep`` repeats bit-identically.  pythonfmu's default saves
  only the registered variables (and as JSON); serialisation here is pickle.
* **Errors never crash the importer**: pythonfmu turns any Python exception into
  ``fmi2Fatal`` *and* frees the Python instance (later calls then touch freed
  objects).  Every FMI entry point here catches exceptions, logs a message
  naming the offending value and reports through the status channel instead:
  bad inputs -> ``do_step`` returns False (``fmi2Discard``); invalid
  parameters -> a message with status ``fmi2Error``.  The status shim compiled
  into each FMU by :mod:`._build` makes the FMI function return the worst
  status logged during the call (so invalid parameters give ``fmi2Error`` from
  ``fmi2ExitInitializationMode`` / ``fmi2DoStep``).
* **Real values without pythonfmu**: inside an FMU whose binary is the shim, the
  slave shares its Real inputs and outputs with the shim (:mod:`._shared`): the
  shim serves ``fmi2SetReal`` / ``fmi2GetReal`` of them from that buffer and calls
  :meth:`FmuSlave._shim_refresh` / :meth:`FmuSlave._shim_step` itself.  Every
  other entry point reads the inputs the shim holds first (:meth:`_pull_inputs`)
  and leaves the buffer current (:meth:`_publish`), so FMU states, parameters and
  errors behave exactly as without it.
* **Model description**: causality/variability/initial, descriptions, SI units
  and the ModelStructure (output dependencies, InitialUnknowns) are derived from
  the declarations; :mod:`._build` writes them into the built FMU.

Everything in this package imports its siblings relatively, so the package can
be bundled into an FMU under a content-hashed name (see :mod:`._build`).
"""
from __future__ import annotations

import copy
import functools
import math
import operator
import pickle
import struct
import sys
import traceback
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real

from . import _shared

__all__ = ["Variable", "parameter", "input_", "output", "FmuSlave", "STATE_FORMAT"]

STATE_FORMAT = "rotorbearing-fmu-state/1"

#: references to the slave scripts' module dicts, see FmuSlave.__init__
_PINNED_GLOBALS: list = []

_STATUS_NAMES = {Fmi2Status.warning: "warning", Fmi2Status.discard: "discard", Fmi2Status.error: "error"}


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable of a wrapper.

    ``depends_on`` (outputs only): names of the inputs the output depends on
    algebraically (direct feedthrough); ``None`` means all inputs, ``()`` none
    (e.g. a rotor's position output, which depends on its state only).
    """

    name: str
    causality: str  # "parameter" | "input" | "output"
    description: str
    unit: str | None = None
    start: Any = None
    type: type = float
    variability: str = "continuous"
    depends_on: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.causality not in ("parameter", "input", "output"):
            raise ValueError(f"{self.name}: unknown causality {self.causality!r}")
        if self.type not in (float, int, bool):
            raise ValueError(f"{self.name}: type must be float, int or bool")
        if self.causality != "output" and self.start is None:
            raise ValueError(f"{self.name}: {self.causality} needs a start value")
        if not self.description:
            raise ValueError(f"{self.name}: every variable needs a description")


def parameter(name, start, unit, description, *, type=float, tunable=False) -> Variable:
    """A parameter (``fixed`` unless ``tunable``); ``unit=None`` for integers/booleans."""
    return Variable(name, "parameter", description, unit, start, type, "tunable" if tunable else "fixed")


def input_(name, start, unit, description, *, type=float) -> Variable:
    """A continuous (Real) or discrete (Integer/Boolean) input."""
    return Variable(name, "input", description, unit, start, type, "continuous" if type is float else "discrete")


def output(name, unit, description, *, depends_on=None, type=float) -> Variable:
    """A calculated output; ``depends_on`` lists its direct-feedthrough inputs (None = all)."""
    deps = None if depends_on is None else tuple(depends_on)
    return Variable(name, "output", description, unit, None, type,
                    "continuous" if type is float else "discrete", deps)


_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input, "output": Fmi2Causality.output}
_VARIABILITY = {v.name: v for v in Fmi2Variability}
_PY_TYPE = {float: Real, int: Integer, bool: Boolean}


def _synced(method):
    """An FMI entry point reached through pythonfmu: it sees the inputs the shim holds and leaves
    the shim's buffer holding the slave's values (see :mod:`._shared`)."""

    @functools.wraps(method)
    def entry(self, *args):
        self._pull_inputs()
        try:
            return method(self, *args)
        finally:
            try:
                self._publish()
            except Exception as e:  # e.g. an output that is not a number: never an exception into pythonfmu
                self._shared_header.outputs_current = 0  # the shim then asks the slave again
                self.log(f"updating the shim's buffer failed: {type(e).__name__}: {e}", Fmi2Status.error)

    return entry


def _tuple_getter(names):
    """``f(mapping)`` -> the values of ``names`` as a tuple (itemgetter returns a bare value for one name)."""
    if len(names) == 1:
        name = names[0]
        return lambda mapping: (mapping[name],)
    if not names:
        return lambda mapping: ()
    return operator.itemgetter(*names)


def _fmt(value) -> str:
    return repr(float(value)) if isinstance(value, float) else repr(value)


class FmuSlave(Fmi2Slave):
    """Base class of all rotorbearing slaves (abstract: subclass and declare ``variables``)."""

    #: the FMU's modelName and modelIdentifier (file name of the .fmu and its binary)
    model_name: ClassVar[str] = ""
    #: one-line description written into the modelDescription
    model_description: ClassVar[str] = ""
    variables: ClassVar[tuple[Variable, ...]] = ()
    #: (start, stop, step) of the default experiment
    experiment: ClassVar[tuple[float, float, float] | None] = None
    #: set by the generated slave script: the content hash of the bundled package
    build_id: ClassVar[str] = "dev"

    # pythonfmu reads these through getattr on the class
    author = "rotorbearing"
    license = "MIT"
    version = "0.1.0"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cls = type(self)
        # pythonfmu 0.7's C++ findClass() does Py_DECREF(PyModule_GetDict(module)) on a
        # *borrowed* reference each time an instance is created: without compensation
        # the second instantiation of an FMU in a process finds the script module's
        # dict freed (AttributeError -> fmi2Fatal, or a segfault).  Each instance adds
        # the reference back (leaking one reference per Reset, harmless).
        module = sys.modules.get(cls.__module__)
        if module is not None and cls.__module__ != __name__:
            _PINNED_GLOBALS.append(module.__dict__)
        if cls.model_name:
            self.modelName = cls.model_name
        if cls.model_description:
            self.description = cls.model_description
        if cls.experiment is not None:
            from pythonfmu.default_experiment import DefaultExperiment

            start, stop, step = cls.experiment
            self.default_experiment = DefaultExperiment(start_time=start, stop_time=stop, step_size=step)
        self._by_name = {v.name: v for v in cls.variables}
        self._values: dict[str, Any] = {}
        self._model = None
        self._model_params: dict | None = None  # parameters the current model was built with
        # per-call bookkeeping precomputed (a cycle's Python layers otherwise cost as much as a bearing solve)
        self._parameter_names = frozenset(v.name for v in cls.variables if v.causality == "parameter")
        self._input_names = tuple(v.name for v in cls.variables if v.causality == "input")
        self._output_order = tuple(v.name for v in cls.variables if v.causality == "output")
        self._output_names = frozenset(self._output_order)
        self._params_dirty = True  # a parameter may differ from _model_params
        self._dynamic = type(self).advance is not FmuSlave.advance
        self._outputs_valid = False
        self._problem: tuple[Fmi2Status, str] | None = None  # why the last computation failed
        self._time = 0.0
        self._initialized = False
        for v in cls.variables:
            self._values[v.name] = v.start if v.causality != "output" else (math.nan if v.type is float else v.type(0))
            self._register(v)
        # value reference -> name of the Real variables, for the fast get_real / set_real
        self._real_names = {vr: var.name for vr, var in self.vars.items() if isinstance(var, Real)}
        self._real_settable = {vr: name for vr, name in self._real_names.items() if name not in self._output_names}
        self._real_parameter_vrs = frozenset(vr for vr, name in self._real_settable.items()
                                             if name in self._parameter_names)
        self._output_types = {v.name: v.type for v in cls.variables if v.causality == "output"}
        self._outputs_all_real = all(t is float for t in self._output_types.values())
        self._attach_shared()

    # ------------------------------------------------------------------ the shim's Real buffer
    def _attach_shared(self):
        """Share the Real inputs and outputs with the shim, if this slave is being instantiated by one."""
        self._shared_header = self._shared_values = None
        self._dict_behind = False  # the fast lane wrote held values the dict does not have yet
        self._fast_lane = False
        vr_of = {var.name: vr for vr, var in self.vars.items()}
        held_inputs = tuple(v.name for v in self.variables if v.causality == "input" and v.type is float)
        held_outputs = tuple(v.name for v in self.variables if v.causality == "output" and v.type is float)
        self._shim_methods = (self._shim_refresh, self._shim_step)  # borrowed by the shim
        attached = _shared.attach(self.modelName, self.resources, [vr_of[n] for n in held_inputs],
                                  [vr_of[n] for n in held_outputs], *self._shim_methods)
        if attached is None:
            return
        self._held_inputs, self._held_outputs = held_inputs, held_outputs
        self._held_names = held_inputs + held_outputs
        self._shared_header, self._shared_values = attached
        # struct and itemgetter: a third of the time of ctypes slices and list comprehensions
        self._held_inputs_struct = struct.Struct(f"{len(held_inputs)}d")
        self._held_outputs_struct = struct.Struct(f"{len(held_outputs)}d")
        self._held_all_struct = struct.Struct(f"{len(self._held_names)}d")
        self._outputs_offset = 8 * len(held_inputs)
        self._held_outputs_of = _tuple_getter(held_outputs)
        self._held_all_of = _tuple_getter(self._held_names)
        self._fast_lane = (type(self).compute_outputs_in_order is not None and not self._dynamic
                           and held_inputs == self._input_names and held_outputs == self._output_order)
        self._publish()

    def _pull_inputs(self):
        """Take the inputs the shim set since the slave last saw them (they invalidate the outputs),
        and the outputs the fast lane computed."""
        header = self._shared_header
        if header is None:
            return
        if self._dict_behind:
            self._dict_behind = False
            self._values.update(zip(self._held_names, self._held_all_struct.unpack_from(self._shared_values)))
        if header.inputs_changed:
            header.inputs_changed = 0
            self._values.update(zip(self._held_inputs, self._held_inputs_struct.unpack_from(self._shared_values)))
            self._outputs_valid = False

    def _publish(self):
        """Write every held value and whether the outputs are current into the shim's buffer."""
        header = self._shared_header
        if header is not None:
            self._held_all_struct.pack_into(self._shared_values, 0, *self._held_all_of(self._values))
            header.outputs_current = 1 if self._outputs_valid else 0

    def _publish_outputs(self):
        self._held_outputs_struct.pack_into(self._shared_values, self._outputs_offset,
                                            *self._held_outputs_of(self._values))
        self._shared_header.outputs_current = 1 if self._outputs_valid else 0

    def _shim_code(self, failed: bool) -> int:
        return (1 if failed else 0) | (2 if self.log_queue else 0)

    def _fast_lane_open(self) -> bool:
        """The fast lane applies: an algebraic slave whose inputs and outputs are all held, with its
        parameters applied, its model built and its last computation fine."""
        return self._fast_lane and not self._params_dirty and self._model is not None and self._problem is None

    def _fast_outputs(self, t) -> bool:
        """The fast lane: outputs of the held inputs from buffer to buffer through
        :meth:`compute_outputs_in_order` (where :meth:`_fast_lane_open`).  False: nothing was changed
        (the lane closed, non-finite inputs, an exception), the general path then computes again and
        reports as it always did."""
        if not self._fast_lane_open():
            return False
        buffer = self._shared_values
        x = self._held_inputs_struct.unpack_from(buffer)
        if not math.isfinite(sum(x)):
            return False
        try:
            out = self.compute_outputs_in_order(self._model, x, t)
            if len(out) != len(self._held_outputs):
                return False
            self._held_outputs_struct.pack_into(buffer, self._outputs_offset, *out)
        except Exception:
            return False
        header = self._shared_header
        header.inputs_changed = 0
        header.outputs_current = 1
        self._outputs_valid = True
        self._dict_behind = True
        return True

    def _shim_refresh(self) -> int:
        """The shim's fmi2GetReal of outputs that are not current: what :meth:`get_real` does."""
        if self._fast_outputs(self._time):
            return self._shim_code(False)
        try:
            self._pull_inputs()
            self._ensure_outputs()
            self._publish_outputs()
        except Exception as e:
            self.log(f"computing the outputs failed: {type(e).__name__}: {e}", Fmi2Status.error)
        return self._shim_code(False)

    def _shim_step(self) -> int:
        """The shim's fmi2DoStep: :meth:`do_step` at the time and step the shim wrote."""
        header = self._shared_header
        if self._fast_lane_open():
            t = header.time
            if (self._outputs_valid and not header.inputs_changed) or self._fast_outputs(t):
                self._time = t + header.step  # what the general path does for an algebraic slave
                return self._shim_code(False)
        ok = False
        try:
            self._pull_inputs()
            ok = self._do_step(header.time, header.step)
            self._publish_outputs()
        except Exception as e:
            self.log(f"fmi2DoStep failed: {type(e).__name__}: {e}", Fmi2Status.error)
            ok = False
        return self._shim_code(not ok)

    # ------------------------------------------------------------------ variables
    def _register(self, v: Variable):
        name = v.name
        kwargs = dict(causality=_CAUSALITY[v.causality], description=v.description,
                      variability=_VARIABILITY[v.variability])
        if v.causality == "output":
            getter = lambda: self._get_output(name)  # noqa: E731
            setter = None
        else:
            getter = lambda: self._values[name]  # noqa: E731
            setter = lambda value: self._set_value(name, value)  # noqa: E731
            if v.causality == "parameter":
                kwargs["initial"] = Fmi2Initial.exact
        self.register_variable(_PY_TYPE[v.type](name, getter=getter, setter=setter, **kwargs))

    def _set_value(self, name, value):
        v = self._by_name[name]
        self._values[name] = v.type(value)
        self._outputs_valid = False
        if name in self._parameter_names:
            self._params_dirty = True

    def _ensure_outputs(self):
        """Compute the outputs if an input or parameter changed since (warn once if that failed)."""
        if not self._outputs_valid:
            self._refresh()
            if self._problem is not None:
                status, msg = self._problem
                # the doStep that follows reports the failure with its status
                self.log(f"{msg}; outputs are NaN", Fmi2Status.warning)

    def _get_output(self, name):
        self._ensure_outputs()
        return self._values[name]

    def parameters(self) -> dict:
        return {v.name: self._values[v.name] for v in self.variables if v.causality == "parameter"}

    def inputs(self) -> dict:
        values = self._values
        return {name: values[name] for name in self._input_names}

    # ------------------------------------------------------------------ hooks
    def build_model(self, p: Mapping[str, Any]):  # pragma: no cover - abstract
        raise NotImplementedError

    def compute_outputs(self, model, u: Mapping[str, Any], t: float) -> Mapping[str, Any]:  # pragma: no cover
        raise NotImplementedError

    #: optional, algebraic slaves: ``compute_outputs_in_order(model, x, t)`` with ``x`` the inputs as a
    #: tuple in their declared order, returning the outputs as a tuple in theirs (what
    #: ``compute_outputs`` returns for them); the shim's fast lane when every input and output is a Real
    compute_outputs_in_order = None

    def advance(self, model, u: Mapping[str, Any], t: float, dt: float) -> None:
        """Integrate internal state over [t, t+dt] (algebraic models: nothing)."""

    def save_model_state(self, model):
        """Snapshot of the model's internal state (default: the whole object, deep-copied)."""
        get_state = getattr(model, "get_state", None)
        if callable(get_state) and callable(getattr(model, "set_state", None)):
            return ("state", copy.deepcopy(get_state()))
        return ("object", copy.deepcopy(model))

    def restore_model_state(self, model, saved):
        """Return the model with ``saved`` (from :meth:`save_model_state`) restored."""
        kind, data = saved
        if kind == "object":
            return copy.deepcopy(data)
        model.set_state(copy.deepcopy(data))
        return model

    # ------------------------------------------------------------------ core logic
    def _check_finite(self, kind: str, values: Mapping[str, Any]) -> str | None:
        try:  # fast path: a finite sum means every (numeric) value is finite
            if math.isfinite(sum(values.values())):
                return None
        except TypeError:  # strings among the values
            pass
        for name, value in values.items():
            if isinstance(value, float) and not math.isfinite(value):
                return f"{kind} {name} = {value!r} is not finite"
        return None

    def _ensure_model(self) -> bool:
        """Build the model if needed; on invalid parameters set ``_problem`` (error)."""
        if self._model is not None and not self._params_dirty:
            return True
        params = self.parameters()
        if self._model is not None and params == self._model_params:
            self._params_dirty = False
            return True
        msg = self._check_finite("parameter", params)
        if msg is None:
            try:
                model = self.build_model(params)
            except ValueError as e:
                msg = f"invalid parameter: {e} (parameters: {_describe(params)})"
            except Exception as e:  # a bug in the core: report, never raise into pythonfmu
                msg = f"building the model failed: {type(e).__name__}: {e}\n{traceback.format_exc()}"
            else:
                old, self._model, self._model_params = self._model, model, params
                self._params_dirty = False
                if old is not None:
                    self.on_rebuild(old, model)
                return True
        self._problem = (Fmi2Status.error, msg)
        self._set_outputs_nan()
        self._outputs_valid = True
        return False

    def on_rebuild(self, old_model, new_model) -> None:
        """Called when a tunable parameter change rebuilt the model (carry state over here)."""

    def _set_outputs_nan(self):
        for v in self.variables:
            if v.causality == "output" and v.type is float:
                self._values[v.name] = math.nan

    def _refresh(self) -> bool:
        """Compute outputs for the current inputs/parameters; True on success."""
        self._problem = None
        if not self._ensure_model():
            return False
        u = self.inputs()
        msg = self._check_finite("input", u)
        if msg is None:
            try:
                out = self.compute_outputs(self._model, u, self._time)
            except ValueError as e:
                msg = f"bad input: {e} (inputs: {_describe(u)})"
            except Exception as e:
                msg = f"computing outputs failed: {type(e).__name__}: {e}\n{traceback.format_exc()}"
                self._problem = (Fmi2Status.error, msg)
                self._set_outputs_nan()
                self._outputs_valid = True
                return False
            else:
                if isinstance(out, tuple):  # all outputs in declared order
                    if len(out) != len(self._output_order):
                        raise RuntimeError(f"compute_outputs returned {len(out)} values for "
                                           f"{len(self._output_order)} outputs {list(self._output_order)}")
                    pairs = zip(self._output_order, out)
                else:
                    pairs = out.items()
                values = self._values
                if self._outputs_all_real:  # get_real converts with float() on the way out
                    values.update(pairs)
                else:
                    types = self._output_types
                    for name, value in pairs:
                        values[name] = types[name](value)
                self._outputs_valid = True
                return True
        self._problem = (Fmi2Status.discard, msg)
        self._set_outputs_nan()
        self._outputs_valid = True
        return False

    def _report(self, where: str) -> None:
        status, msg = self._problem
        self.log(f"{where}: {msg}", status)

    # ------------------------------------------------------------------ FMI entry points
    @_synced
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)

    @_synced
    def exit_initialization_mode(self):
        try:
            self._initialized = True
            if not self._refresh():
                status, _ = self._problem
                if status == Fmi2Status.error:
                    self._report("fmi2ExitInitializationMode")
                else:  # bad initial inputs may still be changed before the first step
                    self.log(f"fmi2ExitInitializationMode: {self._problem[1]}", Fmi2Status.warning)
        except Exception as e:
            self.log(f"fmi2ExitInitializationMode failed: {type(e).__name__}: {e}", Fmi2Status.error)

    def _do_step(self, current_time, step_size):
        try:
            self._time = float(current_time)
            if not self._ensure_model():
                self._report(f"fmi2DoStep at t={current_time!r}")
                return False
            if not self._outputs_valid or self._problem is not None:
                self._refresh()
                if self._problem is not None:
                    self._report(f"fmi2DoStep at t={current_time!r}")
                    return False
            if not self._dynamic:  # algebraic: outputs are current, nothing to integrate
                self._time = float(current_time) + float(step_size)
                return True
            u = self.inputs()
            try:
                self.advance(self._model, u, float(current_time), float(step_size))
            except ValueError as e:
                self._problem = (Fmi2Status.discard, f"bad input: {e} (inputs: {_describe(u)})")
                self._report(f"fmi2DoStep at t={current_time!r}")
                return False
            self._time = float(current_time) + float(step_size)
            if self._dynamic:  # outputs change with the state
                self._outputs_valid = False
                if not self._refresh():
                    self._report(f"fmi2DoStep at t={current_time!r}")
                    return False
            return True
        except Exception as e:
            self.log(f"fmi2DoStep failed: {type(e).__name__}: {e}\n{traceback.format_exc()}", Fmi2Status.error)
            return False

    do_step = _synced(_do_step)

    # getters/setters: never let an exception reach pythonfmu (fatal + freed instance)
    def _guard_get(self, method, vrs, fill):
        try:
            return method(self, vrs)
        except Exception as e:
            self.log(f"get of value references {list(vrs)} failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return [fill] * len(vrs)

    def _guard_set(self, method, vrs, values):
        try:
            method(self, vrs, values)
        except Exception as e:
            self.log(f"set of value references {list(vrs)} to {list(values)} failed: {type(e).__name__}: {e}",
                     Fmi2Status.error)

    @_synced
    def get_real(self, vrs):
        try:
            names = [self._real_names[vr] for vr in vrs]
        except (KeyError, TypeError):  # not a Real: pythonfmu's path names the value reference
            return self._guard_get(Fmi2Slave.get_real, vrs, math.nan)
        try:
            if not self._outputs_valid:
                for name in names:
                    if name in self._output_names:
                        self._ensure_outputs()  # refresh once (and log a failure once)
                        break
            values = self._values
            return [float(values[name]) for name in names]
        except Exception as e:
            self.log(f"get of value references {list(vrs)} failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return [math.nan] * len(vrs)

    @_synced
    def get_integer(self, vrs):
        return self._guard_get(Fmi2Slave.get_integer, vrs, 0)

    @_synced
    def get_boolean(self, vrs):
        return self._guard_get(Fmi2Slave.get_boolean, vrs, False)

    @_synced
    def get_string(self, vrs):
        return self._guard_get(Fmi2Slave.get_string, vrs, "")

    @_synced
    def set_real(self, vrs, values):
        settable = self._real_settable
        if not settable.keys() >= set(vrs):  # outputs or other types: pythonfmu's path reports them
            return self._guard_set(Fmi2Slave.set_real, vrs, values)
        try:
            stored = self._values
            for vr, value in zip(vrs, values):
                stored[settable[vr]] = float(value)
            self._outputs_valid = False
            if not self._params_dirty and not self._real_parameter_vrs.isdisjoint(vrs):
                self._params_dirty = True
        except Exception as e:
            self.log(f"set of value references {list(vrs)} to {list(values)} failed: {type(e).__name__}: {e}",
                     Fmi2Status.error)

    @_synced
    def set_integer(self, vrs, values):
        self._guard_set(Fmi2Slave.set_integer, vrs, values)

    @_synced
    def set_boolean(self, vrs, values):
        self._guard_set(Fmi2Slave.set_boolean, vrs, values)

    @_synced
    def set_string(self, vrs, values):
        self._guard_set(Fmi2Slave.set_string, vrs, values)

    # ------------------------------------------------------------------ FMU state
    # pythonfmu's C wrapper keeps the object returned by _get_fmu_state as the
    # fmi2FMUstate (a new reference, freed by fmi2FreeFMUstate), passes it back
    # unchanged to _set_fmu_state, and calls the *class* attributes
    # _fmu_state_to_bytes / _fmu_state_from_bytes for (de)serialisation.
    @_synced
    def _get_fmu_state(self):
        try:
            state = {
                "format": STATE_FORMAT,
                "model_name": self.modelName,
                "build_id": type(self).build_id,
                "values": dict(self._values),
                "time": self._time,
                "outputs_valid": self._outputs_valid,
                "problem": self._problem,
                "initialized": self._initialized,
                "model_params": dict(self._model_params) if self._model_params is not None else None,
                "model": self.save_model_state(self._model) if self._model is not None else None,
            }
            # no deepcopy of the whole: the values are scalars, the dicts are new and save_model_state
            # copies the model's state (a deepcopy of the ~60 scalars cost as much as the model's state)
            return state
        except Exception as e:
            self.log(f"fmi2GetFMUstate failed: {type(e).__name__}: {e}", Fmi2Status.error)
            return {"format": "invalid", "reason": f"fmi2GetFMUstate failed: {e}"}

    @_synced
    def _set_fmu_state(self, state):
        try:
            if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
                reason = state.get("reason", "unknown format") if isinstance(state, dict) else type(state).__name__
                self.log(f"fmi2SetFMUstate: not a valid state of this FMU ({reason})", Fmi2Status.error)
                return
            if state["model_name"] != self.modelName or state["build_id"] != type(self).build_id:
                self.log(f"fmi2SetFMUstate: state of {state['model_name']} build {state['build_id']} given to "
                         f"{self.modelName} build {type(self).build_id}", Fmi2Status.error)
                return
            # the importer may restore the same state again: restore_model_state copies the model's
            # state, the values are scalars, the parameters are copied here
            self._values.update(state["values"])
            self._params_dirty = True
            self._time = state["time"]
            self._initialized = state["initialized"]
            saved_params, saved_model = state["model_params"], state["model"]
            saved_params = dict(saved_params) if saved_params is not None else None
            if saved_model is None:
                self._model, self._model_params = None, None
            else:
                kind = saved_model[0]
                if kind == "object":
                    self._model = self.restore_model_state(None, saved_model)
                else:
                    if self._model is None or self._model_params != saved_params:
                        self._model = self.build_model(saved_params)
                    self._model = self.restore_model_state(self._model, saved_model)
                self._model_params = saved_params
            self._outputs_valid = state["outputs_valid"]
            self._problem = state["problem"]
        except Exception as e:
            self.log(f"fmi2SetFMUstate failed: {type(e).__name__}: {e}", Fmi2Status.error)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        try:
            return pickle.loads(data)
        except Exception as e:
            return {"format": "invalid", "reason": f"cannot deserialize FMU state: {type(e).__name__}: {e}"}


def _describe(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in values.items())


def interface_table(cls) -> Sequence[Variable]:
    """The declared variables of a slave class (used by the builder)."""
    return cls.variables
