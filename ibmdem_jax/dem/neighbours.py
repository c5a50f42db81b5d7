"""Candidate sphere pairs between different bodies, and their contact history across rebuilds.

Two static modes:

* ``"neighbour_list"`` — ``jax_md.partition.neighbor_list`` (cell list) over the sphere centres in
  ``OrderedSparse`` format, same-body pairs masked by ``custom_mask_function``. The list is rebuilt
  inside jit when a sphere moved more than skin/2; capacity overflow is kept as data
  (``did_buffer_overflow``) and the host reallocates between chunks.
* ``"all"`` — every inter-body sphere pair, fixed; for a handful of bodies (validation) this has no
  rebuild cost at all.

Pair history (the tangential spring ξ) is stored aligned with the pair slots. Whenever the slots
change (rebuild or reallocation) :func:`remap_history` carries ξ over by matching the pair key
``i·N + j`` (sort + binary search, O(P log P)), so a contact never loses its history.
"""
from __future__ import annotations

import numpy as np

import jax
import jax.numpy as jnp
from jax_md import partition, space

_SENTINEL = np.uint32(0xFFFFFFFF)


def _pair_key(idx, n_spheres: int):
    valid = idx[0] < n_spheres
    key = idx[0].astype(jnp.uint32) * jnp.uint32(n_spheres) + idx[1].astype(jnp.uint32)
    return jnp.where(valid, key, _SENTINEL)


def remap_history(old_idx, old_values, new_idx, n_spheres: int):
    """Values ``old_values`` (a pytree of (..., P_old) arrays), aligned with the ``old_idx`` slots on the last axis,
    moved to the ``new_idx`` slots (..., P_new). Pairs absent from the old list get zeros; the two
    lists may have different capacities.
    """
    k_old = _pair_key(old_idx, n_spheres)
    order = jnp.argsort(k_old)
    k_sorted = k_old[order]
    k_new = _pair_key(new_idx, n_spheres)
    pos = jnp.clip(jnp.searchsorted(k_sorted, k_new), 0, k_sorted.shape[0] - 1)
    match = (k_sorted[pos] == k_new) & (k_new != _SENTINEL)
    return jax.tree_util.tree_map(lambda a: jnp.where(match, a[..., order][..., pos], 0.0), old_values)


def segments_from_keys(key):
    """Segment id per slot such that slots with equal ``key`` share an id (sentinel keys too)."""
    order = jnp.argsort(key)
    ks = key[order]
    new = jnp.concatenate([jnp.ones((1,), bool), ks[1:] != ks[:-1]])
    seg_sorted = jnp.cumsum(new.astype(jnp.int32)) - 1
    return jnp.zeros_like(seg_sorted).at[order].set(seg_sorted)


def body_pair_segments(idx, n_spheres: int, spheres_per_body: int, n_bodies: int):
    """Segment id per pair slot: slots of the same two bodies share an id (for contact counts)."""
    valid = idx[0] < n_spheres
    bi = (idx[0] // spheres_per_body).astype(jnp.uint32)
    bj = (idx[1] // spheres_per_body).astype(jnp.uint32)
    return segments_from_keys(jnp.where(valid, bi * jnp.uint32(n_bodies) + bj, _SENTINEL))


def body_wall_segments(idx, n_spheres: int, spheres_per_body: int, n_walls: int):
    """Segment id per sphere–wall slot: slots of the same body and wall share an id."""
    valid = idx[0] < n_spheres
    b = (idx[0] // spheres_per_body).astype(jnp.uint32)
    return segments_from_keys(jnp.where(valid, b * jnp.uint32(n_walls) + idx[1].astype(jnp.uint32), _SENTINEL))


def wall_candidates(gap, capacity: int):
    """Compact list (2, capacity) of (sphere, wall) with ``gap`` (W, NS) below zero, padded with
    (NS, 0), and whether it overflowed. ``gap`` is the sphere–wall distance minus radius minus skin."""
    W, NS = gap.shape
    near = (gap < 0).T.reshape(-1)                         # sphere-major: key = sphere·NS + wall ordered
    slot = jnp.cumsum(near.astype(jnp.int32)) - 1
    count = slot[-1] + 1
    target = jnp.where(near & (slot < capacity), slot, capacity)
    flat = jnp.arange(NS * W, dtype=jnp.int32)
    sphere = jnp.full((capacity + 1,), NS, jnp.int32).at[target].set(flat // W)[:capacity]
    wall = jnp.zeros((capacity + 1,), jnp.int32).at[target].set(flat % W)[:capacity]
    return jnp.stack([sphere, wall]), count > capacity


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


def make_neighbour_fn(box, contact_distance: float, skin: float, spheres_per_body: int,
                      capacity_multiplier: float = 1.5):
    """jax_md neighbour-list functions over sphere centres, same-body pairs masked.

    ``box`` is the cell-list extent; positions are clipped into it (bodies outside the domain are
    reported by the step's error flags, not by the list).
    """
    displacement, _ = space.free()
    s = spheres_per_body

    def mask_same_body(idx):
        n = idx.shape[0]
        body = jnp.arange(n) // s
        other = jnp.minimum(idx, n - 1) // s
        return jnp.where(body[:, None] == other, n, idx)

    return partition.neighbor_list(
        displacement, jnp.asarray(box), r_cutoff=contact_distance, dr_threshold=skin,
        capacity_multiplier=capacity_multiplier, format=partition.OrderedSparse,
        custom_mask_function=mask_same_body)


def clip_into_box(x, box):
    box = jnp.asarray(box)
    return jnp.clip(x, 0.0, box * (1.0 - 1e-6))


def did_rebuild(old, new) -> jax.Array:
    """True when jax_md rebuilt the list (its reference positions moved)."""
    return jnp.any(old.reference_position != new.reference_position)
