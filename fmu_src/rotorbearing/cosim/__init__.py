"""Co-simulation of rotor + journal bearings as FMUs: system description and masters.

* :mod:`.system`: :class:`CosimSystem` (FMUs, connections, parameters from a RigParameters;
  ``rotor="laval" | "elastic"``, ``fluid_model="nonlinear" | "linearized"``); the SSP export
  :mod:`.ssp` reads it.
* :mod:`.masters`: :class:`CoSimulation` (Gauss-Seidel with interface Jacobians, Jacobi / ZOH,
  iterated with rollback), :func:`equilibrium_through_fmus`, :func:`simulate`.
"""
from .masters import (METHODS, CoSimulation, CosimError, CosimFailure, CosimResult, FmuEquilibrium,
                      equilibrium_through_fmus, simulate)
from .system import CosimSystem

__all__ = ["CosimSystem", "CoSimulation", "CosimResult", "CosimError", "CosimFailure", "FmuEquilibrium",
           "equilibrium_through_fmus", "simulate", "METHODS"]
