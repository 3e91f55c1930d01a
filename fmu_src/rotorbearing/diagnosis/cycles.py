"""Correction cycles with an acceptance test: a fine stage whose answer is the fine model's (issue 14).

The fits run on a cheap coarse model plus corrections ``c(x_k) = fine(x_k) - coarse(x_k)`` frozen at the last
point ``x_k`` (:meth:`.fit.Problem.corrections_at`: the 64 x 12 mesh's equilibria, coefficients and orbit bases,
and the nonlinear orbit). They are *zeroth-order* corrections: the corrected model agrees with the fine one at
``x_k`` in value, not in slope. A refit of the corrected model from ``x_k`` proposes ``x'``.

Taken without a test (the fixed-point iteration ``x_{k+1} = argmin |y - C(x) - c(x_k)|^2``), the proposal is
accepted whatever the fine model says there, and the chi^2 reported is that of the stale corrections. The
iteration converges only where the coarse model's slopes are close enough to the fine one's: for one parameter
and linear models ``C(x) = a x``, ``F(x) = b x`` it is ``x_{k+1} - x* = (1 - b / a) (x_k - x*)``, which diverges
for ``b > 2 a`` and cycles between two points at ``b = 2 a``.

:func:`managed_cycles` is the model management of a trust-region framework (Alexandrov, Dennis, Lewis & Torczon
1998, "A trust-region framework for managing the use of approximation models in optimization", Structural
Optimization 15, 16-23): after each refit the corrections are refreshed at the proposal (the next cycle needs
them anyway), which gives the fine model's chi^2 there; the proposal is accepted only if that is below the
accepted point's, else the corrected model is refitted within a smaller trust region around ``x_k`` (its radius
halved, at most ``max_shrinks`` times, each one more refit and refresh); a cycle none of whose trials gains ends
the cycles at ``x_k``. The trust region also bounds the first refit of a cycle: corrections computed at ``x_k``
hold near ``x_k`` only, and a refit that follows them far (a groove pressure from 0.3 to 10 bar, onto the plateau
where the film is full at every speed) lands where they say nothing. The fine chi^2 of
the accepted points decreases monotonically, and the result is the best accepted point with the corrections
computed there: every chi^2 it reports is the fine model's at the point it returns.

The fixed point. With zeroth-order corrections a point where the corrected refit does not move satisfies
``J_C^T r = 0`` (the coarse model's slopes against the fine model's residuals ``r``), where the fine model's own
optimum needs ``J_F^T r = 0``; the two differ by ``(J_F - J_C)^T r``, small where the residuals are small or the
meshes' slopes agree (on the four-speed folder of ``tests/test_diagnosis_fit.py``: 0.68 SE from the fine model's
own fit). A first-order correction also matches the slope at ``x_k``: ``c(x) = c(x_k) + G (x - x_k)`` with
``G = J_F(x_k) - J_C(x_k)`` (:meth:`.fit.Problem.first_order_corrections`, one fine correction per nonlinear
parameter), so that where the refit no longer moves ``J_F^T r = 0``: the fine model's own optimum (Alexandrov et
al.'s first-order consistency; the stage ``"firstorder"`` of :func:`.search.corrected_fit`, an option; measured
0.003 SE from the fine model's own fit on that folder, docs/diagnosis.md, "First-order corrections"). This module
is the same for both: ``refit`` decides which corrections the refit uses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["CycleResult", "managed_cycles", "MAX_SHRINKS", "SHRINK"]

#: shortened trials of one cycle after its proposal is rejected (each costs one refresh of the corrections)
MAX_SHRINKS = 2
#: the step's factor per shortened trial
SHRINK = 0.5


@dataclass
class CycleResult:
    """The best accepted point ``x``, the corrected model there (``model``: its corrections), the fine
    objective there (``value``), and the path: ``values`` of the accepted points (start first, decreasing),
    ``refreshes`` (fine-model evaluations made), ``rejected`` trials, ``cycles`` refits, ``stopped`` why the
    cycles ended (``"settled"``, ``"no gain"``, ``"budget"``)."""
    x: object
    model: object
    value: float
    values: list = field(default_factory=list)
    refreshes: int = 0
    rejected: int = 0
    cycles: int = 0
    stopped: str = "budget"


def managed_cycles(x0, refresh, refit, *, cycles, settled=None, start=None, max_shrinks=MAX_SHRINKS, shrink=SHRINK):
    """Correction cycles from ``x0`` with the acceptance test of the module docstring.

    ``refresh(x) -> (model, value)``: the corrected model at ``x`` (its corrections refreshed there) and the
    fine model's objective at ``x`` (``math.inf`` where it has none); ``refit(x, model, t) -> x'``: the corrected
    model's fit from ``x`` within ``t`` times its trust radius (``t`` = 1 first, times ``shrink`` after each
    rejected trial of the cycle); ``settled(x, x')`` (optional): the refit moved nothing that matters, so the
    cycles end at ``x`` without a refresh; ``start``: ``(model, value)`` at ``x0`` if known (a resumed task),
    else ``refresh(x0)`` is called. At most ``cycles`` cycles. Returns a :class:`CycleResult`."""
    if int(cycles) != cycles or cycles < 0:
        raise ValueError(f"cycles must be an integer >= 0, got {cycles!r}")
    if not 0.0 < shrink < 1.0:
        raise ValueError(f"shrink must be in (0, 1), got {shrink!r}")
    out = CycleResult(x=x0, model=None, value=math.inf)
    out.model, out.value = start if start is not None else refresh(x0)
    out.refreshes = 0 if start is not None else 1
    out.values.append(out.value)
    for _ in range(int(cycles)):
        out.cycles += 1
        t = 1.0
        for _ in range(int(max_shrinks) + 1):
            trial = refit(out.x, out.model, t)
            if t == 1.0 and settled is not None and settled(out.x, trial):
                out.stopped = "settled"
                return out
            model, value = refresh(trial)
            out.refreshes += 1
            if value < out.value:
                out.x, out.model, out.value = trial, model, value
                out.values.append(value)
                break
            out.rejected += 1
            t *= shrink
        else:  # the corrected model's descent from x gains nothing on the fine model: a refit would repeat it
            out.stopped = "no gain"
            return out
    out.stopped = "budget"
    return out
