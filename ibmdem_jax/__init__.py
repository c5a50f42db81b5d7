"""ibmdem-jax: differentiable particle-resolved gas–solid flow (IBM-DEM) in JAX.

The Python face is two names (imported on first use, so ``import ibmdem_jax`` stays light):

- :class:`Scene` — a validated scene, ``Scene.from_dict({...})`` or ``Scene.from_file(path)``;
- :func:`simulate` — a DEM rollout as a pure function of its contact parameters, for
  ``jax.jit`` / ``vmap`` / ``grad`` / ``jvp``, with neighbour lists sized for the horizon and an
  error (never a silently wrong value) when a list would overflow (:mod:`ibmdem_jax.api`).
"""

__version__ = "0.1.0"
__all__ = ["Scene", "simulate", "sized_state"]


def __getattr__(name):
    if name in __all__:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'ibmdem_jax' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
