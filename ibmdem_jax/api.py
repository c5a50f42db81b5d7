"""The Python face: :class:`Scene` and :func:`simulate`, a DEM rollout as a pure function of its
contact parameters that ``jax.jit``, ``jax.vmap``, ``jax.grad`` and ``jax.jvp`` accept.

**Why a face of its own.** The physics layers are pure (``make_dem_step(static)(state, params)``),
but a rollout written from them by hand is silently wrong when the neighbour list fills: inside jit
an overflow only sets a bit in ``state.error``, so spheres fall through each other and the floor and
the observable still looks plausible. The host loop (``ibmdem run``) replays such a chunk with a
larger list; a jitted function cannot. :func:`simulate` closes the gap:

1. *Sizing.* Before it returns, it runs the horizon once forward on the host at the scene's own
   parameters (the *probe*), with the host loop's replay-on-overflow, and gives the starting state
   lists with ``margin`` × the slots that run needed (pair slots of a pour grow ~2× as the loose
   lattice packs; other parameters pack differently, hence the margin).
2. *Never a value from a full list.* The returned function ORs every error bit of the rollout
   (overflow, NaN, too deep an overlap). ``errors="raise"``: called outside a trace it raises
   :class:`~ibmdem_jax.errors.SimulationError` naming the bits; inside ``jit``/``vmap``/``grad`` a
   host callback raises the same error when the compiled function runs (it surfaces as
   ``jax.errors.JaxRuntimeError`` whose message names the bits). ``errors="flag"``: the function
   returns ``(value, error_bits)`` instead and the caller decides (``errors.describe(bits)``).

**Differentiation.** Reverse mode runs through the checkpointed :func:`gradients.rollout`
(two-level ``jax.checkpoint`` segments of √n steps: memory ~√n, and forward mode works through
them, where equinox's treeverse scan is a ``custom_vjp``). On CPU the contact loads run on the native kernel, whose reverse mode is its
hand-written adjoint; forward mode (``jax.jvp``, ``jax.jacfwd``) is defined on the pure-JAX path
only, so pass ``kernels="reference"`` for it (the two paths are equal to 1e-10 in float64,
tests/test_native.py). A slugging bed or a pour is chaotic: the pathwise gradient of a long horizon
grows like exp(λt); for calibration use the windowed estimator (docs/calibration.md).

Coupled (``[fluid]``) scenes are not yet behind this face: their host loop (``ibmdem run``) and
:mod:`ibmdem_jax.coupling` are the routes there; :func:`simulate` refuses them with a one-line error.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, cast

import jax
import jax.numpy as jnp
import numpy as np

from . import errors as _errors
from ibmdem_jax.inverse import gradients
from ibmdem_jax.scene import build as scenes
from .dem import model as dem_model

Scene = scenes.Scene

_REPORTED = ~int(_errors.SOFT)  # the bits that make a value wrong (a body outside the box is only reported)


def _observable(observable) -> Callable | None:
    if observable is None or callable(observable):
        return observable
    return gradients.dem_observable(observable)


def _steps(scene: Scene, steps: int | None, t_end: float | None) -> int:
    if (steps is None) == (t_end is None):
        raise ValueError("simulate: give exactly one of steps (an int >= 1) or t_end (seconds > 0)")
    if steps is None:
        t_end = cast(float, t_end)  # exactly one of the two is None
        if not t_end > 0:
            raise ValueError(f"simulate: t_end = {t_end!r} s must be > 0")
        from ibmdem_jax.run.dem import steps_for

        steps = int(steps_for(float(t_end), float(scene.params.dt)))
    if int(steps) < 1:
        raise ValueError(f"simulate: steps = {steps!r} must be >= 1")
    return int(steps)


def sized_state(scene: Scene, steps: int, margin: float = 1.5):
    """The scene's starting state with neighbour lists for ``steps`` steps: a forward probe at the
    scene's parameters (host replay on overflow), then ``margin`` × the slots it needed (module doc).
    A scene in all-pairs mode (≤ 4 bodies) has fixed lists and is returned unchanged."""
    if not margin >= 1.0:
        raise ValueError(f"simulate: margin = {margin!r} must be >= 1 (1.5 = 50 % headroom over the probe)")
    static, state = scene.static, scene.state
    if state.pairs is None:
        return state
    from ibmdem_jax.run.dem import advance

    end = advance(static, scene.params, state, steps)
    need = np.ceil(np.asarray(dem_model._capacities(end), float) * margin).astype(int)
    have = np.asarray(dem_model._capacities(state))
    return dem_model.reallocate(static, state, needed=np.maximum(need, have), multiplier=1.0)


def _raise_bits(bits) -> None:
    b = int(np.max(np.asarray(bits)))
    if b & _REPORTED:
        raise _errors.SimulationError(
            "simulate: the rollout is not valid: "
            + "; ".join(_errors.describe(b & _REPORTED))
            + (" (raise margin=)" if b & _errors.Flag.NEIGHBOUR_OVERFLOW else "")
        )


def simulate(
    scene: Scene,
    observable: str | Callable | None = "bed_height",
    *,
    steps: int | None = None,
    t_end: float | None = None,
    trajectory: bool = False,
    every: int = 1,
    margin: float = 1.5,
    errors: str = "raise",
    kernels: str | None = None,
    checkpoints: int | str | None = None,
):
    """A pure function ``f(params) -> value`` of a DEM scene's rollout (module doc).

    ``scene``: a :class:`Scene` (``Scene.from_dict``, ``Scene.from_file``). ``observable``: a name
    (``"bed_height"`` = 2⟨z⟩, ``"surface_height"``), a function of a ``DemState``, or None for the
    state itself. ``steps`` or ``t_end``: the horizon (``t_end`` in seconds at the scene's Δt).
    ``trajectory=True``: the value holds the observable every ``every`` steps (leading axis
    ``steps // every``) instead of at the end only; the horizon is then cut to whole frames
    (``f.steps`` says how many steps run). ``margin``: neighbour-list headroom over the
    probe run. ``errors``: ``"raise"`` or ``"flag"`` (then ``f`` returns ``(value, error_bits)``).
    ``kernels``: ``"native"``, ``"reference"`` (needed for ``jax.jvp``) or None (the scene's
    ``contact.kernels``). ``checkpoints``: as :func:`gradients.rollout`; default
    ``"segment:√n"`` (memory √n step residuals + √n states, every step run forward twice under
    ``grad``; the treeverse scheme, an integer, is reverse-mode only).

    ``params``: a dict of some of ``restitution``, ``friction_pp``, ``friction_pw``, ``k_n``,
    ``k_t``, ``density`` (the rest are the scene's), or a whole ``DemParams``. The function is pure:
    ``jax.vmap(f)({"friction_pp": jnp.array([0.3, 0.5])})`` runs two members, ``jax.grad`` differentiates
    the observable through every step.

    Example::

        scene = Scene.from_file("experiments/pour_h50.toml", ["particles.count=12"])
        f = simulate(scene, "bed_height", steps=2000)
        h = f({"friction_pp": 0.5})
    """
    if errors not in ("raise", "flag"):
        raise ValueError(f"simulate: errors = {errors!r}; one of 'raise', 'flag'")
    if scene.coupled is not None:
        raise _errors.SceneError(
            "simulate: scenes with a [fluid] section are not behind this face yet; "
            "run them with `ibmdem run` (module doc)"
        )
    if kernels not in (None, "auto", "native", "reference"):
        raise ValueError(f"simulate: kernels = {kernels!r}; one of None, 'auto', 'native', 'reference'")
    if int(every) < 1:
        raise ValueError(f"simulate: every = {every!r} must be >= 1")
    n = _steps(scene, steps, t_end)
    if trajectory:  # whole frames only: the steps past the last multiple of `every` would be unseen
        if n < every:
            raise ValueError(f"simulate: every = {every} is longer than the horizon ({n} steps)")
        n -= n % every
    static = scene.static if kernels is None else dataclasses.replace(scene.static, kernels=kernels)
    obs = _observable(observable)
    state0 = sized_state(scene, n, margin)  # the probe on the scene's own kernels: the same lists
    step = dem_model.make_dem_step(static)
    base = scene.params
    if checkpoints is None:  # remat segments: flat memory and, unlike treeverse, forward mode too
        checkpoints = f"segment:{max(1, math.isqrt(every if trajectory else n))}"
    hard = jnp.int32(_REPORTED)

    def run(params):
        p = params if isinstance(params, dem_model.DemParams) else gradients.with_params(base, dict(params))
        look = obs if obs is not None else (lambda s: s)
        if trajectory:

            def frame(s, _):
                s, _ = gradients.rollout(step, s, p, every, checkpoints=checkpoints)
                return s, look(s)

            end, values = jax.lax.scan(frame, state0, None, length=n // every)  # n: whole frames
        else:
            end, _ = gradients.rollout(step, state0, p, n, checkpoints=checkpoints)
            values = look(end)
        return values, end.error & hard

    run = jax.jit(run)

    def f(params: Any):
        values, bits = run(params)
        if errors == "flag":
            return values, bits
        if isinstance(bits, jax.core.Tracer):
            jax.debug.callback(_raise_bits, bits)
        else:
            _raise_bits(bits)
        return values

    f.__doc__ = (
        f"The rollout of scene {scene.name!r} over {n} steps (Δt = {float(scene.params.dt):.4g} s) "
        f"as a function of its parameters; see ibmdem_jax.simulate."
    )
    f.steps, f.state0, f.static = n, state0, static  # type: ignore[attr-defined]  # attributes of a function
    return f
