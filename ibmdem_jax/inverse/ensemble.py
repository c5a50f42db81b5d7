"""Ensemble gradients of DEM observables: the windowed estimator of :mod:`gradients` over a batch of
seed replicas, and common-random-number finite differences to check it against.

A *member* here is one trajectory of a DEM scene (a seed replica of ``sweep``): the batch advances
in the batched DEM chunk of the host loop (:class:`simulation.DemModel`), the states at every window
start are kept, and the window gradients are evaluated for all (window, member) pairs with ``vmap``
in blocks of ``block`` rollouts (memory: ``block`` checkpointed window rollouts at a time).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.inverse import gradients as G
from ibmdem_jax.dem.model import DemParams, DemStatic, make_dem_step
from ibmdem_jax.run.dem import DemModel


def tile(tree, n: int):
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (n,) + jnp.shape(a)), tree)


def forward_windows(static: DemStatic, params: DemParams, states, n_steps: int, window: int):
    """Advance a batch ``states`` (leading member axis; ``params`` one member's, shared) ``n_steps``;
    returns (final states, the states at every window start stacked (n_windows, B, ...)). All
    window starts share one list capacity: a list overflow restarts the pass from ``states`` with
    the capacity the overflowing build needed."""
    from ibmdem_jax.run.loop import overflowed, replay_on_overflow

    model = DemModel(static, batched=True)
    B = int(np.asarray(states.step).shape[0])
    pb = tile(params, B)
    step0 = np.asarray(states.step)

    def whole_pass(states):  # stops at the first window whose list overflowed
        starts, s = [], states
        for k in range(0, n_steps, window):
            starts.append(s)
            s = model.chunk(s, pb, (step0 + min(k + window, n_steps)).astype(np.int32), np.ones(B, bool), 10**9)
            if overflowed(s):
                break
        return s, starts

    dem_of = lambda r: r[0] if isinstance(r, tuple) else r
    s, starts = replay_on_overflow(static, whole_pass, states, {"reallocations": 0}, dem_of=dem_of)
    return s, jax.tree_util.tree_map(lambda *a: jnp.stack(a), *starts)


@functools.lru_cache(maxsize=16)
def _window_grad_fn(static: DemStatic, observable: str, names: tuple, window: int, checkpoints):
    step = make_dem_step(static)
    obs = G.dem_observable(observable)

    def one(params, x):
        def change(theta):
            s, _ = G.rollout(step, x, G.with_params(params, theta), window, checkpoints=checkpoints)
            return obs(s) - obs(x)

        theta = {k: getattr(params, k) for k in names}
        return jax.grad(change)(theta)

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def windowed_gradient(
    static: DemStatic,
    params: DemParams,
    starts,
    names,
    window: int,
    observable="bed_height",
    block: int = 32,
    checkpoints=None,
    active=None,
):
    """Per-member windowed gradients {name: (B,)} from the window starts (n_windows, B, ...):
    Σ over windows of ∂θ[A(Φ_W(x)) − A(x)]; ``active`` (n_windows, B) bool skips windows (e.g. those
    in which nothing moves), counting them as zero."""
    nw, B = np.asarray(starts.step).shape
    flat = jax.tree_util.tree_map(lambda a: a.reshape((nw * B,) + a.shape[2:]), starts)
    idx = np.arange(nw * B) if active is None else np.nonzero(np.asarray(active).reshape(-1))[0]
    fn = _window_grad_fn(static, observable, tuple(names), window, checkpoints)
    out = {k: np.zeros(nw * B) for k in names}
    for i in range(0, len(idx), block):
        sel = idx[i : i + block]
        pad = block - len(sel)
        take = np.concatenate([sel, np.repeat(sel[-1:], pad)]) if pad else sel
        g = fn(params, jax.tree_util.tree_map(lambda a: a[take], flat))
        for k in names:
            out[k][sel] = np.asarray(g[k])[: len(sel)]
    return {k: v.reshape(nw, B).sum(0) for k, v in out.items()}
