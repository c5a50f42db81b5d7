"""Candidate sphere pairs between different bodies, built from the bodies' poses, and their contact
history across rebuilds.

Two static modes:

* ``"neighbour_list"`` — a Verlet list built in two stages that use the clumps' rigidity:

  1. **body pairs within reach**: every pair of bodies whose centres are closer than
     2 R_b + skin (R_b: the clump's bounding radius, max |offset| + r) — the only body pairs that
     can have a sphere pair within r_a + r_b + skin;
  2. **sphere pairs**: for each of those body pairs, the S × S sphere pairs closer than
     r_a + r_b + skin, compacted into the list.

  Both stages are dense, fixed-shape array passes; compaction is a prefix sum of per-row counts, a
  histogram of the row ends and a bit select per output slot (:func:`first_true`). The list is rebuilt, inside jit,
  when a sphere has moved more than ``REBUILD_FRACTION`` × skin since the last build (0.45: every
  pair within 0.1 skin of touching is then guaranteed to be listed, which covers the dashpot's
  contact-start window of :func:`contact.spring_dashpot`); the build also records how many slots
  it needed, so capacity overflow is data (``needed``) and the host reallocates exactly between
  chunks.

  Measured on the poured H0 = 50 mm bed (110 cylinders × 21 spheres, 2-core CPU, 2026-12-16): a
  rebuild takes 0.63 ms (0.42 ms per member in a batch of 16), against 14 ms for a
  ``jax_md.partition`` cell list over the sphere centres, which this replaces. Under ``vmap``,
  jax-md's internal ``lax.cond`` on "rebuild?" also turned into a select, so a batched step rebuilt
  every member at every step (7–9× slower per member than a single run, measured). Here the
  decision is :func:`batch_any`: unbatched it is the member's own, under ``vmap`` it is "any
  member needs one", so the cond stays a cond and a batch rebuilds together.

* ``"all"`` — every inter-body sphere pair, fixed; for a handful of bodies (validation) this has no
  rebuild cost at all.

Ordering and history. Slots are ordered by the key ((b_i·N + b_j)·S + a)·S + b (body pair, then
sphere of each body; padding last), so a list is always sorted by key and the tangential spring ξ
is carried to a new list by one binary search per new slot (:func:`remap_sorted`). Sphere–wall
slots likewise by (body·W + wall)·S + sphere. Pairs present in two lists keep their relative order,
so the scatter-adds of the contact loads sum in the same order whenever the list was rebuilt: a
member of a batch (which may rebuild earlier than it would alone) gets the same loads.
"""

from __future__ import annotations

from typing import NamedTuple, cast

import numpy as np

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

from .._types import Array, Bool, Float, Int

_SENTINEL = np.uint32(0xFFFFFFFF)
REBUILD_FRACTION = 0.45


class PairList(NamedTuple):
    """Verlet-list bookkeeping carried in the DEM state (``neighbour_list`` mode)."""

    reference: Float[Array, "3 ns"]  # sphere centres at the last build (components first)
    body_pairs: Int[Array, "2 b"]  # body pairs within reach at the last build (padding = n_bodies)
    needed: Int[Array, "3"]  # slots the last build needed: body pairs, sphere pairs, wall slots


# --- batch-shared decisions ------------------------------------------------------------------------


@custom_vmap
def batch_any(flag):
    """``flag`` for one run; under ``vmap``, ``any`` over the batch, *unbatched*, so a ``lax.cond``
    on it stays a cond (every member takes the same branch) instead of becoming a select that runs
    both branches for every member."""
    return flag


@batch_any.def_vmap
def _batch_any_rule(axis_size, in_batched, flag):
    (batched,) = in_batched
    return (jnp.any(flag) if batched else flag), False


# --- compaction --------------------------------------------------------------------------------------


def prefix_sum(x, block: int = 64):
    """Inclusive cumulative sum of non-negative integer counts along the last axis, as two
    triangular float32 matmuls over blocks of ``block``, recursively over the block totals, so
    O(n·block) (exact while the total stays below 2**24).
    XLA's CPU cumsum is a reduce-window, about 3x slower here (measured on (16, 9240) counts:
    1.09 ms against 0.36 ms)."""
    n = x.shape[-1]
    nb = -(-n // block)
    xf = jnp.pad(x.astype(jnp.float32), [(0, 0)] * (x.ndim - 1) + [(0, nb * block - n)])
    within = xf.reshape(x.shape[:-1] + (nb, block)) @ jnp.triu(jnp.ones((block, block), jnp.float32))
    if nb > 1:
        # offsets of the blocks: the exclusive prefix sum of the block totals, recursively (a dense
        # nb × nb triangle would be O(n²): 3.9 GB and 1.8 s at the 2 M body pairs of 2,000 bodies)
        totals = within[..., -1]
        if nb <= block:
            offsets = totals @ jnp.triu(jnp.ones((nb, nb), jnp.float32), 1)
        else:
            offsets = prefix_sum(totals, block).astype(jnp.float32) - totals
        within = within + offsets[..., None]
    return jnp.round(within.reshape(x.shape[:-1] + (nb * block,))[..., :n]).astype(jnp.int32)


def _select_bit(mask, m):
    """Position of the (m+1)-th set bit of each uint32 ``mask`` (binary search on popcounts)."""
    lo = jnp.zeros_like(m)
    width = 32
    while width > 1:  # invariant: the bit lies in [lo, lo + width)
        width //= 2
        below = jax.lax.population_count(mask & ((jnp.uint32(1) << (lo + width).astype(jnp.uint32)) - jnp.uint32(1)))
        lo = jnp.where(below.astype(jnp.int32) <= m, lo + width, lo)
    return lo


def first_true(flags, capacity: int):
    """Row-major positions of the first ``capacity`` True entries of ``flags`` (R, C).

    Returns (row, col, valid, count): for slot k < capacity the (row, col) of the k-th True entry
    (clipped into range where ``valid`` is False, i.e. k >= count), and the total count (which may
    exceed ``capacity``: overflow). Rows of up to 32 columns are packed into bit masks: per-row
    counts are popcounts, their prefix sum a matmul (:func:`prefix_sum`), each slot's row the prefix
    sum of a histogram of the row ends and its column a bit select — O(R·C + capacity).
    """
    R, C = flags.shape
    k = jnp.arange(capacity, dtype=jnp.int32)
    if C == 1:
        cnt = flags[:, 0].astype(jnp.int32)
    elif C <= 32:
        mask = jnp.sum(
            jnp.where(flags, jnp.left_shift(jnp.uint32(1), jnp.arange(C, dtype=jnp.uint32)), jnp.uint32(0)),
            axis=1,
            dtype=jnp.uint32,
        )
        cnt = jax.lax.population_count(mask).astype(jnp.int32)
    else:
        cnt = jnp.sum(flags, axis=1, dtype=jnp.int32)
    end = prefix_sum(cnt)
    # row of slot k = #{r : end_r <= k} (searchsorted, side right): a histogram of the row ends and
    # its prefix sum — one scatter of R updates instead of a log2(R)-step binary-search loop
    # (3x faster in a batched rebuild, measured)
    hits = jnp.zeros((capacity + 1,), jnp.int32).at[jnp.minimum(end, capacity)].add(1)
    row = prefix_sum(hits[:capacity])
    valid = row < R
    row = jnp.minimum(row, R - 1)
    m = k - (end[row] - cnt[row])
    if C == 1:
        col = jnp.zeros_like(row)
    elif C <= 32:
        col = _select_bit(mask[row], m)
    else:
        rank = prefix_sum(flags[row].astype(jnp.int32))
        col = jnp.argmax(rank > m[:, None], axis=1).astype(jnp.int32)
    return row, col, valid, end[-1]


def dense_rank(group, valid):
    """Segment id per slot for slots sorted by ``group``: equal neighbours share an id (0, 1, ...)."""
    new = jnp.concatenate([jnp.ones((1,), bool), group[1:] != group[:-1]])
    seg = prefix_sum(new.astype(jnp.int32)) - 1
    return jnp.where(valid, seg, jnp.maximum(seg, 0))


# --- keys and history -------------------------------------------------------------------------------


def pair_keys(idx, n_bodies: int, spheres_per_body: int):
    """Sort key ((b_i·N + b_j)·S + a)·S + b of sphere pairs ``idx`` (2, P); padding → sentinel.

    One uint32 while (N·S)² fits it (up to 65,535 spheres); above, the same order as two words
    (b_i, (b_j·S + a)·S + b), a tuple that :func:`remap_sorted` compares lexicographically."""
    S = spheres_per_body
    NS = n_bodies * S
    valid = idx[0] < NS
    i, j = jnp.minimum(idx[0], NS - 1).astype(jnp.uint32), jnp.minimum(idx[1], NS - 1).astype(jnp.uint32)
    low = (i % S) * jnp.uint32(S) + j % S
    if not wide_keys(n_bodies, S):
        key = ((i // S) * jnp.uint32(n_bodies) + j // S) * jnp.uint32(S * S) + low
        return jnp.where(valid, key, _SENTINEL)
    hi = jnp.where(valid, i // S, _SENTINEL)
    lo = jnp.where(valid, (j // S) * jnp.uint32(S * S) + low, _SENTINEL)
    return hi, lo


def wide_keys(n_bodies: int, spheres_per_body: int) -> bool:
    """Whether pair keys need two 32-bit words ((N·S)² does not fit one)."""
    return (n_bodies * spheres_per_body) ** 2 >= 2**32 - 1


def wall_keys(idx, n_spheres: int, spheres_per_body: int, n_walls: int):
    """Sort key (body·W + wall)·S + sphere of (sphere, wall) slots ``idx`` (2, C)."""
    S = spheres_per_body
    valid = idx[0] < n_spheres
    s = jnp.minimum(idx[0], n_spheres - 1).astype(jnp.uint32)
    key = ((s // S) * jnp.uint32(n_walls) + idx[1].astype(jnp.uint32)) * jnp.uint32(S) + s % S
    return jnp.where(valid, key, _SENTINEL)


def remap_sorted(old_keys, old_values, new_keys):
    """Values aligned with the sorted ``old_keys`` moved to the ``new_keys`` slots (zeros where a
    key is new); a pytree of (P_old,) arrays in, (P_new,) out. Keys are (P,) uint32 arrays or
    (hi, lo) pairs of them (:func:`pair_keys` above 65,535 spheres), sorted lexicographically."""
    if isinstance(old_keys, tuple):
        pos = _searchsorted_pair(old_keys, new_keys)
        hi, lo = old_keys
        pos = jnp.clip(pos, 0, hi.shape[0] - 1)
        match = (hi[pos] == new_keys[0]) & (lo[pos] == new_keys[1]) & (new_keys[0] != _SENTINEL)
    else:
        pos = jnp.clip(jnp.searchsorted(old_keys, new_keys), 0, old_keys.shape[0] - 1)
        match = (old_keys[pos] == new_keys) & (new_keys != _SENTINEL)
    return jax.tree_util.tree_map(lambda a: jnp.where(match, a[pos], 0.0), old_values)


def _searchsorted_pair(keys, queries):
    """Left insertion points of the (hi, lo) ``queries`` in the lexicographically sorted (hi, lo)
    ``keys``: a bisection of ceil(log2(P + 1)) vectorized steps."""
    hi, lo = keys
    qh, ql = queries
    n = hi.shape[0]
    a = jnp.zeros(qh.shape, jnp.int32)
    b = jnp.full(qh.shape, n, jnp.int32)
    for _ in range(max(1, int(np.ceil(np.log2(n + 1))))):
        mid = (a + b) // 2
        m = jnp.minimum(mid, n - 1)
        less = (hi[m] < qh) | ((hi[m] == qh) & (lo[m] < ql))
        go = a < b
        a = jnp.where(go & less, mid + 1, a)
        b = jnp.where(go & ~less, mid, b)
    return a


def _generic_key(idx, n_spheres: int):
    valid = idx[0] < n_spheres
    key = idx[0].astype(jnp.uint32) * jnp.uint32(n_spheres) + idx[1].astype(jnp.uint32)
    return jnp.where(valid, key, _SENTINEL)


def remap_history(old_idx, old_values, new_idx, n_spheres: int):
    """History moved between two lists in any order (sort + binary search on the key i·NS + j).
    ``old_values`` is a pytree of (P_old,) arrays aligned with the ``old_idx`` slots."""
    k_old = _generic_key(old_idx, n_spheres)
    order = jnp.argsort(k_old)
    vals = jax.tree_util.tree_map(lambda a: a[..., order], old_values)
    return remap_sorted(k_old[order], vals, _generic_key(new_idx, n_spheres))


# --- the build ----------------------------------------------------------------------------------------


def body_pairs_all(n_bodies: int) -> tuple[np.ndarray, np.ndarray]:
    """Every body pair i < j (lexicographic), the candidates of stage 1."""
    i, j = np.triu_indices(n_bodies, k=1)
    return i.astype(np.int32), j.astype(np.int32)


class Build(NamedTuple):
    body_pairs: Int[Array, "2 b"]
    pair_idx: Int[Array, "2 p"]
    pair_segment: Int[Array, "p"]
    wall_idx: Int[Array, "2 c"]
    wall_segment: Int[Array, "c"]
    needed: Int[Array, "3"]
    cell_overflow: Bool[Array, ""] | bool = False  # a broad-phase cell held more centres than it can


# --- stage 1 at scale: a cell list over the body centres -------------------------------------------

CELL_LIST_FROM = 512  # bodies; below, the dense all-pairs pass is faster (native/dem_neighbours.cc too)


class CellGrid(NamedTuple):
    """Static layout of the broad-phase cells: ``n`` cells of side ``h`` per axis over the box
    [0, L] (a periodic axis over its period); ``capacity`` centres per cell at most."""

    n: tuple
    h: tuple
    periodic: tuple
    capacity: int


def cell_grid(domain, period, reach: float, n_bodies: int, body_volume: float) -> CellGrid:
    """Cells of side >= ``reach`` (2 R_b + skin) over the box, at most ~4·cbrt(2N) per axis; a
    periodic axis with fewer than 3 cells is one cell (its neighbours would repeat). The capacity is
    twice the number of bodies of volume ``body_volume`` a cell holds at the densest packing of
    equal spheres (0.74), and at least 10: a physical state never fills it (a hard error flags it,
    :data:`errors.Flag.CELL_OVERFLOW`)."""
    cap = max(1.0, np.cbrt(2.0 * n_bodies) * 4.0)
    n, h, per = [], [], []
    for c in range(3):
        periodic = period[c] > 0
        L = float(period[c] if periodic else domain[c])
        k = int(min(cap, max(1.0, np.floor(L / reach))))
        if periodic and k < 3:
            k = 1
        n.append(k)
        h.append(L / k if L > 0 else 1.0)
        per.append(periodic)
    vol = float(np.prod(h))
    capacity = max(10, int(np.ceil(2.0 * 0.74 * vol / max(body_volume, 1e-300))))
    return CellGrid(tuple(n), tuple(h), tuple(per), capacity)


def body_pairs_cells(X, grid: CellGrid, period, reach: float, capacity: int):
    """Stage 1 in O(N): body pairs i < j with centres closer than ``reach``, lexicographic — the
    all-pairs pass's list. Centres are binned (stable sort by cell; a non-periodic coordinate
    outside the box is clamped into the edge cell, which keeps two centres closer than a cell side
    at most one cell apart), each body's candidates are the bodies of its own and adjacent cells
    (``grid.capacity`` slots per cell), sorted per row, then compacted (:func:`first_true`).

    X: 3 (N,) centre components. Returns (bi, bj, valid, count, cell_overflow)."""
    N = X[0].shape[0]
    n, h, per, C = grid.n, grid.h, grid.periodic, grid.capacity
    k = []
    for c in range(3):
        x = X[c] - period[c] * jnp.floor(X[c] / period[c]) if per[c] else X[c]
        f = jnp.floor(jnp.where(jnp.isfinite(x), x, 0.0) / h[c])
        k.append(jnp.clip(f, 0, n[c] - 1).astype(jnp.int32))
    cid = (k[2] * n[1] + k[1]) * n[0] + k[0]
    total = n[0] * n[1] * n[2]
    order = jnp.argsort(cid, stable=True).astype(jnp.int32)  # ascending body within a cell
    count = jnp.zeros((total,), jnp.int32).at[cid].add(1)
    start = jnp.concatenate([jnp.zeros((1,), jnp.int32), jnp.cumsum(count)])
    overflow = jnp.max(count) > C
    offsets = [
        (dx, dy, dz)
        for dz in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dx in (-1, 0, 1)
        if all(n[c] > 1 or d == 0 for c, d in enumerate((dx, dy, dz)))
    ]
    cand = []
    for d in offsets:
        ok = jnp.ones((N,), bool)
        kk = []
        for c in range(3):
            v = k[c] + d[c]
            if per[c]:
                v = jnp.mod(v, n[c])
            else:
                ok = ok & (v >= 0) & (v < n[c])
            kk.append(jnp.clip(v, 0, n[c] - 1))
        nb = (kk[2] * n[1] + kk[1]) * n[0] + kk[0]
        m = start[nb][:, None] + jnp.arange(C, dtype=jnp.int32)[None, :]
        inside = ok[:, None] & (m < start[nb + 1][:, None])
        cand.append(jnp.where(inside, order[jnp.minimum(m, N - 1)], N))
    j = jnp.concatenate(cand, axis=1)  # (N, K·C), N where empty
    i = jnp.arange(N, dtype=jnp.int32)[:, None]
    jc = jnp.minimum(j, N - 1)
    d2 = sum(_image(X[c][:, None] - X[c][jc], period[c]) ** 2 for c in range(3))
    near = (j < N) & (j > i) & (d2 < reach**2)
    js = jnp.sort(jnp.where(near, j, N), axis=1)
    row, col, valid, n_b = first_true(js < N, capacity)
    bi = jnp.where(valid, row, N)
    bj = jnp.where(valid, js[row, col], N)
    return bi, bj, valid, n_b, overflow


def _image(d, L: float):
    """Minimum image of a separation component along an axis of period L (0: not periodic)."""
    return d - L * jnp.round(d / L) if L > 0 else d


def build_lists(
    position, xs, radii, bounding_radius: float, skin: float, walls, capacities, period=(0.0, 0.0, 0.0), grid=None
):
    """Stage 1 + 2 (module doc) and the sphere–wall candidates, for one run.

    position (N, 3) body centres; xs: :class:`V3` of the (N·S,) sphere centres (sphere k in body
    k // S); radii (S,) of the template; walls: tuple of ``Wall``; capacities (body pairs, sphere
    pairs, wall slots), static; ``grid``: a :class:`CellGrid` for stage 1 (O(N), from
    :data:`CELL_LIST_FROM` bodies) or None (the dense pass). Returns a :class:`Build` whose ``needed``
    may exceed a capacity (then the lists are truncated and the caller flags an overflow).
    """
    cap_b, cap_s, cap_w = capacities
    N = position.shape[0]
    S = len(radii)
    NS = N * S
    r = np.asarray(radii, np.float64)
    X = [position[:, c] for c in range(3)]
    comps = [c.reshape(N, S) for c in (xs.x, xs.y, xs.z)]

    # stage 1: body pairs within reach
    cell_overflow = jnp.zeros((), bool)
    if N > 1:
        reach = 2.0 * bounding_radius + skin
        if grid is not None:
            bi, bj, vb, n_b, cell_overflow = body_pairs_cells(X, grid, period, reach, cap_b)
        else:
            iu, ju = body_pairs_all(N)
            d2 = cast(Array, sum(_image(X[c][iu] - X[c][ju], period[c]) ** 2 for c in range(3)))  # a sum of arrays
            row, _, vb, n_b = first_true((d2 < reach**2)[:, None], cap_b)
            bi = jnp.where(vb, jnp.asarray(iu)[row], N)
            bj = jnp.where(vb, jnp.asarray(ju)[row], N)
        # stage 2: sphere pairs of those body pairs
        bic, bjc = jnp.minimum(bi, N - 1), jnp.minimum(bj, N - 1)
        dd = cast(  # a sum of arrays
            Array, sum(_image(comps[c][bic][:, :, None] - comps[c][bjc][:, None, :], period[c]) ** 2 for c in range(3))
        )
        cut = jnp.asarray((r[:, None] + r[None, :] + skin) ** 2, dd.dtype)
        ok = (dd < cut) & vb[:, None, None]
        rr, b, v, n_s = first_true(ok.reshape(cap_b * S, S), cap_s)
        p, a = rr // S, rr % S
        pair_idx = jnp.stack([jnp.where(v, bi[p] * S + a, NS), jnp.where(v, bj[p] * S + b, NS)])
        pair_seg = dense_rank(p, v)
        body_pairs = jnp.stack([bi, bj])
    else:
        n_b = n_s = jnp.int32(0)
        body_pairs = jnp.full((2, cap_b), N, jnp.int32)
        pair_idx = jnp.full((2, cap_s), NS, jnp.int32)
        pair_seg = jnp.zeros((cap_s,), jnp.int32)

    # sphere–wall candidates, rows (body, wall), columns the body's spheres
    W = len(walls)
    if W:
        gap = (
            jnp.stack(
                [sum((comps[k] - w.point[k]) * w.normal[k] for k in range(3) if w.normal[k]) for w in walls], axis=1
            )
            - jnp.asarray(r, comps[0].dtype)
            - skin
        )  # (N, W, S)
        rw, s, vw, n_w = first_true((gap < 0).reshape(N * W, S), cap_w)
        wall_idx = jnp.stack([jnp.where(vw, (rw // W) * S + s, NS), jnp.where(vw, rw % W, 0)])
        wall_seg = dense_rank(rw, vw)
    else:
        n_w = jnp.int32(0)
        wall_idx = jnp.full((2, cap_w), NS, jnp.int32).at[1].set(0)
        wall_seg = jnp.zeros((cap_w,), jnp.int32)
    needed = jnp.stack([jnp.asarray(n_b, jnp.int32), jnp.asarray(n_s, jnp.int32), jnp.asarray(n_w, jnp.int32)])
    return Build(
        body_pairs, pair_idx.astype(jnp.int32), pair_seg, wall_idx.astype(jnp.int32), wall_seg, needed, cell_overflow
    )


def capacities_for(needed, n_bodies: int, n_spheres: int, multiplier: float, minimum=(0, 0, 0), floors: bool = True):
    """Host side: list capacities for the slot counts ``needed`` (3,) with headroom — ×multiplier,
    and at least 4 body pairs per body (a dense bed has ≈ 3), one sphere pair per sphere and half a
    wall slot per sphere (a loose initial lattice needs almost none, the bed it settles into this
    much) — and never below ``minimum``. ``floors=False``: exactly ``needed`` (tests)."""
    nb, ns, nw = (int(v) for v in np.asarray(needed).reshape(-1, 3).max(axis=0))
    if not floors:
        return tuple(max(v, 1) for v in (nb, ns, nw))
    cb = max(int(np.ceil(multiplier * nb)), min(4 * n_bodies, n_bodies * (n_bodies - 1) // 2), 1)
    cs = max(int(np.ceil(multiplier * ns)), n_spheres, 1)
    cw = max(int(np.ceil(multiplier * nw)), n_spheres // 2 + 32)
    return tuple(max(a, b) for a, b in zip((cb, cs, cw), minimum))


# --- fixed lists for the all-pairs mode ----------------------------------------------------------------


def body_pair_segments(idx, n_spheres: int, spheres_per_body: int, n_bodies: int):
    """Segment id per pair slot of a list in any order: slots of the same two bodies share an id."""
    valid = idx[0] < n_spheres
    bi = (idx[0] // spheres_per_body).astype(jnp.uint32)
    bj = (idx[1] // spheres_per_body).astype(jnp.uint32)
    return _segments_from_keys(jnp.where(valid, bi * jnp.uint32(n_bodies) + bj, _SENTINEL))


def body_wall_segments(idx, n_spheres: int, spheres_per_body: int, n_walls: int):
    """Segment id per sphere–wall slot of a list in any order: same body and wall share an id."""
    valid = idx[0] < n_spheres
    b = (idx[0] // spheres_per_body).astype(jnp.uint32)
    return _segments_from_keys(jnp.where(valid, b * jnp.uint32(n_walls) + idx[1].astype(jnp.uint32), _SENTINEL))


def _segments_from_keys(key):
    order = jnp.argsort(key)
    ks = key[order]
    new = jnp.concatenate([jnp.ones((1,), bool), ks[1:] != ks[:-1]])
    seg_sorted = jnp.cumsum(new.astype(jnp.int32)) - 1
    return jnp.zeros_like(seg_sorted).at[order].set(seg_sorted)


def wall_candidates(gap, capacity: int):
    """Compact list (2, capacity) of (sphere, wall) with ``gap`` (W, NS) below zero, in sphere-major
    order, padded with (NS, 0), and whether it overflowed."""
    W, NS = gap.shape
    row, col, valid, count = first_true((gap < 0).T, capacity)
    return jnp.stack([jnp.where(valid, row, NS), jnp.where(valid, col, 0)]), count > capacity


def all_sphere_walls(n_spheres: int, n_walls: int) -> np.ndarray:
    """(2, NS·W) every (sphere, wall) combination."""
    s, w = np.meshgrid(np.arange(n_spheres), np.arange(n_walls), indexing="ij")
    return np.stack([s.reshape(-1), w.reshape(-1)]).astype(np.int32)


def all_pairs(n_bodies: int, spheres_per_body: int) -> np.ndarray:
    """(2, P) every sphere pair i < j of different bodies."""
    n = n_bodies * spheres_per_body
    i, j = np.triu_indices(n, k=1)
    keep = (i // spheres_per_body) != (j // spheres_per_body)
    return np.stack([i[keep], j[keep]]).astype(np.int32)
