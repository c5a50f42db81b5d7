"""``ibmdem export``: the XDMF descriptions and the sidecar of a run file (``report.export``).

The run files are written with the package's own writer (``RunWriter``) from made-up frames of tiny
scenes — a DEM pour, a coupled bed with gas snapshots, a 3-member sweep — so no simulation runs; the
gas fields are analytic, which makes the cell-centred velocity and the mesh orientation checkable.
One test opens the descriptions with ParaView's own reader (``pvpython``, headless)."""

import json
import os
import pathlib
import shutil
import subprocess
import types
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from ibmdem_jax import cli
from ibmdem_jax.dem import quaternion
from ibmdem_jax.report import analysis, export as ex
from ibmdem_jax.scene import runfile as io

DIAG = {k: 0.0 for k in io.DIAGNOSTICS}
POUR_SCENE = (
    "[domain]\nsize = [0.05, 0.02, 0.08]\n[particles]\nshape = 'cylinder'\ndiameter = 0.01\nlength = 0.012\n"
    "density = 900.0\ncount = 7\n[time]\nend = 0.03\n[output]\ninterval = 0.01\n"
)
GRID = types.SimpleNamespace(origin=(0.0, 0.0, -0.004), spacing=(0.005, 0.005, 0.005), shape=(4, 3, 6))
U_S = 1.5  # inlet velocity of the bed
FACES = "x-=wall x+=wall y-=periodic y+=periodic z-=inlet z+=outlet"


def _frame(rng, n, lead=(), t=0.0, step=0):
    q = rng.normal(size=lead + (n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    vec = lambda s=1.0: (s * rng.normal(size=lead + (n, 3))).astype(np.float32)  # noqa: E731
    return types.SimpleNamespace(
        time=np.full(lead, t),
        step=np.full(lead, step),
        position=(rng.uniform(0.01, 0.04, size=lead + (n, 3))).astype(np.float32),
        orientation=q.astype(np.float32),
        velocity=vec(0.3),
        angular_velocity=vec(10.0),
        contact_force=vec(1e-3),
    )


def _pour(path, frames=4, n=7, seed=0):
    rng = np.random.default_rng(seed)
    w = io.RunWriter(path, n, POUR_SCENE)
    for k in range(frames):
        w.append(_frame(rng, n, t=0.01 * k, step=100 * k), DIAG)
    w.flush()
    return path


def _gas(t):
    """Analytic staggered fields on GRID: u_x = x_face (L_x - x_face) on the x faces (0 at the
    walls), u_y = y_face on the periodic y faces, u_z = u_s; p = x + 10 y + 100 z and a solid
    fraction that is 1 in cell (1, 2, 3) only, at the cell centres."""
    o, h, (nx, ny, nz) = np.asarray(GRID.origin), GRID.spacing[0], GRID.shape
    xc, yc, zc = (o[d] + (np.arange(n) + 0.5) * h for d, n in enumerate(GRID.shape))
    xf, yf = o[0] + (np.arange(nx) + 1) * h, o[1] + (np.arange(ny) + 1) * h
    X, Y, Z = np.meshgrid(xc, yc, zc, indexing="ij")
    u = np.zeros((3, nx, ny, nz), np.float32)
    u[0] = (xf * (nx * h - xf))[:, None, None]
    u[1] = yf[None, :, None]
    u[2] = U_S
    alpha = np.zeros((nx, ny, nz), np.float32)
    alpha[1, 2, 3] = 1.0
    return u, (X + 10 * Y + 100 * Z + t).astype(np.float32), alpha


def _bed(path, frames=5, n=4, every=2):
    rng = np.random.default_rng(1)
    attrs = {"coupled_faces": FACES, "coupled_inlet_velocity": U_S, "coupled_inlet_ramp": 0.0}
    w = io.RunWriter(
        path,
        n,
        POUR_SCENE.replace("cylinder", "sphere"),
        attrs=attrs,
        extra_particles={"fluid_force": "N", "fluid_torque": "N m"},
        extra_diagnostics={"pressure_drop": "Pa"},
    )
    for k in range(frames):
        t = 0.001 * k
        w.append(
            _frame(rng, n, t=t, step=10 * k),
            {**DIAG, "pressure_drop": 1.0},
            {"fluid_force": np.ones((n, 3), np.float32), "fluid_torque": np.zeros((n, 3), np.float32)},
        )
        if k % every == 0:
            w.append_fields(10 * k, t, GRID, *_gas(t))
    w.flush()
    return path


def _sweep(path, members=3, frames=3, n=5):
    rng = np.random.default_rng(2)
    w = io.RunWriter(path, n, POUR_SCENE, members=members)
    for k in range(frames):
        st = _frame(rng, n, (members,), t=0.01 * k, step=100 * k)
        st.time = st.time + 1e-4 * np.arange(members)  # members keep their own frame times
        w.append(st, {k2: np.zeros(members) for k2 in DIAG})
    w.flush()
    with h5py.File(path, "a") as f:  # the /members table as ``sweep.write_members`` writes it
        g = f.create_group("members")
        g.create_dataset("contact.friction_pp", data=np.array([0.2, 0.5, 0.8]))
        g.create_dataset("seed", data=np.zeros(members, np.int64))
        g.create_dataset("status", data=np.array([b"done"] * members, dtype="S16"))
        g.attrs["parameters"] = np.asarray(["contact.friction_pp"], dtype=h5py.string_dtype())
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    return {"pour": _pour(d / "pour.h5"), "bed": _bed(d / "bed.h5"), "sweep": _sweep(d / "sweep.h5")}


def _hdf_items(xdmf):
    """Every HDF DataItem of an XDMF file: (element, its parent, the dataset's file path, name)."""
    root = ET.parse(xdmf).getroot()
    parents = {c: p for p in root.iter() for c in p}
    for e in root.iter("DataItem"):
        if e.get("Format") == "HDF":
            file, name = e.text.strip().split(":", 1)
            yield e, parents[e], pathlib.Path(xdmf).parent / file, name


@pytest.mark.parametrize("kind", ["pour", "bed"])
def test_xdmf_is_valid_xml_referencing_existing_datasets(runs, kind, tmp_path):
    run = runs[kind]
    paths = ex.export(run, tmp_path / "out")  # another folder: the references are relative
    xdmf, sidecar = pathlib.Path(paths[0]), pathlib.Path(paths[-1])
    assert paths == [str(tmp_path / "out" / f"{kind}.xdmf"), str(tmp_path / "out" / f"{kind}.export.h5")]
    assert sidecar.is_file()
    with h5py.File(run) as f:
        N, frames = f["particles/position"].shape[1], f["time"].shape[0]
        times = f["time"][:]
    used = set()
    for e, parent, file, name in _hdf_items(xdmf):
        assert file.resolve() in (run.resolve(), sidecar.resolve()), file
        with h5py.File(file) as h:
            shape, itemsize = h[name].shape, h[name].dtype.itemsize
        assert [int(v) for v in e.get("Dimensions").split()] == list(shape)
        assert int(e.get("Precision")) == itemsize
        if parent.get("ItemType") == "HyperSlab":  # start, stride, count; the slab drops the unit axes
            sel = np.array(parent[0].text.split(), int).reshape(3, -1)
            assert np.all(sel[0] + sel[2] <= shape) and np.all(sel[1] == 1)
            assert [int(v) for v in parent.get("Dimensions").split()] == [c for c in sel[2][1:]]
        used.add((file.name, name))
    # the run file's own datasets are referenced in place, the derived ones in the sidecar
    for name in ("position", "velocity", "angular_velocity", "contact_force", "orientation"):
        assert (run.name, f"/particles/{name}") in used
    assert (sidecar.name, "/particles/axis") in used and (sidecar.name, "/particles/radius") in used
    root = ET.parse(xdmf).getroot()
    series = {g.get("Name"): g for g in root.find("Domain")}
    steps = series["particles"].findall("Grid")
    assert len(steps) == frames
    assert np.allclose([float(g.find("Time").get("Value")) for g in steps], times)
    for g in steps:
        assert g.find("Topology").get("TopologyType") == "Polyvertex"
        assert g.find("Topology").get("NumberOfElements") == str(N)
        names = {a.get("Name") for a in g.findall("Attribute")}
        assert {"velocity", "angular_velocity", "contact_force", "orientation", "axis", "radius"} <= names
    if kind == "bed":
        assert {"fluid_force", "fluid_torque"} <= names
        gas = series["gas"].findall("Grid")
        assert len(gas) == frames  # every frame shows the latest snapshot: frames 0, 0, 2, 2, 4
        slabs = [int(g.find("Attribute/DataItem/DataItem").text.split()[0]) for g in gas]
        assert slabs == [0, 0, 1, 1, 2]
        nx, ny, nz = GRID.shape
        assert gas[0].find("Topology").get("Dimensions") == f"{nz + 1} {ny + 1} {nx + 1}"
    else:
        assert "gas" not in series


def test_the_sidecar_holds_axes_radii_and_the_cell_centred_gas(runs, tmp_path):
    ex.export(runs["bed"], tmp_path)
    with h5py.File(runs["bed"]) as f, h5py.File(tmp_path / "bed.export.h5") as s:
        q = f["particles/orientation"][:]
        ez = np.asarray(quaternion.rotate(q, np.broadcast_to([0.0, 0.0, 1.0], q.shape[:-1] + (3,))))
        assert np.allclose(s["particles/axis"][:], ez, atol=1e-6)
        assert np.allclose(s["particles/radius"][:], 0.005) and np.all(s["particles/shape_index"][:] == 0)
        assert np.array_equal(s["particles/id"][:], np.arange(4))
        # the cell-centred velocity, in (nz, ny, nx, 3) order: u_x the mean of the two x faces (0 on
        # the x- wall), u_y wrapped on the periodic y axis, u_z = the inlet's u_s below the first face
        o, h, (nx, ny, nz) = np.asarray(GRID.origin), GRID.spacing[0], GRID.shape
        uc = s["fields/velocity"][1]
        assert uc.shape == (nz, ny, nx, 3)
        xf = np.concatenate([[0.0], o[0] + (np.arange(nx) + 1) * h])
        ux = 0.5 * (xf[1:] * (nx * h - xf[1:]) + xf[:-1] * (nx * h - xf[:-1]))
        assert np.allclose(uc[..., 0], ux[None, None, :], atol=1e-7)
        yf = o[1] + (np.arange(ny) + 1) * h
        assert np.allclose(uc[..., 1], (0.5 * (yf + np.roll(yf, 1)))[None, :, None], atol=1e-7)
        assert np.allclose(uc[..., 2], U_S)
        assert np.allclose(uc[3, 1, 2], [ux[2], 0.5 * (yf[1] + yf[0]), U_S], atol=1e-7)
        assert np.array_equal(s["fields/pressure"][2], f["fields/pressure"][2].T)
        assert s["fields/solid_fraction"][0][3, 2, 1] == 1.0


def test_low_faces_follow_the_inlet_ramp_and_profile():
    attrs = {"coupled_faces": "x-=wall x+=wall y-=slip y+=slip z-=inlet z+=outlet", "coupled_inlet_velocity": 2.0}
    attrs["coupled_inlet_ramp"] = 0.1
    low = ex.low_faces(attrs, (4, 2, 3), t=0.05)
    assert low[0] == 0.0 and low[1] == 0.0 and np.allclose(low[2], 1.0) and low[2].shape == (4, 2, 1)
    attrs["scene"] = "[boundary.faces]\nz- = {kind = 'inlet', profile = 'parabolic'}\n"
    prof = ex.low_faces(attrs, (4, 2, 3), t=1.0, inlet_velocity=3.0)[2]
    assert np.isclose(prof.mean(), 3.0) and prof[0, 0, 0] < prof[1, 0, 0]
    u = np.ones((3, 2, 2, 2))
    assert np.allclose(analysis.cell_centre_velocity(u, ["periodic", 1.0, 0.0])[2, :, :, 0], 0.5)


PV_SCRIPT = """
import json, sys
from paraview import simple as pv
from paraview import servermanager as sm
out = {}
for path in sys.argv[1:]:
    r = pv.XDMFReader(FileNames=[path])
    r.UpdatePipelineInformation()
    ts = list(r.TimestepValues)
    r.UpdatePipeline(ts[-1])
    d = sm.Fetch(r)
    blocks = {"particles": d}
    if d.IsA("vtkMultiBlockDataSet"):
        blocks = {d.GetMetaData(i).Get(d.NAME()): d.GetBlock(i) for i in range(d.GetNumberOfBlocks())}
    p = blocks["particles"]
    pd = p.GetPointData()
    res = {"times": ts, "points": p.GetNumberOfPoints(), "z": p.GetBounds()[4:],
           "speed": pd.GetArray("velocity").GetRange(-1), "radius": pd.GetArray("radius").GetRange(0),
           "arrays": sorted(pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays()))}
    if "gas" in blocks:
        g = blocks["gas"]
        cid = g.ComputeCellId([1, 2, 3])
        cd = g.GetCellData()
        res["gas"] = {"cells": g.GetNumberOfCells(), "bounds": g.GetBounds(),
                      "pressure_113": cd.GetArray("pressure").GetValue(g.ComputeCellId([1, 1, 3])),
                      "alpha_123": cd.GetArray("solid_fraction").GetValue(cid),
                      "u_123": list(cd.GetArray("gas_velocity").GetTuple3(cid)),
                      "gas_time": g.GetFieldData().GetArray("gas_time").GetValue(0)}
    out[path] = res
print("JSON" + json.dumps(out))
"""


def test_paraview_reads_the_export(runs, tmp_path):
    """ParaView's XDMF reader (pvpython, headless) sees the frames, the particles and the gas grid of
    the export, with the values the run file holds (read here with h5py)."""
    if shutil.which("pvpython") is None:
        pytest.skip("pvpython not found: apt-get install paraview")
    files = [ex.export(runs[k], tmp_path)[i] for k, i in (("pour", 0), ("bed", 0), ("sweep", 2))]
    script = tmp_path / "read.py"
    script.write_text(PV_SCRIPT)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    proc = subprocess.run(["pvpython", str(script), *files], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.split("JSON", 1)[1])
    for (kind, member), path in zip((("pour", None), ("bed", None), ("sweep", 2)), files):
        res = got[path]
        with h5py.File(runs[kind]) as f:
            at = () if member is None else (member,)
            times = f["time"][at]
            v, x = f["particles/velocity"][at][-1], f["particles/position"][at][-1]
        speed = np.linalg.norm(v.astype(float), axis=1)
        assert np.allclose(res["times"], times) and res["points"] == x.shape[0]
        assert np.allclose(res["speed"], [speed.min(), speed.max()], rtol=1e-5)
        assert np.allclose(res["z"], [x[:, 2].min(), x[:, 2].max()], rtol=1e-6)
        assert np.allclose(res["radius"], 0.005)
        assert {"velocity", "angular_velocity", "contact_force", "orientation", "axis", "id"} <= set(res["arrays"])
    gas = got[files[1]]["gas"]
    o, h, (nx, ny, nz) = np.asarray(GRID.origin), GRID.spacing[0], GRID.shape
    assert gas["cells"] == nx * ny * nz
    assert np.allclose(gas["bounds"], [o[0], o[0] + nx * h, o[1], o[1] + ny * h, o[2], o[2] + nz * h])
    # VTK's (i, j, k) is (x, y, z): the cell (1, 1, 3) holds p = x + 10 y + 100 z + t of its centre
    xc = o + (np.array([1, 1, 3]) + 0.5) * h
    t_last = 0.004
    assert np.isclose(gas["pressure_113"], xc[0] + 10 * xc[1] + 100 * xc[2] + t_last, rtol=1e-6)
    assert gas["alpha_123"] == 1.0 and np.isclose(gas["u_123"][2], U_S) and np.isclose(gas["gas_time"], t_last)
    assert "fluid_force" in got[files[1]]["arrays"]


def test_a_sweep_gives_one_series_per_member(runs, tmp_path):
    paths = ex.export(runs["sweep"], tmp_path)
    assert [pathlib.Path(p).name for p in paths] == [
        "sweep.member000.xdmf",
        "sweep.member001.xdmf",
        "sweep.member002.xdmf",
        "sweep.export.h5",
    ]
    with h5py.File(runs["sweep"]) as f:
        times = f["time"][:]
    for m, p in enumerate(paths[:3]):
        root = ET.parse(p).getroot()
        steps = root.find("Domain/Grid").findall("Grid")
        assert np.allclose([float(g.find("Time").get("Value")) for g in steps], times[m])
        for _e, parent, _file, _name in _hdf_items(p):
            if parent.get("ItemType") == "HyperSlab":
                assert int(parent[0].text.split()[0]) == m  # the member's slab of (M, frames, N, w)
        mu = [a for a in steps[0].findall("Attribute") if a.get("Name") == "contact.friction_pp"][0]
        assert float(mu.find("DataItem").text) == [0.2, 0.5, 0.8][m]
    with h5py.File(paths[-1]) as s:
        assert s["particles/axis"].shape == (3, 3, 5, 3)


def test_files_that_cannot_be_exported_give_one_line_errors(tmp_path, capsys):
    text = tmp_path / "scene.toml"
    text.write_text(POUR_SCENE)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    empty = tmp_path / "empty.h5"
    io.RunWriter(empty, 3, POUR_SCENE)  # the layout, no frame yet
    cases = {
        tmp_path / "missing.h5": "no such file",
        text: "is not an HDF5 file",
        other: r"is not an ibmdem run file \(no /time or /particles/position\)",
        empty: r"holds no frames yet \(nothing to export\)",
    }
    for path, msg in cases.items():
        with pytest.raises(ex.ExportError, match=msg) as err:
            ex.export(path, tmp_path / "out")
        assert "\n" not in str(err.value) and str(path) in str(err.value)
        assert cli.main(["export", str(path)]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("export error: ")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_cli_export_prints_the_paths(runs, tmp_path, capsys):
    assert cli.main(["export", str(runs["pour"]), "--out", str(tmp_path / "pv")]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tmp_path / "pv" / "pour.xdmf"), str(tmp_path / "pv" / "pour.export.h5")]
    assert all(pathlib.Path(p).is_file() for p in printed)
    with pytest.raises(SystemExit):
        cli.main(["export", "--help"])
    assert "XDMF Reader" in capsys.readouterr().out
