"""Error flags carried as data in the simulation state.

Jitted code cannot raise, so every stage ORs a bit into ``State.error`` and the host loop, between
chunks, decodes the bits into a :class:`SimulationError` (or a warning for soft conditions).
"""

from __future__ import annotations

import enum

import jax.numpy as jnp


class Flag(enum.IntFlag):
    NONE = 0
    NEIGHBOUR_OVERFLOW = 1 << 0  # pair buffer too small: host reallocates and replays the chunk
    NON_FINITE = 1 << 1  # NaN/Inf in positions or velocities
    LEFT_DOMAIN = 1 << 2  # a body centre left the domain box (soft: reported)
    CFL_EXCEEDED = 1 << 3  # fluid CFL above its limit
    OVERLAP_TOO_DEEP = 1 << 4  # a contact overlap above the allowed fraction of the radius
    CELL_OVERFLOW = 1 << 5  # a broad-phase cell held more body centres than bodies can fit in it


SOFT = Flag.LEFT_DOMAIN
MESSAGES = {
    Flag.NEIGHBOUR_OVERFLOW: "neighbour-list capacity exceeded",
    Flag.NON_FINITE: "non-finite value (NaN/Inf) in the state; the time step is probably too large",
    Flag.LEFT_DOMAIN: "a particle left the domain",
    Flag.CFL_EXCEEDED: "CFL number above its limit",
    Flag.OVERLAP_TOO_DEEP: "contact overlap deeper than the allowed fraction of the sphere radius "
    "(time step too large or impact too fast for k_n)",
    Flag.CELL_OVERFLOW: "more body centres in one broad-phase cell than twice the densest packing holds "
    "(bodies interpenetrate: time step too large or k_n too soft)",
}


class SimulationError(RuntimeError):
    """A run stopped because its state reported a hard error."""


class SceneError(ValueError):
    """A scene file (or --set override) has a bad key or value."""


class Interrupted(RuntimeError):
    """A run stopped on SIGTERM or SIGINT after writing a final checkpoint (``signum``: the signal);
    ``--resume`` continues it bit for bit."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


class NoCheckpoint(FileNotFoundError):
    """A run file that holds no checkpoint yet (stopped before its first one was committed)."""


def raise_flag(error, condition, flag: Flag):
    """Return ``error`` with ``flag`` set where ``condition`` is true (jit-safe)."""
    return error | jnp.where(condition, jnp.int32(int(flag)), jnp.int32(0))


def describe(bits: int) -> list[str]:
    return [MESSAGES[f] for f in Flag if f and (bits & f)]
