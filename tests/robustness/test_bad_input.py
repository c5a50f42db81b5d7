"""Bad input refused before compilation: hand-written bad scene files (tests/data/bad_scenes, each
with the message it must produce on its first line) and property-based checks over generated scene
tables (hypothesis): every invalid value is refused with one line naming the key, every valid
generated scene builds."""

import math
import pathlib
import re
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibmdem_jax import cli
from ibmdem_jax.scene import schema
from ibmdem_jax.scene import build as scenes
from ibmdem_jax.errors import SceneError

BAD = sorted((pathlib.Path(__file__).resolve().parents[1] / "data" / "bad_scenes").glob("*.toml"))


def _expected(path) -> str:
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: "), path
    return first[len("# expect: ") :]


def test_there_are_at_least_ten_bad_scenes():
    assert len(BAD) >= 10


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scene_exits_2_with_one_line_naming_the_key(path, tmp_path, capsys):
    rc = cli.main(["run", str(path), "--out", str(tmp_path / "out.h5"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1, err
    assert re.search(_expected(path), err[0]), err[0]
    assert not (tmp_path / "out.h5").exists()  # refused before anything is written


def test_bad_scene_from_the_real_command_has_no_traceback(tmp_path):
    path = next(p for p in BAD if p.stem == "negative_density")
    r = subprocess.run(
        [sys.executable, "-m", "ibmdem_jax.cli", "run", str(path), "--out", str(tmp_path / "o.h5")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1
    assert "particles.density" in r.stderr


def test_output_errors_before_the_run(tmp_path, capsys):
    scene = pathlib.Path(__file__).resolve().parents[2] / "experiments" / "pour_h50.toml"
    rc = cli.main(["run", str(scene), "--out", str(tmp_path / "missing" / "run.h5"), "--quiet"])
    assert rc == 2 and "output folder" in capsys.readouterr().err
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        import os

        if os.access(ro, os.W_OK):  # running as root: permissions are not enforced
            pytest.skip("the file system ignores permissions for this user (root)")
        rc = cli.main(["run", str(scene), "--out", str(ro / "run.h5"), "--quiet"])
        assert rc == 2 and "not writable" in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
    rc = cli.main(["run", str(scene), "--out", str(tmp_path), "--quiet"])
    assert rc == 2 and "is a folder" in capsys.readouterr().err
    from ibmdem_jax.scene import runfile as io

    with pytest.raises(OSError, match="not enough disk"):
        io.check_output_path(tmp_path / "big.h5", estimate_bytes=10**18)


# ---- property-based: generated scene tables --------------------------------------------------------


def _base():
    return {
        "domain": {"size": [0.05, 0.05, 0.1]},
        "particles": {"shape": "sphere", "diameter": 0.01, "density": 900.0, "count": 4},
        "time": {"end": 0.01},
    }


NUMERIC = [
    (sec, k, spec)
    for sec, keys in schema.SCHEMA.items()
    for k, spec in keys.items()
    if spec.kind in ("float", "int") and (spec.lo is not None or spec.hi is not None)
]


def _outside(spec):
    """Values outside a key's range (and non-finite ones)."""
    bad = [st.just(math.nan), st.just(math.inf), st.just(-math.inf)]
    if spec.lo is not None:
        lo = spec.lo
        bad.append(st.just(lo) if spec.lo_open else st.floats(lo - 1e6, lo, exclude_max=True, allow_nan=False))
        bad.append(
            st.floats(-1e9, lo, exclude_max=not spec.lo_open, allow_nan=False).filter(
                lambda v: v < lo or (spec.lo_open and v <= lo)
            )
        )
    if spec.hi is not None:
        bad.append(
            st.floats(spec.hi, 1e3 * (spec.hi + 1.0), exclude_min=True, allow_nan=False).filter(lambda v: v > spec.hi)
        )
    return st.one_of(bad)


@st.composite
def invalid_value(draw):
    sec, key, spec = draw(st.sampled_from(NUMERIC))
    v = draw(_outside(spec))
    if spec.kind == "int" and math.isfinite(v):
        v = int(math.floor(v)) if spec.lo is not None and v < spec.lo else int(math.ceil(v))
        if (spec.lo is None or v >= spec.lo + (1 if spec.lo_open else 0)) and (spec.hi is None or v <= spec.hi):
            v = (spec.hi + 1) if spec.hi is not None else int(spec.lo) - 1
    return sec, key, v


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(invalid_value())
def test_every_out_of_range_value_is_refused_naming_the_key(case):
    sec, key, v = case
    raw = _base()
    if sec in ("fluid", "boundary"):
        raw["fluid"] = {}
    raw.setdefault(sec, {})[key] = v
    with pytest.raises(SceneError) as exc:
        schema.validate(raw)
    msg = str(exc.value)
    assert f"{sec}.{key}" in msg and "\n" not in msg


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(
        [
            (s, k, spec)
            for s, keys in schema.SCHEMA.items()
            for k, spec in keys.items()
            if spec.kind in ("float", "int", "bool", "vec3", "choice")
        ]
    ),
    st.one_of(
        st.text(max_size=5),
        st.lists(st.integers(), max_size=2),
        st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
    ),
)
def test_wrong_types_are_refused_naming_the_key(spec_case, value):
    sec, key, spec = spec_case
    if spec.kind == "choice" and value in spec.choices:
        return
    raw = _base()
    if sec in ("fluid", "boundary"):
        raw["fluid"] = {}
    raw.setdefault(sec, {})[key] = value
    with pytest.raises(SceneError) as exc:
        schema.validate(raw)
    assert f"{sec}.{key}" in str(exc.value)


@settings(max_examples=40, deadline=None)
@given(st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12), st.sampled_from(list(schema.SCHEMA)))
def test_unknown_keys_are_refused(key, sec):
    if key in schema.SCHEMA[sec]:
        return
    raw = _base()
    if sec in ("fluid", "boundary"):
        raw["fluid"] = {}
    raw.setdefault(sec, {})[key] = 1.0
    with pytest.raises(SceneError, match=f"unknown key {sec}.{key}"):
        schema.validate(raw)


@settings(max_examples=3, deadline=None)
@given(
    density=st.floats(1.0, 1e4),
    e=st.floats(0.01, 1.0),
    mu=st.floats(0.0, 2.0),
    k_n=st.floats(10.0, 1e6),
    count=st.integers(1, 12),
    diameter=st.floats(0.002, 0.012),
    shape=st.sampled_from(["sphere", "cylinder"]),
)
def test_valid_generated_scenes_build(density, e, mu, k_n, count, diameter, shape):
    """Every valid generated DEM scene builds (pose, lists, loads, automatic step) without error and
    with a step that resolves its stiffest collision with >= 8 steps."""
    raw = _base()
    raw["particles"].update(shape=shape, diameter=diameter, density=density, count=count)
    raw["contact"] = {"restitution": e, "friction_pp": mu, "friction_pw": mu, "k_n": k_n}
    sc = scenes.build(raw)
    assert sc.static.n_bodies == count
    assert sc.dt_info["steps_per_stiffest_collision"] >= 8.0 - 1e-9
