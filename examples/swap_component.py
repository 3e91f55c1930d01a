#!/usr/bin/env python
"""Swap the FMU of components in an SSP archive, editing the SSP only (standard library only).

    python examples/swap_component.py models/RotorBearingSystem.ssp ocvirk.ssp \\
        --component bearing_1 --component bearing_2 --fmu examples/ocvirk_bearing/OcvirkBearing.fmu

Writes a copy of the archive in which each named component's ``source`` points to
``resources/<new>.fmu`` (the FMU is added to the archive).  Parameter values bound to a variable
the new FMU does not have are removed -- from the component's inline bindings and from the
system-level ``.ssv`` files -- and listed on stdout, so that nothing is bound to a missing
variable; connections are left alone (the new FMU must have the connected ports).
"""
from __future__ import annotations

import argparse
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def fmu_variables(fmu: Path) -> set:
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name") for sv in root.iter("ScalarVariable")}


def swap(ssp_in, ssp_out, components, fmu) -> list:
    """Write ``ssp_out``; return the removed bindings as ``component.variable``."""
    fmu = Path(fmu)
    keep = fmu_variables(fmu)
    source = f"resources/{fmu.name}"
    removed = []
    with zipfile.ZipFile(ssp_in) as zin:
        files = {n: zin.read(n) for n in zin.namelist()}
    root = ET.fromstring(files["SystemStructure.ssd"])
    system = root.find("ssd:System", NS)
    for comp in system.iterfind("ssd:Elements/ssd:Component", NS):
        if comp.get("name") not in components:
            continue
        comp.set("source", source)
        for cons in comp.iterfind("ssd:Connectors", NS):
            for c in list(cons):
                if c.get("kind") == "parameter" and c.get("name") not in keep:
                    cons.remove(c)
        for plist in comp.iterfind(".//ssv:Parameters", NS):
            for p in list(plist):
                if p.get("name") not in keep:
                    plist.remove(p)
                    removed.append(f"{comp.get('name')}.{p.get('name')}")
    for binding in system.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        src = binding.get("source")
        if not src or src not in files:
            continue
        ssv = ET.fromstring(files[src])
        for plist in ssv.iterfind("ssv:Parameters", NS):
            for p in list(plist):
                comp, _, var = p.get("name").partition(".")
                if comp in components and var not in keep:
                    plist.remove(p)
                    removed.append(p.get("name"))
        files[src] = ET.tostring(ssv, encoding="UTF-8", xml_declaration=True)
    files["SystemStructure.ssd"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    files[source] = fmu.read_bytes()
    used = {c.get("source") for c in system.iterfind("ssd:Elements/ssd:Component", NS)}
    with zipfile.ZipFile(ssp_out, "w", zipfile.ZIP_DEFLATED) as zout:
        for name, data in files.items():
            if name.endswith(".fmu") and name not in used:
                continue  # FMUs no component uses any more
            zout.writestr(name, data)
    return sorted(set(removed))


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ssp_in")
    parser.add_argument("ssp_out")
    parser.add_argument("--component", action="append", required=True)
    parser.add_argument("--fmu", required=True)
    args = parser.parse_args()
    for name in swap(args.ssp_in, args.ssp_out, set(args.component), args.fmu):
        print(f"removed binding {name} (not a variable of {Path(args.fmu).name})")
    print(f"written: {args.ssp_out}")
