"""Gradients through whole simulations (``ibmdem_jax.inverse.gradients``) against central finite differences,
in float64: a whole small DEM pour and 50 coupled IBM-DEM gas steps. (The gas alone:
tests/test_fluid_validation.py::test_gradients_vs_finite_differences; single contacts and a
fixed particle: the ``dem-gradients`` validation case and tests/test_ibm.py.)"""

import jax
import jax.numpy as jnp
import pytest

from ibmdem_jax.inverse import gradients as G
from ibmdem_jax.scene import build as scenes

POUR4 = {
    "domain": {"size": [0.08, 0.02, 0.05], "walls": ["x-", "x+", "y-", "y+", "z-"]},
    "particles": {
        "diameter": 0.01,
        "density": 900.0,
        "fill": "list",
        "positions": [[0.012, 0.01, 0.008], [0.032, 0.01, 0.012], [0.052, 0.01, 0.016], [0.07, 0.01, 0.02]],
        "velocities": [[0.1, 0.0, 0.0], [-0.08, 0.02, 0.0], [0.05, -0.03, 0.0], [-0.06, 0.0, 0.0]],
    },
    "contact": {"pair_mode": "neighbour_list"},
    "time": {"end": 0.1},
}


@pytest.fixture(scope="module")
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def test_whole_small_pour_gradient_matches_finite_differences(x64):
    """Four 10 x 10 mm cylinders (21-sphere clumps) dropped 3-15 mm onto the floor with sliding
    velocities: they land, bounce (e = 0.59), slide against wall and floor friction and come to rest
    (0.1 s, 1,005 steps). Observable: the time integral of 2<z> + <x> (heights and sliding travel).
    jax.grad through the checkpointed rollout against central differences with h = 1e-6 relative:
    within 10 % for mu_pw, k_n, k_t and e (the function is rough on larger scales: h = 1e-3 gives
    up to 4x other values, from contact-onset and stick-slip kinks — why calibration uses the
    windowed estimator, docs/calibration.md); mu_pp has no pair contacts here and gives exactly 0."""
    from ibmdem_jax.dem.model import make_dem_step

    sc = scenes.build(POUR4)
    assert sc.params.dt.dtype == jnp.float64 and sc.state.position.dtype == jnp.float64
    step = make_dem_step(sc.static)
    n = int(round(0.1 / float(sc.params.dt)))
    names = ("friction_pp", "friction_pw", "restitution", "k_n", "k_t")

    def obj(p):
        _, acc = G.rollout(
            step, sc.state, p, n, accumulate=lambda s: jnp.mean(s.position[:, 0]) + 2 * jnp.mean(s.position[:, 2])
        )
        return acc * sc.params.dt

    theta = {k: getattr(sc.params, k) for k in names}
    g = jax.jit(jax.grad(lambda th: obj(G.with_params(sc.params, th))))(theta)
    fo = jax.jit(obj)
    h = 1e-6
    for k in names:
        p0 = float(getattr(sc.params, k))
        fd = (fo(G.with_params(sc.params, {k: p0 * (1 + h)})) - fo(G.with_params(sc.params, {k: p0 * (1 - h)}))) / (
            2 * h * p0
        )
        if k == "friction_pp":
            assert float(g[k]) == 0.0 and float(fd) == 0.0
        else:
            assert float(g[k]) == pytest.approx(float(fd), rel=0.10), k
    assert abs(float(g["friction_pw"])) > 1e-5  # m s per unit mu: the walls' friction matters


def test_checkpoint_schemes_give_the_same_gradient(x64):
    """The two-level segment scheme (with a remainder) differentiates the same function as storing
    every step: value and gradient agree to round-off (1e-10) over 40 steps of the four-cylinder
    drop (treeverse, the default, is checked against finite differences above)."""
    from ibmdem_jax.dem.model import make_dem_step

    sc = scenes.build(POUR4)
    step = make_dem_step(sc.static)
    names = ("restitution", "friction_pw", "k_n")
    theta = {k: getattr(sc.params, k) for k in names}

    def obj(th, ck):
        _, acc = G.rollout(
            step,
            sc.state,
            G.with_params(sc.params, th),
            40,
            checkpoints=ck,
            accumulate=lambda s: jnp.mean(s.position[:, 0]) + 2 * jnp.mean(s.position[:, 2]),
        )
        return acc

    ref_v, ref_g = jax.jit(jax.value_and_grad(lambda th: obj(th, "all")))(theta)
    v, g = jax.jit(jax.value_and_grad(lambda th: obj(th, "segment:16")))(theta)
    assert float(v) == pytest.approx(float(ref_v), rel=1e-10)
    for k in names:
        assert float(g[k]) == pytest.approx(float(ref_g[k]), rel=1e-10, abs=1e-14), k
    with pytest.raises(ValueError, match="segment length"):
        G.rollout(step, sc.state, sc.params, 10, checkpoints="segment:0")


TINY = {
    "domain": {"size": [0.05, 0.02, 0.08]},
    "particles": {"diameter": 0.01, "density": 900.0, "count": 10, "seed": 1},
    "time": {"end": 0.01},
    "fluid": {"cells_per_diameter": 4},
    "boundary": {"inlet_velocity": 2.8, "ramp_time": 0.0},
    "output": {"pressure_tap_height": 0.05},
}


def test_coupled_steps_gradient_matches_finite_differences(x64):
    """50 coupled IBM-DEM gas steps at d_p/dx = 4 (adaptive CFL step, multirate DEM) of the tiny bed
    with the gas started at u_s: the gradient of the mean pressure drop plus 100 Pa s/m x the
    particles' mean vertical velocity with respect to the inlet velocity and the gas viscosity,
    against central differences (h = 1e-5 relative), 2 %."""
    from ibmdem_jax.coupling import make_coupled_step
    from ibmdem_jax.dem.diagnostics import pressure_drop

    sc = scenes.build(TINY)
    c = sc.coupled
    assert c.state.fluid.u.dtype == jnp.float64
    step = make_coupled_step(c.static)
    grid = c.static.fluid.grid

    def run(u_s, nu):
        p = c.params._replace(fluid=c.params.fluid._replace(inlet_velocity=u_s, nu=nu))
        s, acc = G.rollout(
            step, c.state, p, 50, checkpoints="all", accumulate=lambda s: pressure_drop(s.fluid.p, grid, 0.05)
        )
        return acc / 50.0 + 100.0 * jnp.mean(s.bodies.velocity[:, 2])

    u0, nu0 = c.params.fluid.inlet_velocity, c.params.fluid.nu
    grad = jax.jit(jax.grad(run, argnums=(0, 1)))(u0, nu0)
    f = jax.jit(run)
    for arg, x0 in ((0, u0), (1, nu0)):
        h = 1e-5 * float(x0)
        lo = f(*[x0 - h if a == arg else v for a, v in enumerate((u0, nu0))])
        hi = f(*[x0 + h if a == arg else v for a, v in enumerate((u0, nu0))])
        fd = (float(hi) - float(lo)) / (2 * h)
        assert float(grad[arg]) == pytest.approx(fd, rel=0.02), arg
    assert float(grad[0]) > 0  # more gas, more pressure drop and lift
