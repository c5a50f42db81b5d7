"""LIGGGHTS peer for the ``dem-pour`` benchmark (issue 2, "Benchmarks").

Drives the Debian ``liggghts`` package (LIGGGHTS-PUBLIC 3.8.0), serially, on the same pour as the
JAX code: the project's 21-sphere clump of a D = L = 10 mm cylinder with the true cylinder's mass and
inertia, the seed's linear spring-dashpot contact with tangential history (k_n, k_t, absolute
damping eta = 2 gamma sqrt(m* k), separate particle-particle and particle-wall friction), the
150 x 20 x 300 mm box (open top), all bodies inserted at once at rest, and the same rest criterion
(rms body speed below ``rest_vrms``).  Self-contained: numpy and the standard library only.

    python -m benchmarks.peers.liggghts [--n 155] [--dt 5e-6] [--tmax 1.5] [--workdir DIR]

prints the figures as JSON (or a one-line skip message, exit status 0, when LIGGGHTS is absent).
See ``benchmarks/peers/README.md`` for the configuration and what differs from the JAX model.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

__all__ = [
    "LiggghtsNotFound",
    "find_liggghts",
    "skip_message",
    "clump_spheres",
    "damping_coefficients",
    "union_volume_mc",
    "run_pour",
]

SPHERES_PER_CLUMP = 21
_CANDIDATES = ("liggghts", "lmp_debian", "lmp_serial", "lmp_mpi", "lmp_auto", "lmp")


class LiggghtsNotFound(RuntimeError):
    """Raised by :func:`run_pour` when no LIGGGHTS executable is on PATH."""


def find_liggghts() -> str | None:
    """Path of the LIGGGHTS executable (``$LIGGGHTS`` if set, else ``liggghts``/``lmp_*`` on PATH)."""
    env = os.environ.get("LIGGGHTS")
    if env:
        path = shutil.which(env)
        if path:
            return path
    for name in _CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def skip_message() -> str:
    """One line for the caller to print when the peer cannot run."""
    return (
        "LIGGGHTS peer skipped: no 'liggghts' (or lmp_*) executable on PATH "
        "(Debian: apt-get install -y liggghts; or set $LIGGGHTS)"
    )


# --------------------------------------------------------------------------- model set-up


def clump_spheres(diameter: float = 0.010) -> np.ndarray:
    """The project's 21-sphere clump (seed Fig. 3c) for L = D, body frame, axis along z.

    Seven columns (one on the axis, six on a hexagon at radial distance D/3) of three spheres of
    diameter D/3 at axial positions -D/3, 0, +D/3.  Rows: (x, y, z, r) in metres.  The outer
    spheres touch the cylinder's mantle (D/3 + D/6 = D/2) and end faces (D/3 + D/6 = L/2);
    neighbouring spheres touch each other (spacing D/3 = one sphere diameter), so the union
    volume is exactly 21 sphere volumes.
    """
    a = diameter / 3.0
    rows = []
    for z in (-a, 0.0, a):
        rows.append((0.0, 0.0, z, a / 2))
        for k in range(6):
            ang = k * math.pi / 3
            rows.append((a * math.cos(ang), a * math.sin(ang), z, a / 2))
    return np.array(rows)


def union_volume_mc(spheres: np.ndarray, n: int = 2_000_000, seed: int = 0) -> float:
    """Monte Carlo volume of the sphere union (m^3), as ``shared/peers/make_clump.py`` does."""
    lo = (spheres[:, :3] - spheres[:, 3:]).min(axis=0)
    hi = (spheres[:, :3] + spheres[:, 3:]).max(axis=0)
    p = np.random.default_rng(seed).uniform(lo, hi, (n, 3))
    inside = np.zeros(n, bool)
    for x, y, z, r in spheres:
        inside |= ((p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2 + (p[:, 2] - z) ** 2) <= r * r
    return float(inside.mean() * np.prod(hi - lo))


def damping_coefficients(k: float, e: float, mass: float) -> tuple[float, float]:
    """(eta_pp, eta_pw) = 2 gamma sqrt(m* k), gamma = a/sqrt(1+a^2), a = -ln(e)/pi.

    m* = m/2 for two equal bodies, m* = m against a wall (seed eqs. 13-15, DESIGN.md).  Called with
    k = k_n for the normal dashpot and k = k_t for the tangential one, as the JAX contact does.
    """
    a = -math.log(e) / math.pi
    gamma = a / math.sqrt(1.0 + a * a)
    return (2.0 * gamma * math.sqrt(0.5 * mass * k), 2.0 * gamma * math.sqrt(mass * k))


def _cylinder(diameter: float, density: float) -> tuple[float, float, float]:
    """(mass, I_axial, I_transverse) of the solid L = D cylinder."""
    length = diameter
    m = density * math.pi * diameter**2 / 4 * length
    return m, m * diameter**2 / 8, m * (3 * diameter**2 / 4 + length**2) / 12


_DECK = """\
# LIGGGHTS-PUBLIC 3.8.0 peer of the ibmdem-jax dem-pour benchmark (written by
# benchmarks/peers/liggghts.py).  {n} bodies x 21 spheres, D = L = {D_mm:g} mm, dt = {dt:g} s.
# Run: liggghts -in {deck}
atom_style      sphere
atom_modify     map array sort 0 0
boundary        f f f
newton          off
communicate     single vel yes
processors      1 1 1
units           si

region          reg block {bx0:.6g} {bx1:.6g} {by0:.6g} {by1:.6g} {bz0:.6g} {bz1:.6g} units box
create_box      2 reg

neighbor        {skin:g} bin
neigh_modify    delay 0

# atom type 1 = clump spheres, type 2 = walls.  Linear spring-dashpot, absolute damping (N s/m):
# normal     eta_pp = 2 gamma sqrt(m/2 k_n) = {eta_pp:.6g}, eta_pw = 2 gamma sqrt(m k_n) = {eta_pw:.6g}
# tangential eta_pp = 2 gamma sqrt(m/2 k_t) = {etat_pp:.6g}, eta_pw = 2 gamma sqrt(m k_t) = {etat_pw:.6g}
# (m = {mass:.6g} kg, e = {e:g}, gamma = {gamma:.6g}), as in ibmdem_jax/dem/contact.py.
fix kn all property/global kn peratomtypepair 2 {kn:.9g} {kn:.9g} {kn:.9g} {kn:.9g}
fix kt all property/global kt peratomtypepair 2 {kt:.9g} {kt:.9g} {kt:.9g} {kt:.9g}
fix gn all property/global gamman_abs peratomtypepair 2 {eta_pp:.9g} {eta_pw:.9g} {eta_pw:.9g} {eta_pw:.9g}
fix gt all property/global gammat_abs peratomtypepair 2 {etat_pp:.9g} {etat_pw:.9g} {etat_pw:.9g} {etat_pw:.9g}
fix cf all property/global coefficientFriction peratomtypepair 2 {mu_pp:g} {mu_pw:g} {mu_pw:g} {mu_pw:g}

pair_style      gran model hooke/stiffness tangential history absolute_damping on
pair_coeff      * *

timestep        {dt:.9g}
fix gravi all gravity 9.81 vector 0.0 0.0 -1.0

fix xw1 all wall/gran model hooke/stiffness tangential history primitive type 2 xplane 0.0 absolute_damping on
fix xw2 all wall/gran model hooke/stiffness tangential history primitive type 2 xplane {W:.9g} absolute_damping on
fix yw1 all wall/gran model hooke/stiffness tangential history primitive type 2 yplane 0.0 absolute_damping on
fix yw2 all wall/gran model hooke/stiffness tangential history primitive type 2 yplane {Dp:.9g} absolute_damping on
fix zw1 all wall/gran model hooke/stiffness tangential history primitive type 2 zplane 0.0 absolute_damping on

# Template (clumps: explicit mass and inertia tensor of the TRUE solid cylinder (axis = template z),
# use_volume -> density = mass / MC union volume; 'density constant' is the mass-matched value
# {rho_match:.6g} kg/m3 = {density:g} x V_cyl / V_union (same number, for the record).
{template}
fix pdd1 all particledistribution/discrete {seed_d} 1 pts1 1.0

# all bodies at once, at rest, random orientations, no overlap, in the lower part of the box
region insreg block 0.0 {W:.9g} 0.0 {Dp:.9g} {iz0:.9g} {iz1:.9g} units box
fix ins all insert/pack seed {seed_i} distributiontemplate pdd1 insert_every once &
    overlapcheck yes all_in yes {orient}vel constant 0. 0. 0. &
    particles_in_region {n} region insreg ntry_mc 10000

fix integr all {integrator}

# rest criterion: v_rms = sqrt(2 KE_trans / (N m)) (compute ke/multisphere = sum 1/2 M Vcm^2)
compute tke all {ke}
variable vrms equal sqrt(2.0*c_tke/({n}*{mass:.9g}))
variable isfast equal v_vrms>{arm_v:.9g}
variable isrest equal (v_vrms<{rest_v:.9g})&&(time>={tmin:.9g})
thermo_style    custom step atoms c_tke v_vrms cpu
thermo          0
thermo_modify   lost warn norm no flush yes

# insertion step (counted in time to rest, not in the per-step figures)
run 1
print "@@INSERTED"
write_dump all custom {initial} id {mol} type x y z radius

variable armed equal 0
label chunk
variable ichunk loop {nchunks}
  run {every} pre no post no
  if "${{isfast}} == 1" then "variable armed equal 1"
  if "${{armed}} == 1 && ${{isrest}} == 1" then "jump SELF rest"
  next ichunk
jump SELF chunk
print "@@TMAX"
jump SELF finish

label rest
print "@@REST"

label finish
write_dump all custom {final} id {mol} type x y z radius
print "@@DONE"
"""

_THERMO = re.compile(r"^\s*(\d+)\s+(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s*$")
_LOOP = re.compile(r"^Loop time of (\S+) on \d+ procs for (\d+) steps")
_VERSION = re.compile(r"LIGGGHTS \(Version ([^,)]+)")


def _write_inputs(workdir: Path, p: dict) -> Path:
    np.savetxt(
        workdir / "clump21.multisphere",
        clump_spheres(p["D"]),
        fmt="%.12e",
        header="x y z r (m): 21-sphere clump of a D = L cylinder (seed Fig. 3c)",
    )
    deck = workdir / "in.pour"
    deck.write_text(
        _DECK.format(
            deck=deck.name, clump="clump21.multisphere", final="final_atoms.dump", initial="initial_atoms.dump", **p
        )
    )
    return deck


def _stamped(stream, copy):
    """Yield (monotonic time, line) as LIGGGHTS prints (thermo_modify flush yes + stdbuf -oL)."""
    for line in stream:
        copy.write(line)
        yield time.monotonic(), line


def _bed_height_mm(dump: Path, per_body: int = SPHERES_PER_CLUMP) -> tuple[float, int, float]:
    """H = 2 x mean z of the body centres (mean of each body's 21 sphere centres, which is the
    centre of mass of the equal-sphere, centred clump), in mm; also bodies found and max z."""
    lines = dump.read_text().splitlines()
    start = next(i for i, s in enumerate(lines) if s.startswith("ITEM: ATOMS")) + 1
    data = np.loadtxt(lines[start:], ndmin=2)  # id mol type x y z radius
    mol = data[:, 1].astype(int)
    if np.unique(mol).size <= 1 and data.shape[0] > per_body:
        # no body id in the dump: insert/pack gives each body consecutive atom ids
        mol = (data[:, 0].astype(int) - 1) // per_body
    ids, inv = np.unique(mol, return_inverse=True)
    zc = np.bincount(inv, weights=data[:, 5]) / np.bincount(inv)
    return 2000.0 * float(zc.mean()), int(ids.size), float(data[:, 5].max())


def run_pour(
    workdir,
    n_bodies: int = 155,
    dt: float = 5e-6,
    width: float = 0.150,
    depth: float = 0.020,
    height: float = 0.300,
    t_max: float = 1.5,
    rest_vrms: float = 0.01,
    k_n: float = 810.0,
    k_t: float = 260.0,
    e: float = 0.59,
    mu_pp: float = 0.64,
    mu_pw: float = 0.34,
    density: float = 900.0,
    diameter: float = 0.010,
    seed: int = 32452843,
    timeout_s: float = 3600.0,
    check_every: int = 400,
    insert_z: tuple[float, float] = (0.005, 0.25),
    arm_factor: float = 10.0,
    rest_min_time: float = 0.0,
    skin: float = 0.001,
    executable: str | None = None,
    shape: str = "clump",
) -> dict:
    """Pour ``n_bodies`` clumps with LIGGGHTS until at rest (or ``t_max``) and return the figures.

    The rest criterion v_rms = sqrt(2 KE_trans/(N m)) < ``rest_vrms`` is checked every
    ``check_every`` steps, once the bed has been moving (v_rms > ``arm_factor`` x ``rest_vrms``;
    the bodies start at rest, so the criterion trivially holds at t = 0) and simulated time has
    reached ``rest_min_time`` (the JAX scenes' ``rest_min_time``; default 0).  ``shape="sphere"``:
    plain spheres of ``diameter`` (``particletemplate/sphere``, ``nve/sphere``) instead.  Raises
    :class:`LiggghtsNotFound` if LIGGGHTS is absent, RuntimeError if the run fails or inserts
    fewer bodies than asked.
    """
    exe = executable or find_liggghts()
    if exe is None:
        raise LiggghtsNotFound(skip_message())
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)

    per_body = SPHERES_PER_CLUMP if shape == "clump" else 1
    mass, i_ax, i_tr = _cylinder(diameter, density)
    if shape == "sphere":
        mass = density * math.pi * diameter**3 / 6
        i_ax = i_tr = mass * diameter**2 / 10
    spheres = clump_spheres(diameter)
    v_union = float(np.sum(4.0 / 3.0 * math.pi * spheres[:, 3] ** 3))  # exact: spheres only touch
    v_cyl = math.pi * diameter**2 / 4 * diameter
    eta_pp, eta_pw = damping_coefficients(k_n, e, mass)
    etat_pp, etat_pw = damping_coefficients(k_t, e, mass)
    a = -math.log(e) / math.pi
    nsteps_max = int(math.ceil(t_max / dt))
    nchunks = max(1, int(math.ceil((nsteps_max - 1) / check_every)))
    margin = 0.001
    p = dict(
        n=n_bodies,
        D=diameter,
        D_mm=diameter * 1e3,
        dt=dt,
        W=width,
        Dp=depth,
        bx0=-margin,
        bx1=width + margin,
        by0=-margin,
        by1=depth + margin,
        bz0=-margin,
        bz1=height + margin,
        skin=skin,
        kn=k_n,
        kt=k_t,
        eta_pp=eta_pp,
        eta_pw=eta_pw,
        etat_pp=etat_pp,
        etat_pw=etat_pw,
        gamma=a / math.sqrt(1 + a * a),
        mu_pp=mu_pp,
        mu_pw=mu_pw,
        e=e,
        mass=mass,
        Iax=i_ax,
        Itr=i_tr,
        density=density,
        rho_match=mass / v_union,
        seed_t=15485863,
        seed_d=15485867,
        seed_i=int(seed),
        iz0=insert_z[0],
        iz1=min(insert_z[1], height),
        every=int(check_every),
        nchunks=nchunks,
        arm_v=arm_factor * rest_vrms,
        rest_v=rest_vrms,
        tmin=rest_min_time,
    )
    if shape == "sphere":
        p["template"] = (
            f"fix pts1 all particletemplate/sphere {p['seed_t']} atom_type 1 density constant {density:.9g} "
            f"radius constant {diameter / 2:.9g}"
        )
        p.update(orient="", integrator="nve/sphere", ke="ke", mol="id")  # no molecule ids: one body per atom
    else:
        p["template"] = (
            f"fix pts1 all particletemplate/multisphere {p['seed_t']} atom_type 1 density constant "
            f"{p['rho_match']:.9g} &\n    nspheres 21 ntry 1000000 spheres file clump21.multisphere scale 1.0 "
            f"type 1 &\n    mass {mass:.9g} inertia_tensor {i_tr:.9g} 0 0 {i_tr:.9g} 0 {i_ax:.9g} use_volume"
        )
        p.update(orient="orientation random ", integrator="multisphere", ke="ke/multisphere", mol="mol")
    deck = _write_inputs(workdir, p)

    cmd = [exe, "-in", deck.name, "-log", "log.liggghts"]
    if shutil.which("stdbuf"):
        cmd = ["stdbuf", "-oL"] + cmd
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t_launch = time.monotonic()
    t_setup = t_inserted = None
    thermo, loops, tail = [], [], []
    version, status = None, "?"
    with (
        open(workdir / "screen.txt", "w") as screen,
        subprocess.Popen(
            cmd, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        ) as proc,
    ):
        killed = threading.Event()

        def _kill():  # also fires if LIGGGHTS hangs without printing
            killed.set()
            proc.kill()

        watchdog = threading.Timer(timeout_s, _kill)
        watchdog.start()
        try:
            lines = list(_stamped(proc.stdout, screen))
        finally:
            watchdog.cancel()
        rc = proc.wait()
    t_end = time.monotonic()
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    if killed.is_set():
        raise RuntimeError(f"LIGGGHTS killed after timeout_s={timeout_s} s; see {workdir}")
    for now, line in lines:
        tail = (tail + [line])[-30:]
        if version is None and (m := _VERSION.search(line)):
            version = m.group(1).strip()
        elif t_setup is None and line.startswith("Setting up run"):
            t_setup = now
        elif m := _THERMO.match(line):
            thermo.append((int(m.group(1)), int(m.group(2)), float(m.group(4)), now))
        elif m := _LOOP.match(line):
            loops.append((float(m.group(1)), int(m.group(2))))
        elif line.startswith("@@INSERTED"):
            t_inserted = now
        elif line.startswith("@@REST"):
            status = "rest"
            break
        elif line.startswith("@@TMAX"):
            status = "t_max"
    if rc != 0 or not (workdir / "final_atoms.dump").exists():
        raise RuntimeError(f"LIGGGHTS failed (rc={rc}); last output:\n{''.join(tail)}")

    atoms_inserted = next((a for s, a, _, _ in thermo if s >= 1), 0)
    if atoms_inserted != n_bodies * per_body:
        raise RuntimeError(
            f"LIGGGHTS inserted {atoms_inserted // per_body} of {n_bodies} bodies (region too small?); see {workdir}"
        )
    chunk_loops = loops[1:]  # loops[0] is the 1-step insertion run
    per_step_us = [1e6 * t / n for t, n in chunk_loops if n > 0]
    n_steps = sum(n for _, n in loops)
    # the deck stops at the end of the first chunk where the criterion held: its last thermo line
    rest_step = rest_stamp = None
    if status == "rest" and thermo:
        rest_step, _, _, rest_stamp = thermo[-1]
    h_mm, n_found, zmax = _bed_height_mm(workdir / "final_atoms.dump", per_body)
    h0_mm, _, _ = _bed_height_mm(workdir / "initial_atoms.dump", per_body)
    n_spheres = n_bodies * per_body
    step_us = statistics.median(per_step_us) if per_step_us else float("nan")
    loop_to_rest = None
    if rest_step is not None:
        loop_to_rest, steps_acc = loops[0][0], loops[0][1]
        for t, n in chunk_loops:
            if steps_acc >= rest_step:
                break
            loop_to_rest += t
            steps_acc += n
    return {
        "peer": "LIGGGHTS",
        "version": version,
        "executable": exe,
        "deck": str(deck),
        "workdir": str(workdir),
        "n_bodies": n_bodies,
        "n_spheres": n_spheres,
        "n_bodies_final": n_found,
        "dt": dt,
        "n_steps": n_steps,
        "sim_time_s": n_steps * dt,
        "status": status,  # "rest" or "t_max"
        "liggghts_step_us": step_us,
        "liggghts_step_us_mean": statistics.fmean(per_step_us) if per_step_us else float("nan"),
        "liggghts_step_us_p90": float(np.percentile(per_step_us, 90)) if per_step_us else None,
        "liggghts_ns_per_sphere_step": 1e3 * step_us / n_spheres,
        "liggghts_time_to_rest_s": (rest_stamp - t_setup) if rest_stamp and t_setup else None,
        "liggghts_loop_time_to_rest_s": loop_to_rest,
        "liggghts_sim_time_to_rest_s": rest_step * dt if rest_step is not None else None,
        "liggghts_settled_height_mm": h_mm,
        "liggghts_max_sphere_z_mm": 1e3 * zmax,
        "liggghts_initial_height_mm": h0_mm,  # same definition, just after insertion
        "liggghts_insert_s": (t_inserted - t_setup) if t_inserted and t_setup else None,
        "liggghts_process_wall_s": t_end - t_launch,
        # CPU seconds of the LIGGGHTS process; cpu/wall < 1 means it was starved by other load
        "liggghts_process_cpu_s": cpu_s,
        "liggghts_cpu_over_wall": cpu_s / (t_end - t_launch),
        # load-insensitive cross-check: process CPU time / steps (includes start-up and insertion)
        "liggghts_cpu_us_per_step": 1e6 * cpu_s / n_steps if n_steps else None,
        "check_every_steps": check_every,
        "rest_vrms": rest_vrms,
        "arm_vrms": arm_factor * rest_vrms,
        "rest_min_time_s": rest_min_time,
        "mass_kg": mass,
        "inertia_axial_kgm2": i_ax,
        "inertia_transverse_kgm2": i_tr,
        "sphere_density_kgm3": mass / v_union,
        "union_over_cylinder_volume": v_union / v_cyl,
        "eta_pp": eta_pp,
        "eta_pw": eta_pw,
        "eta_t_pp": etat_pp,
        "eta_t_pw": etat_pw,
        "loadavg_1min_at_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=155, help="number of bodies (155: H0 = 70 mm)")
    ap.add_argument("--dt", type=float, default=5e-6, help="time step (s)")
    ap.add_argument("--tmax", type=float, default=1.5, help="max simulated time (s)")
    ap.add_argument("--rest-vrms", type=float, default=0.01, help="rest threshold (m/s)")
    ap.add_argument("--rest-min-time", type=float, default=0.0, help="no rest before this simulated time (s)")
    ap.add_argument("--check-every", type=int, default=400, help="steps between rest checks")
    ap.add_argument("--seed", type=int, default=32452843, help="insertion seed (prime > 1e4)")
    ap.add_argument("--workdir", default=None, help="where the deck and logs go (default: tmp)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="wall-clock limit (s)")
    a = ap.parse_args(argv)
    if find_liggghts() is None:
        print(skip_message())
        return 0
    workdir = a.workdir or tempfile.mkdtemp(prefix="liggghts_pour_")
    res = run_pour(
        workdir,
        n_bodies=a.n,
        dt=a.dt,
        t_max=a.tmax,
        rest_vrms=a.rest_vrms,
        rest_min_time=a.rest_min_time,
        check_every=a.check_every,
        seed=a.seed,
        timeout_s=a.timeout,
    )
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
