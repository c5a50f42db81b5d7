"""Coupled (IBM-DEM) scenes: schema, builder, the coupled host loop and its run file."""

import dataclasses
import pathlib

import h5py
import numpy as np
import pytest

from ibmdem_jax.run import coupled as coupled_run
from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.coupling import CoupledParams, CoupledState, CoupledStatic
from ibmdem_jax.errors import SceneError

TINY = {
    "domain": {"size": [0.05, 0.02, 0.08]},
    "particles": {"diameter": 0.01, "density": 900.0, "count": 10, "seed": 1},
    "time": {"end": 0.0006},
    "fluid": {"cells_per_diameter": 5},
    "boundary": {"inlet_velocity": 2.8},
    "output": {"interval": 0.0003, "pressure_tap_height": 0.05, "fields_every": 1},
}


def _raw(**over):
    raw = {k: dict(v) for k, v in TINY.items()}
    for path, val in over.items():
        sec, key = path.split("__")
        raw.setdefault(sec, {})[key] = val
    return raw


@pytest.fixture(scope="module")
def tiny_scene():
    return scenes.build(_raw())


def test_coupled_scene_builds(tiny_scene):
    c = tiny_scene.coupled
    assert isinstance(c.static, CoupledStatic) and isinstance(c.params, CoupledParams)
    assert isinstance(c.state, CoupledState)
    assert c.static.fluid.grid.shape == (25, 10, 45)  # + the 10 mm plenum below z = 0
    assert c.static.fluid.grid.origin == pytest.approx((0.0, 0.0, -0.01))
    assert c.static.fluid.bc == (("wall", "wall"), ("wall", "wall"), ("inlet", "outlet"))
    # outlet sponge "auto": the upper half of the gas above the 50 mm tap in the 80 mm box
    assert c.static.fluid.outlet_sponge == pytest.approx(0.015) and c.static.fluid.sponge_rate == 2000.0
    assert c.static.ibm.geometry.kind == "cylinder" and c.static.ibm.n_particles == 10
    assert c.static.substeps >= 1
    # the DEM sub-step never exceeds the DEM step cap
    assert float(c.params.fluid.max_dt) / c.static.substeps <= tiny_scene.dt_info["dt"] * (1 + 1e-6)
    assert float(c.params.fluid.inlet_velocity) == pytest.approx(2.8)
    assert float(c.params.fluid.nu) == pytest.approx(1.81e-5 / 1.205, rel=1e-5)
    assert np.allclose(np.asarray(c.state.fluid.u), 0.0)  # gas at rest, inlet ramped
    assert c.static.inlet_ramp == pytest.approx(0.1)
    assert not c.static.enclosed_fluid  # ρ_p/ρ_f = 747: seed eq. 7 + buoyancy


def test_outlet_sponge_below_the_pressure_tap_is_refused():
    with pytest.raises(SceneError, match="boundary.outlet_sponge: 0.05 m reaches below output.pressure_tap_height"):
        scenes.build(_raw(boundary__outlet_sponge=0.05))


def test_impulsive_start_option():
    c = scenes.build(_raw(boundary__ramp_time=0.0)).coupled
    assert c.static.inlet_ramp == 0.0
    assert np.allclose(np.asarray(c.state.fluid.u[2]), 2.8)  # uniform initial gas


def test_dem_only_scene_has_no_fluid():
    raw = _raw()
    del raw["fluid"], raw["boundary"]
    s = scenes.build(raw)
    assert s.coupled is None
    cfg = schema.validate(raw)
    assert cfg["fluid"] is None and cfg["boundary"] is None


@pytest.mark.parametrize(
    "over,msg",
    [
        (
            {"fluid__cells_per_diameter": 3},
            r"fluid.cells_per_diameter: 3 is outside the allowed range int in \[4, 40\]",
        ),
        ({"fluid__cells_per_diameter": 50}, "fluid.cells_per_diameter"),
        ({"fluid__cfl": 0.7}, r"fluid.cfl: 0.7 is outside the allowed range float in \(0, 0.5\]"),
        ({"fluid__cfl": 0.0}, "fluid.cfl"),
        ({"fluid__density": -1.0}, "fluid.density"),
        ({"fluid__viscosity": 0.0}, "fluid.viscosity"),
        ({"fluid__fixed_dt": "fast"}, "fluid.fixed_dt"),
        ({"fluid__fixed_dt": 1e-2}, "fluid.fixed_dt.*stable limit"),
        ({"fluid__fluid_torque": 1}, "fluid.fluid_torque"),
        ({"fluid__ramp": 0.1}, "fluid.ramp"),
        ({"fluid__colour": "blue"}, "unknown key fluid.colour"),
        ({"boundary__inlet_velocity": "fast"}, "boundary.inlet_velocity"),
        ({"domain__size": [0.051, 0.02, 0.08]}, r"domain.size\[0\].*whole number of cells"),
    ],
)
def test_bad_fluid_values_name_the_key(over, msg):
    with pytest.raises(SceneError, match=msg):
        scenes.build(_raw(**over))


def test_boundary_without_fluid_is_an_error():
    raw = _raw()
    del raw["fluid"]
    with pytest.raises(SceneError, match=r"\[boundary\] needs a \[fluid\]"):
        schema.validate(raw)


def test_describe_lists_the_new_sections():
    text = schema.describe()
    assert "[fluid]" in text and "[boundary]" in text
    for k in ("cells_per_diameter", "fixed_dt", "fluid_torque", "inlet_velocity", "pressure_tap_height"):
        assert k in text


@pytest.fixture(scope="module")
def straight_run(tiny_scene, tmp_path_factory):
    """The tiny coupled scene run to 0.6 ms through the CLI's entry point (frames every 0.3 ms)."""
    path = tmp_path_factory.mktemp("bed") / "bed.h5"
    summary = coupled_run.run_scene(tiny_scene, path, progress=False)
    return path, summary


def test_short_coupled_run_writes_the_diagnostics(tiny_scene, straight_run):
    c = tiny_scene.coupled
    path, summary = straight_run
    assert summary["gas_steps"] >= 3 and summary["sim_time_s"] >= 0.0006
    assert summary["pressure_tap_height"] == pytest.approx(0.05)
    assert 0 < summary["gas_dt"] <= float(c.params.fluid.max_dt) * (1 + 1e-6)
    with h5py.File(path) as f:
        dp = f["diagnostics/pressure_drop"][:]
        assert len(dp) == 3 and dp[0] == 0.0 and np.all(np.isfinite(dp[1:])) and dp[-1] > 0
        assert f["particles/fluid_force"].shape == (3, 10, 3)
        assert f["particles/fluid_torque"].shape == (3, 10, 3)
        assert np.all(f["diagnostics/gas_dt"][1:] > 0)
        # multirate DEM (the default here: substeps = 1): the frame's mean DEM step, at most the cap
        assert c.static.dem_dt_cap == pytest.approx(tiny_scene.dt_info["dt"])
        dem_dt = f["diagnostics/dem_dt"][1:]
        assert np.all(dem_dt <= c.static.dem_dt_cap * (1 + 1e-5)) and np.all(
            dem_dt >= f["diagnostics/gas_dt"][1:] * 0.999
        )
        assert np.any(f["particles/fluid_force"][-1] != 0)
        assert f.attrs["coupled_substeps"] == c.static.substeps
        # gas snapshots every frame: staggered velocity, pressure, solid fraction on the grid
        shape = c.static.fluid.grid.shape
        assert f["fields/velocity"].shape == (3, 3) + shape
        assert f["fields/pressure"].shape == (3,) + shape and f["fields/solid_fraction"].shape == (3,) + shape
        assert np.array_equal(f["fields/time"][:], f["time"][:])
        sf = f["fields/solid_fraction"][-1]
        assert 0.0 <= sf.min() and sf.max() <= 1.0
        # Σ α ΔV is the particles' volume (10 cylinders of 10 x 10 mm, d/Δ = 5: within 5 %)
        vol = sf.sum() * np.prod(f["fields"].attrs["spacing"])
        assert vol == pytest.approx(10 * np.pi * 0.005**2 * 0.01, rel=0.05)
        assert np.array_equal(f["fields/velocity"][-1], f["checkpoint/coupled/fluid_u"][()])
    # the checkpoint holds the gas and coupling state too, with no error bits set
    back = coupled_run.read_checkpoint(path, c.static, c.state)
    assert int(back.fluid.error) == 0 and int(back.bodies.error) & ~1 == 0
    assert float(back.fluid.t) >= 0.0006 and np.any(np.asarray(back.fluid.u) != 0)


def test_resume_reproduces_a_straight_run(tiny_scene, straight_run, tmp_path):
    ref, _ = straight_run
    cfg = tiny_scene.config
    first = dataclasses.replace(tiny_scene, config={**cfg, "time": {**cfg["time"], "end": 0.0003}})
    half = tmp_path / "half.h5"
    coupled_run.run_scene(first, half, progress=False)
    summary = coupled_run.run_scene(tiny_scene, half, resume=True, progress=False)
    assert summary["gas_steps"] > 0
    with h5py.File(ref) as a, h5py.File(half) as b:
        assert a["time"].shape == b["time"].shape
        for name in ("particles/position", "particles/fluid_force", "diagnostics/pressure_drop"):
            assert np.array_equal(a[name][:], b[name][:]), name
        assert np.array_equal(a["checkpoint/coupled/fluid_u"][()], b["checkpoint/coupled/fluid_u"][()])
        assert np.array_equal(a["fields/step"][:], b["fields/step"][:])  # truncated, then appended
        assert np.array_equal(a["fields/velocity"][:], b["fields/velocity"][:])


def test_multirate_dem_against_one_dem_step_per_gas_step(tmp_path):
    """A fixed gas step of 0.24 × the DEM cap: the multirate DEM steps once per 4 gas steps (plus the
    catch-up at each frame), and the free-falling bodies end where one DEM step per gas step puts
    them — the impulse is handed over exactly, so velocities agree to 0.5 % of their change."""
    runs = {}
    for mr in (True, False):
        sc = scenes.build(_raw(time__dem_multirate=mr, fluid__fixed_dt=2.4e-5))
        assert (sc.coupled.static.dem_dt_cap > 0) == mr and sc.coupled.info["dem_multirate"] == mr
        summary = coupled_run.run_scene(sc, tmp_path / f"{mr}.h5", progress=False)
        with h5py.File(tmp_path / f"{mr}.h5") as f:
            runs[mr] = summary, f["particles/position"][:], f["particles/velocity"][:], f["diagnostics/dem_dt"][1:]
    (s1, x1, v1, d1), (s0, x0, v0, d0) = runs[True], runs[False]
    assert s1["gas_steps"] == s0["gas_steps"] == 25 and s0["dem_steps"] == 25
    assert s1["dem_steps"] == 7  # one per 4 gas steps, and a catch-up at the end of each of the 2 frames
    assert np.all(d1 <= 9.95e-5) and np.allclose(d0, 2.4e-5)
    change = np.abs(v0[-1] - v0[0]).max()  # ≈ g t = 5.9 mm/s
    assert change > 5e-3
    assert np.abs(v1[-1] - v0[-1]).max() < 5e-3 * change
    assert np.abs(x1[-1] - x0[-1]).max() < 1e-7  # m (Δ = 2 mm)


def test_window_summary_and_wall_time_of_a_run(straight_run):
    from ibmdem_jax.report.bed import window_summary

    path, summary = straight_run
    w = window_summary(path, 0.0)
    assert w["cells_per_diameter"] == 5 and w["t1_s"] == pytest.approx(summary["sim_time_s"], rel=1e-3)
    assert w["wall_s"] == pytest.approx(summary["wall_s_total"]) and w["wall_s"] > 0  # recorded in the file
    assert np.isfinite(w["bed_height_mean_m"]) and np.isfinite(w["fluid_torque_power_w"])
    assert len(w["mean_abs_omega_rad_s"]) == 3


def test_plot_of_a_coupled_run(straight_run, tmp_path):
    from ibmdem_jax.report.plots import plot_run

    files = plot_run(straight_run[0], tmp_path)
    names = {pathlib.Path(f).name for f in files}
    for part in (
        "packing",
        "history",
        "pressure",
        "trajectories",
        "omega",
        "snapshots",
        "particle_profiles",
        "gas_profiles",
        "gas_midplane",
    ):
        assert f"bed_{part}.png" in names, part
    assert all(pathlib.Path(f).stat().st_size > 0 for f in files)
    import json

    rep = json.loads((tmp_path / "bed_report.json").read_text())
    assert rep["n_particles"] == 10 and rep["u_s"] == pytest.approx(2.8)
    assert len(rep["gas_profiles"]["uz_m_s"]) == 2 and rep["label"].startswith("d_p/Δ = 5")
    assert np.isfinite(rep["fluid_torque_power_w"])


def test_openfoam_reference_geometry_is_closed_and_outward(tmp_path):
    """The body-fitted reference (experiments/packed_bed_openfoam.py) meshes true cylinders: each
    triangulation is closed and outward (divergence theorem: its volume is the inscribed 64-gon
    prism's, π r² L sin(2π/64)/(2π/64)), and the STL holds every particle of the packing."""
    import importlib.util

    path = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "packed_bed_openfoam.py"
    spec = importlib.util.spec_from_file_location("packed_bed_openfoam", path)
    foam = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(foam)
    tri = foam.cylinder_triangles(np.array([0.01, 0.02, 0.03]), [0.3, -0.5, 0.8], 0.01, 0.01, n=64)
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    n = 64
    assert volume == pytest.approx(np.pi * 0.005**2 * 0.01 * np.sin(2 * np.pi / n) / (2 * np.pi / n), rel=1e-9)
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]).round(12)
    fwd = {tuple(map(tuple, e)) for e in edges}
    assert all((tuple(e[1]), tuple(e[0])) in fwd for e in edges)  # every edge used once each way
    packing = {
        "position": np.array([[0.02, 0.01, 0.005], [0.04, 0.01, 0.005]]),
        "orientation": np.array([[1.0, 0, 0, 0], [np.cos(0.4), np.sin(0.4), 0, 0]]),
    }
    foam.write_stl(tmp_path / "p.stl", foam.packing_triangles(packing))
    assert (tmp_path / "p.stl").read_text().count("facet normal") == 2 * 4 * 64
