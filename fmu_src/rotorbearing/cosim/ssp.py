"""SSP 1.0 archives of FMU systems: write and read, knowing FMUs only through their model descriptions.

An archive written by :func:`write_ssp` holds

* ``SystemStructure.ssd``: one ``ssd:System`` with a ``ssd:Component`` per FMU
  (``source="resources/<file>.fmu"``), connectors for the connected inputs/outputs, the observed
  outputs and the bound parameters, the connections, and the parameter values twice over: inline
  per component (``ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues``; read by
  libcosim and OMSimulator) and at system level from ``resources/<name>.ssv`` (names
  ``component.variable``; FMPy's ``simulate_ssp`` applies only a parameter set it is given, so
  ``simulate_ssp(ssp, parameter_set=read_ssv(ssp, resource="resources/<name>.ssv"))`` runs it
  with FMPy's own two calls);
* annotations for the tools that need their own: ``org.openmodelica`` (OMSimulator 3.0:
  ``oms:FixedStepMaster`` on the system) and ``com.opensimulationplatform`` (libcosim:
  ``osp:FixedStepAlgorithm baseStepSize`` in the DefaultExperiment);
* ``ssd:DefaultExperiment`` (start, stop);
* ``resources/*.fmu`` and ``resources/<name>.ssv``.

fmu-manipulation-toolbox's SSD import drops all parameter bindings, so
:func:`write_container_description` writes the same system as its JSON container description
(``fmu``, ``path``, ``link``, ``output``, ``start``, ``step_size``; sequential scheduling in SSD
order): ``fmucontainer -container <name>.json -fmu-directory <dir>`` builds a container FMU that
keeps the start values.

Inputs that carry a constant value (a speed, a misalignment) are given as parameter values and
get no input connector: FMPy's ``simulate_ssp`` sets every input connector from its connection
(0 when unconnected) before each step.

:func:`read_ssp` reads an archive (or an extracted directory) back into a :class:`SystemSpec`
whose component sources are paths on disk; :func:`check_system` checks a spec against the FMUs'
model descriptions and raises :class:`SspError` naming component and variable.
"""
from __future__ import annotations

import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

__all__ = ["NS", "SystemSpec", "SspError", "write_ssp", "read_ssp", "check_system", "model_variables",
           "ssv_resource", "container_description", "write_container_description"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


class SspError(ValueError):
    """A system that cannot run: names the component and the variable."""


@dataclass
class SystemSpec:
    """An FMU system: components, parameter values, connections, experiment.

    components: name -> path of the .fmu file on disk; parameters: component -> {variable: value}
    (start values of parameters and of inputs that stay constant); connections: (start component,
    output, end component, input); observed: component -> outputs to declare as connectors even
    when unconnected (so that importers that record connectors record them).
    """

    name: str
    components: dict
    parameters: dict
    connections: list
    step_size: float
    stop_time: float
    start_time: float = 0.0
    observed: dict = field(default_factory=dict)
    description: str = ""

    def fmu_sources(self) -> dict:
        """component -> archive path ``resources/<file>.fmu``."""
        return {c: f"resources/{Path(p).name}" for c, p in self.components.items()}


def ssv_resource(name: str) -> str:
    """Archive path of the system-level parameter values of system ``name``."""
    return f"resources/{name}.ssv"


# ----------------------------------------------------------------------------- model descriptions
_MD_CACHE: dict = {}


def model_variables(fmu_path) -> dict:
    """name -> fmpy ScalarVariable of an FMU (cached per file and modification time)."""
    from fmpy import read_model_description

    p = Path(fmu_path)
    key = (str(p.resolve()), p.stat().st_mtime_ns)
    if key not in _MD_CACHE:
        md = read_model_description(str(p), validate=False)
        _MD_CACHE[key] = (md, {v.name: v for v in md.modelVariables})
    return _MD_CACHE[key][1]


def check_system(spec: SystemSpec) -> dict:
    """Check every component, binding and connection against the FMUs; return component -> variables.

    Raises :class:`SspError` for an FMU missing on disk, a connection to a variable an FMU does not
    have, a connection that is not output -> input or joins different types, and a parameter value
    bound to a variable that is missing or neither a parameter nor an input.
    """
    variables = {}
    for comp, path in spec.components.items():
        if not Path(path).is_file():
            raise SspError(f"component {comp}: FMU {Path(path).name} is missing ({path})")
        variables[comp] = model_variables(path)
    for sc, sv, ec, ev in spec.connections:
        ends = []
        for comp, var, kind in ((sc, sv, "output"), (ec, ev, "input")):
            if comp not in variables:
                raise SspError(f"connection {sc}.{sv} -> {ec}.{ev}: no component {comp!r}")
            v = variables[comp].get(var)
            if v is None:
                raise SspError(f"connection {sc}.{sv} -> {ec}.{ev}: component {comp} "
                               f"({Path(spec.components[comp]).name}) has no variable {var!r}")
            if v.causality != kind:
                raise SspError(f"connection {sc}.{sv} -> {ec}.{ev}: {comp}.{var} has causality {v.causality!r}, "
                               f"a connection needs an {kind} there")
            ends.append(v)
        if ends[0].type != ends[1].type:
            raise SspError(f"connection {sc}.{sv} -> {ec}.{ev}: type mismatch ({sc}.{sv} is {ends[0].type}, "
                           f"{ec}.{ev} is {ends[1].type})")
    for comp, values in spec.parameters.items():
        if comp not in variables:
            raise SspError(f"parameter values for {comp!r}: no such component")
        for name, value in values.items():
            v = variables[comp].get(name)
            if v is None:
                raise SspError(f"parameter binding {comp}.{name}: component {comp} "
                               f"({Path(spec.components[comp]).name}) has no variable {name!r}")
            if v.causality not in ("parameter", "input"):
                raise SspError(f"parameter binding {comp}.{name}: causality {v.causality!r} cannot be set "
                               f"(only parameters and inputs)")
            _check_value_type(f"{comp}.{name}", v.type, value)
    for comp, names in spec.observed.items():
        for name in names:
            v = variables.get(comp, {}).get(name)
            if v is None or v.causality != "output":
                raise SspError(f"observed {comp}.{name}: not an output of component {comp}")
    return variables


def _check_value_type(where, typ, value):
    ok = {"Real": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool),
          "Integer": lambda x: isinstance(x, int) and not isinstance(x, bool),
          "Enumeration": lambda x: isinstance(x, int) and not isinstance(x, bool),
          "Boolean": lambda x: isinstance(x, bool),
          "String": lambda x: isinstance(x, str)}.get(typ)
    if ok is None or not ok(value):
        raise SspError(f"parameter binding {where}: value {value!r} does not fit the variable's type {typ}")


# ----------------------------------------------------------------------------- writing
def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _value_element(parent, value, typ):
    if typ == "String":
        ET.SubElement(parent, _q("ssv", "String"), value=str(value))
    elif typ in ("Integer", "Enumeration"):
        ET.SubElement(parent, _q("ssv", "Integer"), value=str(int(value)))
    elif typ == "Boolean":
        ET.SubElement(parent, _q("ssv", "Boolean"), value="true" if value else "false")
    else:
        ET.SubElement(parent, _q("ssv", "Real"), value=repr(float(value)))


def _parameter_set(parent, name, items):
    """ssv:ParameterSet with (name, value, type) items under ``parent``."""
    pset = ET.SubElement(parent, _q("ssv", "ParameterSet"), version="1.0", name=name)
    plist = ET.SubElement(pset, _q("ssv", "Parameters"))
    for pname, value, typ in items:
        _value_element(ET.SubElement(plist, _q("ssv", "Parameter"), name=pname), value, typ)
    return pset


def ssv_xml(spec: SystemSpec, variables: dict) -> bytes:
    """The system-level parameter values, names ``component.variable``."""
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=spec.name)
    plist = ET.SubElement(root, _q("ssv", "Parameters"))
    for comp, values in spec.parameters.items():
        for name, value in values.items():
            _value_element(ET.SubElement(plist, _q("ssv", "Parameter"), name=f"{comp}.{name}"), value,
                           variables[comp][name].type)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def ssd_xml(spec: SystemSpec, variables: dict) -> bytes:
    """SystemStructure.ssd of ``spec`` (``variables`` from :func:`check_system`)."""
    connectors = {c: {} for c in spec.components}
    for sc, sv, ec, ev in spec.connections:
        connectors[sc][sv] = "output"
        connectors[ec][ev] = "input"
    for comp, names in spec.observed.items():
        for name in names:
            connectors[comp].setdefault(name, "output")
    for comp, values in spec.parameters.items():
        for name in values:
            if variables[comp][name].causality == "parameter":
                connectors[comp].setdefault(name, "parameter")

    root = ET.Element(_q("ssd", "SystemStructureDescription"), name=spec.name, version="1.0",
                      generationTool="rotorbearing.cosim.ssp")
    system = ET.SubElement(root, _q("ssd", "System"), name=spec.name, description=spec.description or spec.name)
    binding = ET.SubElement(ET.SubElement(system, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding"),
                            source=ssv_resource(spec.name))
    binding.set("type", "application/x-ssp-parameter-set")
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp, source in spec.fmu_sources().items():
        el = ET.SubElement(elements, _q("ssd", "Component"), name=comp, source=source,
                           type="application/x-fmu-sharedlibrary")
        cons = ET.SubElement(el, _q("ssd", "Connectors"))
        for var, kind in connectors[comp].items():
            c = ET.SubElement(cons, _q("ssd", "Connector"), name=var, kind=kind)
            typ = variables[comp][var].type
            ET.SubElement(c, _q("ssc", "Integer" if typ == "Enumeration" else typ))
        values = spec.parameters.get(comp, {})
        if values:
            pv = ET.SubElement(ET.SubElement(ET.SubElement(el, _q("ssd", "ParameterBindings")),
                                             _q("ssd", "ParameterBinding")), _q("ssd", "ParameterValues"))
            _parameter_set(pv, f"{comp}_parameters",
                           [(n, v, variables[comp][n].type) for n, v in values.items()])
    conns = ET.SubElement(system, _q("ssd", "Connections"))
    for sc, sv, ec, ev in spec.connections:
        ET.SubElement(conns, _q("ssd", "Connection"), startElement=sc, startConnector=sv, endElement=ec,
                      endConnector=ev)
    # OMSimulator 3.0 needs its master on the system (else "[NewSystem] internal error")
    oms = ET.SubElement(ET.SubElement(ET.SubElement(ET.SubElement(system, _q("ssd", "Annotations")),
                                                    _q("ssc", "Annotation"), type="org.openmodelica"),
                                      _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    ET.SubElement(oms, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=repr(spec.step_size),
                  absoluteTolerance="0.0001", relativeTolerance="0.0001")
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(spec.start_time),
                       stopTime=repr(spec.stop_time))
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                        type="com.opensimulationplatform")
    ET.SubElement(ET.SubElement(ann, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
                  baseStepSize=repr(spec.step_size))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def write_ssp(path, spec: SystemSpec) -> Path:
    """Check ``spec`` against its FMUs and write the SSP archive ``path`` (FMUs copied in)."""
    variables = check_system(spec)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(f".{path.name}.part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd_xml(spec, variables))
        z.writestr(ssv_resource(spec.name), ssv_xml(spec, variables))
        for comp, source in spec.fmu_sources().items():
            if source not in z.namelist():
                z.write(spec.components[comp], source)
    part.replace(path)
    return path


# ----------------------------------------------------------------------------- fmucontainer
def container_description(spec: SystemSpec, fmu_directory, name: str | None = None) -> dict:
    """fmu-manipulation-toolbox's JSON container description of ``spec`` (FMU paths relative to
    ``fmu_directory``; one alias ``<component>.fmu`` per component; unconnected observed outputs
    exposed as ``<component>.<variable>``; every bound value as a start value)."""
    variables = check_system(spec)
    connected_out = {(sc, sv) for sc, sv, _, _ in spec.connections}
    alias = {c: f"{c}.fmu" for c in spec.components}
    return {
        "name": f"{name or spec.name}.fmu", "step_size": float(spec.step_size), "mt": False, "sequential": True,
        "auto_link": False, "auto_input": False, "auto_output": False, "auto_parameter": False,
        "auto_local": False,
        "fmu": list(alias.values()),
        "path": {alias[c]: os.path.relpath(p, fmu_directory) for c, p in spec.components.items()},
        "link": [[alias[sc], sv, alias[ec], ev] for sc, sv, ec, ev in spec.connections],
        "output": [[alias[c], v, f"{c}.{v}"] for c, names in spec.observed.items() for v in names
                   if (c, v) not in connected_out],
        "start": [[alias[c], n, (bool(v) if variables[c][n].type == "Boolean" else v)]
                  for c, vals in spec.parameters.items() for n, v in vals.items()],
    }


def write_container_description(path, spec: SystemSpec, fmu_directory=None) -> Path:
    """Write :func:`container_description` as JSON (``fmu_directory``: default the file's folder)."""
    import json

    path = Path(path)
    directory = path.parent if fmu_directory is None else Path(fmu_directory)
    path.write_text(json.dumps(container_description(spec, directory, path.stem), indent=1) + "\n")
    return path


# ----------------------------------------------------------------------------- reading
def _typed(element):
    """(value, type) of an ssv:Parameter's value element."""
    for child in element:
        tag = child.tag.split("}")[1]
        text = child.get("value")
        if tag == "Real":
            return float(text), "Real"
        if tag in ("Integer", "Enumeration"):
            return int(text), "Integer"
        if tag == "Boolean":
            return text.strip().lower() in ("true", "1"), "Boolean"
        if tag == "String":
            return text, "String"
    raise SspError(f"parameter {element.get('name')!r}: no value element")


def _read_ssv_bytes(data: bytes) -> list:
    root = ET.fromstring(data)
    return [(p.get("name"), _typed(p)[0]) for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS)]


def _extract(ssp_path) -> Path:
    ssp_path = Path(ssp_path)
    if ssp_path.is_dir():
        return ssp_path
    if ssp_path.suffix == ".ssd":
        return ssp_path.parent
    if not ssp_path.is_file():
        raise SspError(f"no SSP archive at {ssp_path}")
    try:
        with zipfile.ZipFile(ssp_path) as z:
            out = Path(tempfile.mkdtemp(prefix="rb_ssp_"))
            z.extractall(out)
    except zipfile.BadZipFile as e:
        raise SspError(f"{ssp_path} is not an SSP archive (zip): {e}") from None
    return out


def read_ssp(ssp_path) -> SystemSpec:
    """A :class:`SystemSpec` from an ``.ssp`` archive, an extracted directory or an ``.ssd`` file.

    Parameter values: component-level bindings (inline or ``source=`` .ssv) and system-level
    bindings whose names are ``component.variable`` (later bindings override earlier ones, the
    system level last).  Component sources become paths in the extracted directory.  The step is
    the OMSimulator or OSP fixed step if given, else stop time / 1000.
    """
    root_dir = _extract(ssp_path)
    ssd_file = Path(ssp_path) if Path(ssp_path).suffix == ".ssd" else root_dir / "SystemStructure.ssd"
    if not ssd_file.is_file():
        raise SspError(f"{ssp_path}: no SystemStructure.ssd")
    root = ET.parse(ssd_file).getroot()
    system = root.find("ssd:System", NS)
    if system is None:
        raise SspError(f"{ssp_path}: the SSD has no ssd:System")

    def bindings(element, prefix=""):
        out = []
        for b in element.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            pre = b.get("prefix") or prefix
            if b.get("source"):
                src = root_dir / b.get("source")
                if not src.is_file():
                    raise SspError(f"parameter binding of {element.get('name')}: {b.get('source')} is missing "
                                   f"from the archive")
                out += [(pre + n, v) for n, v in _read_ssv_bytes(src.read_bytes())]
            for pset in b.iterfind("ssd:ParameterValues/ssv:ParameterSet", NS):
                out += [(pre + p.get("name"), _typed(p)[0]) for p in pset.iterfind("ssv:Parameters/ssv:Parameter", NS)]
        return out

    components, parameters, observed = {}, {}, {}
    for c in system.iterfind("ssd:Elements/ssd:Component", NS):
        name = c.get("name")
        components[name] = str(root_dir / c.get("source"))
        parameters[name] = dict(bindings(c))
        observed[name] = [k.get("name") for k in c.iterfind("ssd:Connectors/ssd:Connector", NS)
                          if k.get("kind") == "output"]
    for full, value in bindings(system):
        comp, _, var = full.partition(".")
        if comp not in components or not var:
            raise SspError(f"system parameter binding {full!r}: names must be component.variable of a component "
                           f"of the system ({', '.join(components)})")
        parameters[comp][var] = value
    connections = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                   for c in system.iterfind("ssd:Connections/ssd:Connection", NS)]
    de = root.find("ssd:DefaultExperiment", NS)
    start = float(de.get("startTime", 0.0)) if de is not None else 0.0
    stop = float(de.get("stopTime", 1.0)) if de is not None else 1.0
    step = None
    for path in ("ssd:Annotations/ssc:Annotation/oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",):
        el = system.find(path, NS)
        if el is not None and el.get("stepSize"):
            step = float(el.get("stepSize"))
    el = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    if el is not None and el.get("baseStepSize"):
        step = float(el.get("baseStepSize"))
    return SystemSpec(name=system.get("name") or root.get("name") or os.path.basename(str(ssp_path)),
                      components=components, parameters=parameters, connections=connections,
                      step_size=step if step else (stop - start) / 1000, stop_time=stop, start_time=start,
                      observed=observed, description=system.get("description") or "")
