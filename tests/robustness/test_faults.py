"""Mid-run faults are detected between chunks, reported with the step, the time and the cause, and
the last good state is kept in the checkpoint; nothing continues on garbage."""

import pathlib

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from ibmdem_jax import cli
from ibmdem_jax.scene import runfile as io
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.errors import SceneError, SimulationError

FAST_IMPACT = """
[domain]
size = [0.05, 0.05, 0.1]

[particles]
shape = "sphere"
diameter = 0.01
density = 900.0
fill = "list"
positions = [[0.025, 0.025, 0.05], [0.025, 0.025, 0.075]]
velocities = [[0.0, 0.0, 0.0], [0.0, 0.0, -30.0]]

[time]
end = 0.05
chunk_steps = 50

[output]
interval = 0.0005
checkpoint_interval = 0.0005
"""


def test_too_fast_impact_stops_with_step_time_cause_and_keeps_the_last_good_state(tmp_path, capsys):
    """30 m/s against k_n = 810 N/m: the overlap passes the sphere radius (contact.max_overlap); the
    run stops (exit 3) naming the step, the time and the cause, and the checkpoint holds the state
    before the failing chunk (finite, bodies apart)."""
    scene = tmp_path / "impact.toml"
    scene.write_text(FAST_IMPACT)
    out = tmp_path / "impact.h5"
    rc = cli.main(["run", str(scene), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 3
    line = next(l for l in err.splitlines() if l.startswith("simulation error"))
    assert "stopped at step" in line and "(t = " in line and "overlap deeper" in line
    assert "last good state" in line
    with h5py.File(out, "r") as f:
        ck = f["checkpoint"]
        t_good, x = float(ck["time"][()]), ck["position"][()]
        assert int(ck["error"][()]) == 0
        assert f["time"].shape[0] == int(ck.attrs["frames"])
    t_fail = float(line.split("(t = ")[1].split(" s")[0])
    assert 0 < t_good < t_fail
    assert np.all(np.isfinite(x))


def test_non_finite_state_is_refused_not_continued(tmp_path):
    sc = scenes.build(scenes.read(pathlib.Path(__file__).resolve().parents[1] / "data" / "ok_two_spheres.toml")[0])
    bad = sc.state._replace(velocity=sc.state.velocity.at[0, 2].set(jnp.nan))
    w = io.RunWriter(tmp_path / "nan.h5", sc.static.n_bodies, "")
    with pytest.raises(SimulationError, match=r"stopped at step 1 \(t = .*non-finite"):
        simulation.run(sc.static, sc.params, bad, 0.01, writer=w, output_interval=0.005, progress=False)
    with h5py.File(tmp_path / "nan.h5", "r") as f:
        assert int(f["checkpoint/step"][()]) == 0  # the last good state: the start


def test_unstable_fixed_gas_step_refused_before_the_run():
    raw = scenes.read(pathlib.Path(__file__).resolve().parents[1] / "data" / "ok_two_spheres.toml")[0]
    raw["fluid"] = {"density": 1000.0, "viscosity": 1.0, "cells_per_diameter": 4, "fixed_dt": 0.01}
    raw["boundary"] = {"faces": {"z-": "wall", "z+": "wall"}}
    with pytest.raises(SceneError, match=r"fluid.fixed_dt: .*"):
        scenes.build(raw)
