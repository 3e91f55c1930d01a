"""rotorbearing: rotors in hydrodynamic journal bearings, as a physics core and FMI 2.0 FMUs."""
from ._blas import set_environment as _one_blas_thread

_one_blas_thread()
from .rig import TABLE_1, RigParameters, load_rig, save_rig

__all__ = ["TABLE_1", "RigParameters", "load_rig", "save_rig", "JournalBearing"]
__version__ = "0.1.0"


def __getattr__(name):  # lazy import keeps `import rotorbearing` cheap for FMU hosts
    if name == "JournalBearing":
        from .bearing import JournalBearing

        return JournalBearing
    raise AttributeError(name)
