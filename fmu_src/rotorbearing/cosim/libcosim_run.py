"""Run the rotor + two bearings system in libcosim (OSP, via libcosimpy): a non-fmpy FMI importer.

Two ways, same result (tested):

* :func:`run_libcosim` -- programmatic: ``add_local_slave`` per component, start values with
  ``real/integer/boolean/string_initial_value``, ``connect_real_variables`` for every coupling of
  the :class:`~.ssp.SystemSpec`;
* :func:`run_libcosim_ssp` -- from the SSP archive written by :mod:`.ssp`
  (``CosimExecution.from_ssp_file``; step from the OSP annotation unless given).

libcosim's master is fixed-step and Jacobi-type: every slave steps from the values of the
previous communication point, then the outputs are transferred.  So at ``t_n`` the rotor gets
the bearing's ``F, K, D`` evaluated at the journal state of ``t_{n-1}`` (one step older than with
the fmpy Gauss-Seidel master, where the algebraic bearing is evaluated at the rotor's current
output).  The rotor FMU integrates ``F0 - K (r - r0) - D (v - v0)`` exactly over the step, so
the coupling stays stable; the lag is a first-order error, ``O(h)``, of order ``K v h``.

Positions are recorded after every step with a last-value observer: times ``h, 2h, ..., N h``
(the start state is the spec's equilibrium).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .ssp import SystemSpec

__all__ = ["DEFAULT_OBSERVED", "CosimResult", "run_libcosim", "run_libcosim_ssp", "libcosim_available"]

#: (component, variable) recorded by default: journal and disk positions
DEFAULT_OBSERVED = (("rotor", "r1_x"), ("rotor", "r1_y"), ("rotor", "r2_x"), ("rotor", "r2_y"),
                    ("rotor", "disk_x"), ("rotor", "disk_y"),
                    ("bearing_1", "F_x"), ("bearing_1", "F_y"), ("bearing_2", "F_x"), ("bearing_2", "F_y"))


def libcosim_available() -> bool:
    try:
        import libcosimpy.CosimExecution  # noqa: F401
    except Exception:
        return False
    return True


@dataclass
class CosimResult:
    """Time series of a co-simulation: ``values["rotor.r1_x"]`` etc. at ``time``."""

    time: np.ndarray
    values: dict
    step_size: float
    importer: str
    info: dict = field(default_factory=dict)

    def __getitem__(self, name) -> np.ndarray:
        return self.values[name]

    def journal(self, k: int = 1) -> np.ndarray:
        """(N, 2) positions of journal ``k``."""
        return np.column_stack([self.values[f"rotor.r{k}_x"], self.values[f"rotor.r{k}_y"]])

    def disk(self) -> np.ndarray:
        return np.column_stack([self.values["rotor.disk_x"], self.values["rotor.disk_y"]])


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _quiet():
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)


def _variables(ex, index) -> dict:
    """name -> (reference, CosimVariableType value) of one slave."""
    return {v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(slave_index=index)}


def _run(ex, indices: dict, observed, step_size: float, stop_time: float, importer: str, info=None) -> CosimResult:
    from libcosimpy.CosimObserver import CosimObserver

    obs = CosimObserver.create_last_value()
    assert ex.add_observer(observer=obs)
    refs = {}
    for comp, var in observed:
        names = _variables(ex, indices[comp])
        if var not in names:
            raise KeyError(f"{comp} has no variable {var!r}")
        refs.setdefault(comp, []).append((var, names[var][0]))
    n = int(round(stop_time / step_size))
    if n < 1 or abs(n * step_size - stop_time) > 1e-9 * max(stop_time, 1.0):
        raise ValueError(f"stop_time {stop_time} is not a whole number of steps of {step_size}")
    data = {f"{c}.{v}": np.empty(n) for c, v in observed}
    for i in range(n):
        if not ex.step(step_count=1):
            raise RuntimeError(f"libcosim step {i + 1} (t = {i * step_size:.6g} s) failed")
        for comp, pairs in refs.items():
            vals = obs.last_real_values(slave_index=indices[comp], variable_references=[r for _, r in pairs])
            for (var, _), x in zip(pairs, vals):
                data[f"{comp}.{var}"][i] = x
    return CosimResult(time=step_size * np.arange(1, n + 1), values=data, step_size=step_size,
                       importer=importer, info=dict(info or {}))


def run_libcosim(spec: SystemSpec, *, step_size: float | None = None, stop_time: float | None = None,
                 observed=DEFAULT_OBSERVED, quiet: bool = True) -> CosimResult:
    """Set up the system programmatically in libcosim and run it (fixed step ``step_size``)."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave

    if quiet:
        _quiet()
    h = spec.step_size if step_size is None else float(step_size)
    stop = spec.stop_time if stop_time is None else float(stop_time)
    ex = CosimExecution.from_step_size(step_size=_ns(h))
    indices = {}
    for comp, path in spec.components.items():
        if not Path(path).exists():
            raise FileNotFoundError(path)
        indices[comp] = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(path), instance_name=comp))
    for comp, params in spec.parameters.items():
        names = _variables(ex, indices[comp])
        for name, value in params.items():
            ref, typ = names[name]
            if typ == CosimVariableType.REAL.value:
                ok = ex.real_initial_value(slave_index=indices[comp], variable_reference=ref, value=float(value))
            elif typ == CosimVariableType.INTEGER.value:
                ok = ex.integer_initial_value(slave_index=indices[comp], variable_reference=ref, value=int(value))
            elif typ == CosimVariableType.STRING.value:
                ok = ex.string_initial_value(slave_index=indices[comp], variable_reference=ref, value=str(value))
            else:
                ok = ex.boolean_initial_value(slave_index=indices[comp], variable_reference=ref, value=bool(value))
            if not ok:
                raise RuntimeError(f"libcosim refused the start value {comp}.{name} = {value!r}")
    for sc, sv, ec, ev in spec.connections:
        rc = ex.connect_real_variables(indices[sc], _variables(ex, indices[sc])[sv][0],
                                       indices[ec], _variables(ex, indices[ec])[ev][0])
        if rc != 0:  # libcosimc return code (0 = success), not a bool
            raise RuntimeError(f"libcosim refused the connection {sc}.{sv} -> {ec}.{ev}")
    return _run(ex, indices, observed, h, stop, "libcosim", dict(setup="programmatic"))


def run_libcosim_ssp(ssp_path, *, step_size: float | None = None, stop_time: float | None = None,
                     observed=DEFAULT_OBSERVED, quiet: bool = True) -> CosimResult:
    """Load the SSP (``.ssp`` archive, a directory with SystemStructure.ssd, or the .ssd) and run it."""
    from libcosimpy.CosimExecution import CosimExecution

    from .ssp import read_ssp

    if quiet:
        _quiet()
    ssp_path = Path(ssp_path)
    spec = read_ssp(ssp_path)
    h = step_size if step_size is not None else spec.step_size
    stop = stop_time if stop_time is not None else spec.stop_time
    if h is None or stop is None:
        raise ValueError("give step_size and stop_time (no DefaultExperiment read)")
    ex = (CosimExecution.from_ssp_file(ssp_path=str(ssp_path)) if step_size is None
          else CosimExecution.from_ssp_file(ssp_path=str(ssp_path), step_size=_ns(h)))
    indices = {info.name.decode(): info.index for info in ex.slave_infos()}
    return _run(ex, indices, observed, float(h), float(stop), "libcosim", dict(setup="ssp", ssp=str(ssp_path)))
