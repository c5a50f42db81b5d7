"""Killed runs: SIGKILL at a random moment (once the committed run file has reached a simulated time
the seed picks, plus a random fraction of a second — `pytest -k sigkill` with more seeds for more
moments; the moment comes from the run's own progress, not from a guess of its speed) leaves a
readable run file whose checkpoint resumes to the same final state as an uninterrupted run (bit for
bit); SIGTERM (a batch scheduler's warning) writes a final checkpoint and exits with 143 and one
line; a file with no checkpoint yet resumes from the scene's start; a kill inside a commit leaves
the previous version of the file intact (io.atomic)."""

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
        return (
            {k: ck[k][()] for k in ("position", "velocity", "angular_velocity", "time", "step")},
            f["time"][:],
            f["particles/position"][:],
        )


def _committed_time(path) -> float:
    """Simulated time of the last committed frame of a run file (-1 while none is readable)."""
    try:
        with h5py.File(path, "r") as f:
            return float(f["time"][-1]) if f["time"].shape[0] else -1.0
    except (OSError, KeyError):
        return -1.0


def _wait_for_progress(proc, path, t_sim: float, timeout: float = 300.0) -> float:
    t0 = time.perf_counter()
    while proc.poll() is None and time.perf_counter() - t0 < timeout:
        t = _committed_time(path)
        if t >= t_sim:
            return t
        time.sleep(0.02)
    raise AssertionError(f"the run ended or stalled before its committed frames reached t = {t_sim} s")


def _assert_resume_equals(scene, ref, out):
    subprocess.run(_cmd(scene, "--out", out, "--resume"), check=True, timeout=600)
    (ck_a, t_a, x_a), (ck_b, t_b, x_b) = _final(ref), _final(out)
    for k in ck_a:
        np.testing.assert_array_equal(ck_a[k], ck_b[k], err_msg=k)
    np.testing.assert_array_equal(t_a, t_b)
    np.testing.assert_array_equal(x_a, x_b)


@pytest.mark.parametrize("seed", [1])
def test_sigkill_at_a_random_moment_then_resume_equals_uninterrupted(reference, tmp_path, seed):
    scene, ref, _ = reference
    out = tmp_path / "run.h5"
    rng = random.Random(seed)
    proc = subprocess.Popen(_cmd(scene, "--out", out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for_progress(proc, out, rng.uniform(0.3, 2.0))  # the file's own progress (commits: 0.1 s apart)
    time.sleep(rng.uniform(0.0, 0.2))
    assert proc.poll() is None, "the run ended before the kill"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(out, "r") as f:  # readable, its frames complete
        n = f["time"].shape[0]
        assert f["particles/position"].shape[0] == n and np.all(np.isfinite(f["particles/position"][:]))
        assert float(f["time"][-1]) < 3.0 and "checkpoint" in f
    _assert_resume_equals(scene, ref, out)


def test_sigterm_writes_a_checkpoint_and_resumes_bit_identically(reference, tmp_path):
    scene, ref, _ = reference
    out = tmp_path / "run.h5"
    proc = subprocess.Popen(_cmd(scene, "--out", out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    seen = _wait_for_progress(proc, out, 0.8)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 128 + signal.SIGTERM, err
    line = [x for x in err.splitlines() if x.startswith("interrupted:")]
    assert len(line) == 1 and "SIGTERM" in line[0] and "--resume" in line[0], err
    with h5py.File(out, "r") as f:
        assert float(f["checkpoint/time"][()]) >= seen and float(f["checkpoint/time"][()]) < 3.0
    _assert_resume_equals(scene, ref, out)


def test_resume_of_a_file_without_a_checkpoint_starts_from_the_scene(reference, tmp_path):
    """A run file killed before its first commit with a checkpoint (here: written by hand, frames and
    no checkpoint): --resume starts the scene from t = 0 with a one-line notice, no traceback."""
    scene, ref, _ = reference
    out = tmp_path / "run.h5"
    with h5py.File(out, "w") as f:
        f["time"] = np.zeros(1)
    r = subprocess.run(_cmd(scene, "--out", out, "--resume"), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "holds no checkpoint yet" in r.stderr
    (ck_a, t_a, _), (ck_b, t_b, _) = _final(ref), _final(out)
    for k in ck_a:
        np.testing.assert_array_equal(ck_a[k], ck_b[k], err_msg=k)
    np.testing.assert_array_equal(t_a, t_b)


def test_kill_inside_a_commit_leaves_the_previous_file(tmp_path):
    """A process killed (SIGKILL) in the middle of a commit: the run file is the version before it,
    readable, and the half-written copy is only the .tmp beside it."""
    path = tmp_path / "run.h5"
    code = textwrap.dedent(f"""
        import os, signal, numpy as np, h5py
        from ibmdem_jax.scene import runfile as io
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
    from ibmdem_jax.scene import runfile as io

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
