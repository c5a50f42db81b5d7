"""The edges of the stated ranges (docs/limits.md): each runs stably with the automatic steps and
still gives the physics, or is refused with a message naming the key."""

import pathlib

import h5py
import jax
import numpy as np
import pytest

from ibmdem_jax.run import coupled as coupled_run
from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.dem.model import make_dem_step
from ibmdem_jax.errors import SceneError

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("k_n", [810.0, 1e6])
@pytest.mark.parametrize("e", [0.01, 1.0])
@pytest.mark.parametrize("mu", [0.0, 2.0])
def test_wall_impact_at_the_edges_of_stiffness_restitution_and_friction(k_n, e, mu):
    """A 10 mm sphere hitting the floor at 1 m/s (and 0.3 m/s sideways for μ = 2), dt = 'auto':
    the normal rebound is e within 0.002 (linear spring-dashpot: exact up to the time step;
    measured 0.0114 / 1.0000 at k_n = 810, 0.0103 / 1.0000 at 10⁶ N/m) and the impact never adds
    kinetic energy (friction up to 2)."""
    raw = {
        "domain": {"size": [0.05, 0.05, 0.05], "gravity": [0.0, 0.0, 0.0]},
        "particles": {
            "shape": "sphere",
            "diameter": 0.01,
            "density": 2500.0,
            "fill": "list",
            "positions": [[0.025, 0.025, 0.0051]],
            "velocities": [[0.3 if mu else 0.0, 0.0, -1.0]],
        },
        "contact": {"k_n": k_n, "k_t": 0.32 * k_n, "restitution": e, "friction_pw": mu},
        "time": {"end": 1.0},
    }
    sc = scenes.build(raw)
    step = make_dem_step(sc.static)
    n = int(5 * sc.dt_info["t_collision_single"] / sc.dt_info["dt"])
    s = jax.jit(lambda s: jax.lax.fori_loop(0, n, lambda _, s: step(s, sc.params), s))(sc.state)
    v, w = np.asarray(s.velocity)[0], np.asarray(s.angular_velocity)[0]
    assert int(s.error) == 0
    assert v[2] == pytest.approx(e, abs=0.002)
    m = 2500.0 * np.pi / 6 * 0.01**3
    ke = 0.5 * m * v @ v + 0.5 * (0.1 * m * 0.01**2) * w @ w
    assert ke <= 0.5 * m * (1.0 + (0.09 if mu else 0.0)) * (1 + 1e-3)


@pytest.mark.parametrize("cells,ok", [(3, False), (4, True), (30, True), (40, True), (41, False)])
def test_grid_resolution_range(cells, ok):
    raw = {
        "domain": {"size": [0.05, 0.05, 0.05]},
        "particles": {"shape": "sphere", "diameter": 0.01, "density": 2500.0, "count": 1},
        "time": {"end": 0.01},
        "fluid": {"cells_per_diameter": cells},
    }
    if ok:
        schema.validate(raw)
    else:
        with pytest.raises(SceneError, match=r"fluid.cells_per_diameter: .* int in \[4, 40\]"):
            schema.validate(raw)


def test_density_ratio_ten_thousand_falls_freely(tmp_path):
    """ρ_p/ρ_f = 10⁴ (the heavy edge; multirate DEM): the 15 mm sphere of the ten Cate box in a gas
    of ρ_f = 0.112 kg/m³ falls as v = −g t (1 − ρ_f/ρ_p) within 1 % at 0.1 s (drag is 10⁻⁴ of the
    weight there)."""
    sc = scenes.load(
        ROOT / "experiments" / "settling_sphere_tencate.toml",
        [
            "fluid.density=0.112",
            "fluid.viscosity=1.8e-5",
            "time.end=0.1",
            "output.interval=0.05",
            "particles.density=1120.0",
        ],
    )
    out = tmp_path / "heavy.h5"
    coupled_run.run_scene(sc, out, progress=False)
    with h5py.File(out) as f:
        t, v = f["time"][-1], f["particles/velocity"][-1, 0, 2]
    assert v == pytest.approx(-9.81 * t * (1 - 1e-4), rel=0.01)


def test_inlet_at_ten_metres_per_second_runs_stably(tmp_path):
    """u_s = 10 m/s (the fast edge, ~5.5 U_mf for the seed's cylinders) into the tiny bed: the
    adaptive gas step shrinks with the speed, nothing hard fails, the bed is blown upwards."""
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from test_bed import _raw

    sc = scenes.build(
        _raw(
            boundary__inlet_velocity=10.0,
            boundary__ramp_time=0.0,
            time__end=0.02,
            output__interval=0.005,
            output__fields_every=0,
        )
    )
    out = tmp_path / "fast.h5"
    summary = coupled_run.run_scene(sc, out, progress=False)
    with h5py.File(out) as f:
        dt = f["diagnostics/gas_dt"][1:]
        vz = f["particles/velocity"][-1, :, 2]
    assert np.all(np.isfinite(dt)) and np.max(dt) <= 0.4 * 0.002 / 10.0 * 1.001  # CFL: dt <= cfl h / u_s
    assert summary["gas_steps"] > 0 and np.mean(vz) > 0
