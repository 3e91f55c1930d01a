"""JournalBearing FMU: the fluid force and its linearisation, algebraic in all inputs.

Inputs are the journal state (r, v), the speed omega and the parallel
misalignment a; outputs the force F (eq. 13), K = -dF/dr and D = -dF/dv (eq. 17;
pythonfmu has no directional derivatives, so they are plain outputs),
eccentricity ratio, minimum film thickness and peak pressure.  The LCP
warm-start active set is part of the FMU state (``JournalBearing.get_state``).
"""
from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status

from ..bearing import JournalBearing
from ..rig import TABLE_1
from ._framework import FmuSlave, input_, output, parameter

_C = TABLE_1.radial_clearance_m
_GEOMETRY = ("radius", "clearance", "length", "n_circumferential", "n_axial")


class JournalBearingSlave(FmuSlave):
    model_name = "JournalBearing"
    model_description = ("Hydrodynamic journal bearing: Reynolds equation (Q8 finite elements) with "
                         "LCP cavitation and misalignment; force, stiffness and damping")
    experiment = (0.0, 0.1, 0.01)
    variables = (
        input_("r_x", 0.0, "m", "journal centre position x in the bearing frame"),
        input_("r_y", -0.5 * _C, "m", "journal centre position y in the bearing frame"),
        input_("v_x", 0.0, "m/s", "journal centre velocity x"),
        input_("v_y", 0.0, "m/s", "journal centre velocity y"),
        input_("omega", 2 * math.pi * TABLE_1.orbit_speed_rps, "rad/s", "journal angular speed"),
        input_("a_x", 0.0, "m", "parallel misalignment: bearing centre position x"),
        input_("a_y", 0.0, "m", "parallel misalignment: bearing centre position y"),
        parameter("radius", TABLE_1.bearing_radius_m, "m", "bearing (shell) radius R2"),
        parameter("clearance", _C, "m", "radial clearance (journal radius R1 = R2 - clearance)"),
        parameter("length", TABLE_1.bearing_length_m, "m", "bearing length"),
        parameter("viscosity", TABLE_1.viscosity_Pa_s, "Pa.s", "dynamic viscosity of the oil", tunable=True),
        parameter("density", TABLE_1.density_kg_per_m3, "kg/m3", "density of the oil", tunable=True),
        parameter("n_circumferential", 16, None, "number of finite elements around the circumference", type=int),
        parameter("n_axial", 3, None, "number of finite elements along the bearing axis", type=int),
        parameter("tilt_x", 0.0, "rad", "angular misalignment: slope of the journal axis, x", tunable=True),
        parameter("tilt_y", 0.0, "rad", "angular misalignment: slope of the journal axis, y", tunable=True),
        parameter("z_offset", 0.0, "m", "axial position of the bearing mid-plane for the tilt", tunable=True),
        parameter("p_end_1", 0.0, "Pa", "prescribed pressure at the axial end z = -L/2", tunable=True),
        parameter("p_end_2", 0.0, "Pa", "prescribed pressure at the axial end z = +L/2", tunable=True),
        output("F_x", "N", "fluid force on the journal, x"),
        output("F_y", "N", "fluid force on the journal, y"),
        output("K_xx", "N/m", "stiffness -dF_x/dr_x"),
        output("K_xy", "N/m", "stiffness -dF_x/dr_y"),
        output("K_yx", "N/m", "stiffness -dF_y/dr_x"),
        output("K_yy", "N/m", "stiffness -dF_y/dr_y"),
        output("D_xx", "N.s/m", "damping -dF_x/dv_x"),
        output("D_xy", "N.s/m", "damping -dF_x/dv_y"),
        output("D_yx", "N.s/m", "damping -dF_y/dv_x"),
        output("D_yy", "N.s/m", "damping -dF_y/dv_y"),
        output("eccentricity_ratio", "1", "eccentricity / clearance at the bearing mid-plane"),
        output("h_min", "m", "minimum film thickness"),
        output("p_max", "Pa", "peak film pressure"),
    )

    def build_model(self, p):
        jb = JournalBearing(**p)
        # which implementation this host runs (the compiled kernel falls back to numpy without numba)
        self.log(f"bearing kernel: {jb.kernel}", Fmi2Status.ok)
        return jb

    def on_rebuild(self, old, new):  # tunable change: keep the warm start if the mesh is the same
        if all(old.parameters[k] == new.parameters[k] for k in _GEOMETRY):
            new.set_state(old.get_state())

    def compute_outputs(self, jb, u, t):  # a tuple in the declared output order (JournalBearing.OUTPUT_NAMES)
        return jb.evaluate_outputs(u["r_x"], u["r_y"], u["v_x"], u["v_y"], u["omega"], u["a_x"], u["a_y"])

    def compute_outputs_in_order(self, jb, x, t):  # x: the inputs in their declared order
        return jb.evaluate_outputs(*x)
