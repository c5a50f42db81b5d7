"""The Python face (``ibmdem_jax.Scene``, ``ibmdem_jax.simulate``): the user script of docs/api.md
runs and recovers its twin; a 20-sphere pour through ``simulate`` gets the host loop's 2⟨z⟩
(the hand-written jitted rollout of the scene's own state overflows its 20 pair slots and lets the
spheres sink into each other); an overflow raises outside jit and inside it, or is returned as a
flag; ``jax.jvp`` agrees with ``jax.grad``."""

import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ibmdem_jax
from ibmdem_jax import Scene, api, errors, simulate
from ibmdem_jax.inverse import gradients
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.dem import model

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "api.md"
POUR = {
    "domain": {"size": [0.04, 0.04, 0.10], "walls": ["x-", "x+", "y-", "y+", "z-"]},
    "particles": {"shape": "sphere", "diameter": 0.01, "density": 900.0, "count": 20},
    "contact": {"k_n": 810.0, "k_t": 260.0, "restitution": 0.59, "friction_pp": 0.64, "friction_pw": 0.34},
    "time": {"end": 0.3},
}


@pytest.fixture(scope="module")
def pour():
    return Scene.from_dict(POUR, name="pour20")


def test_the_user_script_of_docs_api_runs_and_recovers_its_twin():
    """The first python block of docs/api.md, executed as written: four heights from one vmap,
    a positive d(apex)/de, and 10 SGD steps recover e = 0.59 from e = 0.8 (a smooth observable:
    the apex of a drop's rebound, ≈ r + e²·h)."""
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    ns: dict = {}
    exec(compile(code, str(DOC), "exec"), ns)
    h = np.asarray(ns["heights"])
    assert h.shape == (4,) and np.all((h > 0.009) & (h < 0.03)), h
    # apex ≈ r + e² (z0 - r): d/de = 2 e (z0 - r) = 0.053 m at e = 0.59, z0 = 50 mm, r = 5 mm
    assert 0.8 * 0.053 < float(ns["slope"]["restitution"]) < 1.2 * 0.053, ns["slope"]
    assert abs(float(ns["theta"]["restitution"]) - 0.59) < 2e-3, ns["theta"]


def test_help_shows_the_documented_signature():
    assert "t_end" in ibmdem_jax.simulate.__doc__ and ibmdem_jax.Scene is api.Scene
    assert "simulate" in dir(ibmdem_jax)


def test_a_20_sphere_pour_through_simulate_gets_the_host_loop_height(pour):
    """``simulate`` sizes the lists for the horizon: same 2⟨z⟩ as ``ibmdem run``'s loop (which
    reallocates and replays on overflow) within 0.3 mm, where a plain jitted rollout of the
    scene's state overflows (its error bit set) and ends with the spheres sunk into each other."""
    n = 1500
    f = simulate(pour, "bed_height", steps=n)
    h = float(f({}))
    ref, summary = simulation.run(
        pour.static, pour.params, pour.state, n * float(pour.params.dt) * (1 - 1e-9), progress=False
    )
    assert int(ref.step) == n and summary["neighbour_reallocations"] >= 1
    assert abs(h - float(summary["bed_height"])) < 3e-4, (h, summary["bed_height"])
    assert f.state0.pair_idx.shape[1] > pour.state.pair_idx.shape[1]
    # the route the issue tried: the scene's own state, the step, a jitted rollout — it overflows
    step = model.make_dem_step(pour.static)
    raw = jax.jit(lambda p: gradients.rollout(step, pour.state, p, n)[0])(pour.params)
    assert int(raw.error) & errors.Flag.NEIGHBOUR_OVERFLOW


def test_an_overflow_raises_outside_jit_and_inside_or_is_a_flag(pour, monkeypatch):
    """Lists too small for the horizon (the probe bypassed): the value is never returned silently."""
    monkeypatch.setattr(api, "sized_state", lambda scene, steps, margin: scene.state)
    f = simulate(pour, "bed_height", steps=1500)
    with pytest.raises(errors.SimulationError, match="neighbour-list capacity"):
        f({})
    with pytest.raises(Exception, match="neighbour-list capacity"):
        jax.block_until_ready(jax.jit(f)({"friction_pp": jnp.float32(0.5)}))
    value, bits = simulate(pour, "bed_height", steps=1500, errors="flag")({})
    assert int(bits) & errors.Flag.NEIGHBOUR_OVERFLOW


def test_bad_arguments_are_one_line_errors(pour):
    with pytest.raises(ValueError, match="exactly one of steps"):
        simulate(pour, "bed_height")
    with pytest.raises(ValueError, match="margin"):
        simulate(pour, "bed_height", steps=10, margin=0.5)
    with pytest.raises(ValueError, match="unknown observable"):
        simulate(pour, "height", steps=10)


def test_jvp_agrees_with_grad_on_the_pour(pour):
    """Forward mode (``kernels="reference"``) and reverse mode give one derivative of the pour's
    height after 300 steps, to float32 round-off (a plain scan: the smallest program to compile)."""
    f = simulate(pour, "bed_height", steps=300, kernels="reference", checkpoints="all")
    g = lambda mu: f({"friction_pp": mu, "restitution": 0.5 + mu / 4})
    mu = jnp.float32(0.6)
    rev = float(jax.grad(g)(mu))
    _, fwd = jax.jvp(g, (mu,), (jnp.float32(1.0),))
    assert rev != 0.0
    assert abs(float(fwd) - rev) <= 1e-4 * abs(rev) + 1e-7, (float(fwd), rev)
