"""Read and write a rig measurement folder, exactly per ``docs/rig-data-format.md``.

    from rotorbearing.datafolder import read_folder, write_folder
    folder = read_folder("models/rig_paper_synthetic")
    folder.rig                      # RigParameters (rig.json)
    folder.equilibrium["x_m"]       # structured array (speed_rps, x_m, y_m) or None
    folder.coefficients["d_Ns_per_m"]
    folder.orbit["t_s"]
    folder.skipped                  # CSV files that were absent (["orbit.csv", ...])
    folder.notes                    # what was skipped or ignored, in words

A folder holds ``rig.json`` (required) and any of ``equilibrium.csv``,
``coefficients.csv``, ``orbit.csv``; a missing CSV gives ``None`` and an entry in
``skipped``.  Extra columns are ignored (and noted).  Everything else that breaks the
contract raises :class:`DataFolderError` naming file, row and column: a missing
required column, a non-numeric / NaN / infinite value, speeds or times that do not
increase strictly, non-uniform orbit sampling, or an orbit that does not span whole
revolutions at ``orbit_speed_rps``.

After the contract, :func:`check_plausibility` holds the values against the rig (before any
fit): impossible values raise :class:`DataFolderError`, values a real rig can produce but
that deserve a look are recorded in ``warnings`` (and in ``notes``).

``truth.json`` (generated data only) is never opened by :func:`read_folder`; only a
scoring function may call :func:`read_truth`.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .rig import RigDataError, RigParameters, load_rig, read_json_file, save_rig

__all__ = [
    "DataFolderError",
    "MeasurementFolder",
    "read_folder",
    "write_folder",
    "read_truth",
    "truth_effects",
    "COLUMNS",
    "ORBIT_SAMPLING_RTOL",
    "ORBIT_REVOLUTION_TOL",
    "mean_coefficients",
    "PLAUSIBILITY_NOISE_SIGMAS",
    "check_plausibility",
]

#: required columns of each CSV file, in the contract's order
COLUMNS = {
    "equilibrium.csv": ("speed_rps", "x_m", "y_m"),
    "coefficients.csv": ("speed_rps", "K_N_per_m", "k_N_per_m", "D_Ns_per_m", "d_Ns_per_m"),
    "orbit.csv": ("t_s", "x_m", "y_m"),
}
_INCREASING = {"equilibrium.csv": "speed_rps", "coefficients.csv": "speed_rps", "orbit.csv": "t_s"}

#: orbit sampling steps may differ from their mean by this fraction (rounding of written times)
ORBIT_SAMPLING_RTOL = 1e-3
#: the orbit's span (number of samples x step) may differ from whole revolutions by this many revolutions
ORBIT_REVOLUTION_TOL = 0.01


class DataFolderError(RigDataError):
    """A measurement folder that breaks the data contract (the message names file, row and column)."""


@dataclass
class MeasurementFolder:
    """The contents of one measurement folder (SI units, the contract's column names as fields).

    equilibrium, coefficients, orbit: numpy structured arrays whose field names are the
    contract's columns (e.g. ``folder.orbit["x_m"]``), or ``None`` if the file is absent.
    skipped: names of the CSV files that were absent. notes: human-readable record of
    everything skipped or ignored (absent files, extra columns) and of every warning.
    warnings: plausibility warnings (:func:`check_plausibility`), each naming file, row and column.
    """

    path: Path
    rig: RigParameters
    equilibrium: np.ndarray | None = None
    coefficients: np.ndarray | None = None
    orbit: np.ndarray | None = None
    skipped: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    @property
    def orbit_revolutions(self) -> int | None:
        """Number of whole revolutions the orbit spans (None without orbit)."""
        if self.orbit is None:
            return None
        t = self.orbit["t_s"]
        dt = (t[-1] - t[0]) / (t.size - 1)
        return int(round(t.size * dt * self.rig.orbit_speed_rps))


def _structured(columns, data: np.ndarray) -> np.ndarray:
    out = np.empty(data.shape[0], dtype=[(c, float) for c in columns])
    for j, c in enumerate(columns):
        out[c] = data[:, j]
    return out


def _read_csv(path: Path, name: str, notes: list) -> tuple[np.ndarray, list]:
    required = COLUMNS[name]
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    # drop blank lines (e.g. a trailing newline) but keep line numbers for messages
    numbered = [(i + 1, row) for i, row in enumerate(rows) if any(cell.strip() for cell in row)]
    if not numbered:
        raise DataFolderError(f"{path}: empty file, expected header {','.join(required)}")
    header_line, header = numbered[0]
    header = [h.strip() for h in header]
    if header and header[0].startswith("\ufeff"):
        header[0] = header[0][1:]
    duplicated = sorted({h for h in header if header.count(h) > 1})
    if duplicated:
        raise DataFolderError(f"{path}: line {header_line}: column(s) {duplicated} appear more than once")
    missing = [c for c in required if c not in header]
    if missing:
        raise DataFolderError(
            f"{path}: missing required column(s) {missing} (header has {header}; required: {list(required)})"
        )
    extra = [h for h in header if h not in required]
    if extra:
        notes.append(f"{name}: ignored extra column(s) {extra}")
    index = [header.index(c) for c in required]
    body = numbered[1:]
    if not body:
        raise DataFolderError(f"{path}: no data rows below the header")
    data = np.empty((len(body), len(required)))
    for r, (line, row) in enumerate(body):
        if len(row) != len(header):
            raise DataFolderError(
                f"{path}: row {r + 1} (line {line}) has {len(row)} fields, the header has {len(header)}"
            )
        for j, (col, k) in enumerate(zip(required, index)):
            cell = row[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise DataFolderError(
                    f"{path}: row {r + 1} (line {line}), column '{col}': not a number: {cell!r}"
                ) from None
            if not math.isfinite(value):
                raise DataFolderError(
                    f"{path}: row {r + 1} (line {line}), column '{col}': value must be finite, got {cell!r}"
                )
            data[r, j] = value
    # strictly increasing speed / time
    inc = _INCREASING[name]
    col = data[:, required.index(inc)]
    bad = np.flatnonzero(np.diff(col) <= 0)
    if bad.size:
        r = int(bad[0]) + 1  # 0-based index of the offending row
        raise DataFolderError(
            f"{path}: row {r + 1} (line {body[r][0]}), column '{inc}': values must increase strictly, "
            f"got {col[r]!r} after {col[r - 1]!r}"
        )
    if name != "orbit.csv" and np.any(col <= 0):
        r = int(np.flatnonzero(col <= 0)[0])
        raise DataFolderError(
            f"{path}: row {r + 1} (line {body[r][0]}), column '{inc}': speed must be > 0, got {col[r]!r}"
        )
    return _structured(required, data), [line for line, _ in body]


def _check_orbit(path: Path, orbit: np.ndarray, lines: list, speed_rps: float) -> None:
    t = orbit["t_s"]
    n = t.size
    if n < 4:
        raise DataFolderError(f"{path}: column 't_s': an orbit needs at least 4 samples, got {n}")
    steps = np.diff(t)
    dt = (t[-1] - t[0]) / (n - 1)
    dev = np.abs(steps - dt)
    worst = int(np.argmax(dev))
    if dev[worst] > ORBIT_SAMPLING_RTOL * dt:
        r = worst + 1
        raise DataFolderError(
            f"{path}: row {r + 1} (line {lines[r]}), column 't_s': sampling is not uniform: step "
            f"{steps[worst]!r} s differs from the mean step {dt!r} s by more than {ORBIT_SAMPLING_RTOL:g} of it"
        )
    revs = n * dt * speed_rps  # periodic sampling: n samples of step dt cover n*dt
    whole = round(revs)
    if whole < 1 or abs(revs - whole) > ORBIT_REVOLUTION_TOL:
        hint = ""
        revs_closed = (n - 1) * dt * speed_rps
        if round(revs_closed) >= 1 and abs(revs_closed - round(revs_closed)) <= ORBIT_REVOLUTION_TOL:
            hint = (" (the last sample seems to repeat the first one a whole number of revolutions later; "
                    "drop it: n samples of step dt must span n*dt)")
        raise DataFolderError(
            f"{path}: column 't_s': the orbit does not span whole revolutions at orbit_speed_rps = "
            f"{speed_rps} rev/s: {n} samples x {dt:.9g} s = {revs:.6g} revolutions "
            f"(tolerance {ORBIT_REVOLUTION_TOL} rev){hint}"
        )

#: margin of the plausibility bounds on positions, in position-noise sigmas
PLAUSIBILITY_NOISE_SIGMAS = 5.0


def _row_text(path: Path, lines, r: int, column: str) -> str:
    line = f" (line {lines[r]})" if lines else ""
    return f"{path}: row {r + 1}{line}, column '{column}'"


def check_plausibility(folder: MeasurementFolder, line_numbers: dict | None = None) -> list:
    """Hold the folder's values against its rig; raise on impossible values, return warnings.

    Positions (equilibrium.csv, orbit.csv) are relative to the reference-speed position and the
    journal centre never leaves the clearance circle, so no two positions can be more than the
    clearance diameter ``2 c`` apart; with ``sigma = noise_position_m``:

    * error: a position farther than ``2 c + 5 sigma`` from the reference position (a value cut
      inside its number, mm or um written as m);
    * error: an orbit sample farther than ``2 c + 5 sigma`` from the orbit's mean (the mean of a
      closed orbit lies inside the circle, so no sample can be);
    * error: a mean direct damping ``D <= 0``: a passive oil film dissipates energy, so the
      symmetric part of the damping matrix is positive definite and its trace positive; the
      coefficient noise is relative to D itself and cannot flip its sign;
    * warning: a mean direct stiffness ``K <= 0``: a real rig can produce it, since K falls towards
      zero as the journal approaches the bearing centre (lightly loaded, or lifted by an
      unmodelled pressure) and an identified value then scatters around zero;
    * warning: the row at ``reference_speed_rps`` farther than ``5 sigma`` from zero (it is zero
      by definition; a real rig produces this when the reference was measured in another run
      and drifted);
    * warning: an orbit larger than the clearance radius c (possible only for an orbit whose
      centre is far off the bearing centre; check the units).

    Speeds and times that do not increase strictly (duplicates included) are refused earlier,
    by the contract checks of :func:`read_folder`.
    """
    rig = folder.rig
    c = rig.radial_clearance_m
    sigma = rig.noise_position_m or 0.0
    bound = 2 * c + PLAUSIBILITY_NOISE_SIGMAS * sigma
    lines = line_numbers or {}
    warnings = []
    for name, table in (("equilibrium.csv", folder.equilibrium), ("orbit.csv", folder.orbit)):
        if table is None:
            continue
        path = folder.path / name
        xy = np.column_stack([table["x_m"], table["y_m"]])
        for label, ref in (("the reference-speed position", np.zeros(2)),) + (
                (("the orbit's mean", xy.mean(axis=0)),) if name == "orbit.csv" else ()):
            dist = np.hypot(*(xy - ref).T)
            r = int(np.argmax(dist))
            if dist[r] > bound:
                col = "x_m" if abs(xy[r, 0] - ref[0]) >= abs(xy[r, 1] - ref[1]) else "y_m"
                raise DataFolderError(
                    f"{_row_text(path, lines.get(name), r, col)}: position ({xy[r, 0]!r}, {xy[r, 1]!r}) m is "
                    f"{dist[r]:.3g} m from {label}, more than the clearance diameter 2 x {c:g} m "
                    f"(+ {PLAUSIBILITY_NOISE_SIGMAS:g} x noise {sigma:g} m = {bound:.3g} m): impossible inside the "
                    f"bearing (a number cut short, or not in metres?)")
    if folder.orbit is not None:
        xy = np.column_stack([folder.orbit["x_m"], folder.orbit["y_m"]])
        size = float(np.max(np.hypot(*(xy - xy.mean(axis=0)).T)))
        if size > c + PLAUSIBILITY_NOISE_SIGMAS * sigma:
            warnings.append(f"{folder.path / 'orbit.csv'}: the orbit reaches {size:.3g} m from its mean, more than "
                            f"the clearance radius {c:g} m: possible only far off the bearing centre; check the units")
    eq = folder.equilibrium
    if eq is not None:
        at_ref = np.flatnonzero(np.isclose(eq["speed_rps"], rig.reference_speed_rps, rtol=1e-9, atol=0))
        if at_ref.size:
            r = int(at_ref[0])
            dist = float(np.hypot(eq["x_m"][r], eq["y_m"][r]))
            if dist > PLAUSIBILITY_NOISE_SIGMAS * sigma:
                warnings.append(f"{_row_text(folder.path / 'equilibrium.csv', lines.get('equilibrium.csv'), r, 'x_m')}: "
                                f"the row at the reference speed {rig.reference_speed_rps:g} rev/s is {dist:.3g} m "
                                f"from zero (expected zero within {PLAUSIBILITY_NOISE_SIGMAS:g} x noise {sigma:g} m)")
    co = folder.coefficients
    if co is not None:
        path = folder.path / "coefficients.csv"
        bad = np.flatnonzero(co["D_Ns_per_m"] <= 0)
        if bad.size:
            r = int(bad[0])
            raise DataFolderError(f"{_row_text(path, lines.get('coefficients.csv'), r, 'D_Ns_per_m')}: mean direct "
                                  f"damping must be > 0 (a passive oil film dissipates energy), got "
                                  f"{co['D_Ns_per_m'][r]!r} N s/m")
        for r in np.flatnonzero(co["K_N_per_m"] <= 0):
            warnings.append(f"{_row_text(path, lines.get('coefficients.csv'), int(r), 'K_N_per_m')}: mean direct "
                            f"stiffness {co['K_N_per_m'][r]!r} N/m <= 0 (possible only near the bearing centre)")
    return warnings


def read_folder(path) -> MeasurementFolder:
    """Read a measurement folder; never opens ``truth.json``."""
    path = Path(path)
    if not path.is_dir():
        raise DataFolderError(f"{path}: not a folder")
    try:
        rig = load_rig(path / "rig.json")
    except DataFolderError:
        raise
    except RigDataError as exc:
        raise DataFolderError(str(exc)) from None
    folder = MeasurementFolder(path=path, rig=rig)
    line_numbers = {}
    for name in COLUMNS:
        file = path / name
        if not file.exists():
            folder.skipped.append(name)
            folder.notes.append(f"{name}: not found, skipped")
            continue
        data, lines = _read_csv(file, name, folder.notes)
        if name == "orbit.csv":
            _check_orbit(file, data, lines, rig.orbit_speed_rps)
        setattr(folder, name[:-4], data)
        line_numbers[name] = lines
    folder.warnings.extend(check_plausibility(folder, line_numbers))
    folder.notes.extend(f"warning: {w}" for w in folder.warnings)
    return folder


def _as_table(name: str, data) -> np.ndarray:
    """Accept a structured array with the contract's fields, a dict of columns, or an (n, k) array."""
    cols = COLUMNS[name]
    if isinstance(data, np.ndarray) and data.dtype.names:
        arr = np.column_stack([np.asarray(data[c], dtype=float) for c in cols])
    elif isinstance(data, dict):
        missing = [c for c in cols if c not in data]
        if missing:
            raise DataFolderError(f"{name}: missing column(s) {missing} to write")
        arr = np.column_stack([np.asarray(data[c], dtype=float).reshape(-1) for c in cols])
    else:
        arr = np.asarray(data, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != len(cols):
            raise DataFolderError(f"{name}: expected an (n, {len(cols)}) array with columns {list(cols)}")
    if not np.all(np.isfinite(arr)):
        raise DataFolderError(f"{name}: refusing to write non-finite values")
    return arr


def write_folder(path, rig: RigParameters, equilibrium=None, coefficients=None, orbit=None,
                 truth: dict | None = None) -> Path:
    """Write a measurement folder (``truth`` only from generators). Returns the folder path.

    Tables may be structured arrays with the contract's field names, dicts of columns,
    or plain (n, k) arrays in the contract's column order; ``None`` leaves a file out
    (an existing one is removed, so the folder reflects exactly what was written).
    Numbers are written with ``repr`` (shortest round-trip form).
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    save_rig(rig, path / "rig.json")
    for name, data in (("equilibrium.csv", equilibrium), ("coefficients.csv", coefficients),
                       ("orbit.csv", orbit)):
        file = path / name
        if data is None:
            if file.exists():
                file.unlink()
            continue
        arr = _as_table(name, data)
        with file.open("w", newline="") as fh:
            fh.write(",".join(COLUMNS[name]) + "\n")
            for row in arr:
                fh.write(",".join(repr(float(v)) for v in row) + "\n")
    truth_file = path / "truth.json"
    if truth is not None:
        truth_file.write_text(json.dumps(truth, indent=2) + "\n")
    elif truth_file.exists():
        truth_file.unlink()
    return path


def read_truth(path) -> dict:
    """The generator's ``truth.json`` -- for the scoring of a blind benchmark ONLY, never for a diagnosis."""
    file, truth = read_json_file(path, "truth.json", "only generated folders have truth.json", DataFolderError)
    for key in ("effect", "parameters", "misalignment_m"):
        if key not in truth:
            raise DataFolderError(f"{file}: missing key '{key}'")
    return truth


def truth_effects(truth: dict) -> dict:
    """``{effect name: {parameter: value}}`` from a truth dict, for one or several effects.

    One effect: ``{"effect": "viscosity_change", "parameters": {"factor": 1.2}}``;
    several: ``{"effect": [names...], "parameters": {name: {...}, ...}}``; ``"none"`` gives ``{}``.
    """
    effect = truth["effect"]
    params = truth.get("parameters") or {}
    if isinstance(effect, str):
        return {} if effect == "none" else {effect: dict(params)}
    return {name: dict(params.get(name, {})) for name in effect if name != "none"}


def mean_coefficients(stiffness, damping) -> tuple[float, float, float, float]:
    """The contract's mean coefficients (paper, section 5, after eq. 17) of ONE bearing's 2x2 K_f, D_f:

    ``K = (K_xx + K_yy)/2, k = (k_xy + k_yx)/2, D = (D_xx + D_yy)/2, d = (d_xy + d_yx)/2``,
    the columns ``K_N_per_m, k_N_per_m, D_Ns_per_m, d_Ns_per_m`` of ``coefficients.csv``. A model
    that holds the two bearings' total passes half of it.
    """
    K, D = np.asarray(stiffness, float), np.asarray(damping, float)
    return (float((K[0, 0] + K[1, 1]) / 2), float((K[0, 1] + K[1, 0]) / 2), float((D[0, 0] + D[1, 1]) / 2),
            float((D[0, 1] + D[1, 0]) / 2))
