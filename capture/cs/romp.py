"""Batched sparse recovery of reflectance functions: modified ROMP and its precomputed variant.

Every camera pixel ``i`` is one independent problem ``y_i = Φ t_i`` (the seed's
``c_i = Lᵀ t_i``): ``y_i`` holds the pixel's ``m`` measurements (one per Bernoulli
pattern, per colour channel), ``Φ`` is the ``m × n`` sensing matrix (row ``k`` =
pattern ``k`` over the ``n`` projector pixels) and ``t_i`` the sparse reflectance
function. This module solves a *batch* of ``B`` such rows at once with vectorised
NumPy: the correlations of all rows are one matrix product, the top-``b``
selection and the regularisation are array operations over the batch, and the
least-squares updates are batched block Gram–Schmidt steps.

Algorithms (seed 002, Fig. 5)
-----------------------------
``romp_batch`` — modified ROMP (Sen & Darabi), ``it`` iterations of
    identification (the ``b`` largest correlations ``|u| = |Φᵀ r|``),
    regularisation (split them into subsets whose magnitudes are within a factor
    2 of each other, ``|u_i| < 2 |u_j|``, keep the subset of largest energy),
    optimisation (least squares on the grown support, update the residual).
``precomputed_batch`` — precomputed compressive sensing: least squares on a given
    initial support (the *pre-optimisation*), then one ROMP cycle with a small ``b``.

Colour channels are solved together (joint sparsity): the ``C`` channels of a row
share one support; a column's correlation is the ℓ2 norm of its ``C`` channel
correlations, and the least squares on the shared support solves all channels
with one factorisation.

Numerics
--------
The support's columns are orthonormalised incrementally (block classical
Gram–Schmidt applied twice — "twice is enough" — so ``Q`` stays orthonormal to
working precision) and the coefficients come from the triangular factor by
back-substitution: a QR solve, never the normal equations. A new column whose
component orthogonal to the current support is below ``drop_tol`` times its norm
(near-collinear with the support) is not added, which bounds the condition
number of every least-squares problem. Rows stop growing their support when the
residual reaches ``stop_norm`` (zero rows stop at once). Accumulation is float64;
only the correlation product, which just ranks columns, runs in float32.

The seed solved the least squares by conjugate gradients started from the
previous solution (``v_{t-1}``, or ``v_ini`` for the pre-optimisation). The QR
update here gives the exact least-squares solution, so no starting value is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflectance6d.errors import ConfigError, ShapeError

__all__ = [
    "Sensing",
    "BatchResult",
    "romp_batch",
    "precomputed_batch",
    "regularise",
    "top_b",
]

_CHUNK = 64  # columns per chunk in the two-stage top-b selection
_GEMM_ROWS = 64  # rows per correlation product (keeps the (rows, n) block in cache)
_ADD_BLOCK = 8  # columns orthogonalised per block Gram-Schmidt step


# --------------------------------------------------------------------------- sensing


@dataclass(frozen=True, eq=False)
class Sensing:
    """A sensing matrix in the two layouts the solver needs.

    phi : (m, n_pad) float32, columns ``n … n_pad − 1`` zero (a multiple of 64 wide)
    phi_t : (n, m) float64, row ``j`` = column ``j`` of Φ (gathered for least squares)
    inv_norms : (n_pad,) float64, ``1 / ‖Φ_j‖`` (0 for zero and padding columns)
    equal_norms : True when every column has the same norm (Bernoulli ±1)
    """

    phi: np.ndarray
    phi_t: np.ndarray
    inv_norms: np.ndarray
    norms: np.ndarray
    equal_norms: bool

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> "Sensing":
        """matrix : (m, n) real, finite. Row k is pattern k's value at each projector pixel."""
        a = np.asarray(matrix)
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
            raise ShapeError(f"sensing matrix has shape {a.shape}, expected (m >= 1, n >= 1)")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ShapeError("sensing matrix contains NaN or infinite values")
        m, n = a.shape
        n_pad = -(-n // _CHUNK) * _CHUNK
        phi = np.zeros((m, n_pad), np.float32)
        phi[:, :n] = a
        norms = np.sqrt(np.einsum("kj,kj->j", a, a))
        inv = np.zeros(n_pad)
        nz = norms > 0
        inv[:n][nz] = 1.0 / norms[nz]
        equal = bool(np.all(norms == norms[0]) and norms[0] > 0)
        return cls(phi=phi, phi_t=np.ascontiguousarray(a.T), inv_norms=inv, norms=norms, equal_norms=equal)

    @property
    def m(self) -> int:
        return int(self.phi.shape[0])

    @property
    def n(self) -> int:
        return int(self.phi_t.shape[0])


# --------------------------------------------------------------------------- pieces


def top_b(energy: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``b`` largest entries of every row, in descending order.

    energy : (B, n) float, n a multiple of 64 for the fast path
    returns (indices (B, b) int64, values (B, b))

    Two stages: the maximum of every chunk (chunk ``c`` holds the columns ``j`` with
    ``j mod (n / 64) = c``, so the maxima are 64 contiguous row slices reduced
    elementwise), the ``b`` best chunks, then the ``b`` best of their ``64 b``
    entries. The ``b`` largest entries always lie in the ``b`` chunks with the
    largest maxima, so the result equals a full selection (ties aside) at a
    fraction of a full partition's cost.
    """
    B, n = energy.shape
    b = min(int(b), n)
    rows = np.arange(B)[:, None]
    n_chunks = n // _CHUNK
    if n % _CHUNK or n_chunks < 4 * b:
        idx = np.argpartition(energy, n - b, axis=1)[:, n - b :]
    else:
        blocks = energy.reshape(B, _CHUNK, n_chunks)
        cmax = blocks.max(axis=1)
        best = np.argpartition(cmax, n_chunks - b, axis=1)[:, n_chunks - b :]  # (B, b)
        cand = np.take_along_axis(blocks, np.broadcast_to(best[:, None, :], (B, _CHUNK, b)), axis=2)
        cand = cand.reshape(B, _CHUNK * b)
        j = np.argpartition(cand, _CHUNK * b - b, axis=1)[:, _CHUNK * b - b :]
        cols = (np.arange(_CHUNK)[None, :, None] * n_chunks + best[:, None, :]).reshape(B, _CHUNK * b)
        idx = cols[rows, j]
    vals = energy[rows, idx]
    order = np.argsort(-vals, axis=1, kind="stable")
    return idx[rows, order].astype(np.int64), vals[rows, order]


def regularise(magnitudes: np.ndarray) -> np.ndarray:
    """ROMP's regularisation of sorted correlation magnitudes.

    magnitudes : (B, b) non-negative, sorted descending along axis 1
    returns (B, b) bool: the chosen subset ``J_0``.

    A subset is *comparable* when ``|u_i| < 2 |u_j|`` for all its members; in sorted
    order the maximal comparable subsets are the runs ``s … e(s)``. The run of
    largest energy ``Σ |u|²`` is chosen. Zero magnitudes are never chosen.
    """
    a = np.asarray(magnitudes, np.float64)
    b = a.shape[1]
    upper = np.triu(np.ones((b, b), bool))
    comparable = upper[None] & (a[:, :, None] < 2.0 * a[:, None, :])
    energy = np.einsum("bse,be->bs", comparable, a * a)
    start = np.argmax(energy, axis=1)
    return comparable[np.arange(a.shape[0]), start]


# --------------------------------------------------------------------------- state


class _Support:
    """Incremental QR of a batch of growing supports.

    Slots ``0 … k − 1`` are shared by all rows; a slot whose column was not added
    (padding or near-collinear) has index −1, a zero basis vector and R diagonal 1,
    so its coefficient is exactly 0.
    """

    def __init__(self, y: np.ndarray, sensing: Sensing, slots: int, drop_tol: float):
        self.sensing = sensing
        self.y = y
        self.r = y.copy()
        B, m, C = y.shape
        self.Q = np.zeros((B, slots, m))
        self.R = np.zeros((B, slots, slots))
        self.X = np.zeros((B, slots, C))
        self.idx = np.full((B, slots), -1, np.int64)
        self.k = 0
        self.drop_tol = float(drop_tol)

    @property
    def n_valid(self) -> np.ndarray:
        return np.count_nonzero(self.idx[:, : self.k] >= 0, axis=1)

    def residual_norm(self) -> np.ndarray:
        return np.sqrt(np.einsum("bmc,bmc->b", self.r, self.r))

    def add(self, new: np.ndarray) -> None:
        """Append columns ``new`` (B, j) int, −1 = nothing, to every row's support."""
        new = np.asarray(new, np.int64)
        B, j = new.shape
        if j == 0:
            return
        if j > _ADD_BLOCK:  # long supports in blocks: block steps are matrix products
            for s in range(0, j, _ADD_BLOCK):
                self.add(new[:, s : s + _ADD_BLOCK])
            return
        K = self.k
        if K + j > self.Q.shape[1]:
            raise ShapeError(f"support slots exhausted: {K} + {j} > {self.Q.shape[1]}")
        valid = new >= 0
        safe = np.where(valid, new, 0)
        W = self.sensing.phi_t[safe]  # (B, j, m)
        W *= valid[..., None]
        norm0 = np.where(valid, self.sensing.norms[safe], 1.0)
        S = np.zeros((B, j, K + j))
        if K > 0:
            Qk = self.Q[:, :K]
            QkT = Qk.transpose(0, 2, 1)
            s1 = W @ QkT
            W -= s1 @ Qk
            s2 = W @ QkT
            W -= s2 @ Qk
            S[:, :, :K] = s1 + s2
        for c in range(j):
            kk = K + c
            w = W[:, c]
            if c > 0:
                Qc = self.Q[:, K:kk]
                s1 = np.einsum("bkm,bm->bk", Qc, w)
                w -= np.einsum("bk,bkm->bm", s1, Qc)
                s2 = np.einsum("bkm,bm->bk", Qc, w)
                w -= np.einsum("bk,bkm->bm", s2, Qc)
                S[:, c, K:kk] = s1 + s2
            nrm = np.sqrt(np.einsum("bm,bm->b", w, w))
            ok = valid[:, c] & (nrm > self.drop_tol * norm0[:, c])
            scale = np.where(ok, 1.0 / np.where(ok, nrm, 1.0), 0.0)
            q = w * scale[:, None]
            self.Q[:, kk] = q
            self.R[:, :kk, kk] = np.where(ok[:, None], S[:, c, :kk], 0.0)
            self.R[:, kk, kk] = np.where(ok, nrm, 1.0)
            x = np.einsum("bm,bmc->bc", q, self.r)
            self.r -= q[:, :, None] * x[:, None, :]
            self.X[:, kk] = x
            self.idx[:, kk] = np.where(ok, new[:, c], -1)
        self.k = K + j

    def coefficients(self) -> np.ndarray:
        """(B, k, C) float64 least-squares coefficients of the support slots."""
        K = self.k
        R = self.R[:, :K, :K]
        X = self.X[:, :K]
        z = np.zeros_like(X)
        for k in range(K - 1, -1, -1):
            acc = X[:, k] - np.einsum("bj,bjc->bc", R[:, k, k + 1 :], z[:, k + 1 :])
            z[:, k] = acc / R[:, k, k][:, None]
        return z


def _identify(
    state: _Support,
    b: int,
    cap: int,
    stop_norm: np.ndarray,
    nonnegative: bool,
) -> np.ndarray:
    """One identification + regularisation step. Returns new columns (B, j) −1 padded."""
    sens = state.sensing
    B, m, C = state.r.shape
    remaining = cap - state.n_valid
    active = (state.residual_norm() > stop_norm) & (remaining > 0)
    rows_all = np.flatnonzero(active)
    new = np.full((B, b), -1, np.int64)
    sel_idx = state.idx[:, : state.k]
    for start in range(0, rows_all.size, _GEMM_ROWS):
        rows = rows_all[start : start + _GEMM_ROWS]
        nb = rows.size
        r32 = np.ascontiguousarray(state.r[rows].transpose(0, 2, 1), dtype=np.float32).reshape(nb * C, m)
        u = r32 @ sens.phi  # (nb·C, n_pad)
        if nonnegative:
            np.maximum(u, 0.0, out=u)
        if C == 1:
            energy = np.abs(u, out=u)
        else:
            u = u.reshape(nb, C, -1)
            energy = np.sqrt(np.einsum("bcj,bcj->bj", u, u))
        if not sens.equal_norms:
            energy = energy * sens.inv_norms.astype(np.float32)
        sel = sel_idx[rows]
        rr, cc = np.nonzero(sel >= 0)
        energy[rr, sel[rr, cc]] = 0.0
        idx, mag = top_b(energy, b)
        chosen = regularise(mag)
        rank = np.cumsum(chosen, axis=1) - 1
        keep = chosen & (rank < remaining[rows][:, None])
        new[rows, : idx.shape[1]] = np.where(keep, idx, -1)
    # left-align and trim slots nobody uses
    order = np.argsort(new < 0, axis=1, kind="stable")
    new = np.take_along_axis(new, order, axis=1)
    used = int(np.max(np.count_nonzero(new >= 0, axis=1), initial=0))
    return new[:, :used]


def _finish(state: _Support, nonnegative: bool, rounds: int) -> np.ndarray:
    """Coefficients, with the optional non-negativity: drop and re-solve, then clip."""
    z = state.coefficients()
    if not nonnegative:
        return z
    for _ in range(rounds):
        neg = (state.idx[:, : state.k] >= 0) & (z.max(axis=2) <= 0.0)
        rows = np.flatnonzero(neg.any(axis=1))
        if rows.size == 0:
            break
        keep_idx = np.where(neg[rows], -1, state.idx[rows, : state.k])
        order = np.argsort(keep_idx < 0, axis=1, kind="stable")
        keep_idx = np.take_along_axis(keep_idx, order, axis=1)
        sub = _Support(state.y[rows], state.sensing, state.k, state.drop_tol)
        sub.add(keep_idx)
        k = state.k
        state.Q[rows, :k] = sub.Q
        state.R[rows, :k, :k] = sub.R
        state.X[rows, :k] = sub.X
        state.idx[rows, :k] = sub.idx
        state.r[rows] = sub.r
        z = state.coefficients()
    return np.maximum(z, 0.0)


@dataclass
class BatchResult:
    """Recovered rows of one batch.

    indices : (B, K) int64 projector pixels, −1 = empty slot
    values : (B, K, C) float64 coefficients (0 in empty slots)
    residual : (B,) ‖y − Φ t‖ over all channels
    norm : (B,) ‖y‖
    hit_cap : (B,) bool, the support reached its cap with the residual above the stop
    """

    indices: np.ndarray
    values: np.ndarray
    residual: np.ndarray
    norm: np.ndarray
    hit_cap: np.ndarray


def _check(y: np.ndarray, sensing: Sensing) -> np.ndarray:
    y = np.asarray(y, np.float64)
    if y.ndim == 2:
        y = y[:, :, None]
    if y.ndim != 3 or y.shape[1] != sensing.m:
        raise ShapeError(f"measurements have shape {y.shape}, expected (rows, m={sensing.m}, C)")
    if not np.all(np.isfinite(y)):
        raise ShapeError(f"measurements contain {int(np.sum(~np.isfinite(y)))} NaN or infinite values")
    return y


def _stop_norm(y: np.ndarray, stop_norm, rtol: float) -> np.ndarray:
    norm = np.sqrt(np.einsum("bmc,bmc->b", y, y))
    s = np.zeros_like(norm) if stop_norm is None else np.broadcast_to(np.asarray(stop_norm, np.float64), norm.shape)
    return np.maximum(s, rtol * norm), norm


def _result(state: _Support, z: np.ndarray, norm: np.ndarray, stop: np.ndarray, cap: int) -> BatchResult:
    res = state.residual_norm()
    idx = state.idx[:, : state.k].copy()
    z = np.where((idx >= 0)[..., None], z, 0.0)
    return BatchResult(idx, z, res, norm, (state.n_valid >= cap) & (res > stop))


def romp_batch(
    y: np.ndarray,
    sensing: Sensing,
    *,
    b: int = 10,
    iterations: int = 5,
    max_support: int | None = None,
    stop_norm: float | np.ndarray | None = None,
    rtol: float = 1e-6,
    drop_tol: float = 1e-2,
    nonnegative: bool = False,
    nonnegative_rounds: int = 3,
) -> BatchResult:
    """Modified ROMP (seed Fig. 5(a)) for a batch of rows.

    y : (B, m) or (B, m, C) measurements ``Φ t`` of each row
    b : correlations identified per iteration; iterations : ``it``
    max_support : cap on the non-zeros of a row (default ``b · iterations``)
    stop_norm : a row stops growing once ``‖r‖ ≤ max(stop_norm, rtol ‖y‖)`` (scalar or (B,));
        the default rtol, 1e-6, sits above the rounding of float32 measurements, so
        exact data do not fill the support with columns that fit rounding noise
    drop_tol : relative orthogonal remainder below which a new column counts as collinear
    nonnegative : select only positively correlated columns, then drop coefficients
        ≤ 0 in every channel and re-solve (``nonnegative_rounds`` times), then clip at 0
    """
    if b < 1 or iterations < 1:
        raise ConfigError(f"ROMP needs b >= 1 and iterations >= 1, got b={b}, iterations={iterations}")
    y = _check(y, sensing)
    cap = b * iterations if max_support is None else int(max_support)
    stop, norm = _stop_norm(y, stop_norm, rtol)
    state = _Support(y, sensing, slots=b * iterations, drop_tol=drop_tol)
    for _ in range(iterations):
        new = _identify(state, b, cap, stop, nonnegative)
        if new.shape[1] == 0:
            break
        new = new[:, : state.Q.shape[1] - state.k]
        state.add(new)
    z = _finish(state, nonnegative, nonnegative_rounds)
    return _result(state, z, norm, stop, cap)


def precomputed_batch(
    y: np.ndarray,
    sensing: Sensing,
    initial: np.ndarray,
    *,
    b: int = 5,
    cycles: int = 1,
    max_support: int | None = None,
    stop_norm: float | np.ndarray | None = None,
    rtol: float = 1e-6,
    drop_tol: float = 1e-2,
    nonnegative: bool = False,
    nonnegative_rounds: int = 3,
) -> BatchResult:
    """Precomputed compressive sensing (seed Fig. 5(b)) for a batch of rows.

    y : (B, m) or (B, m, C) measurements
    initial : (B, K0) int projector pixels of each row's initial support ``I_ini``, −1 padded
    b, cycles : the ROMP cycles after the pre-optimisation (the seed: b = 5, one cycle)
    max_support : cap on a row's non-zeros (default ``K0 + b · cycles``)
    Other options as in :func:`romp_batch`.
    """
    if b < 0 or cycles < 0:
        raise ConfigError(f"precomputed ROMP needs b >= 0 and cycles >= 0, got b={b}, cycles={cycles}")
    y = _check(y, sensing)
    initial = np.asarray(initial, np.int64)
    if initial.ndim != 2 or initial.shape[0] != y.shape[0]:
        raise ShapeError(f"initial support has shape {initial.shape}, expected ({y.shape[0]}, K0)")
    if initial.size and initial.max() >= sensing.n:
        raise ShapeError(f"initial support index {int(initial.max())} >= n={sensing.n}")
    k0 = initial.shape[1]
    slots = k0 + b * cycles
    cap = slots if max_support is None else int(max_support)
    stop, norm = _stop_norm(y, stop_norm, rtol)
    state = _Support(y, sensing, slots=slots, drop_tol=drop_tol)
    if k0:
        # rows whose initial support exceeds the cap keep its first (largest) entries
        rank = np.cumsum(initial >= 0, axis=1)
        state.add(np.where(rank <= cap, initial, -1))
    for _ in range(cycles if b > 0 else 0):
        new = _identify(state, b, cap, stop, nonnegative)
        if new.shape[1] == 0:
            break
        state.add(new[:, : state.Q.shape[1] - state.k])
    z = _finish(state, nonnegative, nonnegative_rounds)
    return _result(state, z, norm, stop, cap)
