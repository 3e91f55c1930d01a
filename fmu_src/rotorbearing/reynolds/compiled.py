"""Load the compiled bearing kernel (:mod:`.kernel`) with a persistent numba cache.

numba's on-disk cache (``cache=True``) sits next to the source file and is keyed by that
file's path and time stamp.  An FMU importer extracts the FMU, and with it this package, to
a fresh temporary directory at every instantiation (fmpy does), so a cache next to the
bundled source would be cold every time.  The kernel module therefore imports nothing from
the package: :func:`load_kernel` copies its source once to a content-addressed path,

    <cache dir>/kernel-<sha256 of the source, 16 hex>/rotorbearing_kernel_<same>.py

(cache dir: ``ROTORBEARING_CACHE_DIR``, else ``$XDG_CACHE_HOME/rotorbearing``, else
``~/.cache/rotorbearing``, else the temp directory), and imports it from there under that
module name.  Every build, bundle and process with the same kernel source shares one file
and one compiled cache; a changed kernel gets a new directory.  The copy is written to a
temporary name and linked into place, so concurrent first runs never see a partial file
nor replace one another's copy (which would reset numba's time-stamp check).

``ROTORBEARING_KERNEL=numpy`` makes :class:`rotorbearing.JournalBearing` default to the
numpy reference (process-wide); :func:`available` says whether numba can be used at all.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np

_SOURCE = Path(__file__).with_name("kernel.py")
_lock = threading.Lock()
_kernel = None
_error: str | None = None


def cache_root() -> Path:
    explicit = os.environ.get("ROTORBEARING_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "rotorbearing"
    try:
        return Path.home() / ".cache" / "rotorbearing"
    except (RuntimeError, KeyError):  # no HOME and no passwd entry (a host with a bare environment)
        return Path(tempfile.gettempdir()) / f"rotorbearing-{os.getuid()}"


def _stable_copy(source: bytes, digest: str) -> Path:
    name = f"rotorbearing_kernel_{digest}"
    candidates = [cache_root(), Path(tempfile.gettempdir()) / f"rotorbearing-{os.getuid()}"]
    last_error = None
    for root in candidates:
        target_dir = root / f"kernel-{digest}"
        target = target_dir / f"{name}.py"
        try:
            if target.is_file() and target.read_bytes() == source:
                return target
            target_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target_dir, prefix=".kernel-", suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(source)
                try:
                    os.link(tmp, target)  # atomic, never replaces a copy another process wrote
                except FileExistsError:
                    pass
            finally:
                os.unlink(tmp)
            if target.read_bytes() == source:
                return target
            last_error = f"{target} exists with other content"
        except OSError as exc:
            last_error = f"{root}: {exc}"
    raise OSError(f"no writable cache directory for the compiled kernel ({last_error})")


def load_kernel():
    """The compiled kernel module (cached after the first call); raises ImportError if numba is missing."""
    global _kernel, _error
    if _kernel is not None:
        return _kernel
    with _lock:
        if _kernel is not None:
            return _kernel
        if _error is not None:
            raise ImportError(_error)
        try:
            import numba  # noqa: F401
        except ImportError as exc:
            _error = f"the compiled bearing kernel needs numba ({exc}); kernel='numpy' runs without it"
            raise ImportError(_error) from None
        source = _SOURCE.read_bytes()
        digest = hashlib.sha256(source).hexdigest()[:16]
        name = f"rotorbearing_kernel_{digest}"
        module = sys.modules.get(name)
        if module is None:
            path = _stable_copy(source, digest)
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
        _kernel = module
        return module


def available() -> bool:
    """True if the compiled kernel can be loaded (numba importable, a cache directory writable)."""
    try:
        load_kernel()
    except (ImportError, OSError):
        return False
    return True


def banded_order(ops) -> np.ndarray:
    """A bandwidth-reducing order of the free nodes (reverse Cuthill-McKee on A_ff's pattern).

    order[k] is the free-node index (position in ``ops.free``) placed at position k.  The
    kernel's Cholesky keeps to the envelope of the rows, so its cost falls with the bandwidth
    (the periodic mesh in the reference's row-by-row order couples the first and last nodes of
    each row).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    nf = ops.n_free
    rows, cols = ops._ff_flat // nf, ops._ff_flat % nf
    pattern = csr_matrix((np.ones(rows.size), (rows, cols)), shape=(nf, nf))
    return np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), dtype=np.int64)


def envelope(rows, cols, n) -> tuple[np.ndarray, np.ndarray]:
    """The lower envelope of a symmetric n x n pattern with entries at (rows, cols): (first, ptr).

    Row i of the envelope holds columns first[i]..i (first[i]: its leftmost entry on or below
    the diagonal) at positions ptr[i]..ptr[i + 1] - 1 of one flat array, the storage of the
    kernel's free system and of its Cholesky factors (no fill falls outside it).
    """
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    first = np.arange(n, dtype=np.int64)
    lower = cols <= rows
    np.minimum.at(first, rows[lower], cols[lower])
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.arange(n) - first + 1, out=ptr[1:])
    return first, ptr


def kernel_arrays(ops, elements, p_dirichlet) -> tuple:
    """The state-independent arrays of :func:`kernel.evaluate`, contiguous and of fixed dtypes (one
    compiled specialisation serves every bearing)."""
    order = banded_order(ops)
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    free_index = np.where(ops.free_index >= 0, position[np.maximum(ops.free_index, 0)], -1)
    nf = ops.n_free
    env_first, env_ptr = envelope(position[ops._ff_flat // nf], position[ops._ff_flat % nf], nf)
    return tuple(np.ascontiguousarray(x, dtype=dt) for x, dt in (
        (ops.z_q, float), (ops.cos_phi, float), (ops.sin_phi, float), (ops.weights, float), (ops.N, float),
        (ops.dN_dy, float), (ops.G_flat, float), (elements, np.int64), (free_index, np.int64),
        (order, np.int64), (env_first, np.int64), (env_ptr, np.int64), (p_dirichlet, float)))
