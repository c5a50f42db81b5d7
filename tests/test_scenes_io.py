"""Scene validation, the host loop (reallocation, errors), checkpoints and the command line."""

import pathlib
import subprocess
import sys

import h5py
import jax
import numpy as np
import pytest

from ibmdem_jax import cli
from ibmdem_jax.scene import runfile as io
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.run import dem as simulation
from ibmdem_jax.errors import SceneError

SMALL = {
    "domain": {"size": [0.06, 0.02, 0.12]},
    "particles": {"diameter": 0.01, "density": 900.0, "count": 12, "velocity_jitter": 0.3, "seed": 2},
    "time": {"end": 0.08},
    "output": {"interval": 0.01},
}


def _raw(**over):
    raw = {k: dict(v) for k, v in SMALL.items()}
    for path, val in over.items():
        sec, key = path.split("__")
        raw.setdefault(sec, {})[key] = val
    return raw


@pytest.mark.parametrize(
    "over,msg",
    [
        ({"particles__colour": "red"}, "unknown key particles.colour"),
        ({"contact__restitution": 1.5}, r"contact.restitution: 1.5 is outside the allowed range float in \(0, 1\]"),
        ({"contact__friction_pp": -0.1}, "contact.friction_pp"),
        ({"particles__template": "7-sphere"}, "particles.template"),
        ({"time__dt": 0.01}, "above the DEM stability/accuracy limit"),
        ({"particles__count": 100000}, "particles.count"),
        ({"domain__size": [0.06, 0.02]}, "domain.size"),
    ],
)
def test_bad_scene_values_name_the_key(over, msg):
    with pytest.raises(SceneError, match=msg):
        scenes.build(_raw(**over))


def test_unknown_section_and_missing_key():
    with pytest.raises(SceneError, match=r"unknown section \[gas\]"):
        scenes.build({**_raw(), "gas": {}})
    raw = _raw()
    del raw["particles"]["diameter"]
    with pytest.raises(SceneError, match="missing required key particles.diameter"):
        scenes.build(raw)


def test_initially_overlapping_particles_are_an_error():
    raw = _raw(particles__fill="list", particles__positions=[[0.03, 0.01, 0.02], [0.034, 0.01, 0.02]])
    with pytest.raises(SceneError, match="initially overlapping particles"):
        scenes.build(raw)


def test_set_override_parsing(tmp_path):
    raw = scenes.schema.apply_overrides({}, ["time.end=0.5", "particles.shape=sphere", "domain.size=[1,2,3]"])
    assert raw == {"time": {"end": 0.5}, "particles": {"shape": "sphere"}, "domain": {"size": [1, 2, 3]}}
    with pytest.raises(SceneError, match="section.key=value"):
        scenes.schema.apply_overrides({}, ["nokey"])


@pytest.fixture(scope="module")
def small_scene():
    return scenes.build(_raw())


def test_checkpoint_resume_is_bit_for_bit(small_scene, tmp_path):
    sc = small_scene
    full, _ = simulation.run(sc.static, sc.params, sc.state, 0.08, output_interval=0.01, progress=False)
    path = tmp_path / "half.h5"
    w = io.RunWriter(path, sc.static.n_bodies, "")
    half, _ = simulation.run(sc.static, sc.params, sc.state, 0.04, writer=w, output_interval=0.01, progress=False)
    restored, _ = io.read_checkpoint(path, sc.static, sc.state)
    for k in ("position", "orientation", "velocity", "angular_velocity", "pair_idx", "wall_idx"):
        np.testing.assert_array_equal(np.asarray(getattr(restored, k)), np.asarray(getattr(half, k)))
    resumed, _ = simulation.run(sc.static, sc.params, restored, 0.08, output_interval=0.01, progress=False)
    assert int(resumed.step) == int(full.step)
    leaves_a = jax.tree_util.tree_leaves(full)
    leaves_b = jax.tree_util.tree_leaves(resumed)
    for a, b in zip(leaves_a, leaves_b):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.any(np.asarray(full.pair_shear.x) != 0) or np.any(np.asarray(full.wall_shear.x) != 0)


def test_neighbour_overflow_reallocates_without_losing_history(small_scene):
    sc = small_scene
    from ibmdem_jax.dem.model import reallocate

    mid, _ = simulation.run(sc.static, sc.params, sc.state, 0.06, output_interval=0.01, progress=False)
    assert np.any(np.asarray(mid.pair_shear.x) != 0)  # contacts with history in flight
    tight = reallocate(sc.static, mid, multiplier=1.0, floors=False)  # just the current pairs, no headroom
    assert tight.pair_idx.shape[1] < mid.pair_idx.shape[1]
    a, summ = simulation.run(sc.static, sc.params, tight, 0.1, output_interval=0.01, progress=False)
    b, _ = simulation.run(sc.static, sc.params, mid, 0.1, output_interval=0.01, progress=False)
    assert summ["neighbour_reallocations"] >= 1
    np.testing.assert_allclose(np.asarray(a.position), np.asarray(b.position), atol=1e-5)


def test_cli_run_plot_validate(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(
        '[domain]\nsize = [0.06, 0.02, 0.12]\n[particles]\ndiameter = 0.01\ndensity = 900.0\n'
        'count = 6\nvelocity_jitter = 0.2\n[time]\nend = 0.03\n[output]\ninterval = 0.01\n'
    )
    out = tmp_path / "r.h5"
    assert cli.main(["run", str(scene), "--out", str(out), "--quiet", "--set", "time.end=0.02"]) == 0
    with h5py.File(out) as f:
        assert f["particles/position"].shape[1:] == (6, 3)
        assert f["time"][-1] == pytest.approx(0.02, abs=1.5e-4)  # whole steps of dt ≈ 99 µs
        assert "bed_height" in f["diagnostics"] and "time.end=0.02" in f.attrs["scene"]
        assert f["particles/position"].attrs["units"] == "m"
    files = __import__("ibmdem_jax.report.plots", fromlist=["plot_run"]).plot_run(out, tmp_path / "fig")
    assert all(pathlib.Path(p).stat().st_size > 10_000 for p in files)
    assert cli.main(["run", str(scene), "--out", str(out), "--resume", "--quiet"]) == 0
    with h5py.File(out) as f:
        assert f["time"][-1] == pytest.approx(0.03, abs=1.5e-4)
        assert np.all(np.diff(f["time"][:]) > 0)
    assert cli.main(["run", str(scene), "--set", "contact.restitution=2"]) == 2
    r = subprocess.run([sys.executable, "-m", "ibmdem_jax.cli", "validate", "--list"], capture_output=True, text=True)
    assert "dem-normal-impact" in r.stdout


def test_bodies_leaving_the_domain_are_reported():
    raw = {
        "domain": {"size": [0.05, 0.05, 0.05], "gravity": [0.0, 0.0, 0.0]},
        "particles": {
            "shape": "sphere",
            "diameter": 0.01,
            "density": 900.0,
            "fill": "list",
            "positions": [[0.025, 0.025, 0.04], [0.01, 0.01, 0.01]],
            "velocities": [[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]],
        },
        "time": {"end": 0.02},
    }
    sc = scenes.build(raw)
    with pytest.warns(UserWarning, match=r"bodies \[0\] left the domain"):
        _, summ = simulation.run(sc.static, sc.params, sc.state, 0.02, output_interval=0.005, progress=False)
    assert summ["bodies_outside_domain"] == [0]
