"""Global multi-start search of a candidate effect's parameters (issue 13, item 2).

Local fits (:meth:`.fit.Problem.fit`, ``scipy.optimize.least_squares``) end in the basin of their start; the tilt's
objective has several (its direction enters through the cavitation pattern of both films), and a large
groove pressure pulls the baseline's misalignment far from the truth. Instead of case-tuned starts,
:func:`global_search` covers the parameter space:

1. **starts** (:class:`Space`, placed by a named strategy of :data:`START_STRATEGIES`, as scipy names
   its methods): ``"grid"`` (the default) log-spaces a size over its bounds and gives a direction
   parameter (the tilt, a polar pair) an odd number of directions around the full circle -- with the
   tilt's symmetry (tilt and -tilt act alike) N odd directions over 2 pi give N distinct ones, pi / N
   apart -- at each of its log-spaced magnitudes; ``"halton"`` places as many quasi-random points over
   the same bounds (scrambled Halton sequence);
2. **brief fits** from every start on the coarse model with the corrections frozen where the search
   starts (a few least-squares iterations each; first the other parameters -- the misalignment, the accepted
   effects -- at the start's values of the candidate's, a profile, then all), run as independent
   tasks through the sweep layer
   (:func:`rotorbearing.sweep.run_sweep`, ``workers=1`` by default: a plain loop, so it also works
   inside a sweep worker);
3. **basins**: the end points clustered by :meth:`Space.distance` (sizes on a log scale, directions
   modulo the symmetry period), best first;
4. **screening** of up to ``n_screen`` basins (best first on the coarse model): one correction cycle each on
   the fine model (its own fine-mesh and nonlinear-orbit corrections at its own point, a refit; with the
   managed fine stage, :data:`FINE_STAGE`, also the corrections refreshed at the refit's point and the point
   accepted only if the fine model's chi^2 is lower there, :mod:`.cycles`; independent tasks again), which
   ranks them anew. The coarse ranking alone is not enough: the corrections frozen at the
   search's start were made without the candidate, and near a detection limit the candidate's effect is of
   the coarse mesh's error's size (a 0.8 mrad tilt: its right direction ranked fourth of eight basins on the
   coarse model, 236 against 148, and first after one cycle, 109 against 128);
5. **refinement** of the best ``n_refine`` screened basins: the remaining correction cycles, so basins are
   compared at fine-mesh accuracy; the best refined one is the result.

The generic part (:func:`global_search`) knows no bearing: it takes two task functions
``fit_task(task, rng)`` and ``refine_task(task, rng)`` that return plain data ``{"x": {...}, "fun": f,
"evaluations": n, "bearing_solves": n}``; :func:`search_candidate` supplies the diagnosis's ones
(:func:`coarse_fit_task`, :func:`refine_fit_task`), which rebuild the problem from plain data (the
folder's path, the observations' sigmas, the frozen corrections) as the sweep contract requires.
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .. import effects as effect_registry
from ..bearing import BearingInputError
from ..models import EquilibriumError
from ..sweep import run_sweep
from .effects import EquilibriumFailure

__all__ = ["Size", "Polar", "Space", "Basin", "SearchResult", "global_search", "cluster", "SPACES", "space_for",
           "START_STRATEGIES", "SCREEN_BASINS", "register_start_strategy", "start_points", "grid_starts", "halton_starts",
           "search_candidate", "coarse_fit_task", "refine_fit_task", "problem_spec"]


@dataclass(frozen=True)
class Size:
    """A positive size parameter, log-spaced starts over [lo, hi]; ``neutral`` the no-effect value (the
    log distance is taken of ``|value - neutral|`` when ``relative`` is False, of ``value`` else)."""
    name: str
    lo: float
    hi: float
    n: int
    scale: float = math.log(1.3)  # basin radius on ln(value): 30 %

    def starts(self):
        return [{self.name: float(v)} for v in np.geomspace(self.lo, self.hi, self.n)]

    dimension = 1

    def from_unit(self, u):
        """The point at ``u`` in [0, 1): log-uniform over [lo, hi]."""
        return {self.name: float(self.lo * (self.hi / self.lo) ** float(u[0]))}

    def coordinates(self, x):
        return [math.log(max(float(x[self.name]), 1e-300)) / self.scale]

    def distance(self, p, q):
        return abs(self.coordinates(p)[0] - self.coordinates(q)[0])


@dataclass(frozen=True)
class Polar:
    """A direction parameter as the pair (``x_name``, ``y_name``) = m (cos phi, sin phi): magnitudes
    log-spaced over [lo, hi] (``n_magnitudes``), ``n_directions`` directions around the full circle
    (2 pi k / n); ``period`` is the direction's symmetry (pi: the pair and its negative act alike)."""
    x_name: str
    y_name: str
    lo: float
    hi: float
    n_magnitudes: int
    n_directions: int
    period: float = 2 * math.pi
    scale: float = math.log(1.3)  # basin radius on ln(magnitude): 30 % ...
    direction_scale: float = math.radians(20.0)  # ... and on the direction: 20 degrees

    def starts(self):
        out = []
        for m in np.geomspace(self.lo, self.hi, self.n_magnitudes):
            for k in range(self.n_directions):
                phi = 2 * math.pi * k / self.n_directions
                out.append({self.x_name: float(m * math.cos(phi)), self.y_name: float(m * math.sin(phi))})
        return out

    dimension = 2

    def from_unit(self, u):
        """The point at ``u`` in [0, 1)^2: magnitude log-uniform over [lo, hi], direction uniform over the
        full circle."""
        m = self.lo * (self.hi / self.lo) ** float(u[0])
        phi = 2 * math.pi * float(u[1])
        return {self.x_name: float(m * math.cos(phi)), self.y_name: float(m * math.sin(phi))}

    def polar(self, x):
        tx, ty = float(x[self.x_name]), float(x[self.y_name])
        return math.hypot(tx, ty), math.atan2(ty, tx) % self.period

    def distance(self, p, q):
        mp_, ap = self.polar(p)
        mq, aq = self.polar(q)
        da = abs(ap - aq) % self.period
        da = min(da, self.period - da)
        dm = math.log(max(mp_, 1e-300) / max(mq, 1e-300)) / self.scale
        return math.hypot(dm, da / self.direction_scale)


@dataclass(frozen=True)
class Space:
    """The searched parameters of one candidate: independent axes (a start is one point of their grid)."""
    axes: tuple

    def starts(self):
        pts = [{}]
        for ax in self.axes:
            pts = [{**p, **s} for p in pts for s in ax.starts()]
        return pts

    def distance(self, p, q):
        return math.sqrt(sum(ax.distance(p, q) ** 2 for ax in self.axes))

    @property
    def dimension(self):
        return sum(ax.dimension for ax in self.axes)

    def from_unit(self, u):
        """The point at ``u`` in the unit cube of :attr:`dimension` (each axis takes its own coordinates)."""
        out, k = {}, 0
        for ax in self.axes:
            out.update(ax.from_unit(u[k:k + ax.dimension]))
            k += ax.dimension
        return out

    @property
    def names(self):
        out = []
        for ax in self.axes:
            out += [ax.name] if isinstance(ax, Size) else [ax.x_name, ax.y_name]
        return out


def space_for(effect: str) -> "Space | None":
    """The search space of ``effect`` from its registry entry's ``search`` axes (``effects.SearchAxis``),
    or None when it has none (the third harmonic is linear, solved exactly in every evaluation). A start
    without an equilibrium is skipped and counted."""
    axes = effect_registry.get(effect).search
    if not axes:
        return None
    out = []
    for a in axes:
        scale = {} if a.basin_scale is None else {"scale": a.basin_scale}
        if a.kind == "size":
            out.append(Size(a.names[0], a.low, a.high, n=a.n, **scale))
        else:
            out.append(Polar(a.names[0], a.names[1], a.low, a.high, n_magnitudes=a.n, n_directions=a.n_directions,
                             period=a.period, **scale))
    return Space(tuple(out))


class _Spaces(Mapping):
    """``SPACES[name]``: :func:`space_for` read from the registry at every access (an effect registered
    later is searched too); only effects with search axes are keys."""

    def __getitem__(self, name):
        space = space_for(name) if name in effect_registry.names() else None
        if space is None:
            raise KeyError(name)
        return space

    def __iter__(self):
        return iter([n for n in effect_registry.names() if effect_registry.get(n).search])

    def __len__(self):
        return sum(1 for _ in self)


SPACES = _Spaces()


# ---------------------------------------------------------------------------------------------- start strategies
def grid_starts(space, n=None, seed=0):
    """The grid of every axis's own starts (:meth:`Space.starts`: log-spaced sizes, directions evenly
    around the circle), in its order; ``n`` and ``seed`` are not used (the grid is what the axes say)."""
    return space.starts()


def halton_starts(space, n=None, seed=0):
    """``n`` (default: as many as the grid) quasi-random points of a scrambled Halton sequence
    (``scipy.stats.qmc.Halton``, ``seed``) mapped into the space by :meth:`Space.from_unit`: the same bounds
    as the grid, no two starts on one grid line."""
    import scipy.stats.qmc

    n = len(space.starts()) if n is None else int(n)
    if n < 1:
        raise ValueError(f"a search needs at least one start, got n = {n}")
    u = scipy.stats.qmc.Halton(d=space.dimension, scramble=True, seed=seed).random(n)
    return [space.from_unit(row) for row in u]


#: name -> ``strategy(space, n=None, seed=0) -> [start point]``: how :func:`global_search` places its starts
START_STRATEGIES = {"grid": grid_starts, "halton": halton_starts}


def register_start_strategy(name, function):
    """Add a start strategy under ``name`` (``function(space, n=None, seed=0)`` returns the start points)."""
    if name in START_STRATEGIES:
        raise ValueError(f"start strategy {name!r} is already registered")
    START_STRATEGIES[name] = function
    return function


def start_points(space, strategy="grid", **options):
    """The start points of ``space`` by the named ``strategy`` (:data:`START_STRATEGIES`)."""
    try:
        make = START_STRATEGIES[strategy]
    except KeyError:
        raise ValueError(f"unknown start strategy {strategy!r}; valid: {', '.join(START_STRATEGIES)}") from None
    return [dict(p) for p in make(space, **options)]


@dataclass
class Basin:
    """End points of the brief fits that lie within one radius of the best of them."""
    x: dict  # the best end point's parameters (all of them: searched and nuisance)
    fun: float  # its objective on the coarse model
    members: list  # indices of the starts that ended here
    screened_fun: float | None = None  # its objective after one correction cycle (the screening)
    screened: dict | None = None  # the screening task's whole result
    refined_x: dict | None = None
    refined_fun: float | None = None
    refined: dict | None = None  # the refine task's whole result (e.g. the corrections at the basin)

    @property
    def n_members(self):
        return len(self.members)


@dataclass
class SearchResult:
    """scipy-like: ``x``, ``fun`` of the best refined basin; every basin found, best first."""
    x: dict | None
    fun: float
    basins: list
    best: Basin | None
    n_starts: int
    n_fits: int  # brief fits that ended (starts without an equilibrium are not counted)
    n_refined: int
    bearing_solves: int
    evaluations: int
    success: bool
    message: str
    runtime_s: float
    failures: list = field(default_factory=list)

    def summary(self):
        lines = [f"{self.message}: {len(self.basins)} basin(s) from {self.n_fits}/{self.n_starts} starts, "
                 f"{self.n_refined} refined, {self.bearing_solves} bearing solves, {self.runtime_s:.1f} s"]
        for b in self.basins:
            scr = f", screened {b.screened_fun:.1f}" if b.screened_fun is not None else ""
            ref = f", refined {b.refined_fun:.1f}" if b.refined_fun is not None else ""
            lines.append(f"  basin of {b.n_members} start(s): coarse {b.fun:.1f}{scr}{ref}")
        return "\n".join(lines)


def cluster(points, values, distance, radius=1.0):
    """Greedy clustering, best value first: a point joins the first basin whose representative (its best
    point) is within ``radius``; else it opens a new basin. Returns [(representative index, [members])]."""
    order = sorted(range(len(points)), key=lambda i: values[i])
    basins = []
    for i in order:
        for rep, members in basins:
            if distance(points[rep], points[i]) <= radius:
                members.append(i)
                break
        else:
            basins.append((i, [i]))
    return basins


def global_search(fit_task, refine_task, base_task, space, *, n_refine=2, n_screen=None, radius=1.0, workers=1,
                  progress=False, extra_starts=(), strategy="grid", strategy_options=None):
    """Multi-start search (module docstring). ``base_task``: plain data common to every task; a task is
    ``{**base_task, "start": point}``. ``strategy``: how the starts are placed in ``space``, a name of
    :data:`START_STRATEGIES` (``"grid"``, ``"halton"``, ...) with its ``strategy_options`` (``n``, ``seed``).
    ``extra_starts``: further points (e.g. the current fit's) added to them. ``n_screen``: basins screened
    by one refinement cycle before the best ``n_refine`` of them are refined (None: :data:`SCREEN_BASINS`;
    0 or at most ``n_refine``: no screening, the coarse ranking decides; then ``refine_task`` is called once per
    basin with ``base_task``'s cycles). ``refine_task`` takes ``"cycles"`` and an optional ``"resume"`` (an
    earlier result of its own at the start) in its task. Returns a :class:`SearchResult`."""
    t0 = time.perf_counter()
    starts = start_points(space, strategy, **(strategy_options or {})) + [dict(s) for s in extra_starts]
    tasks = [{**base_task, "id": i, "start": s} for i, s in enumerate(starts)]
    sw = run_sweep(fit_task, tasks, workers=workers, progress=progress, desc="search starts")
    _raise_on_broken_tasks(sw, "search start")
    ends, values, idx = [], [], []
    solves, evals = _costs(sw)
    for i in sw.ids:
        r = sw.results[i]
        if r.get("x") is None or not np.isfinite(r.get("fun", np.inf)):
            continue
        ends.append(r["x"])
        values.append(float(r["fun"]))
        idx.append(i)
    failures = [f"start {i}: {sw.results[i]['error']}" for i in sw.ids if sw.results[i].get("error")]
    basins = [Basin(x=ends[rep], fun=values[rep], members=[idx[m] for m in members])
              for rep, members in cluster(ends, values, space.distance, radius)]
    if not basins:
        return SearchResult(x=None, fun=math.inf, basins=[], best=None, n_starts=len(starts), n_fits=0, n_refined=0,
                            bearing_solves=solves, evaluations=evals, success=False,
                            message="no start had a solution", runtime_s=time.perf_counter() - t0, failures=failures)
    n_refine = max(1, n_refine)
    n_screen = SCREEN_BASINS if n_screen is None else int(n_screen)
    cycles = int(base_task.get("cycles", 2))
    if n_screen > n_refine and cycles > 1:
        screened = basins[:n_screen]
        found, s, e = _fine_stage(refine_task, base_task, screened, workers, progress, failures, "search screen",
                                  lambda b: {"start": b.x, "cycles": 1, "screen": True})
        solves, evals = solves + s, evals + e
        for b, r in zip(screened, found):
            if r is not None:
                b.screened_fun, b.screened = float(r["fun"]), r
        ranked = sorted((b for b in screened if b.screened_fun is not None), key=lambda b: b.screened_fun)
        top = (_distinct(ranked, n_refine, lambda a, b: space.distance(a.screened["x"], b.screened["x"]) <= radius)
               if FINE_STAGE in MANAGED_STAGES else ranked[:n_refine])
        rest = lambda b: {"start": b.screened["x"], "cycles": cycles - 1, "resume": b.screened}
    else:
        top = basins[:n_refine]
        rest = lambda b: {"start": b.x}
    found, s, e = _fine_stage(refine_task, base_task, top, workers, progress, failures, "search refine", rest)
    solves, evals = solves + s, evals + e
    for b, r in zip(top, found):
        if r is not None:
            b.refined_x, b.refined_fun, b.refined = r["x"], float(r["fun"]), r
    done = [b for b in top if b.refined_fun is not None]
    best = min(done, key=lambda b: b.refined_fun) if done else None
    msg = (f"best of {len(done)} refined basin(s)" if best is not None else "no basin could be refined")
    return SearchResult(x=best.refined_x if best else None, fun=best.refined_fun if best else math.inf,
                        basins=basins, best=best, n_starts=len(starts), n_fits=len(ends), n_refined=len(done),
                        bearing_solves=solves, evaluations=evals, success=best is not None, message=msg,
                        runtime_s=time.perf_counter() - t0, failures=failures)


def _distinct(ranked, n, same):
    """The first ``n`` of ``ranked`` (best first) none of which is ``same`` as a better chosen one; fewer if
    fewer are distinct. Two screened basins that ended in one basin would spend the refinement's budget on the
    same answer twice: their screened chi^2 are the fine model's at their own points (:mod:`.cycles`), so the
    better one stands for both."""
    out = []
    for b in ranked:
        if len(out) == n:
            break
        if not any(same(a, b) for a in out):
            out.append(b)
    return out


#: basins screened by one correction cycle before the best n_refine are refined (global_search): the coarse
#: ranking is unreliable where the candidate's effect is of the coarse mesh error's size; each screened basin
#: costs one fine-mesh correction and a brief refit
SCREEN_BASINS = 6


def _fine_stage(refine_task, base_task, basins, workers, progress, failures, desc, task_of):
    """One stage of fine-model tasks, one per basin (``task_of(basin)``: its task's own entries); a task's
    error is appended to ``failures``. Returns (per basin its result, None where it has no finite end point;
    bearing solves; evaluations)."""
    tasks = [{**base_task, "id": k, **task_of(b)} for k, b in enumerate(basins)]
    sr = run_sweep(refine_task, tasks, workers=workers, progress=progress, desc=desc)
    _raise_on_broken_tasks(sr, desc)
    found = [None] * len(basins)
    for k in sr.ids:
        r = sr.results[k]
        if r.get("x") is not None and np.isfinite(r.get("fun", np.inf)):
            found[k] = r
        elif r.get("error"):
            failures.append(f"{desc} {k}: {r['error']}")
    return (found, *_costs(sr))


def _costs(sweep_result):
    """(bearing solves, evaluations) summed over a sweep's task results."""
    results = [sweep_result.results[i] for i in sweep_result.ids]
    return (sum(int(r.get("bearing_solves", 0)) for r in results),
            sum(int(r.get("evaluations", 0)) for r in results))


def _raise_on_broken_tasks(sweep_result, what):
    """A task that raised (rather than returning a start without an end point, as a fit whose start has no
    equilibrium does) is a defect of the task, its inputs or the model: never counted as a dead start."""
    if sweep_result.failures:
        lines = "\n".join(f"  {f.task_id}: {f.error}" for f in sweep_result.failures[:5])
        raise RuntimeError(f"{len(sweep_result.failures)} {what} task(s) failed (not a start without a solution):\n"
                           f"{lines}\nfirst traceback:\n{sweep_result.failures[0].traceback}")


# ---------------------------------------------------------------------------------------------- diagnosis
def problem_spec(problem, folder_path):
    """Plain data from which a task rebuilds ``problem`` (sweep contract: no heavy objects in a task):
    the folder, the meshes, the observations' current sigmas and the frozen corrections."""
    c = problem.corrections
    corr, dB1, dB3 = c.corr.copy(), c.dB1.copy(), c.dB3.copy()
    return dict(folder=str(folder_path), mesh=list(problem.model.mesh),
                fine_mesh=list(problem.fine.mesh) if problem.fine is not None else None,
                nonlinear_orbit=bool(problem.nonlinear_orbit), linearization=problem.model.linearization,
                sigma_noise=problem.obs.sigma_noise.copy(), sigma_model=problem.obs.sigma_model.copy(),
                corr=corr, dB1=dB1, dB3=dB3, guesses=problem.model.guesses(),
                fine_guesses=problem.fine.guesses() if problem.fine is not None else None,
                fine_anchor=problem.fine_anchor() if problem.fine is not None and problem.fine.reuse else None)


def _rebuild(spec, fine):
    import dataclasses

    from ..datafolder import read_folder
    from .fit import Corrections, Problem
    from .gap import build_observations

    folder = read_folder(spec["folder"])
    obs = dataclasses.replace(build_observations(folder), sigma_noise=np.asarray(spec["sigma_noise"], float),
                              sigma_model=np.asarray(spec["sigma_model"], float))
    problem = Problem(obs, folder.rig, mesh=tuple(spec["mesh"]),
                      fine_mesh=tuple(spec["fine_mesh"]) if fine and spec["fine_mesh"] else None,
                      nonlinear_orbit=spec["nonlinear_orbit"], linearization=spec["linearization"], check_mesh=None)
    problem = problem.with_corrections(Corrections(spec["corr"], spec["dB1"], spec["dB3"]))
    problem.model.set_guesses(spec.get("guesses"))  # warm starts: equilibria and cavitation sets per speed
    if problem.fine is not None:
        problem.fine.set_guesses(spec.get("fine_guesses"))
        problem.set_fine_anchor(spec.get("fine_anchor"))
    return problem


#: errors that end a brief fit from a start without an end point (the model has no equilibrium there, the
#: journal reaches the clearance, a singular system); any other error is a defect and fails the search
DEAD_START_ERRORS = (EquilibriumFailure, EquilibriumError, BearingInputError, np.linalg.LinAlgError,
                     FloatingPointError)


#: how the brief fits of the search's starts update their Jacobian (:meth:`.fit.Problem.fit`'s
#: ``jacobian_updates``): ``"full"`` (a finite-difference one at every accepted step, the default) or
#: ``"broyden"`` (one finite-difference Jacobian per fit, then rank-one updates: 1.8x cheaper brief fits);
#: ``ROTORBEARING_SEARCH_JACOBIAN`` chooses it. Broyden is off by default: it loses the test suite's large
#: groove pressure (0.6 bar, five speeds: ``unexplained``) and moves the verdict set's groove + tilt folder's
#: parameters by 2-5 standard errors (docs/performance.md, "Diagnosis", 2026-12-18 afternoon)
SEARCH_JACOBIAN_UPDATES = os.environ.get("ROTORBEARING_SEARCH_JACOBIAN", "full").strip().lower()


def coarse_fit_task(task, rng):
    """Sweep task: a brief least-squares fit of ``task["effects"]`` from ``task["theta"]`` updated by ``task["start"]``
    on the coarse model with the frozen corrections of ``task["problem"]``."""
    from .fit import Corrections

    problem = _rebuild(task["problem"], fine=False)
    start = dict(task["start"])
    if not start.pop("_frozen_corrections", True):  # a start far from where the corrections were computed
        problem = problem.with_corrections(Corrections.zero(problem.obs.n))
    theta = {**task["theta"], **start}
    effects = tuple(task["effects"])
    updates = task.get("jacobian_updates", "full")
    try:
        f = _profiled_fit(problem, effects, theta, profile_first=task.get("profile_first"),
                          profile_max_iter=task.get("profile_max_iter", PROFILE_MAX_ITER),
                          max_iter=task.get("max_iter", 3), covariance=False, jacobian_updates=updates)
    except DEAD_START_ERRORS as exc:  # e.g. the film closes at this start: no end point, counted
        return dict(x=None, fun=math.inf, error=f"{type(exc).__name__}: {exc}", evaluations=problem.nfev,
                    bearing_solves=problem.bearing_solves)
    return dict(x=f.theta, fun=f.chi2, evaluations=problem.nfev, bearing_solves=problem.bearing_solves)


def refine_fit_task(task, rng):
    """Sweep task: the basin at ``task["start"]`` on the fine model -- up to ``cycles`` correction cycles
    (:func:`corrected_fit`; with the managed fine stage each proposal accepted only if the fine model's chi^2
    there is lower); stops early at the fixed point (:func:`_settled`: the refit moved no parameter, so a further
    refresh would be made where this one was), each refit of at most :data:`FINE_FIT_MAX_ITER` steps, with the
    brief fits' ``profile_first``. ``resume``: an earlier result of this task at the start (its corrections were
    computed there). Returns the point, its chi2 (the fine model's there with the managed stage; with the plain
    one, that of the corrections it was fitted with) and the corrections it carries."""
    from .fit import Corrections

    problem = _rebuild(task["problem"], fine=True)
    effects = tuple(task["effects"])
    theta = dict(task["start"])
    resume = task.get("resume")  # an earlier cycle's result at the start: its corrections were computed there
    corrections = Corrections(resume["corr"], resume["dB1"], resume["dB3"]) if resume else None
    try:
        # the linear parameters at the start (a resumed basin: at its point, whose corrections hold; else one
        # step of the coarse model with the search's frozen corrections)
        managed = FINE_STAGE in MANAGED_STAGES
        f = problem.fit(effects, theta, max_iter=0 if resume and managed else 1, covariance=False,
                        corrections=corrections)
        screening = resume is None and task.get("cycles", 2) == 1 and task.get("screen", False)
        f = corrected_fit(problem, effects, f, cycles=task.get("cycles", 2),
                          max_iter=task.get("fine_max_iter", FINE_FIT_MAX_ITER),
                          stop_early=problem.model.reuse, profile_first=bool(task.get("profile_first")),
                          start=corrections if managed else None, min_gain=SCREEN_MIN_GAIN if screening else None)
    except DEAD_START_ERRORS as exc:  # the fine model has no end point from this basin: not refined
        return dict(x=None, fun=math.inf, error=f"{type(exc).__name__}: {exc}", evaluations=problem.nfev,
                    bearing_solves=problem.bearing_solves)
    c = f.corrections
    return dict(x=f.theta, fun=f.chi2, lin=f.lin, corr=c.corr.copy(), dB1=c.dB1.copy(), dB3=c.dB3.copy(),
                evaluations=problem.nfev,
                bearing_solves=problem.bearing_solves)


#: accepted least-squares steps per correction cycle of the screening and refinement fits (each ends earlier at
#: least_squares' own convergence): basins are compared converged, not after a fixed few steps. Far from the
#: baseline (a large groove pressure moves the misalignment ~150 um) 3 steps per cycle left the truth's basin
#: far above its minimum, below a basin on the plateau where the film is full at every speed and the pressure
#: no longer acts (docs/diagnosis_search.md, "Profiles and converged fits far from the baseline")
FINE_FIT_MAX_ITER = 10
#: accepted least-squares steps of each brief fit's profile (the other parameters -- the misalignment, the
#: accepted effects -- fitted at the start's values of the candidate's, ``profile_first``); it ends earlier at
#: least_squares' own convergence. A profile is a minimum over the other parameters: after 3 steps from a
#: misalignment ~150 um from the truth's (a large groove pressure) it was not one, and no start ended in the
#: truth's basin (docs/diagnosis_search.md, "Profiles and converged fits far from the baseline")
PROFILE_MAX_ITER = 10
#: ``ROTORBEARING_SCREEN_MIN_GAIN`` (chi^2 units; unset: None, off): the screening's fits (one correction cycle per
#: basin, to rank the basins) end after a step that gained less than this (:meth:`.fit.Problem.fit`'s
#: ``min_gain``), where least_squares' relative ftol goes on while a step gains 1e-4 of chi^2. Off by default:
#: the cut measured in docs/performance.md (2026-12-18 late evening, "E"; 2026-12-24, branch finecycle)
SCREEN_MIN_GAIN = (float(os.environ["ROTORBEARING_SCREEN_MIN_GAIN"])
                   if os.environ.get("ROTORBEARING_SCREEN_MIN_GAIN", "").strip() else None)
#: how the correction cycles of every fit the selection compares run (:func:`corrected_fit`):
#: ``"plain"`` (the default: each refit taken, the chi^2 reported that of the corrections it was fitted with)
#: or ``"managed"`` (each refit's point accepted only if the fine model's chi^2 there is lower, the result
#: carrying the corrections computed at its point, :mod:`.cycles`; the screened basins refined only where
#: distinct; its refits within a trust region, :data:`TRUST_STEPS`). ``ROTORBEARING_FINE_STAGE`` chooses it.
#: "managed" is not the default: within the same 3 cycles it converges less far (tuning seed 4242's large groove
#: pressures: fine chi^2 427 and 113 against plain's 286 and 100 at plain's end points), costs 4-19 % more bearing
#: solves, and moves the verdict set's groove + tilt tilt by 9 SE to the folder's other end point, whose fine chi^2
#: is the higher (89.8 against 85.3); without the trust region it lost the test suite's two large groove
#: pressures (docs/performance.md, 2026-12-24, branch finecycle)
#: ``"firstorder"``: the managed cycles whose refits use first-order corrections (the corrections' slopes in the
#: nonlinear parameters at the accepted point, :meth:`.fit.Problem.first_order_corrections`), so that their fixed
#: point is the fine model's own optimum (0.003 SE from it on tests/test_diagnosis_fit.py's folder, zeroth order
#: 0.68 SE). Not the default: it keeps the verdict set's verdicts but moves groove + tilt's tilt 16.5 SE to a third
#: end point, costs 11-31 % more solves, and on large groove pressures its end points stay path dependent (the fine
#: chi^2 jumps ~10 within 0.1 um where the fine mesh's cavitation boundary crosses a node line) (docs/diagnosis.md,
#: "First-order corrections"; docs/performance.md, 2026-12-25, branch firstorder)
FINE_STAGES = ("plain", "managed", "firstorder")
#: the stages with the acceptance test (:mod:`.cycles`): their fits carry the corrections computed at their point
MANAGED_STAGES = ("managed", "firstorder")
FINE_STAGE = os.environ.get("ROTORBEARING_FINE_STAGE", "plain").strip().lower()
if FINE_STAGE not in FINE_STAGES:
    raise ValueError(f"ROTORBEARING_FINE_STAGE={FINE_STAGE!r}: must be one of {', '.join(FINE_STAGES)}")
#: the managed fine stage's trust region (:func:`corrected_fit`): a cycle's refit moves each nonlinear parameter by
#: at most this many of its finite-difference steps from the point where the corrections were computed (20 um of
#: misalignment, 0.5 bar of groove pressure, 2.5 mrad of tilt, 0.05 of viscosity factor), half as far after each
#: rejected trial
TRUST_STEPS = 50
#: the firstorder stage's refit uses the first-order corrections (their slopes) only from a point that the last
#: refit reached by a step of fewer than this many finite-difference steps in every nonlinear parameter (4 um of
#: misalignment, 0.1 bar, 0.5 mrad, 0.01 of viscosity factor): near the optimum, where the corrections' linear
#: part holds over the next step; after a longer step (and at the cycles' start) the zeroth-order ones for the
#: first, full trial, the slopes for the shortened trials after it is rejected. Always
#: first order (None) lost tuning seed 4242's large groove pressures: from 20 um steps at the trust region's
#: boundary the linear extrapolation of the corrections led the refits to worse points than the constant one
#: (docs/performance.md, 2026-12-25, branch firstorder). ``ROTORBEARING_FIRST_ORDER_WITHIN`` ("none": always).
FIRST_ORDER_WITHIN = (None if os.environ.get("ROTORBEARING_FIRST_ORDER_WITHIN", "").strip().lower() == "none"
                      else float(os.environ.get("ROTORBEARING_FIRST_ORDER_WITHIN", "10")))
#: how the first-order stage gets the slopes at each later point of one :func:`corrected_fit`
#: (``ROTORBEARING_FIRST_ORDER_SLOPES``): "full" (one fine correction per nonlinear parameter at every point,
#: :meth:`.fit.Problem.first_order_corrections`) or "broyden" (full at the first point, then one Broyden update
#: from the last slopes and the corrections' change, :meth:`.fit.Problem.updated_slopes`: no fine solves of its own)
FIRST_ORDER_SLOPES = os.environ.get("ROTORBEARING_FIRST_ORDER_SLOPES", "full").strip().lower()
if FIRST_ORDER_SLOPES not in ("full", "broyden"):
    raise ValueError(f"ROTORBEARING_FIRST_ORDER_SLOPES must be 'full' or 'broyden', got {FIRST_ORDER_SLOPES!r}")
#: correction cycles (corrections refreshed at the fit, refit) of every fit the selection compares: the
#: refined basins, the baseline and each accepted model (:func:`corrected_fit`)
CORRECTION_CYCLES = 3
#: a refinement cycle whose refit moves every nonlinear parameter by less than this fraction of its
#: finite-difference step (0.04 um of misalignment; far below every reported standard error) ends the cycles
SETTLED_FRACTION = 0.1


def corrected_fit(problem, effects, fit, *, cycles=CORRECTION_CYCLES, max_iter=3, covariance=False, stop_early=True,
                  profile_first=False, start=None, trace=None, min_gain=None, stage=None, first_order_within="default"):
    """``fit`` at fine-mesh accuracy, by the correction cycles of ``stage`` (None: :data:`FINE_STAGE`).

    ``"plain"`` (the default, :func:`_plain_cycles`): up to ``cycles`` times the corrections refreshed at the
    fit's point and a refit with them, each refit taken. ``"managed"``: the corrections refreshed at the fit's
    point (:meth:`.fit.Problem.corrections_at`), then up to ``cycles`` refits with the corrections of the last
    accepted point, each proposal accepted only if the fine model's chi^2 there (its corrections refreshed at it)
    is below the accepted point's, else the step shortened (:func:`.cycles.managed_cycles`); it returns the fit at
    the best accepted point with the corrections computed there (its ``chi2`` is the fine model's at its
    ``theta``; with ``covariance`` the covariance of the corrected model there); ``start``: the corrections at
    ``fit.theta`` if known (a resumed refinement), which saves their refresh; ``trace``: a list to which the
    :class:`.cycles.CycleResult` is appended. In both, ``stop_early`` ends the cycles at the fixed point
    (:func:`_settled`), and ``min_gain`` ends each refit after a step that gained less chi^2 than this
    (:meth:`.fit.Problem.fit`).

    Every fit that is compared with another (the baseline, each accepted model, each refined basin) gets the
    same cycles, so that a candidate does not gain from a cycle the model it is compared with did not get.
    ``profile_first``: in each cycle the other parameters (the misalignment, the accepted effects: all of
    ``effects`` but the last) are fitted first at the last effect's current values, then all: far from the
    baseline a joint step from a misalignment that has not yet followed the candidate moves the candidate
    instead (a groove pressure onto the plateau where the film is full at every speed).

    ``"firstorder"``: the managed cycles whose refits use first-order corrections at the accepted point
    (:meth:`.fit.Problem.first_order_corrections`: the slopes of the corrections in the nonlinear parameters,
    computed once per accepted point from which a refit starts, ``len(nl_spec(effects))`` fine corrections each),
    so that the fixed point is the fine model's own optimum (:mod:`.cycles`). ``first_order_within``: the short-step rule's
    :data:`FIRST_ORDER_WITHIN` for this call ("default": that constant; None: slopes from the first refit on, as
    a polish of a zeroth-order fixed point needs, where a zeroth-order refit does not move). The acceptance test, the trust
    region and the fit returned are the managed stage's: the fit carries the zeroth-order corrections at its
    point (its chi2 the fine model's there; its covariance the zeroth-order corrected model's), so that every
    later use of them (profiles, held-out fits, the candidates' frozen corrections) is as with "managed"."""
    stage = FINE_STAGE if stage is None else stage
    if stage == "plain":
        return _plain_cycles(problem, effects, fit, cycles=cycles, max_iter=max_iter, covariance=covariance,
                             stop_early=stop_early, profile_first=profile_first, min_gain=min_gain)
    if stage not in MANAGED_STAGES:
        raise ValueError(f"stage must be one of {', '.join(FINE_STAGES)}, got {stage!r}")
    from .cycles import managed_cycles
    from .fit import nl_spec

    effects = tuple(effects)
    within = FIRST_ORDER_WITHIN if first_order_within == "default" else first_order_within

    first = {}  # id(zeroth-order corrections) -> (them, their first-order extension at the same point)
    near = {}  # id -> the corrections at points reached by a step shorter than FIRST_ORDER_WITHIN steps (kept, so
    # that no later corrections reuse the id)
    came_from = {}  # "point": the point the last refit started from; "slopes": the last first-order corrections

    def refresh(point):
        theta, lin = point
        try:
            corrections = problem.corrections_at(theta, lin, effects)
            value = problem.with_corrections(corrections).evaluate(theta, effects).chi2
        except DEAD_START_ERRORS:  # no equilibrium at the trial point: rejected
            return None, math.inf
        if within is not None and "point" in came_from and _within(came_from["point"][0], theta, effects, within):
            near[id(corrections)] = corrections
        return corrections, value

    def refit(point, corrections, t):
        came_from["point"] = point
        # the slopes at the accepted point, once per point (the shortened trials reuse them), where it was reached by
        # a short step (near the optimum) or the zeroth-order refit's proposal was rejected (t < 1: the shortened
        # trials); the full trial after a long step (far from the optimum) with the zeroth-order corrections
        if stage == "firstorder" and (id(corrections) in near or t < 1.0 or within is None):
            if id(corrections) not in first:
                last = came_from.get("slopes")
                if FIRST_ORDER_SLOPES == "broyden" and last is not None:
                    extended = problem.updated_slopes(last, corrections, point[0], point[1])
                else:
                    extended = problem.first_order_corrections(point[0], point[1], effects, base=corrections)
                first[id(corrections)] = (corrections, extended)
            corrections = came_from["slopes"] = first[id(corrections)][1]
        box = {name: (float(point[0][name]) - t * TRUST_STEPS * step, float(point[0][name]) + t * TRUST_STEPS * step)
               for name, _, step, *_ in nl_spec(effects) if name in point[0]}
        f = _profiled_fit(problem, effects, point[0], profile_first=profile_first, profile_max_iter=max_iter,
                          max_iter=max_iter, covariance=False, corrections=corrections, box=box, min_gain=min_gain)
        return f.theta, f.lin

    settled = (lambda p, q: _settled(p[0], q[0], effects)) if stop_early else None
    begin = None if start is None else (start, problem.with_corrections(start).evaluate(fit.theta, effects).chi2)
    result = managed_cycles((fit.theta, fit.lin), refresh, refit, cycles=cycles, settled=settled, start=begin)
    if trace is not None:
        trace.append(result)
    if not math.isfinite(result.value):
        raise EquilibriumFailure("the fine model has no equilibrium at the start of the correction cycles")
    # the fit at the accepted point itself (no step): its chi2 is the fine model's there, its covariance the
    # corrected model's
    return problem.fit(effects, result.x[0], max_iter=0, covariance=covariance, corrections=result.model)


def _plain_cycles(problem, effects, fit, *, cycles, max_iter, covariance, stop_early, profile_first, min_gain):
    """The plain correction cycles (``FINE_STAGE`` "plain"): up to ``cycles`` times the corrections refreshed at
    the fit's point and a refit with them, each refit taken; stops at the fixed point (:func:`_settled`) with
    ``stop_early``. The fit returned carries the corrections it was fitted with (computed at the point it started
    from), and its chi2 is the coarse model's with them."""
    for _ in range(cycles):
        before = fit.theta
        fit = _profiled_fit(problem, effects, fit.theta, profile_first=profile_first, profile_max_iter=max_iter,
                            max_iter=max_iter, covariance=covariance,
                            corrections=problem.corrections_at(fit.theta, fit.lin, effects), min_gain=min_gain)
        if stop_early and _settled(before, fit.theta, effects):
            break
    return fit


def _profiled_fit(problem, effects, theta, *, profile_first, profile_max_iter, max_iter, covariance, **fit_options):
    """:meth:`.fit.Problem.fit` of ``effects`` from ``theta``; with ``profile_first`` the other parameters (the
    misalignment, the accepted effects: all of ``effects`` but the last) are fitted first, at most
    ``profile_max_iter`` steps, at the last effect's values in ``theta`` (a profile). ``fit_options`` go to both
    fits (``corrections``, ``jacobian_updates``)."""
    if profile_first and effects:
        theta = problem.fit(effects[:-1], theta, max_iter=profile_max_iter, covariance=False, **fit_options).theta
    return problem.fit(effects, theta, max_iter=max_iter, covariance=covariance, **fit_options)


def _within(before, after, effects, n_steps):
    """True if no nonlinear parameter of ``effects`` (and the misalignment) moved by ``n_steps`` of its step."""
    from .fit import nl_spec

    return all(abs(float(after[name]) - float(before[name])) < n_steps * step
               for name, _, step, *_ in nl_spec(effects) if name in before and name in after)


def _settled(before, after, effects):
    """True if no nonlinear parameter of ``effects`` (and the misalignment) moved by SETTLED_FRACTION of its step."""
    from .fit import nl_spec

    return all(abs(float(after[name]) - float(before[name])) < SETTLED_FRACTION * step
               for name, _, step, *_ in nl_spec(effects))


def search_candidate(problem, folder_path, effects, candidate, theta, *, space=None, n_refine=2, workers=1,
                     max_iter=3, cycles=CORRECTION_CYCLES, include_current=True, progress=False, nuisance_starts=(),
                     profile_first=True, strategy="grid", strategy_options=None):
    """Global search of ``candidate``'s parameters on top of ``effects`` (the accepted ones; ``candidate``
    is appended) from the current fit's parameters ``theta`` (their misalignment and accepted effects
    start every brief fit). ``problem``'s current corrections are the frozen ones of the coarse phase.
    ``include_current``: also start from ``theta``'s own values of the candidate's parameters, if any.
    ``nuisance_starts``: further values of the other parameters (e.g. the misalignment read from the data
    instead of the current fit); every grid point is started from each of them too, on the coarse model
    without the frozen corrections (those hold only near the fit they were computed at).
    ``profile_first``: each brief fit first fits the other parameters at the start's values of the
    candidate's (a profile), then all of them. ``strategy``, ``strategy_options``: the start strategy
    (:func:`global_search`); the nuisance starts use the same points."""
    space = space or SPACES[candidate]
    eff = tuple(effects) + (candidate,) if candidate not in effects else tuple(effects)
    base = dict(problem=problem_spec(problem, folder_path), effects=list(eff), theta=dict(theta),
                max_iter=max_iter, cycles=cycles, profile_first=bool(profile_first),
                jacobian_updates=SEARCH_JACOBIAN_UPDATES)
    extra = []
    if include_current and all(n in theta for n in space.names):
        extra.append({n: theta[n] for n in space.names})
    for nz in nuisance_starts:
        extra += [{**nz, **g, "_frozen_corrections": False}
                  for g in start_points(space, strategy, **(strategy_options or {}))]
    return global_search(coarse_fit_task, refine_fit_task, base, space, n_refine=n_refine, workers=workers,
                         progress=progress, extra_starts=extra, strategy=strategy, strategy_options=strategy_options)


def fit_candidate(problem, folder_path, effects, candidate, theta, *, workers=1, covariance=True, **options):
    """The candidate's fit for the selection: its global search (:func:`search_candidate`, from
    ``problem``'s corrections), then one least-squares pass with the covariance and the corrections of the
    best basin (the result's ``corrections``; ``problem`` is left as it is).
    Returns ``(FitResult, SearchResult)``; a candidate without a searched parameter (the third harmonic,
    linear) is fitted directly from ``theta`` (``SearchResult`` None). Raises ``EquilibriumFailure`` when
    no basin could be refined."""
    from .effects import EquilibriumFailure
    from .fit import Corrections

    eff = tuple(effects) + (candidate,) if candidate not in effects else tuple(effects)
    if candidate not in SPACES:
        f = problem.fit(eff, theta, max_iter=6, covariance=False)
        return corrected_fit(problem, eff, f, max_iter=3, covariance=covariance), None
    res = search_candidate(problem, folder_path, effects, candidate, theta, workers=workers, **options)
    if not res.success:
        raise EquilibriumFailure(f"global search of {candidate}: {res.message}")
    r = res.best.refined
    # managed: at the best basin's point itself, with the corrections computed there (its chi2 the fine model's)
    return problem.fit(eff, res.x, max_iter=0 if FINE_STAGE in MANAGED_STAGES else 2, covariance=covariance,
                       corrections=Corrections(r["corr"], r["dB1"], r["dB3"])), res
