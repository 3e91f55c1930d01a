"""Rotor models of the paper, section 4, free of FMI.

* :class:`LavalRotor` -- model A, eq. (14): ``m r'' + c r = F_f,1 + F_f,2 + F_ext``.
* :class:`ElasticRotor` -- model B, eq. (19): Euler-Bernoulli beam FE with a rigid
  disk, reduced to twelve Ritz modes, ``M q'' + C q = sum_k T_k^T F_f,k + T_d^T F_ext``.

Both are :class:`StructuralModel` s (mass and stiffness matrices, bearing and disk
ports), so ODE code, FMUs and masters can treat them alike.
"""
from .elastic import ElasticRotor, ShaftPlaneFE, RigidDisk, steel_disk, tune_end_rotational_stiffness
from .laval import LavalRotor
from .structural import StructuralModel

__all__ = [
    "StructuralModel",
    "LavalRotor",
    "ElasticRotor",
    "ShaftPlaneFE",
    "RigidDisk",
    "steel_disk",
    "tune_end_rotational_stiffness",
]
