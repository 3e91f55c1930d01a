"""Co-simulation of FMU systems, knowing FMUs only through their model descriptions.

* :mod:`.ssp`: SSP 1.0 archives (:class:`SystemSpec`, :func:`write_ssp`, :func:`read_ssp`,
  :func:`check_system`), readable by FMPy, libcosim and OMSimulator.
* :mod:`.master`: the generic master (:class:`Master`, :func:`run_system`; Gauss-Seidel with
  interface Jacobians, Jacobi / ZOH, iterated with rollback; static equilibrium through FMI calls);
  ``rotorbearing cosim SYSTEM.ssp``.
* :mod:`.libcosim_run`: the same systems in libcosim (OSP).

The rig's system (which FMUs, Table 1 parameters, start equilibrium) is built by
:mod:`rotorbearing.experiments.rig_system`.  Port convention: ``docs/fmu_interface.md``.
"""
from .master import (METHODS, START_MODES, CosimError, CosimFailure, CosimRun, EquilibriumError, Master,
                     run_system)
from .ssp import SspError, SystemSpec, check_system, read_ssp, write_ssp

__all__ = ["Master", "run_system", "CosimRun", "CosimError", "CosimFailure", "EquilibriumError", "METHODS",
           "START_MODES", "SystemSpec", "SspError", "read_ssp", "write_ssp", "check_system"]
