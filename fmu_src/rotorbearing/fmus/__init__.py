"""FMI 2.0 co-simulation FMUs of the physics core (pythonfmu slaves) and their build.

* :mod:`._framework`: :class:`FmuSlave` and the variable declarations every wrapper uses.
* :mod:`.journal_bearing`: the JournalBearing FMU.
* :mod:`._build`: :func:`build_all` / :func:`build_fmu` (bundling, model-description
  post-processing, FMI status shim); ``build_fmu.py`` at the repository top is its CLI.

Only relative imports in here: the package is bundled into each FMU under a hashed name.
"""
from ._framework import FmuSlave, Variable, input_, output, parameter

__all__ = ["FmuSlave", "Variable", "parameter", "input_", "output", "build_all", "build_fmu"]


def build_all(out_dir="models", force=False, verbose=True):
    """Build every FMU into ``out_dir`` (see :func:`._build.build_all`)."""
    from ._build import build_all as _build_all

    return _build_all(out_dir, force=force, verbose=verbose)


def build_fmu(model_name, out_dir="models", force=False, **kwargs):
    """Build one FMU (see :func:`._build.build_fmu`)."""
    from ._build import build_fmu as _build_fmu

    return _build_fmu(model_name, out_dir, force=force, **kwargs)
