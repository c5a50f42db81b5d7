"""Killed runs: SIGKILL at a random moment (after the first committed checkpoint; the seed picks
it — `pytest -k sigkill` with more seeds for more moments) leaves a readable run file whose checkpoint resumes to
the same final state as an uninterrupted run (bit for bit); a kill inside a commit leaves the
previous version of the file intact (io.atomic)."""
import random
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

SCENE = """
[domain]
size = [0.06, 0.06, 0.2]

[particles]
shape = "sphere"
diameter = 0.01
density = 900.0
count = 27
fill_region = [[0.0, 0.0, 0.05], [0.06, 0.06, 0.2]]
velocity_jitter = 0.1

[time]
end = 3.0

[output]
interval = 0.02
checkpoint_interval = 0.1
"""


def _cmd(*args):
    return [sys.executable, "-m", "ibmdem_jax.cli", "run", *map(str, args), "--quiet"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill")
    scene = d / "pour.toml"
    scene.write_text(SCENE)
    ref = d / "ref.h5"
    t0 = time.perf_counter()
    subprocess.run(_cmd(scene, "--out", ref), check=True, timeout=600)
    return scene, ref, time.perf_counter() - t0


def _final(path):
    with h5py.File(path, "r") as f:
        ck = f["checkpoint"]
        return ({k: ck[k][()] for k in ("position", "velocity", "angular_velocity", "time", "step")},
                f["time"][:], f["particles/position"][:])


@pytest.mark.parametrize("seed", [1])
def test_sigkill_at_a_random_moment_then_resume_equals_uninterrupted(reference, tmp_path, seed):
    scene, ref, wall = reference
    out = tmp_path / "run.h5"
    proc = subprocess.Popen(_cmd(scene, "--out", out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # a random moment after the first checkpoint was committed (compilation is over) and before the end
    t0, first = time.perf_counter(), None
    while proc.poll() is None and time.perf_counter() - t0 < 300:
        try:
            with h5py.File(out, "r") as f:
                if "checkpoint" in f:
                    first = time.perf_counter() - t0
                    break
        except OSError:                # not there yet
            pass
        time.sleep(0.05)
    assert first is not None and proc.poll() is None, "the run ended before its first checkpoint"
    time.sleep(random.Random(seed).uniform(0.1, 0.7) * max(wall - first, 1.0))
    assert proc.poll() is None, "the run ended before the kill"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(out, "r") as f:           # readable, its frames complete
        n = f["time"].shape[0]
        assert f["particles/position"].shape[0] == n and np.all(np.isfinite(f["particles/position"][:]))
        killed_at = float(f["time"][-1]) if n else 0.0
    assert killed_at < 3.0
    subprocess.run(_cmd(scene, "--out", out, "--resume"), check=True, timeout=600)
    (ck_a, t_a, x_a), (ck_b, t_b, x_b) = _final(ref), _final(out)
    for k in ck_a:
        np.testing.assert_array_equal(ck_a[k], ck_b[k], err_msg=k)
    np.testing.assert_array_equal(t_a, t_b)
    np.testing.assert_array_equal(x_a, x_b)


def test_kill_inside_a_commit_leaves_the_previous_file(tmp_path):
    """A process killed (SIGKILL) in the middle of a commit: the run file is the version before it,
    readable, and the half-written copy is only the .tmp beside it."""
    path = tmp_path / "run.h5"
    code = textwrap.dedent(f"""
        import os, signal, numpy as np, h5py
        from ibmdem_jax import io
        with h5py.File({str(path)!r}, "w") as f:
            f["time"] = np.arange(5.0)
        with io.atomic({str(path)!r}) as f:
            del f["time"]
            f["time"] = np.zeros(1000)
            f.flush()
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    r = subprocess.run([sys.executable, "-c", code], timeout=120)
    assert r.returncode == -signal.SIGKILL
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["time"][:], np.arange(5.0))
    assert (tmp_path / "run.h5.tmp").exists()


def test_failed_commit_keeps_the_previous_file(tmp_path):
    from ibmdem_jax import io
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(RuntimeError):
        with io.atomic(path) as f:
            f["x"][0] = 99
            raise RuntimeError("disk full")
    with h5py.File(path, "r") as f:
        assert f["x"][0] == 0
    assert not (tmp_path / "run.h5.tmp").exists()
