"""Gradients through whole simulations: checkpointed rollouts, observables, and a windowed
(truncated) estimator for chaotic runs.

**Rollouts with memory flat in the horizon.** :func:`rollout` advances a step function ``n`` steps
inside ``equinox.internal.scan(kind="checkpointed")`` — the online treeverse (binomial)
checkpointing of Stumm & Walther (2010) that ``diffrax.RecursiveCheckpointAdjoint`` runs on. We
call that engine directly instead of wrapping the DEM step as a diffrax ODE solver: the state
carries integer pair lists and host bookkeeping that diffrax's ``y`` must not hold, and the step is
already a discrete map. Reverse mode then stores ``checkpoints`` states (default ~ √n, at least
16) and recomputes the rest: memory O(checkpoints), work O(n log n). ``checkpoints="segment:S"``
is the two-level alternative (segment starts stored, each segment recomputed once with its
residuals kept): work 2n forward steps plus the VJPs at any n, memory S step residuals + n/S
states; measured against treeverse in benchmarks/README.md (grad-cost, 2026-12-20).

**Why a windowed estimator.** A pour or a slugging bed is chaotic: a perturbation of the state grows
like exp(λ t), so the exact (pathwise) gradient of one trajectory's observable grows exponentially
with the horizon and says nothing about the ensemble mean a calibration needs
(experiments/gradient_chaos.py measures λ). :func:`windowed_gradient` sums, over consecutive
windows of ``window`` steps, the gradient of the observable's change across the window with the
window's starting state held fixed,

    dĀ/dθ ≈ Σ_k ∂/∂θ [A(Φ_W(x_k; θ)) − A(x_k)],   x_k the trajectory's state at step k·W,

and averages it over the members of a batch (seed replicas). It keeps every local, direct effect of
θ (a contact that dissipates more, slides less) and drops the part of the sensitivity propagated
further than W steps, which is where the exponential growth lives. W → n recovers the exact
gradient; the bias and variance against finite differences of the ensemble mean with common random
numbers are measured in docs/calibration.md.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import equinox.internal as eqxi
import jax
import jax.numpy as jnp

from ibmdem_jax.dem.diagnostics import bed_height, surface_height

DIFFERENTIABLE_DEM = ("restitution", "friction_pp", "friction_pw", "k_n", "k_t", "density")


def default_checkpoints(n_steps: int) -> int:
    return max(16, int(math.ceil(math.sqrt(n_steps))))


def rollout(
    step: Callable,
    state,
    params,
    n_steps: int,
    *,
    checkpoints: int | str | None = None,
    accumulate: Callable | None = None,
):
    """(state after ``n_steps``, Σ over the steps of ``accumulate(state)`` or 0), reverse-mode
    differentiable with checkpointed memory (module doc). ``step(state, params) -> state``.
    ``checkpoints``: the number of stored states for treeverse (default ~√n); ``"all"``: a plain
    ``lax.scan`` that stores every step (fastest, memory linear in n; short horizons); or
    ``"segment:S"``: two levels — the state at the start of every S-step segment is stored, and the
    backward pass recomputes one segment at a time with every step's residuals kept (each step run
    forward twice in all, whatever n: the cheapest flat-memory scheme when S step residuals fit;
    memory S residuals + n/S states)."""

    def body(carry, _):
        s, acc = carry
        s = step(s, params)
        return (s, acc + (accumulate(s) if accumulate is not None else 0.0)), None

    zero = jnp.zeros((), jnp.result_type(float))
    if checkpoints == "all":
        (s, acc), _ = jax.lax.scan(body, (state, zero), None, length=n_steps)
        return s, acc
    if isinstance(checkpoints, str) and checkpoints.startswith("segment:"):
        seg = int(checkpoints.split(":", 1)[1])
        if seg < 1:
            raise ValueError(f"checkpoints={checkpoints!r}: the segment length must be >= 1")
        n_seg, rest = divmod(n_steps, seg)

        # prevent_cse=False: scan already keeps the recomputation apart (the JAX docs' advice for
        # checkpoint inside scan); the same gradient, median 1.11x faster over three noisy runs
        # (benchmarks/checkpoint_schemes.py)
        remat = functools.partial(jax.checkpoint, prevent_cse=False)

        @remat
        def segment(carry, _):
            return jax.lax.scan(body, carry, None, length=seg)[0], None

        carry, _ = jax.lax.scan(segment, (state, zero), None, length=n_seg)
        if rest:
            carry, _ = jax.lax.scan(remat(body), carry, None, length=rest)
        return carry
    if isinstance(checkpoints, str) or (checkpoints is not None and int(checkpoints) < 1):
        raise ValueError(f'checkpoints={checkpoints!r}: one of None, "all", "segment:S" (S >= 1) or an int >= 1')
    ck = default_checkpoints(n_steps) if checkpoints is None else int(checkpoints)
    (s, acc), _ = treeverse_scan(body, (state, zero), n_steps, min(ck, max(n_steps, 1)))
    return s, acc


def treeverse_scan(body: Callable, carry, length: int, checkpoints: int):
    """``lax.scan(body, carry, None, length)`` with online treeverse checkpointing in reverse mode
    (``checkpoints`` stored carries). The one adapter over ``equinox.internal.scan``, a private
    equinox API (the engine of ``diffrax.RecursiveCheckpointAdjoint``; pinned in constraints.txt):
    if it changes, only this function does. Reverse mode only (a ``custom_vjp``); forward mode
    needs ``checkpoints="segment:S"`` or ``"all"`` in :func:`rollout`."""
    return eqxi.scan(body, carry, None, length=length, kind="checkpointed", checkpoints=checkpoints)


OBSERVABLES = {
    "bed_height": lambda s: bed_height(s.position),
    "surface_height": lambda s: surface_height(s.position),
}


def dem_observable(name: str):
    """An observable of a DEM state (``bed_height`` = 2⟨z⟩, ``surface_height``)."""
    if name not in OBSERVABLES:
        raise ValueError(f"unknown observable {name!r}; one of {', '.join(OBSERVABLES)}")
    return OBSERVABLES[name]


def with_params(params, values: dict):
    """``params`` (a DemParams) with the fields in ``values`` replaced (kept differentiable)."""
    return params._replace(**{k: jnp.asarray(v, getattr(params, k).dtype) for k, v in values.items()})


def final_observable_grad(step, observable, state, params, names, n_steps: int, checkpoints=None):
    """(A(state after n_steps), {name: dA/dθ}) by reverse mode through the whole rollout."""

    def f(theta):
        s, _ = rollout(step, state, with_params(params, theta), n_steps, checkpoints=checkpoints)
        return observable(s)

    theta = {k: getattr(params, k) for k in names}
    v, g = jax.value_and_grad(f)(theta)
    return v, g


def windowed_gradient(step, observable, starts, params, names, window: int, checkpoints=None):
    """Σ_k ∂_θ [A(Φ_W(x_k; θ)) − A(x_k)] over the window starts ``starts`` (a state pytree with a
    leading window axis), each window's start held fixed (module doc). Returns {name: gradient}."""

    def change(theta, x):
        s, _ = rollout(step, x, with_params(params, theta), window, checkpoints=checkpoints)
        return observable(s) - observable(x)

    theta = {k: getattr(params, k) for k in names}
    g = jax.vmap(jax.grad(change), in_axes=(None, 0))(theta, starts)
    return {k: jnp.sum(v, axis=0) for k, v in g.items()}
