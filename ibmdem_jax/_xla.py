"""XLA helpers.

:func:`materialize` computes a pytree into buffers exactly once. XLA's CPU fusion duplicates cheap
elementwise producers into each consumer; when one large elementwise computation (the contact law
of every sphere pair) feeds a dozen scatter-adds (the force and torque components of both bodies),
it is then evaluated a dozen times (measured: 60-80 % of a batched DEM step). ``optimization_barrier``
no longer prevents this (XLA drops the barrier before fusion), so the boundary here is a
``while_loop`` with a runtime trip count of zero: its operands must exist as buffers, and its
result is its input.

It is a primitive of its own (``materialize_p``) with the rules of the identity: forward mode
(``jax.jvp``, ``jax.jacfwd``) and reverse mode pass the tangents and cotangents through the same
boundary, and ``vmap`` applies it to the batched arrays. (A ``jax.custom_vjp``, which it was until
2026-12-22, cannot be differentiated in forward mode, and a ``while_loop`` cannot be transposed.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir


def _zero_trip(leaves, token):
    # the body is never run (token >= 0); it must not be the identity, or JAX would hoist the carry
    out = jax.lax.while_loop(lambda c: c[1] < 0, lambda c: ([a + a for a in c[0]], c[1] + 1), (list(leaves), token))[0]
    return tuple(out)


materialize_p = Primitive("ibmdem_materialize")
materialize_p.multiple_results = True
materialize_p.def_impl(lambda *args: _zero_trip(args[:-1], args[-1]))
materialize_p.def_abstract_eval(lambda *avals: tuple(avals[:-1]))
mlir.register_lowering(
    materialize_p, mlir.lower_fun(lambda *args: _zero_trip(args[:-1], args[-1]), multiple_results=True)
)


def _jvp(primals, tangents):
    token = primals[-1]
    out = materialize_p.bind(*primals)
    tans = [ad.instantiate_zeros(t) for t in tangents[:-1]]
    return out, materialize_p.bind(*tans, token)


def _transpose(cts, *args):
    token = args[-1]
    cts = [jnp.zeros(a.aval.shape, a.aval.dtype) if type(c) is ad.Zero else c for c, a in zip(cts, args[:-1])]
    return tuple(materialize_p.bind(*cts, token)) + (None,)


def _batch(args, dims):
    token, tdim = args[-1], dims[-1]
    if tdim is not None:  # any member's index works as the (>= 0) token
        token = jnp.min(token)
    return materialize_p.bind(*args[:-1], token), dims[:-1]


ad.primitive_jvps[materialize_p] = _jvp
ad.primitive_transposes[materialize_p] = _transpose
batching.primitive_batchers[materialize_p] = _batch


def materialize(tree, token):
    """``tree`` unchanged, computed once into buffers (module doc). ``token``: any runtime int32
    scalar >= 0 (e.g. an index of the data): it keeps XLA from proving the loop empty."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return jax.tree_util.tree_unflatten(treedef, list(materialize_p.bind(*leaves, jnp.asarray(token, jnp.int32))))
