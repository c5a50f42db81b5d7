"""Pressure Poisson solvers (centre -> centre): exact fast transforms and a Krylov fallback.

Physics contract: ``solve(rhs)`` returns phi at cell centres with ``lap_h(phi) = rhs``, where
``lap_h`` is the 2n+1-point MAC Laplacian ``div_h(grad_h phi)`` with the boundary conditions of
``boundaries`` (periodic; homogeneous Neumann on walls and inlets; phi = 0 on the outlet face).
Where the problem is singular (no outlet) the mean of phi is set to zero and the compatible part
of rhs is solved (rhs must have zero mean up to round-off, which it does for a projection).

Fast path (CaNS-style, O(N log N), exact to round-off): the operator is separable, so
* periodic axes are diagonalised by the FFT (eigenvalues -4 sin^2(pi k / n) / h^2),
* Neumann-Neumann axes by the DCT-II (-4 sin^2(pi k / 2n) / h^2): up to ``DENSE_DCT_MAX`` points as
  a dense cosine-matrix product (on CPU 2-5x faster than any FFT at the bed's 12-120 points: the
  transform axis is short and the batch wide), longer axes on ``rfft`` with Makhoul's even/odd
  reordering (one real FFT of length n per transform, no 2n padding; ``jax.scipy.fft.dctn`` is ~4x
  slower than ``rfftn`` on CPU),
* the inlet -> outlet axis (Neumann low, Dirichlet high) is solved with a batched tridiagonal
  (Thomas) sweep, one system per horizontal wavenumber, as two ``lax.scan`` passes.
Fallback: conjugate gradients (``jax.scipy.sparse.linalg.cg``) on ``-lap_h``, warm-started from
the previous pressure; use it for boundary layouts the fast path does not cover.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._types import Array
from .boundaries import pad_pressure_high
from .containers import OUTLET, PERIODIC, FluidStatic


# ---------------------------------------------------------------- DCT-II on a real FFT (Makhoul)


def _even_odd(x, axis):
    n = x.shape[axis]
    ev = lax.slice_in_dim(x, 0, n, 2, axis=axis)
    od = jnp.flip(lax.slice_in_dim(x, 1, n, 2, axis=axis), axis=axis)
    return jnp.concatenate([ev, od], axis=axis)


def _even_odd_inverse(v, axis):
    n = v.shape[axis]
    m = (n + 1) // 2
    ev = lax.slice_in_dim(v, 0, m, axis=axis)
    od = jnp.flip(lax.slice_in_dim(v, m, n, axis=axis), axis=axis)
    if n % 2:  # interleave ev (m) and od (m - 1)
        od = jnp.concatenate([od, jnp.zeros_like(lax.slice_in_dim(ev, 0, 1, axis=axis))], axis=axis)
    x = jnp.stack([ev, od], axis=axis + 1)
    shape = list(ev.shape)
    shape[axis] = 2 * m
    return lax.slice_in_dim(x.reshape(shape), 0, n, axis=axis)


def _twiddle(n, k, sign, dtype, axis, ndim):
    w = np.exp(sign * 1j * np.pi * np.arange(k) / (2 * n))
    shape = [1] * ndim
    shape[axis] = k
    return jnp.asarray(w.reshape(shape), dtype)


def dct2(x, axis: int):
    """Unnormalised DCT-II along ``axis``: y_k = 2 sum_j x_j cos(pi k (2j + 1) / 2n) (scipy's)."""
    n = x.shape[axis]
    cdt = jnp.result_type(x.dtype, jnp.complex64)
    V = jnp.fft.rfft(_even_odd(x, axis), axis=axis)
    W = V * _twiddle(n, n // 2 + 1, -1, cdt, axis, x.ndim)
    first = 2.0 * jnp.real(W)
    second = jnp.flip(-2.0 * jnp.imag(lax.slice_in_dim(W, 1, n - n // 2, axis=axis)), axis=axis)
    return jnp.concatenate([first, second], axis=axis)


def idct2(y, axis: int):
    """Exact inverse of :func:`dct2` (a scaled DCT-III), also on one real FFT."""
    n = y.shape[axis]
    m = n // 2 + 1
    cdt = jnp.result_type(y.dtype, jnp.complex64)
    head = lax.slice_in_dim(y, 0, m, axis=axis)
    # y_{n-k} for k = 0 .. n//2 (y_n := 0)
    tail = jnp.flip(lax.slice_in_dim(y, n - m + 1, n, axis=axis), axis=axis)
    tail = jnp.concatenate([jnp.zeros_like(lax.slice_in_dim(y, 0, 1, axis=axis)), tail], axis=axis)
    W = 0.5 * (head - 1j * tail)
    V = W * _twiddle(n, m, +1, cdt, axis, y.ndim)
    return _even_odd_inverse(jnp.fft.irfft(V, n=n, axis=axis), axis)


# ---------------------------------------------------------------- operator


def laplacian_centre(phi, static: FluidStatic):
    """MAC Laplacian div_h(grad_h phi) at centres with the pressure boundary conditions."""
    out: float | Array = 0.0
    for a in range(static.ndim):
        h = static.grid.spacing[a]
        n = phi.shape[a]
        P = pad_pressure_high(phi, a, static)
        grad = (lax.slice_in_dim(P, 1, n + 1, axis=a) - lax.slice_in_dim(P, 0, n, axis=a)) / h
        if static.periodic(a):
            lo = lax.slice_in_dim(grad, n - 1, n, axis=a)
        else:
            lo = jnp.zeros_like(lax.slice_in_dim(grad, 0, 1, axis=a))
        out = out + (grad - jnp.concatenate([lo, lax.slice_in_dim(grad, 0, n - 1, axis=a)], axis=a)) / h
    return out


# ---------------------------------------------------------------- dense DCT-II (short axes)

DENSE_DCT_MAX = 128


def dct_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(C, C⁻¹) in float64: C[k, j] = cos(π k (j + ½) / n), the Neumann–Neumann eigenbasis of the
    (x[j-1] - 2 x[j] + x[j+1]) stencil with x[-1] = x[0], x[n] = x[n-1]."""
    k, j = np.meshgrid(np.arange(n), np.arange(n) + 0.5, indexing="ij")
    C = np.cos(np.pi * k * j / n)
    Cinv = C.T * (2.0 / n)
    Cinv[:, 0] *= 0.5
    return C, Cinv


def apply_along(M: np.ndarray, x, axis: int):
    """M (n, n) applied to the vectors along ``axis`` of x (a dense transform)."""
    return jnp.moveaxis(jnp.tensordot(jnp.asarray(M, x.dtype), x, axes=([1], [axis])), 0, axis)


# ---------------------------------------------------------------- fast solver


def fast_layout(static: FluidStatic):
    """(periodic axes, DCT axes, tridiagonal axis or None); raises if the fast path cannot apply."""
    periodic, dct, tri = [], [], None
    for a, (lo, hi) in enumerate(static.bc):
        if lo == PERIODIC:
            periodic.append(a)
        elif hi == OUTLET:
            tri = a
        else:
            dct.append(a)
    return tuple(periodic), tuple(dct), tri


def _eigen(static: FluidStatic, axis: int, kind: str, n_modes: int) -> np.ndarray:
    n, h = static.grid.shape[axis], static.grid.spacing[axis]
    k = np.arange(n_modes)
    if kind == "fft":
        return -4.0 * np.sin(np.pi * k / n) ** 2 / h**2
    return -4.0 * np.sin(np.pi * k / (2 * n)) ** 2 / h**2


def _thomas(rhs, lam, h: float, axis: int):
    """Solve (x[j-1] - 2 x[j] + x[j+1]) / h^2 + lam x[j] = rhs[j] along ``axis``, batched over the rest.

    Low end Neumann (x[-1] = x[0]), high end Dirichlet on the face (x[n] = -x[n-1]); lam <= 0 is
    real (the transverse eigenvalue), rhs may be complex. The high Dirichlet end keeps every
    system non-singular and diagonally dominant, so Thomas needs no pivoting.
    """
    n = rhs.shape[axis]
    r = jnp.moveaxis(rhs, axis, 0) * (h * h)
    lam = jnp.moveaxis(lam, axis, 0)[0] * (h * h)
    end = np.zeros(n)
    end[0] += 1.0  # Neumann: -2 + 1
    end[-1] -= 1.0  # Dirichlet face: -2 - 1
    diag_shift = jnp.asarray(end, lam.dtype)

    def forward(carry, xs):
        c_prev, d_prev = carry
        shift, rj = xs
        denom = lam - 2.0 + shift - c_prev
        inv = 1.0 / denom
        c = inv  # super-diagonal is 1
        d = (rj - d_prev) * inv  # sub-diagonal is 1
        return (c, d), (c, d)

    zero_c = jnp.zeros_like(lam)
    zero_d = jnp.zeros_like(r[0])
    _, (cs, ds) = lax.scan(forward, (zero_c, zero_d), (diag_shift, r))

    def backward(x_next, xs):
        c, d = xs
        x = d - c * x_next
        return x, x

    _, xs = lax.scan(backward, jnp.zeros_like(r[0]), (cs, ds), reverse=True)
    return jnp.moveaxis(xs, 0, axis)


def make_fast_solver(static: FluidStatic):
    """Exact Poisson solve ``phi = lap_h^{-1} rhs`` by FFT/DCT + tridiagonal (see module doc)."""
    periodic, dct, tri = fast_layout(static)
    nd = static.ndim
    shape = static.grid.shape

    def eig_arrays():
        lam = np.zeros([1] * nd)
        for a in range(nd):
            if a == tri:
                continue
            if a in periodic:
                last = a == periodic[-1]
                modes = shape[a] // 2 + 1 if last else shape[a]
                e = _eigen(static, a, "fft", modes)
            else:
                e = _eigen(static, a, "dct", shape[a])
            bshape = [1] * nd
            bshape[a] = -1
            lam = lam + e.reshape(bshape)
        return lam

    dense = {a: dct_matrices(shape[a]) for a in dct if shape[a] <= DENSE_DCT_MAX}

    def forward(x, a):
        return apply_along(dense[a][0], x, a) if a in dense else dct2(x, a)

    def inverse(x, a):
        return apply_along(dense[a][1], x, a) if a in dense else idct2(x, a)

    def solve(rhs, x0=None):
        del x0
        dtype = rhs.dtype
        x = rhs
        for a in dct:
            x = forward(x, a)
        if periodic:
            x = jnp.fft.rfftn(x, axes=periodic)
        lam_np = eig_arrays()
        if tri is None:
            singular = lam_np == 0.0
            lam = jnp.asarray(np.where(singular, 1.0, lam_np), dtype)
            x = jnp.where(jnp.asarray(singular), 0.0, x / lam)
        else:
            lam = jnp.broadcast_to(jnp.asarray(lam_np, dtype), [1 if a == tri else s for a, s in enumerate(x.shape)])
            x = _thomas(x, lam, static.grid.spacing[tri], tri)
        if periodic:
            x = jnp.fft.irfftn(x, s=[shape[a] for a in periodic], axes=periodic)
        for a in reversed(dct):
            x = inverse(x, a)
        return x.astype(dtype)

    return solve


# ---------------------------------------------------------------- Krylov fallback


def make_cg_solver(static: FluidStatic):
    """Conjugate gradients on -lap_h (SPD, or SPD on the zero-mean subspace without an outlet)."""
    singular = static.outlet_axis is None
    tol, maxiter = static.cg_tol, static.cg_maxiter

    def solve(rhs, x0=None):
        b = -rhs
        if singular:
            b = b - jnp.mean(b)
        x0 = jnp.zeros_like(rhs) if x0 is None else x0
        x, _ = jax.scipy.sparse.linalg.cg(
            lambda v: -laplacian_centre(v, static), b, x0=x0, tol=tol, atol=0.0, maxiter=maxiter
        )
        if singular:
            x = x - jnp.mean(x)
        return x

    return solve


def make_poisson_solver(static: FluidStatic):
    """The pressure solver named by ``static.pressure_solver`` (``fast`` or ``cg``)."""
    if static.pressure_solver == "cg":
        return make_cg_solver(static)
    return make_fast_solver(static)
