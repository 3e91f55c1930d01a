"""The diagnosis's result as values: :class:`DiagnosisResult` (what ``run_diagnosis`` returns and
``diagnosis.json`` holds), its :class:`Verdict` and its selection :class:`Round` s.

``DiagnosisResult.to_json()`` is diagnosis.json, with the keys of ``docs/diagnosis.md`` ("diagnosis.json");
``DiagnosisResult.from_json`` reads it back. The records inside (one per candidate tried, per backward
test, per step of the selection path, per cell) stay plain JSON objects: they are the report's rows.
The one reading of the rounds that every consumer needs -- which trial accepted each named effect -- is
:meth:`DiagnosisResult.acceptance_trials`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .gap import GapMap

__all__ = ["Verdict", "Round", "DiagnosisResult", "acceptance_trials", "jsonable"]


def jsonable(x):
    """``x`` with numpy scalars and arrays as Python numbers and lists, non-finite floats as None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


@dataclass(frozen=True)
class Verdict:
    """The decision: ``status`` (none / explained / unexplained), the named ``effects`` with their
    parameters (``details``: parameters and 95 % half-widths), what remains, the selection path."""

    status: str
    effects: list
    effect_parameters: dict
    details: list
    possible_stand_ins: list
    remaining_gap: str
    remaining_cells: list
    gap_shrinks: dict
    selection_path: list
    confounded: list
    parameter_correlations: list
    summary: str = ""


@dataclass(frozen=True)
class Round:
    """One forward round: the candidates ``tried`` on top of ``on_top_of``, then the ``backward`` tests."""

    on_top_of: list
    tried: list
    backward: list = field(default_factory=list)

    def trial(self, name):
        """The record of candidate ``name`` in this round (None if it was not tried or failed)."""
        for t in self.tried:
            if t.get("name") == name and "held_out_chi2_before" in t:
                return t
        return None


def acceptance_trials(effects, selection_path, rounds):
    """``[(effect, trial record)]`` for every named effect of ``effects``: its trial in the round in which
    it was (last) added, on top of the set the selection path records for it, else (a plain forward path)
    on top of the named effects before it. ``rounds``: :class:`Round` s or their JSON objects."""
    rounds = [r if isinstance(r, Round) else Round(on_top_of=list(r["on_top_of"]), tried=list(r["tried"]))
              for r in rounds]
    added_on = {s["effect"]: list(s["on_top_of"]) for s in selection_path if s["action"] == "added"}
    out = []
    for k, name in enumerate(effects):
        on_top = added_on.get(name, list(effects[:k]))
        for rnd in rounds:
            t = rnd.trial(name) if list(rnd.on_top_of) == on_top else None
            if t is not None:
                out.append((name, t))
    return out


@dataclass(frozen=True)
class DiagnosisResult:
    """Everything a diagnosis found (``to_json()``: diagnosis.json)."""

    folder: str
    verdict: Verdict
    baseline: dict
    final_misalignment_m: list
    final_misalignment_ci95_m: list
    gap_baseline: GapMap
    gap_final: GapMap
    candidates: list
    rounds: tuple
    model: dict
    noise: dict
    baseline_held_out_chi2: float
    notes: list
    runtime_s: float
    model_evaluations: int
    bearing_solves: int
    search: list
    plots: tuple = ()

    def acceptance_trials(self):
        """``[(effect, trial record)]``: :func:`acceptance_trials` of this result."""
        return acceptance_trials(self.verdict.effects, self.verdict.selection_path, self.rounds)

    def to_json(self) -> dict:
        """diagnosis.json (strict JSON values: a non-finite number is null)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "plots" and not v:
                continue
            if isinstance(v, GapMap):
                v = v.to_dict()
            elif isinstance(v, Verdict):
                v = {g.name: getattr(v, g.name) for g in fields(v)}
            elif f.name == "rounds":
                v = [dict(on_top_of=r.on_top_of, tried=r.tried, backward=r.backward) for r in v]
            out[f.name] = v
        return jsonable(out)

    @classmethod
    def from_json(cls, data: dict) -> "DiagnosisResult":
        """The result from diagnosis.json's content (``to_json()``'s inverse up to numpy types)."""
        kw = {f.name: data[f.name] for f in fields(cls) if f.name in data}
        kw["verdict"] = Verdict(**{g.name: data["verdict"][g.name] for g in fields(Verdict) if g.name in data["verdict"]})
        kw["rounds"] = tuple(Round(on_top_of=list(r["on_top_of"]), tried=list(r["tried"]), backward=list(r.get("backward", [])))
                             for r in data.get("rounds", []))
        for key in ("gap_baseline", "gap_final"):
            g = data[key]
            kw[key] = GapMap(cells=g["cells"], alpha=g["alpha_familywise"], significant=g["significant"],
                             words=g["summary"], chi2_total=g["chi2_total"], n_total=g["n_total"])
        kw["plots"] = tuple(data.get("plots", ()))
        return cls(**kw)
