"""XLA helpers.

:func:`materialize` computes a pytree into buffers exactly once. XLA's CPU fusion duplicates cheap
elementwise producers into each consumer; when one large elementwise computation (the contact law
of every sphere pair) feeds a dozen scatter-adds (the force and torque components of both bodies),
it is then evaluated a dozen times (measured: 60-80 % of a batched DEM step). ``optimization_barrier``
no longer prevents this (XLA drops the barrier before fusion), so the boundary here is a
``while_loop`` with a runtime trip count of zero: its operands must exist as buffers, and its
result is its input. Reverse-mode autodiff passes the cotangents through the same boundary.
"""
from __future__ import annotations

import jax


def _zero_trip(tree, token):
    # the body is never run (token >= 0); it must not be the identity, or JAX would hoist the carry
    return jax.lax.while_loop(lambda c: c[1] < 0,
                              lambda c: (jax.tree_util.tree_map(lambda a: a + a, c[0]), c[1] + 1),
                              (tree, token))[0]


@jax.custom_vjp
def materialize(tree, token):
    """``tree`` unchanged, computed once into buffers (module doc). ``token``: any runtime int32
    scalar >= 0 (e.g. an index of the data): it keeps XLA from proving the loop empty."""
    return _zero_trip(tree, token)


def _fwd(tree, token):
    return _zero_trip(tree, token), token


def _bwd(token, g):
    return _zero_trip(g, token), None


materialize.defvjp(_fwd, _bwd)
