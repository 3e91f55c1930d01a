"""SSP 1.0 export of the coupled rotor-bearing system: ``models/RotorBearingSystem.ssp``.

The archive holds ``SystemStructure.ssd`` at its root and the FMUs under ``resources/``:

* components ``rotor`` (LavalRotor.fmu or ElasticRotor.fmu), ``bearing_1`` and ``bearing_2``
  (two instances of JournalBearing.fmu);
* connections ``rotor.r{k}_x/r{k}_y/v{k}_x/v{k}_y -> bearing_k.r_x/r_y/v_x/v_y`` and
  ``bearing_k.F_*/K_*/D_* -> rotor.F{k}_*/K{k}_*/D{k}_*``;
* one inline ``ssv:ParameterSet`` per component (``ssd:ParameterBindings/ssd:ParameterBinding/
  ssd:ParameterValues``): the rig's bearing geometry and oil, each bearing's ``z_offset`` =
  ``rig.bearing_axial_positions_m[k]``, the speed ``omega`` and the misalignment ``a_x, a_y``
  (constant inputs set as start values), the rotor parameters, the unbalance, the fluid model
  and the rotor's initial state = the static equilibrium (:func:`core_equilibrium`), also
  given to the bearings as start values of their journal-state inputs;
* ``ssd:DefaultExperiment`` with the OSP annotation ``osp:FixedStepAlgorithm baseStepSize``
  (libcosim's SSP parser takes the master step from there).

The system itself (FMUs, parameters, constant inputs, connections) is taken from the shared
:class:`~.system.CosimSystem` that the fmpy masters (:mod:`.masters`) run, so the SSP and the
masters describe the same system (bearings renamed ``bearing_k`` here).  Unlike
``CosimSystem.write_ssp`` this file declares connectors only for connected/observed variables
(fmpy.ssp would overwrite unconnected input connectors with 0), sets the constant inputs as
parameter values, the equilibrium start, and the DefaultExperiment/OSP step that libcosim needs.

Loadable by libcosim (``CosimExecution.from_ssp_file(path)`` accepts the ``.ssp`` archive, a
directory holding ``SystemStructure.ssd`` or the ``.ssd`` file itself) and by ``fmpy.ssp``
(validates against the SSP 1.0 schema; see :func:`fmpy_ssp_parameter_set`).
"""
from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from ..rig import TABLE_1, RigParameters

__all__ = ["PAPER_MISALIGNMENT_M", "ROTOR_MODELS", "SystemSpec", "system_spec", "spec_from_system", "make_system",
           "core_equilibrium", "connections", "ssd_xml", "write_ssp", "write_system_ssp", "read_ssd_summary",
           "fmpy_ssp_parameter_set", "NS"]

#: the paper's misalignment a = [-0.15 mm, 0.07 mm] (section 5, Fig. 6)
PAPER_MISALIGNMENT_M = (-0.15e-3, 0.07e-3)
ROTOR_MODELS = ("LavalRotor", "ElasticRotor")
BEARING_MODEL = "JournalBearing"
SSP_NAME = "RotorBearingSystem"

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)

_IJ = ("xx", "xy", "yx", "yy")
#: journal state: rotor output pattern -> bearing input
_STATE = (("r{k}_x", "r_x"), ("r{k}_y", "r_y"), ("v{k}_x", "v_x"), ("v{k}_y", "v_y"))
#: bearing output -> rotor input pattern
_FORCE = (("F_x", "F{k}_x"), ("F_y", "F{k}_y")) + tuple((f"K_{ij}", f"K{{k}}_{ij}") for ij in _IJ) \
    + tuple((f"D_{ij}", f"D{{k}}_{ij}") for ij in _IJ)
#: rotor outputs worth observing (not connected)
ROTOR_OBSERVED = ("disk_x", "disk_y", "disk_v_x", "disk_v_y")


def connections(n_bearings: int = 2) -> list[tuple[str, str, str, str]]:
    """(start component, start variable, end component, end variable) of every coupling."""
    out = []
    for k in range(1, n_bearings + 1):
        b = f"bearing_{k}"
        out += [("rotor", r.format(k=k), b, bi) for r, bi in _STATE]
        out += [(b, bo, "rotor", ri.format(k=k)) for bo, ri in _FORCE]
    return out


@dataclass
class SystemSpec:
    """Everything a master needs: FMU per component, start values, connections, experiment."""

    rotor_model: str
    components: dict  # name -> model name (FMU file stem)
    parameters: dict  # component -> {variable: value} (float, int or str)
    connections: list  # (start comp, start var, end comp, end var)
    step_size: float
    stop_time: float
    start_time: float = 0.0
    equilibrium: object = None  # models.EquilibriumResult of the start state
    info: dict = field(default_factory=dict)

    def fmu_paths(self, models_dir) -> dict:
        return {c: Path(models_dir) / f"{m}.fmu" for c, m in self.components.items()}


def bearing_instance(k: int) -> str:
    """SSP / libcosim instance name of bearing k (1-based)."""
    return f"bearing_{k}"


def core_equilibrium(system):
    """Static equilibrium of a :class:`~.system.CosimSystem` with the core models
    (:func:`..models.equilibrium`: Newton on ``C q = sum T_k^T F_k``; same rotor and bearing
    parameters as the FMUs get)."""
    from ..bearing import JournalBearing
    from ..models import RotorBearingSystem, equilibrium

    bearings = [JournalBearing(**system.bearing_parameters(k)) for k in range(len(system.bearing_names()))]
    return equilibrium(RotorBearingSystem(system.core_rotor(), bearings, system.misalignment_m, system.omega))


def spec_from_system(system, q0=None, qd0=None, *, step_size: float = 1e-4, stop_time: float = 0.3,
                     unbalance_kg_m: float | None = None) -> SystemSpec:
    """The :class:`SystemSpec` of R's shared :class:`~.system.CosimSystem` (same parameters,
    constant inputs and connections as the fmpy masters use), started at ``q0`` (default: the
    static equilibrium, :func:`core_equilibrium`).  Bearings are renamed ``bearing_k``."""
    eq = None
    if q0 is None:
        eq = core_equilibrium(system)
        q0 = eq.q
    q0 = np.asarray(q0, dtype=float)
    rename = {b: bearing_instance(k) for k, b in enumerate(system.bearing_names(), start=1)}
    rename["rotor"] = "rotor"
    params, consts = system.parameters(), system.constant_inputs()
    out = {}
    for inst, model in system.components().items():
        out[rename[inst]] = {**params[inst], **consts.get(inst, {})}
    out["rotor"].update(system.initial_state_parameters(q0, qd0))
    if unbalance_kg_m is not None:
        out["rotor"]["unbalance_kg_m"] = float(unbalance_kg_m)
    # start values of the connected journal-state inputs: libcosim evaluates the bearings in
    # initialisation mode before the rotor's outputs arrive, and the FMU's default r would lie
    # outside the clearance for a large misalignment (NaN outputs)
    rotor = system.core_rotor()
    qd = np.zeros_like(q0) if qd0 is None else np.asarray(qd0, dtype=float)
    for k, T in enumerate(rotor.bearing_ports, start=1):
        r, v = T @ q0, T @ qd
        out[bearing_instance(k)].update(r_x=float(r[0]), r_y=float(r[1]), v_x=float(v[0]), v_y=float(v[1]))
    for inst, p in out.items():  # plain Python scalars (ints stay ints: Integer parameters)
        for name, v in p.items():
            p[name] = v if isinstance(v, (str, int)) and not isinstance(v, bool) else float(v)
    comps = {rename[i]: m for i, m in system.components().items()}
    cons = [(rename[a], x, rename[b], y) for a, x, b, y in system.connections()]
    return SystemSpec(rotor_model=system.components()["rotor"], components=comps, parameters=out,
                      connections=cons, step_size=float(step_size), stop_time=float(stop_time), equilibrium=eq,
                      info=dict(model=system.model_name, speed_rps=system.omega / (2 * math.pi),
                                misalignment_m=list(system.misalignment_m), fluid_model=system.fluid_model,
                                q0=q0.tolist()))


def make_system(rotor_model: str = "LavalRotor", rig: RigParameters = TABLE_1, *,
                misalignment_m=PAPER_MISALIGNMENT_M, speed_rps: float | None = None,
                fluid_model: str = "nonlinear", models_dir="models", n_modes: int = 12, tilt_rad=(0.0, 0.0),
                unbalance: bool = True, **bearing_options):
    """R's :class:`~.system.CosimSystem` for the rig (``rotor_model`` "LavalRotor"/"ElasticRotor")."""
    from .system import CosimSystem

    names = {"LavalRotor": "laval", "ElasticRotor": "elastic", "laval": "laval", "elastic": "elastic"}
    if rotor_model not in names:
        raise ValueError(f"rotor_model must be one of {ROTOR_MODELS}, got {rotor_model!r}")
    return CosimSystem(rig=rig, rotor=names[rotor_model], fluid_model=fluid_model,
                       misalignment_m=tuple(misalignment_m), tilt_rad=tuple(tilt_rad), speed_rps=speed_rps,
                       unbalance=unbalance, models_dir=models_dir, n_modes=n_modes,
                       bearing_options=dict(bearing_options))


def system_spec(rotor_model: str = "LavalRotor", rig: RigParameters = TABLE_1, *,
                misalignment_m=PAPER_MISALIGNMENT_M, speed_rps: float | None = None,
                fluid_model: str = "nonlinear", unbalance_kg_m: float | None = None,
                step_size: float = 1e-4, stop_time: float = 0.3, n_modes: int = 12, tilt_rad=(0.0, 0.0),
                q0=None, models_dir="models", **bearing_options) -> SystemSpec:
    """The rotor + two bearings system of the rig, started at the static equilibrium."""
    system = make_system(rotor_model, rig, misalignment_m=misalignment_m, speed_rps=speed_rps,
                         fluid_model=fluid_model, models_dir=models_dir, n_modes=n_modes, tilt_rad=tilt_rad,
                         **bearing_options)
    return spec_from_system(system, q0, step_size=step_size, stop_time=stop_time, unbalance_kg_m=unbalance_kg_m)


# ----------------------------------------------------------------------------- model descriptions
def _fmu_variables(fmu_path) -> dict:
    """name -> (causality, type) from the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    out = {}
    for sv in root.iter("ScalarVariable"):
        typ = next(ch.tag for ch in sv if ch.tag in ("Real", "Integer", "Boolean", "String", "Enumeration"))
        out[sv.get("name")] = (sv.get("causality", "local"), typ)
    return out


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _value_element(parent, value, typ):
    if typ == "String":
        ET.SubElement(parent, _q("ssv", "String"), value=str(value))
    elif typ == "Integer":
        ET.SubElement(parent, _q("ssv", "Integer"), value=str(int(value)))
    elif typ == "Boolean":
        ET.SubElement(parent, _q("ssv", "Boolean"), value="true" if value else "false")
    else:
        ET.SubElement(parent, _q("ssv", "Real"), value=repr(float(value)))


def ssd_xml(spec: SystemSpec, models_dir) -> bytes:
    """SystemStructure.ssd for ``spec``; variable names and types checked against the built FMUs."""
    paths = spec.fmu_paths(models_dir)
    variables = {c: _fmu_variables(p) for c, p in paths.items()}
    connected = {c: {} for c in spec.components}
    for sc, sv, ec, ev in spec.connections:
        for comp, var, kind in ((sc, sv, "output"), (ec, ev, "input")):
            causality, typ = variables[comp].get(var, (None, None))
            if causality != kind:
                raise ValueError(f"{comp}.{var}: expected an {kind} of {spec.components[comp]}.fmu, "
                                 f"found causality {causality!r}")
            connected[comp][var] = (kind, typ)
    for var in ROTOR_OBSERVED:
        if var in variables["rotor"]:
            connected["rotor"].setdefault(var, ("output", variables["rotor"][var][1]))

    root = ET.Element(_q("ssd", "SystemStructureDescription"), name=SSP_NAME, version="1.0",
                      generationTool="rotorbearing.cosim.ssp")
    system = ET.SubElement(root, _q("ssd", "System"), name=SSP_NAME,
                           description=f"{spec.rotor_model} in two JournalBearing FMUs (rotorbearing)")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp, model in spec.components.items():
        el = ET.SubElement(elements, _q("ssd", "Component"), name=comp, source=f"resources/{model}.fmu",
                           type="application/x-fmu-sharedlibrary")
        cons = ET.SubElement(el, _q("ssd", "Connectors"))
        for var, (kind, typ) in connected[comp].items():
            c = ET.SubElement(cons, _q("ssd", "Connector"), name=var, kind=kind)
            ET.SubElement(c, _q("ssc", typ))
        bindings = ET.SubElement(el, _q("ssd", "ParameterBindings"))
        pv = ET.SubElement(ET.SubElement(bindings, _q("ssd", "ParameterBinding")), _q("ssd", "ParameterValues"))
        pset = ET.SubElement(pv, _q("ssv", "ParameterSet"), version="1.0", name=f"{comp}_parameters")
        plist = ET.SubElement(pset, _q("ssv", "Parameters"))
        for name, value in spec.parameters[comp].items():
            causality, typ = variables[comp].get(name, (None, None))
            if causality not in ("parameter", "input"):
                raise ValueError(f"{comp}.{name} is not a parameter/input of {model}.fmu (causality {causality!r})")
            _value_element(ET.SubElement(plist, _q("ssv", "Parameter"), name=name), value, typ)
    conns = ET.SubElement(system, _q("ssd", "Connections"))
    for sc, sv, ec, ev in spec.connections:
        ET.SubElement(conns, _q("ssd", "Connection"), startElement=sc, startConnector=sv, endElement=ec,
                      endConnector=ev)
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(spec.start_time),
                       stopTime=repr(spec.stop_time))
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type="com.opensimulationplatform")
    alg = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(spec.step_size))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def write_ssp(path, models_dir, spec: SystemSpec | None = None, **spec_kwargs) -> Path:
    """Write the SSP archive ``path`` (FMUs copied from ``models_dir`` into ``resources/``)."""
    spec = system_spec(**spec_kwargs) if spec is None else spec
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    xml = ssd_xml(spec, models_dir)
    part = path.with_name(f".{path.name}.part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", xml)
        for model in sorted(set(spec.components.values())):
            z.write(Path(models_dir) / f"{model}.fmu", f"resources/{model}.fmu")
    part.replace(path)
    return path


def write_system_ssp(out_dir="models", rotor_model: str = "LavalRotor", verbose: bool = True, **spec_kwargs) -> Path:
    """Write ``<out_dir>/RotorBearingSystem.ssp`` from the FMUs already built in ``out_dir``."""
    path = write_ssp(Path(out_dir) / f"{SSP_NAME}.ssp", out_dir, rotor_model=rotor_model, **spec_kwargs)
    if verbose:
        print(f"written: {path}")
    return path


# ----------------------------------------------------------------------------- reading back
def read_ssd_summary(ssp_path) -> dict:
    """Components (name -> source), connections and parameter values (component -> {name: text})."""
    with zipfile.ZipFile(ssp_path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        names = z.namelist()
    comps, params = {}, {}
    for c in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        comps[c.get("name")] = c.get("source")
        params[c.get("name")] = {p.get("name"): next(iter(p)).get("value")
                                 for p in c.iterfind(".//ssv:Parameter", NS)}
    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS)]
    fixed = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    de = root.find("ssd:DefaultExperiment", NS)
    return dict(components=comps, connections=conns, parameters=params, files=names,
                base_step_size=None if fixed is None else float(fixed.get("baseStepSize")),
                stop_time=None if de is None else float(de.get("stopTime")))


def fmpy_ssp_parameter_set(ssp_path):
    """The SSD's inline parameter sets as ONE fmpy ``ParameterSet`` with ``<component>.<name>`` names.

    ``fmpy.ssp.simulation.simulate_ssp`` applies only the ``parameter_set`` it is given (not the
    SSD's bindings) and matches parameter names by the component path prefix.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    ssd = read_ssd(str(ssp_path))  # validates against the SSP 1.0 schema
    out = ParameterSet(name="RotorBearingSystem")
    for comp in ssd.system.elements:
        for binding in comp.parameterBindings:
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    if p.type == "String":  # fmpy.ssp cannot set String variables (fluid_model)
                        continue
                    out.parameters.append(Parameter(name=f"{comp.name}.{p.name}", type=p.type, value=p.value))
    return out
