"""The compiled bearing kernel against the numpy reference, its LCP, its selection and its cache."""
import shutil

import numpy as np
import pytest
from conftest import envelope_free_matrix, run_py

import rotorbearing
from rotorbearing import JournalBearing
from rotorbearing.bearing import BearingInputError
from rotorbearing.reynolds import compiled
from rotorbearing.reynolds.lcp import solve_lcp

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba not installed")

OMEGA = 2 * np.pi * 21
C = JournalBearing().clearance

CONFIGURATIONS = {
    "paper 16x3": dict(),
    "tilt, offset, end pressures": dict(tilt_x=2e-3, tilt_y=-1e-3, z_offset=0.015, p_end_1=1e4, p_end_2=5e4),
    "film start line": dict(film_start_angle=np.pi),
    "24x6, thin oil": dict(n_circumferential=24, n_axial=6, viscosity=0.004),
    "1x1": dict(n_circumferential=1, n_axial=1),
}
# the fine mesh of the diagnosis's correction (2176 free nodes, sparse LU in the reference): two states
FINE = {"64x12 fine mesh, tilted": dict(n_circumferential=64, n_axial=12, tilt_x=1e-3, tilt_y=-5e-4)}


def states(n=12, seed=3):
    """Journal states from centred to eps = 0.9, with whirl and squeeze velocities and omega = 0."""
    rng = np.random.default_rng(seed)
    eps = np.linspace(0.0, 0.9, n)
    angle = rng.uniform(0, 2 * np.pi, n)
    r = (eps * C)[:, None] * np.c_[np.cos(angle), np.sin(angle)]
    v = rng.uniform(-0.02, 0.02, (n, 2))
    omega = np.where(np.arange(n) % 5 == 4, 0.0, OMEGA)
    a = rng.uniform(-0.05, 0.05, (n, 2)) * C
    return list(zip(r, v, omega, a))


def relative(x, ref):
    return np.abs(np.asarray(x) - ref).max() / max(np.abs(ref).max(), 1e-300)


@pytest.mark.parametrize("config", [*CONFIGURATIONS, *FINE], ids=[*CONFIGURATIONS, *FINE])
def test_compiled_kernel_equals_numpy_reference_to_round_off(config):
    """Same force, K, D, pressure, residual, cavitation set and pivoting steps along one warm-started path."""
    kw = {**CONFIGURATIONS, **FINE}[config]
    reference, fast = JournalBearing(kernel="numpy", **kw), JournalBearing(kernel="compiled", **kw)
    assert fast.kernel == "compiled" and reference.kernel == "numpy"
    path = states() if config in CONFIGURATIONS else states(n=12)[5:7]  # eps ~ 0.41, 0.49 (cheap)
    for r, v, omega, a in path:
        ref, res = reference.evaluate(r, v, omega, a), fast.evaluate(r, v, omega, a)
        scale_F = max(np.abs(ref.force).max(), 1e-9 * fast.radius * fast.length * 1e5)
        assert np.abs(res.force - ref.force).max() <= 1e-11 * scale_F
        assert relative(res.stiffness, ref.stiffness) < 1e-10
        assert relative(res.damping, ref.damping) < 1e-10
        assert relative(res.pressure, ref.pressure) < 1e-11
        assert relative(res.lcp.residual, ref.lcp.residual) < 1e-9
        assert np.array_equal(res.lcp.active_set, ref.lcp.active_set)
        assert res.lcp.iterations == ref.lcp.iterations and res.lcp.murty_steps == ref.lcp.murty_steps
        assert res.h_min == ref.h_min and res.eccentricity_ratio == pytest.approx(ref.eccentricity_ratio, rel=1e-15)
        assert res.p_max == pytest.approx(ref.p_max, rel=1e-11, abs=1e-11 * max(ref.p_max, 1.0))


def test_compiled_force_only_call_equals_the_linearised_call():
    jb = JournalBearing(kernel="compiled")
    r, v = [20e-6, -90e-6], [1e-3, -2e-3]
    full = jb.evaluate(r, v, OMEGA)
    force_only = jb.evaluate(r, v, OMEGA, linearize=False)
    assert force_only.stiffness is None and force_only.damping is None
    assert np.array_equal(full.force, force_only.force)


def test_compiled_lcp_murty_fallback_terminates_on_adversarial_start():
    """The kernel's pivoting alone: from the complement of the solution, single pivots from the start."""
    jb = JournalBearing(kernel="numpy")
    A, b, _, _ = jb.assemble([0.0, -100e-6], [2e-3, -1e-3], OMEGA)
    free = jb.ops.free
    A = np.ascontiguousarray(A.toarray()[np.ix_(free, free)])
    b = np.ascontiguousarray(b[free])
    exact = solve_lcp(A, b)
    active = ~exact.active_set
    rows, cols = np.nonzero(A)
    first, ptr = compiled.envelope(rows, cols, b.size)
    lower = np.concatenate([A[i, first[i]:i + 1] for i in range(b.size)])
    assert lower.size == ptr[-1]
    P, w, iterations, murty, status, *_ = compiled.load_kernel()._bpp(lower, first, ptr, b, active, 3, True,
                                                                      np.arange(b.size))
    assert status == 0 and murty > 0
    assert np.array_equal(active, exact.active_set)
    assert np.abs(P - exact.pressure).max() <= 1e-9 * np.abs(exact.pressure).max()
    assert P.min() >= 0 and w.min() >= -1e-10 * np.abs(b).max()


def test_envelope_cholesky_of_a_principal_submatrix_equals_lapack():
    """The kernel's envelope storage and factor against numpy's dense Cholesky of the same submatrix,
    on the RCM order of a 24 x 6 mesh, with a scattered third of the nodes left out of the set."""
    A, first, ptr, lower = envelope_free_matrix(OMEGA)
    n = A.shape[0]
    assert ptr[-1] < n * n / 4  # the band, not the square
    active = np.arange(n) % 3 != 1
    idx = np.flatnonzero(active).astype(np.int64)
    L, f, p = compiled.load_kernel()._factor_subset(lower, first, ptr, active, idx, idx.size)
    dense = np.zeros((idx.size, idx.size))
    for i in range(idx.size):
        dense[i, f[i]:i + 1] = L[p[i]:p[i + 1]]
    exact = np.linalg.cholesky(A[np.ix_(idx, idx)])
    assert np.abs(dense - exact).max() <= 1e-12 * np.abs(exact).max()


def test_kernel_selection_and_its_errors(monkeypatch):
    assert JournalBearing().kernel == "compiled"
    assert JournalBearing(lcp_method="pgs").kernel == "numpy"  # the compiled kernel pivots only
    with pytest.raises(BearingInputError, match="kernel must be one of"):
        JournalBearing(kernel="fortran")
    with pytest.raises(BearingInputError, match="lcp_method='bpp'"):
        JournalBearing(kernel="compiled", lcp_method="pgs")
    assert JournalBearing(n_circumferential=64, n_axial=12).kernel == "compiled"  # faster there too
    monkeypatch.setenv("ROTORBEARING_KERNEL", "numpy")
    assert JournalBearing().kernel == "numpy"
    assert JournalBearing(kernel="compiled").kernel == "compiled"  # an explicit choice wins


def test_kernel_keeps_warm_start_and_state_like_the_reference():
    jb = JournalBearing()
    first = jb.evaluate([0.0, -80e-6], [0, 0], OMEGA)
    again = jb.evaluate([0.0, -80e-6], [0, 0], OMEGA)
    assert first.lcp.iterations > 1 and again.lcp.iterations == 1
    state = jb.get_state()
    jb.set_state(None)
    assert jb.evaluate([0.0, -80e-6], [0, 0], OMEGA).lcp.iterations == first.lcp.iterations
    jb.set_state(state[:-1])
    with pytest.raises(ValueError, match="warm-start active set has shape"):
        jb.evaluate([0.0, -80e-6], [0, 0], OMEGA)


def test_compiled_bearing_copies_and_pickles():
    """Sweeps send bearings to workers and FMU states deep-copy them: same results after both."""
    import copy
    import pickle

    jb = JournalBearing(kernel="compiled")
    ref = jb.evaluate([10e-6, -90e-6], [1e-3, 0], OMEGA)
    for other in (copy.deepcopy(jb), pickle.loads(pickle.dumps(jb))):
        assert other.kernel == "compiled"
        res = other.evaluate([10e-6, -90e-6], [1e-3, 0], OMEGA)
        assert np.array_equal(res.force, ref.force) and np.array_equal(res.stiffness, ref.stiffness)


def test_bundled_copy_of_the_package_reuses_the_persistent_kernel_cache(tmp_path):
    """An FMU runs a renamed copy of the package from a fresh directory: the kernel must come from
    the same content-addressed file and load from numba's cache, not compile again."""
    JournalBearing().evaluate([0.0, -80e-6], [0, 0], OMEGA)  # compiles into the cache if it is cold
    kernel_file = compiled.load_kernel().__file__
    code = """
        import json, sys
        sys.path.insert(0, sys.argv[1])
        import rotorbearing_bundle_copy as pkg
        from rotorbearing_bundle_copy.reynolds import compiled
        jb = pkg.JournalBearing()
        jb.evaluate([0.0, -80e-6], [0, 0], 130.0)
        kernel = compiled.load_kernel()
        print(json.dumps(dict(kernel=jb.kernel, file=kernel.__file__, hits=sum(kernel.evaluate.stats.cache_hits.values()),
                              misses=sum(kernel.evaluate.stats.cache_misses.values()))))
    """
    for copy in ("first", "second"):
        shutil.copytree(rotorbearing.__path__[0], tmp_path / copy / "rotorbearing_bundle_copy",
                        ignore=shutil.ignore_patterns("__pycache__"))
        out = run_py(code, tmp_path / copy)
        assert out["kernel"] == "compiled" and out["file"] == kernel_file
        assert out["hits"] >= 1 and out["misses"] == 0
