"""float32 against float64 on a coupled observable, and long runs that must stay bounded: an
undamped, frictionless DEM gas of spheres in a closed box (energy), a random periodic gas flow at
cell Reynolds number ~100 (kinetic energy never grows, momentum conserved)."""

import pathlib

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from ibmdem_jax.run import coupled as coupled_run
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.dem.model import energies, make_dem_step

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _settle(tmp_path, x64: bool):
    prev = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", x64)
    try:
        sc = scenes.load(
            ROOT / "experiments" / "settling_sphere_tencate.toml", ["time.end=0.5", "output.interval=0.05"]
        )
        out = tmp_path / f"settle{int(x64)}.h5"
        coupled_run.run_scene(sc, out, progress=False)
        with h5py.File(out) as f:
            return f["particles/velocity"][:, 0, 2].astype(np.float64), f["time"][:]
    finally:
        jax.config.update("jax_enable_x64", prev)


def test_float32_matches_float64_on_the_settling_sphere(tmp_path):
    """ten Cate E4 at d/Δ = 6 for 0.5 s: the settling velocity of the float32 run within 1e-4
    relative of the float64 run at every frame (measured 2026-12-17: 6e-6)."""
    v32, t32 = _settle(tmp_path, False)
    v64, t64 = _settle(tmp_path, True)
    np.testing.assert_allclose(t32, t64, atol=1e-4)
    assert np.max(np.abs(v32[1:] - v64[1:]) / np.abs(v64[1:])) < 1e-4
    assert v64[-1] < -0.1


def test_undamped_frictionless_dem_conserves_energy_over_many_collisions():
    """e = 1, μ = 0: 27 spheres bouncing in a closed box under gravity for 20,000 steps: the total
    energy (kinetic + gravitational + elastic) stays within 0.5 % of its start (measured
    2026-12-17: 0.12 %), and no state is non-finite (kick-drift-kick is symplectic: the error stays bounded)."""
    raw = {
        "domain": {"size": [0.06, 0.06, 0.06], "walls": ["x-", "x+", "y-", "y+", "z-", "z+"]},
        "particles": {
            "shape": "sphere",
            "diameter": 0.01,
            "density": 900.0,
            "count": 27,
            "velocity_jitter": 0.5,
            "seed": 3,
        },
        "contact": {"restitution": 1.0, "friction_pp": 0.0, "friction_pw": 0.0},
        "time": {"end": 1.0},
    }
    sc = scenes.build(raw)
    step = make_dem_step(sc.static)
    total = lambda s: sum(float(v) for v in energies(sc.static, sc.params, s).values())
    run = jax.jit(lambda s: jax.lax.fori_loop(0, 2000, lambda _, s: step(s, sc.params), s))
    s, e0, worst = sc.state, total(sc.state), 0.0
    for _ in range(10):
        s = run(s)
        assert int(s.error) & ~1 == 0  # no hard error (overflow is handled below)
        if int(s.error) & 1:
            from ibmdem_jax.dem.model import reallocate

            s = reallocate(sc.static, s)
        worst = max(worst, abs(total(s) - e0) / e0)
    assert worst < 0.005, worst
    assert np.all(np.isfinite(np.asarray(s.position)))


def test_long_periodic_gas_run_stays_bounded():
    """A random solenoidal field in a periodic 16³ box at ν = 1e-3 (cell Reynolds number ~100),
    5,000 adaptive steps: the kinetic energy never grows between checks and the total momentum is
    conserved to 1e-5 of Σ|u|."""
    from ibmdem_jax.fluid import FluidStatic, init_state, kinetic_energy, make_fluid_step, make_params
    from ibmdem_jax.fluid.solver import simulate
    from ibmdem_jax.fluid.grid import Grid
    from ibmdem_jax.validation.gas import random_solenoidal

    n = 16
    static = FluidStatic(Grid((n, n, n), (1.0 / n,) * 3), (("periodic", "periodic"),) * 3)
    params = make_params(static, nu=1e-3)
    u0 = random_solenoidal(static, params, jax.random.PRNGKey(0)) + jnp.asarray([0.3, -0.2, 0.1]).reshape(3, 1, 1, 1)
    ke = [float(kinetic_energy(u0, static))]
    state = simulate(
        make_fluid_step(static),
        init_state(static, u0),
        params,
        5000,
        static=static,
        callback=lambda s: ke.append(float(kinetic_energy(s.u, static))),
    )
    assert np.all(np.diff(ke) <= 1e-6 * ke[0]) and np.isfinite(ke[-1]) and ke[-1] > 0
    m0, m1 = np.asarray(u0, np.float64).sum(axis=(1, 2, 3)), np.asarray(state.u, np.float64).sum(axis=(1, 2, 3))
    assert np.abs(m1 - m0).max() / np.abs(np.asarray(u0, np.float64)).sum() < 1e-5


def test_float32_matches_float64_on_a_tiny_bed(tmp_path):
    """The tiny coupled bed of tests/test_bed.py (10 cylinders falling into a 2.8 m/s gas, d/Δ = 5)
    for 60 ms: bed height within 0.1 mm and pressure drop within 1 % between float32 and float64
    (measured 2026-12-17: 6 µm and 0.04 %; the difference grows with time: a bed is chaotic, so
    longer comparisons are between ensemble statistics, docs/limits.md)."""
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from test_bed import _raw

    res = {}
    prev = jax.config.jax_enable_x64
    try:
        for x64 in (False, True):
            jax.config.update("jax_enable_x64", x64)
            sc = scenes.build(
                _raw(time__end=0.06, output__interval=0.01, output__fields_every=0, boundary__ramp_time=0.02)
            )
            out = tmp_path / f"bed{int(x64)}.h5"
            coupled_run.run_scene(sc, out, progress=False)
            with h5py.File(out) as f:
                res[x64] = f["diagnostics/bed_height"][-1], f["diagnostics/pressure_drop"][-1]
    finally:
        jax.config.update("jax_enable_x64", prev)
    assert abs(res[False][0] - res[True][0]) < 1e-4
    assert abs(res[False][1] - res[True][1]) < 0.01 * abs(res[True][1])
