"""Compiled bearing kernel (numba): kinematics, assembly, cavitation LCP, force and frozen-set K, D.

The same arithmetic as the numpy reference (``rotorbearing.bearing`` with
``rotorbearing.reynolds.assembly`` and ``.lcp``), in loops over elements and
quadrature points, so that one evaluation pays one call's dispatch instead of a
few dozen numpy calls:

* kinematics of eqs. 2 and 8-12 at every quadrature point, and the element
  Poiseuille matrices and load vectors of eq. 3, scattered straight into the
  free system A_ff P = b_f, kept as the envelope (profile) of its lower triangle
  on a bandwidth-reducing order of the free nodes (no n x n array);
* the LCP 0 <= P ⊥ A P - b >= 0 by block principal pivoting with Murty's
  fallback (Judice & Pires 1994), warm-started from the previous active set,
  each step an envelope Cholesky factor of A_FF on the current set (refactored
  from the lowest index the step moved: the rows above it are the same);
* the force of eq. 13 and, with the set frozen, K_f and D_f of eq. 17 from the
  chain rule through the kinematics and four solves with the final factor;
* force-only solves at many states in one call (:func:`forces_at_states`), a
  position that comes back keeping its film and its last factor.

This module imports only numpy, numba and math: :mod:`rotorbearing.reynolds.compiled`
copies it to a stable, content-addressed path so that numba's on-disk cache stays
warm even when an FMU importer extracts the package to a fresh directory.
"""
import math

import numpy as np
from numba import njit

STATUS_OK = 0
STATUS_NO_CONVERGENCE = 1

_TOL_P = 1e-13  # as in reynolds.lcp.block_principal_pivoting
_TOL_W = 1e-12


@njit(cache=True, inline="always")
def _kinematics(e_x, e_y, de_x, de_y, omega, c, s, R1, R2):
    """Eqs. 2, 8-12 at one point: h, v1, dh/dt, journal normal (x, y) (as ``kinematics.film_kinematics``)."""
    e_r = e_x * c + e_y * s
    e_t = -e_x * s + e_y * c
    sq = math.sqrt(R1 * R1 - e_t * e_t)
    h1 = e_r + sq
    dh1_dy = (e_t + e_t * e_r / sq) / R2
    u1 = omega * e_t + de_x * c + de_y * s
    v1 = omega * sq - de_x * s + de_y * c
    dh_dt = -u1 + v1 * dh1_dy
    dh1_dphi = dh1_dy * R2
    normal_x = (h1 * c + dh1_dphi * s) / R2
    normal_y = (h1 * s - dh1_dphi * c) / R2
    return R2 - h1, v1, dh_dt, normal_x, normal_y


@njit(cache=True, inline="always")
def _element_matrix(kq, G_flat, Ae):
    """The element Poiseuille matrix (eq. 3) into ``Ae`` (64,): sum over the points q of k_q G_q."""
    nq = kq.shape[0]
    for k in range(64):
        Ae[k] = kq[0] * G_flat[0, k]
    for q in range(1, nq):
        kk = kq[q]
        for k in range(64):
            Ae[k] += kk * G_flat[q, k]


@njit(cache=True, inline="always")
def _element_load(q, couette, squeeze, N, dN_dy, be):
    """Point q's Couette and squeeze terms (eqs. 3, 8-12) into the element load vector ``be`` (8,); the first
    point sets it."""
    if q == 0:
        for i in range(8):
            be[i] = couette * dN_dy[q, i] + squeeze * N[q, i]
    else:
        for i in range(8):
            be[i] += couette * dN_dy[q, i] + squeeze * N[q, i]


@njit(cache=True, inline="always")
def _kernel_products(G_flat, values, out):
    """``out[q, i] = sum_j G_q[i, j] values[j]`` (nq, 8): the Poiseuille kernel at every point times an element's
    nodal values (its pressures, or an end's indicator)."""
    nq = G_flat.shape[0]
    for q in range(nq):
        for i in range(8):
            acc = 0.0
            for j in range(8):
                acc += G_flat[q, i * 8 + j] * values[j]
            out[q, i] = acc


@njit(cache=True)
def _cholesky_solve(L, first, ptr, x):
    """Solve L L^T X = X in place for the columns of x (m, k); L lower triangular in envelope storage:
    row i holds columns first[i]..i at L[ptr[i]:ptr[i + 1]], accessed by rows only."""
    m, k = x.shape
    for i in range(m):
        fi = first[i]
        pi = ptr[i] - fi
        for r in range(fi, i):
            lir = L[pi + r]
            for c in range(k):
                x[i, c] -= lir * x[r, c]
        inv = 1.0 / L[pi + i]
        for c in range(k):
            x[i, c] *= inv
    for i in range(m - 1, -1, -1):
        fi = first[i]
        pi = ptr[i] - fi
        inv = 1.0 / L[pi + i]
        for c in range(k):
            x[i, c] *= inv
        for r in range(fi, i):
            lir = L[pi + r]
            for c in range(k):
                x[r, c] -= lir * x[i, c]


@njit(cache=True)
def _factor_subset(A, env_first, env_ptr, active, idx, m):
    """Envelope Cholesky factor of A[idx[:m], idx[:m]] (idx = the members of ``active``, ascending);
    see :func:`_refactor_subset`, of which this is the case with no rows kept."""
    return _refactor_subset(A, env_first, env_ptr, active, idx, m, np.empty(0), 0)


@njit(cache=True)
def _refactor_subset(A, env_first, env_ptr, active, idx, m, L_prev, keep):
    """Envelope Cholesky factor of A[idx[:m], idx[:m]] (idx = the members of ``active``, ascending),
    its first ``keep`` rows copied from ``L_prev``: the factor of a set with the same members below
    idx[keep] (row k of a Cholesky factor depends on rows 0..k of the matrix only, so those rows are the
    same numbers; a pivoting step that changes the set from some index on refactors from there).

    A is the lower envelope of the free system (row i, columns env_first[i]..i at
    A[env_ptr[i]:env_ptr[i + 1]]) on a bandwidth-reducing order (reverse Cuthill-McKee, see
    :mod:`rotorbearing.reynolds.compiled`).  Row k of the principal submatrix starts at the
    first member of the set at or after its row's envelope start, and its factor keeps to that
    envelope (no fill outside it), so the cost is that of the band.  Returns (L, first, ptr) in
    the same storage; raises numpy.linalg.LinAlgError if the submatrix is not positive definite.
    """
    n = active.shape[0]
    members_before = np.empty(n + 1, np.int64)  # members_before[c]: members of the set with index < c
    count = 0
    for c in range(n):
        members_before[c] = count
        if active[c]:
            count += 1
    members_before[n] = count
    first = np.empty(m, np.int64)
    ptr = np.empty(m + 1, np.int64)
    ptr[0] = 0
    for i in range(m):
        first[i] = members_before[env_first[idx[i]]]
        ptr[i + 1] = ptr[i] + i - first[i] + 1
    L = np.empty(ptr[m])
    L[:ptr[keep]] = L_prev[:ptr[keep]]
    for i in range(keep, m):
        ii = idx[i]
        row = env_ptr[ii] - env_first[ii]
        pi = ptr[i] - first[i]
        for j in range(first[i], i + 1):
            L[pi + j] = A[row + idx[j]]
    for i in range(keep, m):
        fi = first[i]
        pi = ptr[i] - fi
        for j in range(fi, i + 1):
            fj = first[j]
            pj = ptr[j] - fj
            start = max(fi, fj)
            acc = L[pi + j]
            for k in range(start, j):
                acc -= L[pi + k] * L[pj + k]
            if j < i:
                L[pi + j] = acc / L[pj + j]
            else:
                if not acc > 0.0:
                    raise np.linalg.LinAlgError("Poiseuille matrix not positive definite")
                L[pi + i] = math.sqrt(acc)
    return L, first, ptr


@njit(cache=True)
def _flip(active, bad):
    """Move every flagged unknown to the other set (a full block pivot); returns the lowest index moved."""
    lowest = active.shape[0]
    for i in range(active.shape[0] - 1, -1, -1):
        if bad[i]:
            active[i] = not active[i]
            lowest = i
    return lowest


@njit(cache=True)
def _bpp(A, env_first, env_ptr, b, active, max_full_swaps, murty_only, rank):
    """Block principal pivoting (reynolds.lcp.block_principal_pivoting, the same rules).

    A (with env_first, env_ptr): the symmetric free system in lower envelope storage, see
    :func:`_factor_subset`.
    ``active`` (bool, n) is the warm start on entry and the final set on exit; ``murty_only``
    uses single pivots throughout (for tests of the fallback); ``rank`` (int, n): the index each
    unknown has in the reference's order, for Murty's rule (largest index first).
    Returns (P, w, iterations, murty_steps, status, L, first, ptr, idx, m): L (envelope storage
    ``first``, ``ptr``) the Cholesky factor of A_FF on the final set F = idx[:m].
    """
    return _bpp_from(A, env_first, env_ptr, b, active, max_full_swaps, murty_only, rank,
                     np.empty(0), np.empty(0, np.int64), np.zeros(1, np.int64), False)


@njit(cache=True)
def _bpp_from(A, env_first, env_ptr, b, active, max_full_swaps, murty_only, rank, L0, first0, ptr0, factored):
    """:func:`_bpp`, and if ``factored`` its first step takes (L0, first0, ptr0) as the factor of A_FF on
    the start set ``active`` instead of computing it (the same numbers: the factor is a function of A
    and the set), so that a start set whose factor is at hand costs a back-substitution."""
    n = b.shape[0]
    max_iter = (10 * n + 50) * (20 if murty_only else 1)
    scale_b = 1e-300
    for i in range(n):
        if abs(b[i]) > scale_b:
            scale_b = abs(b[i])
    best_infeasible = n + 1
    swaps_left = max_full_swaps
    murty = 0
    P = np.zeros(n)
    w = np.empty(n)
    idx = np.empty(n, np.int64)
    sol = np.empty((n, 1))
    bad = np.zeros(n, np.bool_)
    L = np.empty(0)
    first = np.empty(0, np.int64)
    ptr = np.zeros(1, np.int64)
    m = 0
    keep = 0  # rows of L that the next step's factor shares (its set has the same members below them)
    for it in range(1, max_iter + 1):
        m = 0
        for i in range(n):
            P[i] = 0.0
            if active[i]:
                idx[m] = i
                m += 1
        if m > 0:
            if factored and it == 1:
                L, first, ptr = L0, first0, ptr0
            else:
                L, first, ptr = _refactor_subset(A, env_first, env_ptr, active, idx, m, L, keep)
            for k in range(m):
                sol[k, 0] = b[idx[k]]
            _cholesky_solve(L, first, ptr, sol[:m])
            for k in range(m):
                P[idx[k]] = sol[k, 0]
        scale_p = 1e-300
        for i in range(n):
            if abs(P[i]) > scale_p:
                scale_p = abs(P[i])
        for i in range(n):  # w = A P - b, by the rows of the lower envelope and their transposes
            w[i] = -b[i]
        for i in range(n):
            fi = env_first[i]
            row = env_ptr[i] - fi
            p_i = P[i]
            acc = A[row + i] * p_i
            for j in range(fi, i):
                a = A[row + j]
                acc += a * P[j]
                w[j] += a * p_i
            w[i] += acc
        n_bad = 0
        last_bad = -1
        for i in range(n):
            acc = w[i]
            if active[i]:
                flag = P[i] < -_TOL_P * scale_p
            else:
                flag = acc < -_TOL_W * scale_b
            bad[i] = flag
            if flag:
                n_bad += 1
                if last_bad < 0 or rank[i] > rank[last_bad]:
                    last_bad = i
        if n_bad == 0:
            for i in range(n):
                if active[i]:
                    w[i] = 0.0
                    if P[i] < 0.0:
                        P[i] = 0.0
                else:
                    P[i] = 0.0
            return P, w, it, murty, STATUS_OK, L, first, ptr, idx, m
        if n_bad < best_infeasible and not murty_only:
            best_infeasible = n_bad
            swaps_left = max_full_swaps
            lowest = _flip(active, bad)
        elif swaps_left > 0 and not murty_only:
            swaps_left -= 1
            lowest = _flip(active, bad)
        else:  # Murty's rule on the largest infeasible index
            murty += 1
            active[last_bad] = not active[last_bad]
            lowest = last_bad
        keep = 0
        if m > 0:
            for i in range(lowest):
                if active[i]:
                    keep += 1
    return P, w, max_iter, murty, STATUS_NO_CONVERGENCE, L, first, ptr, idx, m


@njit(cache=True)
def _assemble(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
              z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, env_first, env_ptr,
              p_dirichlet, nf):
    """Free system A_ff (lower envelope, see :func:`_factor_subset`), b_f - A_fd p_d (eq. 3) and the
    journal normal n1 at the points (eq. 13).  The element matrices are symmetric, so each
    entry below the diagonal is summed once, from the (i, j) of the element with fi >= fj."""
    ne, nq = z_q.shape
    inv12 = 1.0 / (12.0 * viscosity)
    half_rho = 0.5 * density
    nx = np.empty((ne, nq))
    ny = np.empty((ne, nq))
    A = np.zeros(env_ptr[nf])
    b = np.zeros(nf)
    Ae = np.empty(64)
    be = np.empty(8)
    kq = np.empty(nq)
    for e in range(ne):
        for q in range(nq):
            c = cos_phi[e, q]
            s = sin_phi[e, q]
            z = z_q[e, q]
            hh, v1, dh_dt, n_x, n_y = _kinematics(e0_x + tilt_x * z, e0_y + tilt_y * z, v_x, v_y, omega, c, s,
                                                  R1, R2)
            nx[e, q] = n_x
            ny[e, q] = n_y
            kq[q] = density * hh * hh * hh * inv12
            _element_load(q, half_rho * hh * v1 * weights[q], -density * dh_dt * weights[q], N, dN_dy, be)
        _element_matrix(kq, G_flat, Ae)
        for i in range(8):
            fi = free_index[elements[e, i]]
            if fi < 0:
                continue
            b[fi] += be[i]
            row = env_ptr[fi] - env_first[fi]
            for j in range(8):
                node_j = elements[e, j]
                fj = free_index[node_j]
                if fj >= 0:
                    if fj <= fi:
                        A[row + fj] += Ae[i * 8 + j]
                else:
                    b[fi] -= Ae[i * 8 + j] * p_dirichlet[node_j]
    return A, b, nx, ny


@njit(cache=True)
def evaluate(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
             z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, order, env_first, env_ptr,
             p_dirichlet, active, linearize):
    """One bearing evaluation (eqs. 3, 13 and 17) on the free system in envelope storage.

    e0 = r - a + tilt * z_offset (mid-plane eccentricity), tilt the journal's slope; the
    eccentricity at a point is e0 + tilt * z.  ``active`` (bool, n_free): warm start on
    entry, final cavitation set on exit.  ``free_index`` maps a node to its position in the
    kernel's order of the free nodes (-1 for prescribed nodes), ``order`` a position to the
    node's index in the reference's order (:attr:`ReynoldsOperators.free`); inputs and
    outputs on the free nodes are in the reference's order.  env_first, env_ptr: the envelope
    of A_ff's lower triangle in the kernel's order (:func:`_factor_subset`).

    Returns (status, iterations, murty_steps, P_nodes, P_free, w_free, force (2,),
    dF (4, 2) = dF/d(r_x, r_y, v_x, v_y), filled only if ``linearize``).
    """
    no_ends = np.zeros(0)
    return _evaluate_directions(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
                                z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, order,
                                env_first, env_ptr, p_dirichlet, active, 4 if linearize else 0, no_ends, no_ends)


@njit(cache=True)
def _evaluate_directions(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
                         z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, order, env_first,
                         env_ptr, p_dirichlet, active, n_dir, end_1, end_2):
    """:func:`evaluate` with ``n_dir`` frozen-set derivative directions (0: none; 4: r_x, r_y, v_x, v_y;
    9: also tilt_x, tilt_y at fixed e0, viscosity, p_end_1, p_end_2, see :func:`_linearize`); ``end_1``,
    ``end_2``: 1.0 on the nodes of each film end, 0.0 elsewhere (used only with 9 directions)."""
    A, b, nx, ny = _assemble(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
                             z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index,
                             env_first, env_ptr, p_dirichlet, active.shape[0])
    nf = active.shape[0]
    active_b = np.empty(nf, np.bool_)  # the kernel's (bandwidth-reducing) order of the free nodes
    for k in range(nf):
        active_b[k] = active[order[k]]
    P_b, w_b, iterations, murty, status, L, first, ptr, idx, m = _bpp(A, env_first, env_ptr, b, active_b, 3,
                                                                       False, order)
    P_free = np.empty(nf)
    w_free = np.empty(nf)
    for k in range(nf):
        active[order[k]] = active_b[k]
        P_free[order[k]] = P_b[k]
        w_free[order[k]] = w_b[k]
    force = np.zeros(2)
    dF = np.zeros((max(n_dir, 4), 2))
    P = p_dirichlet.copy()
    if status != STATUS_OK:
        return status, iterations, murty, P, P_free, w_free, force, dF
    force[0], force[1], P, p_q = _film_force(P_b, p_dirichlet, free_index, elements, N, weights, nx, ny)
    if n_dir == 0:
        return status, iterations, murty, P, P_free, w_free, force, dF
    _linearize(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
               z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, nx, ny, P, p_q,
               L, first, ptr, idx, m, dF, n_dir, end_1, end_2, True)
    return status, iterations, murty, P, P_free, w_free, force, dF


@njit(cache=True)
def _linearize(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, viscosity,
               z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, nx, ny, P, p_q,
               L, first, ptr, idx, m, dF, n_dir, end_1, end_2, velocity):
    """dF/d(r_x, r_y, v_x, v_y) with the cavitation set frozen (eq. 17), into dF (4, 2); with ``n_dir`` 6, 7 or 9
    also (rows 4-8, as far as ``n_dir``) dF/d(tilt_x, tilt_y) at fixed mid-plane e0, dF/d viscosity and
    dF/d(p_end_1, p_end_2) (``end_1``, ``end_2``: 1.0 on each end's nodes), the parameter sensitivities of the
    diagnosis's fits.

    dP_F = A_FF^-1 (db_F - dA_F. P), dF = dW P + W dP.  The point derivatives of h, v1,
    dh/dt and the normal are the chain rule through eqs. 8-12 (forward mode, written out:
    the numpy reference takes them by a complex step, the two agree to round-off).  A tilt moves the
    point's eccentricity by z times a position's move (e(z) = e0 + tilt z), so its derivatives are
    the position's times z; the viscosity enters only the Poiseuille coefficient (dk = -k / mu); an
    end pressure moves the prescribed nodes' P (dP_d = 1 there: db_F = -A_Fd dP_d, and W dP takes
    those nodes' dP too).  ``velocity`` False leaves the v_x, v_y rows zero (the parameter sensitivities
    need none); every other row is the same number as with it (each direction's arithmetic is its own).
    """
    ne, nq = z_q.shape
    n_nodes = free_index.shape[0]
    nf = free_index.max() + 1
    inv12 = 1.0 / (12.0 * viscosity)
    half_rho = 0.5 * density
    dnx = np.empty((2, ne, nq))  # the normal depends on the position only
    dny = np.empty((2, ne, nq))
    rhs_free = np.zeros((nf, n_dir))
    Pe = np.empty(8)
    GP = np.empty((nq, 8))
    GE = np.zeros((2, nq, 8))  # with the end pressures: G times each end's indicator
    Ee = np.empty((2, 8))
    rhs_e = np.zeros((8, n_dir))
    cols = np.empty(n_dir, np.int64)  # the directions solved
    n_cols = 0
    for d in range(n_dir):
        if velocity or d < 2 or d > 3:
            cols[n_cols] = d
            n_cols += 1
    dk = np.empty(2)
    dcou = np.empty(4)
    dsqz = np.empty(4)
    for e in range(ne):
        for i in range(8):
            Pe[i] = P[elements[e, i]]
        _kernel_products(G_flat, Pe, GP)
        if n_dir > 7:
            for i in range(8):
                Ee[0, i] = end_1[elements[e, i]]
                Ee[1, i] = end_2[elements[e, i]]
            for t in range(2):
                if Ee[t].any():
                    _kernel_products(G_flat, Ee[t], GE[t])
                else:  # an element off that end: G times zeros, the same +0.0 without the products
                    GE[t] = 0.0
        rhs_e[:, :] = 0.0
        for q in range(nq):
            c = cos_phi[e, q]
            s = sin_phi[e, q]
            wq = weights[q]
            z = z_q[e, q]
            ex = e0_x + tilt_x * z
            ey = e0_y + tilt_y * z
            e_r = ex * c + ey * s
            e_t = -ex * s + ey * c
            sq = math.sqrt(R1 * R1 - e_t * e_t)
            h1 = e_r + sq
            g = e_t + e_t * e_r / sq  # d h1 / d phi
            v1 = omega * sq - v_x * s + v_y * c
            hh = R2 - h1
            for d in range(2):  # position directions: d e_r, d e_t along r_x, r_y
                de_r = c if d == 0 else s
                de_t = -s if d == 0 else c
                dsq = -e_t * de_t / sq
                dh1 = de_r + dsq
                dg = de_t + (de_t * e_r + e_t * de_r) / sq - e_t * e_r * dsq / (sq * sq)
                du1 = omega * de_t
                dv1 = omega * dsq
                ddh_dt = -du1 + (dv1 * g + v1 * dg) / R2
                dh = -dh1
                dnx[d, e, q] = (dh1 * c + dg * s) / R2
                dny[d, e, q] = (dh1 * s - dg * c) / R2
                dk[d] = 3.0 * density * hh * hh * dh * inv12
                dcou[d] = half_rho * (dh * v1 + hh * dv1) * wq
                dsqz[d] = -density * ddh_dt * wq
            if velocity:  # velocity directions: only u1 and v1 move (du1, dv1) = (c, -s) along v_x, (s, c) along v_y
                dcou[2] = half_rho * hh * (-s) * wq
                dsqz[2] = -density * (-c + (-s) * g / R2) * wq
                dcou[3] = half_rho * hh * c * wq
                dsqz[3] = -density * (-s + c * g / R2) * wq
            for i in range(8):
                dny_i = dN_dy[q, i]
                n_i = N[q, i]
                gp = GP[q, i]
                rhs_e[i, 0] += dcou[0] * dny_i + dsqz[0] * n_i - dk[0] * gp
                rhs_e[i, 1] += dcou[1] * dny_i + dsqz[1] * n_i - dk[1] * gp
                if velocity:
                    rhs_e[i, 2] += dcou[2] * dny_i + dsqz[2] * n_i
                    rhs_e[i, 3] += dcou[3] * dny_i + dsqz[3] * n_i
            if n_dir > 4:
                k_q = density * hh * hh * hh * inv12
                for i in range(8):
                    dny_i = dN_dy[q, i]
                    n_i = N[q, i]
                    gp = GP[q, i]
                    for d in range(2):  # tilt: the position's derivative times z
                        rhs_e[i, 4 + d] += z * (dcou[d] * dny_i + dsqz[d] * n_i - dk[d] * gp)
                    if n_dir > 6:
                        rhs_e[i, 6] += k_q / viscosity * gp  # -dk P with dk = -k / mu
                    if n_dir > 7:
                        rhs_e[i, 7] -= k_q * GE[0, q, i]
                        rhs_e[i, 8] -= k_q * GE[1, q, i]
        for i in range(8):
            fi = free_index[elements[e, i]]
            if fi >= 0:
                for c in range(n_cols):
                    rhs_free[fi, cols[c]] += rhs_e[i, cols[c]]
    # solve with the final factor; free nodes outside the set stay cavitated (dP = 0)
    dP = np.zeros((n_nodes, n_dir))
    if n_dir > 7:
        for i in range(n_nodes):
            dP[i, 7] = end_1[i]
            dP[i, 8] = end_2[i]
    if m > 0:
        x = np.empty((m, n_cols))
        for k in range(m):
            for c in range(n_cols):
                x[k, c] = rhs_free[idx[k], cols[c]]
        _cholesky_solve(L, first, ptr, x)
        node_of_free = np.empty(nf, np.int64)
        for i in range(n_nodes):
            if free_index[i] >= 0:
                node_of_free[free_index[i]] = i
        for k in range(m):
            node = node_of_free[idx[k]]
            for c in range(n_cols):
                dP[node, cols[c]] = x[k, c]
    g = np.zeros((n_dir, 2))
    dp = np.empty(n_dir)
    for e in range(ne):
        for q in range(nq):
            dp[:] = 0.0
            for i in range(8):
                node = elements[e, i]
                n_i = N[q, i]
                for c in range(n_cols):
                    d = cols[c]
                    dp[d] += dP[node, d] * n_i
            wq = weights[q]
            pw = p_q[e, q] * wq
            for c in range(n_cols):
                d = cols[c]
                g[d, 0] -= nx[e, q] * dp[d] * wq
                g[d, 1] -= ny[e, q] * dp[d] * wq
            for d in range(2):
                g[d, 0] -= dnx[d, e, q] * pw
                g[d, 1] -= dny[d, e, q] * pw
            if n_dir > 4:
                z = z_q[e, q]
                for d in range(2):
                    g[4 + d, 0] -= z * dnx[d, e, q] * pw
                    g[4 + d, 1] -= z * dny[d, e, q] * pw
    dF[:n_dir, :] = g


@njit(cache=True)
def derivatives_at_states(e0, v, tilt_x, tilt_y, omega, R1, R2, density, viscosity,
                          z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, order,
                          env_first, env_ptr, p_dirichlet, end_1, end_2, active, n_dir, velocity=True):
    """Forces (eq. 13) and their frozen-set derivatives in the first ``n_dir`` (4, 6, 7 or 9) directions of
    :func:`_linearize` (r_x, r_y, v_x, v_y, tilt_x, tilt_y, viscosity, p_end_1, p_end_2; the rest zero) at the
    states (e0[k], v[k]), as consecutive :func:`evaluate` calls from the warm start ``active`` give them, bit
    for bit (each state's LCP starts from the previous state's set; states at a position that comes back share
    its film, as in :func:`forces_at_states`).  ``active``: the last converged state's set on exit.
    ``velocity`` False: the v_x, v_y rows are not computed (zero), the others are the same numbers.

    Returns (status, n_converged, forces (n, 2), dF (n, 9, 2))."""
    status, n_done, forces, dF_all, _, _, _ = _states_on_films(
        e0, v, tilt_x, tilt_y, omega, R1, R2, density, viscosity, z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat,
        elements, free_index, order, env_first, env_ptr, p_dirichlet, active, n_dir, end_1, end_2, velocity)
    return status, n_done, forces, dF_all


# -- one film, several velocities (the secant's velocity states) ------------------------------------------

@njit(cache=True)
def _film(e0_x, e0_y, tilt_x, tilt_y, omega, R1, R2, density, viscosity, z_q, cos_phi, sin_phi, weights,
          G_flat, elements, free_index, env_first, env_ptr, nf):
    """The velocity-independent part of :func:`_assemble`: A_ff (lower envelope), the element matrices
    (ne, 64) for the prescribed nodes' part of b, and the journal normal n1 at the points (eqs. 3, 13).

    The film thickness, hence A, and the normal depend on the position only; the same arithmetic as
    :func:`_assemble`, so A, nx, ny are its numbers bit for bit."""
    ne, nq = z_q.shape
    inv12 = 1.0 / (12.0 * viscosity)
    nx = np.empty((ne, nq))
    ny = np.empty((ne, nq))
    A = np.zeros(env_ptr[nf])
    Ae_all = np.empty((ne, 64))
    kq = np.empty(nq)
    for e in range(ne):
        for q in range(nq):
            z = z_q[e, q]
            hh, v1, dh_dt, n_x, n_y = _kinematics(e0_x + tilt_x * z, e0_y + tilt_y * z, 0.0, 0.0, omega,
                                                  cos_phi[e, q], sin_phi[e, q], R1, R2)
            nx[e, q] = n_x
            ny[e, q] = n_y
            kq[q] = density * hh * hh * hh * inv12
        Ae = Ae_all[e]
        _element_matrix(kq, G_flat, Ae)
        for i in range(8):
            fi = free_index[elements[e, i]]
            if fi < 0:
                continue
            row = env_ptr[fi] - env_first[fi]
            for j in range(8):
                fj = free_index[elements[e, j]]
                if fj >= 0 and fj <= fi:
                    A[row + fj] += Ae[i * 8 + j]
    return A, nx, ny, Ae_all


@njit(cache=True)
def _load_vector(e0_x, e0_y, tilt_x, tilt_y, v_x, v_y, omega, R1, R2, density, z_q, cos_phi, sin_phi,
                 weights, N, dN_dy, elements, free_index, Ae_all, p_dirichlet, nf):
    """b_f - A_fd p_d of eq. 3 at velocity (v_x, v_y) (Couette and squeeze terms, eqs. 8-12), the
    arithmetic and order of :func:`_assemble`'s b, so its numbers bit for bit."""
    ne, nq = z_q.shape
    half_rho = 0.5 * density
    b = np.zeros(nf)
    be = np.empty(8)
    for e in range(ne):
        for q in range(nq):
            z = z_q[e, q]
            hh, v1, dh_dt, n_x, n_y = _kinematics(e0_x + tilt_x * z, e0_y + tilt_y * z, v_x, v_y, omega,
                                                  cos_phi[e, q], sin_phi[e, q], R1, R2)
            _element_load(q, half_rho * hh * v1 * weights[q], -density * dh_dt * weights[q], N, dN_dy, be)
        for i in range(8):
            fi = free_index[elements[e, i]]
            if fi < 0:
                continue
            b[fi] += be[i]
            for j in range(8):
                node_j = elements[e, j]
                if free_index[node_j] < 0:
                    b[fi] -= Ae_all[e, i * 8 + j] * p_dirichlet[node_j]
    return b


@njit(cache=True)
def _film_force(P_b, p_dirichlet, free_index, elements, N, weights, nx, ny):
    """The force of eq. 13 from the free nodes' pressure (kernel order): (F_x, F_y, the nodal pressure P, the
    pressure at the points p_q (ne, nq))."""
    ne, nq = nx.shape
    P = p_dirichlet.copy()
    for i in range(free_index.shape[0]):
        fi = free_index[i]
        if fi >= 0:
            P[i] = P_b[fi]
    p_q = np.empty((ne, nq))
    fx = 0.0
    fy = 0.0
    for e in range(ne):
        for q in range(nq):
            acc = 0.0
            for i in range(8):
                acc += P[elements[e, i]] * N[q, i]
            p_q[e, q] = acc
            wp = acc * weights[q]
            fx -= wp * nx[e, q]
            fy -= wp * ny[e, q]
    return fx, fy, P, p_q


@njit(cache=True)
def _film_sources(e0):
    """Per state, the index of the first state at the same position (itself if none before it), and per
    state a slot in the film store (-1 if its position does not come back: no film kept)."""
    n = e0.shape[0]
    source = np.arange(n)
    for k in range(n):
        for j in range(k):
            if source[j] == j and e0[j, 0] == e0[k, 0] and e0[j, 1] == e0[k, 1]:
                source[k] = j
                break
    slot = -np.ones(n, np.int64)
    n_slots = 0
    for j in range(n):
        if source[j] == j:
            for k in range(j + 1, n):
                if source[k] == j:
                    slot[j] = n_slots
                    n_slots += 1
                    break
    for k in range(n):
        if source[k] != k:
            slot[k] = slot[source[k]]
    return source, slot, n_slots


@njit(cache=True)
def forces_at_states(e0, v, tilt_x, tilt_y, omega, R1, R2, density, viscosity,
                     z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, order,
                     env_first, env_ptr, p_dirichlet, active):
    """Forces (eq. 13) at the states (e0[k], v[k]) (e0: mid-plane eccentricity, as in :func:`evaluate`), as
    consecutive :func:`evaluate` calls (linearize False) from the warm start ``active`` give them, bit for
    bit, in one call.

    The velocity enters only the load vector b (the Couette and squeeze terms, eqs. 3 and 8-12), not A:
    states at a position that comes back (the secant's velocity states, at the equilibrium) share one
    film (A, the normal and the element matrices, :func:`_film`), and b is assembled per state
    (:func:`_load_vector`).  A film keeps the factor of its last state's final set; a later state on that
    film whose start set (the previous state's) is that set begins its pivoting with a back-substitution
    with it: if complementarity holds (the kernel's tolerances: P_F >= 0, w = A P - b >= 0 off F) that is
    the solution (unique, A a P-matrix) and no factor is computed; otherwise block principal pivoting goes
    on from there (the fallback, :func:`_bpp_from`).  ``active``: warm start on entry, the last converged
    state's set on exit (reference order, as in evaluate).

    Returns (status, n_converged, forces (n, 2), n_backsubstituted, n_fallback, iterations):
    n_backsubstituted counts the states solved by the back-substitution alone, n_fallback those that
    started from a factor at hand and needed more pivoting steps.
    """
    status, n_done, forces, _, n_back, n_fallback, iterations = _states_on_films(
        e0, v, tilt_x, tilt_y, omega, R1, R2, density, viscosity, z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat,
        elements, free_index, order, env_first, env_ptr, p_dirichlet, active, 0, np.zeros(0), np.zeros(0), True)
    return status, n_done, forces, n_back, n_fallback, iterations


@njit(cache=True)
def _states_on_films(e0, v, tilt_x, tilt_y, omega, R1, R2, density, viscosity, z_q, cos_phi, sin_phi, weights, N,
                     dN_dy, G_flat, elements, free_index, order, env_first, env_ptr, p_dirichlet, active, n_dir,
                     end_1, end_2, velocity):
    """The loop of :func:`forces_at_states` (films shared by the states at one position), and with ``n_dir`` > 0
    each state's frozen-set derivatives (:func:`_linearize`, with that state's final factor) too.
    Returns (status, n_converged, forces, dF (n, 9, 2), n_backsubstituted, n_fallback, iterations)."""
    nf = active.shape[0]
    n = e0.shape[0]
    ne, nq = z_q.shape
    forces = np.zeros((n, 2))
    dF_all = np.zeros((n, 9, 2))
    dF = np.zeros((max(n_dir, 4), 2))
    source, slot, n_slots = _film_sources(e0)
    size = env_ptr[nf]
    films_A = np.empty((n_slots, size))
    films_nx = np.empty((n_slots, ne, nq))
    films_ny = np.empty((n_slots, ne, nq))
    films_Ae = np.empty((n_slots, ne, 64))
    factor_L = np.empty((n_slots, size))  # per film: the factor of its last solved state's set
    factor_first = np.empty((n_slots, nf), np.int64)
    factor_ptr = np.empty((n_slots, nf + 1), np.int64)
    factor_set = np.empty((n_slots, nf), np.bool_)
    factor_m = -np.ones(n_slots, np.int64)  # -1: none yet
    active_b = np.empty(nf, np.bool_)
    for j in range(nf):
        active_b[j] = active[order[j]]
    n_back = 0
    n_fallback = 0
    iterations = 0
    for k in range(n):
        f = slot[k]
        factored = False
        if f < 0:
            A, b, nx, ny = _assemble(e0[k, 0], e0[k, 1], tilt_x, tilt_y, v[k, 0], v[k, 1], omega, R1, R2, density,
                                     viscosity, z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements,
                                     free_index, env_first, env_ptr, p_dirichlet, nf)
            L0, first0, ptr0 = np.empty(0), np.empty(0, np.int64), np.zeros(1, np.int64)
        else:
            if source[k] == k:
                films_A[f], films_nx[f], films_ny[f], films_Ae[f] = _film(
                    e0[k, 0], e0[k, 1], tilt_x, tilt_y, omega, R1, R2, density, viscosity, z_q, cos_phi, sin_phi,
                    weights, G_flat, elements, free_index, env_first, env_ptr, nf)
            A, nx, ny = films_A[f], films_nx[f], films_ny[f]
            b = _load_vector(e0[k, 0], e0[k, 1], tilt_x, tilt_y, v[k, 0], v[k, 1], omega, R1, R2, density, z_q,
                             cos_phi, sin_phi, weights, N, dN_dy, elements, free_index, films_Ae[f], p_dirichlet, nf)
            m0 = factor_m[f]
            if m0 >= 0:
                factored = True
                for j in range(nf):
                    if factor_set[f, j] != active_b[j]:
                        factored = False
                        break
            L0 = factor_L[f]
            first0 = factor_first[f, :max(m0, 0)]
            ptr0 = factor_ptr[f, :max(m0, 0) + 1]
        P_b, _, its, _, status, L, first, ptr, idx, m = _bpp_from(A, env_first, env_ptr, b, active_b, 3, False,
                                                                   order, L0, first0, ptr0, factored)
        iterations += its
        if status != STATUS_OK:
            return status, k, forces, dF_all, n_back, n_fallback, iterations
        if factored:
            if its == 1:
                n_back += 1
            else:
                n_fallback += 1
        if f >= 0:
            factor_m[f] = m
            factor_set[f] = active_b
            if m > 0:
                factor_L[f, :ptr[m]] = L[:ptr[m]]
                factor_first[f, :m] = first[:m]
                factor_ptr[f, :m + 1] = ptr[:m + 1]
        for j in range(nf):
            active[order[j]] = active_b[j]
        forces[k, 0], forces[k, 1], P, p_q = _film_force(P_b, p_dirichlet, free_index, elements, N, weights, nx, ny)
        if n_dir > 0:
            _linearize(e0[k, 0], e0[k, 1], tilt_x, tilt_y, v[k, 0], v[k, 1], omega, R1, R2, density, viscosity,
                       z_q, cos_phi, sin_phi, weights, N, dN_dy, G_flat, elements, free_index, nx, ny, P, p_q,
                       L, first, ptr, idx, m, dF, n_dir, end_1, end_2, velocity)
            dF_all[k, :n_dir] = dF[:n_dir]
    return STATUS_OK, n, forces, dF_all, n_back, n_fallback, iterations
