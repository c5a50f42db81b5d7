"""A body-fitted reference for the frozen packing: OpenFOAM (snappyHexMesh + simpleFoam, laminar) on
the same H0 = 50 mm packing, the same box and the same u_s as ``packed_bed.frozen_bed``.

    python experiments/packed_bed_openfoam.py [--u 1.0[,1.4]] [--cells 8[,10]] [--level 1] [--iters 800]
                                              [--np 2] [--keep DIR] [--json]

Why: the IBM's frozen packing gives ≈ 2× Ergun at u_s = 1 m/s (docs/bed.md, "The frozen packing
against Ergun"), and whether the gap is the IBM or the packing (cylinders two deep, flat faces on
each other and on the walls) needs a solution of the same geometry that does not use the IBM.

Set-up (mirrors ``packed_bed.frozen_bed``): box 150 × 20 mm, the 10 mm plenum below the DEM floor
(z = −10 mm), the particles of ``pour_h50.h5``'s last frame as true L = D cylinders (STL, 64 facets
around), no-slip side walls and particles, a uniform inlet u_s at z = −10 mm, p = 0 at the outlet.
The outlet is at z = 150 mm instead of 300 mm (the empty channel above the bed adds
12 μ u / w² ≈ 0.5 Pa/m at u_s = 1 m/s, w = 20 mm: 0.08 Pa over the cut 150 mm, 0.1 % of Δp).
Mesh: a uniform hex mesh of d/Δ = N cells per particle diameter, castellated and snapped to the
particles (``--level`` 1 adds one refinement level at their surfaces), no prism layers; the gaps of
contacts (and the 2.7 % of particle volume that the DEM overlaps or pushes into the walls) are
closed the way the mesher closes them. Steady laminar SIMPLEC with second-order (linearUpwind)
advection. Δp = ⟨p⟩ over the inlet patch − 0, times ρ_f (OpenFOAM's p is kinematic; no gravity, so
no hydrostatic head to remove), averaged over the last 20 % of the iterations; its drift over those
iterations and the final residuals are reported so a non-converged (unsteady) case is visible. The
interior gradient: the layer means of the final p over the fluid cells (volume-weighted, 1 mm
layers) fitted by a line over z ∈ [0.2 H, 0.8 H] (``packed_bed.interior_gradient``'s slab).
With two or more velocities per mesh, Δp = a u + b u² is fitted through them and U_mf is where it
reaches the bed weight (``packed_bed.fit_quadratic`` / ``crossing``, the IBM sweep's construction).

Skips with a message when OpenFOAM (blockMesh, snappyHexMesh, simpleFoam) is not on PATH
(Debian: ``apt-get install openfoam``). Writes ``experiments/out/packed_bed_openfoam.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ibmdem_jax.report import analysis  # noqa: E402
from ibmdem_jax.scene import runfile as io  # noqa: E402
from ibmdem_jax.studies.packed_bed import (  # noqa: E402
    BOX,
    D,
    D_V,
    MU,
    PHI,
    PLENUM,
    RHO,
    bed_weight,
    crossing,
    ensure_packing,
    ergun_pressure_drop,
    fit_quadratic,
    packing_voidage,
)

Z_TOP = 0.150
TOOLS = ("blockMesh", "snappyHexMesh", "simpleFoam")
HEADER = "FoamFile {{ version 2.0; format ascii; class {cls}; object {obj}; }}\n"


def available() -> bool:
    return all(shutil.which(t) for t in TOOLS)


# --- geometry ---------------------------------------------------------------------------------------


def cylinder_triangles(centre, axis, diameter: float, length: float, n: int = 64) -> np.ndarray:
    """Closed, outward-oriented triangulation of a cylinder, (2n + 2n, 3, 3) vertices."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = 2 * np.pi * np.arange(n) / n
    ring = 0.5 * diameter * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    lo = centre - 0.5 * length * axis + ring
    hi = centre + 0.5 * length * axis + ring
    c_lo, c_hi = centre - 0.5 * length * axis, centre + 0.5 * length * axis
    j = (np.arange(n) + 1) % n
    i = np.arange(n)
    tris = [
        np.stack([lo[i], lo[j], hi[j]], 1),
        np.stack([lo[i], hi[j], hi[i]], 1),  # mantle
        np.stack([np.broadcast_to(c_hi, (n, 3)), hi[i], hi[j]], 1),  # top cap
        np.stack([np.broadcast_to(c_lo, (n, 3)), lo[j], lo[i]], 1),
    ]  # bottom cap
    return np.concatenate(tris)


def write_stl(path, triangles: np.ndarray, name: str = "particles") -> None:
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    with open(path, "w") as f:
        f.write(f"solid {name}\n")
        for nrm, tri in zip(normals, triangles):
            f.write(f" facet normal {nrm[0]:.6e} {nrm[1]:.6e} {nrm[2]:.6e}\n  outer loop\n")
            for v in tri:
                f.write(f"   vertex {v[0]:.8e} {v[1]:.8e} {v[2]:.8e}\n")
            f.write("  endloop\n endfacet\n")
        f.write(f"endsolid {name}\n")


def packing_triangles(packing) -> np.ndarray:
    from ibmdem_jax.dem.quaternion import rotate

    axes = np.asarray(rotate(np.asarray(packing["orientation"], float), np.array([0.0, 0.0, 1.0])))
    return np.concatenate([cylinder_triangles(x, a, D, D) for x, a in zip(packing["position"], axes)])


# --- the case ---------------------------------------------------------------------------------------


def case_files(n_cells: int, level: int, u_s: float, iters: int, nu: float, location, nproc: int = 2) -> dict:
    h = D / n_cells
    nx, ny, nz = round(BOX[0] / h), round(BOX[1] / h), round((Z_TOP + PLENUM) / h)
    return {
        "system/blockMeshDict": (
            "dictionary",
            f"""convertToMeters 1;
vertices ( (0 0 {-PLENUM}) ({BOX[0]} 0 {-PLENUM}) ({BOX[0]} {BOX[1]} {-PLENUM}) (0 {BOX[1]} {-PLENUM})
           (0 0 {Z_TOP}) ({BOX[0]} 0 {Z_TOP}) ({BOX[0]} {BOX[1]} {Z_TOP}) (0 {BOX[1]} {Z_TOP}) );
blocks ( hex (0 1 2 3 4 5 6 7) ({nx} {ny} {nz}) simpleGrading (1 1 1) );
edges ();
boundary (
  inlet {{ type patch; faces ( (0 3 2 1) ); }}
  outlet {{ type patch; faces ( (4 5 6 7) ); }}
  walls {{ type wall; faces ( (0 4 7 3) (1 2 6 5) (0 1 5 4) (3 7 6 2) ); }}
);
mergePatchPairs ();
""",
        ),
        "system/snappyHexMeshDict": (
            "dictionary",
            f"""castellatedMesh true; snap true; addLayers false;
geometry {{ particles.stl {{ type triSurfaceMesh; name particles; }} }}
castellatedMeshControls {{
  maxLocalCells 20000000; maxGlobalCells 40000000; minRefinementCells 0; maxLoadUnbalance 0.1;
  nCellsBetweenLevels 2; features ();
  refinementSurfaces {{ particles {{ level ({level} {level}); patchInfo {{ type wall; }} }} }}
  resolveFeatureAngle 30; refinementRegions {{}};
  locationInMesh ({location[0]} {location[1]} {location[2]}); allowFreeStandingZoneFaces true;
}}
snapControls {{ nSmoothPatch 3; tolerance 2.0; nSolveIter 50; nRelaxIter 5; nFeatureSnapIter 10;
  implicitFeatureSnap true; explicitFeatureSnap false; multiRegionFeatureSnap false; }}
addLayersControls {{ relativeSizes true; layers {{}} expansionRatio 1.0; finalLayerThickness 0.3;
  minThickness 0.1; nGrow 0; featureAngle 60; nRelaxIter 3; nSmoothSurfaceNormals 1; nSmoothNormals 3;
  nSmoothThickness 10; maxFaceThicknessRatio 0.5; maxThicknessToMedialRatio 0.3; minMedialAxisAngle 90;
  nBufferCellsNoExtrude 0; nLayerIter 50; }}
meshQualityControls {{ maxNonOrtho 65; maxBoundarySkewness 20; maxInternalSkewness 4; maxConcave 80;
  minVol 1e-16; minTetQuality 1e-15; minArea -1; minTwist 0.02; minDeterminant 0.001; minFaceWeight 0.05;
  minVolRatio 0.01; minTriangleTwist -1; nSmoothScale 4; errorReduction 0.75; relaxed {{ maxNonOrtho 75; }} }}
writeFlags (); mergeTolerance 1e-6;
""",
        ),
        "system/controlDict": (
            "dictionary",
            f"""application simpleFoam; startFrom startTime; startTime 0;
stopAt endTime; endTime {iters}; deltaT 1; writeControl timeStep; writeInterval {iters};
purgeWrite 0; writeFormat ascii; writePrecision 8; writeCompression off; timeFormat general;
timePrecision 6; runTimeModifiable false;
functions {{
  pInlet {{ type surfaceFieldValue; libs ("libfieldFunctionObjects.so"); writeControl timeStep;
           writeInterval 5; log false; writeFields false; regionType patch; name inlet;
           operation areaAverage; fields (p); }}
}}
""",
        ),
        "system/fvSchemes": (
            "dictionary",
            """ddtSchemes { default steadyState; }
gradSchemes { default Gauss linear; grad(U) cellLimited Gauss linear 1; }
divSchemes { default none; div(phi,U) bounded Gauss linearUpwind grad(U);
             div((nuEff*dev2(T(grad(U))))) Gauss linear; }
laplacianSchemes { default Gauss linear limited corrected 0.5; }
interpolationSchemes { default linear; }
snGradSchemes { default limited corrected 0.5; }
""",
        ),
        "system/fvSolution": (
            "dictionary",
            """solvers {
  p { solver GAMG; smoother GaussSeidel; tolerance 1e-8; relTol 0.05; }
  U { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-9; relTol 0.1; }
}
SIMPLE { nNonOrthogonalCorrectors 1; consistent yes; }
relaxationFactors { equations { U 0.7; } }
""",
        ),
        "system/decomposeParDict": (
            "dictionary",
            f"numberOfSubdomains {nproc}; method simple; coeffs {{ n ({nproc} 1 1); delta 0.001; }}\n",
        ),
        "constant/transportProperties": ("dictionary", f"transportModel Newtonian; nu [0 2 -1 0 0 0 0] {nu:.6e};\n"),
        "constant/turbulenceProperties": ("dictionary", "simulationType laminar;\n"),
        "0/U": (
            "volVectorField",
            f"""dimensions [0 1 -1 0 0 0 0]; internalField uniform (0 0 {u_s});
boundaryField {{ inlet {{ type fixedValue; value uniform (0 0 {u_s}); }}
  outlet {{ type inletOutlet; inletValue uniform (0 0 0); value uniform (0 0 {u_s}); }}
  "(walls|particles.*)" {{ type noSlip; }} }}
""",
        ),
        "0/p": (
            "volScalarField",
            """dimensions [0 2 -2 0 0 0 0]; internalField uniform 0;
boundaryField { inlet { type zeroGradient; } outlet { type fixedValue; value uniform 0; }
  "(walls|particles.*)" { type zeroGradient; } }
""",
        ),
    }


def _run(cmd, case, log, env, timeout):
    with open(os.path.join(case, f"log.{log}"), "w") as f:
        r = subprocess.run(cmd, cwd=case, stdout=f, stderr=subprocess.STDOUT, env=env, timeout=timeout)
    if r.returncode != 0:
        tail = open(os.path.join(case, f"log.{log}")).read()[-3000:]
        raise RuntimeError(f"{' '.join(cmd)} failed (rc {r.returncode}) in {case}:\n{tail}")
    return open(os.path.join(case, f"log.{log}")).read()


def _internal_field(path) -> np.ndarray:
    """The internalField of an ascii OpenFOAM field file (scalar or vector)."""
    text = open(path).read()
    m = re.search(r"internalField\s+nonuniform\s+List<(\w+)>\s*(\d+)\s*\(", text)
    if m is None:
        raise ValueError(f"{path}: no nonuniform internalField")
    n, start = int(m.group(2)), m.end()
    body = text[start : text.index(")\n;", start) if m.group(1) == "scalar" else text.index("\n)\n", start)]
    vals = np.array(body.replace("(", " ").replace(")", " ").split(), float)
    return vals.reshape(n, -1) if m.group(1) == "vector" else vals


def run_case(
    packing,
    n_cells: int,
    u_s: float,
    *,
    level: int = 0,
    iters: int = 1500,
    nproc: int = 2,
    keep=None,
    timeout: float = 7200.0,
) -> dict:
    """Mesh and solve one case; returns Δp (Pa), its convergence, the interior gradient, cell count,
    wall seconds per stage."""
    nu = MU / RHO
    eps, H = packing_voidage(packing)
    case = tempfile.mkdtemp(prefix=f"foam_bed_dp{n_cells}_") if keep is None else str(keep)
    os.makedirs(case, exist_ok=True)
    location = (0.5 * BOX[0] + 0.37e-3, 0.5 * BOX[1] + 0.23e-3, 0.5 * (H + Z_TOP) + 0.31e-3)  # freeboard
    for rel, (cls, body) in case_files(n_cells, level, u_s, iters, nu, location, max(nproc, 1)).items():
        path = os.path.join(case, rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            f.write(HEADER.format(cls=cls, obj=os.path.basename(rel)) + body)
    os.makedirs(os.path.join(case, "constant", "triSurface"), exist_ok=True)
    write_stl(os.path.join(case, "constant", "triSurface", "particles.stl"), packing_triangles(packing))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")
    wall = {}
    t0 = time.perf_counter()
    _run(["blockMesh"], case, "blockMesh", env, timeout)
    _run(["snappyHexMesh", "-overwrite"], case, "snappyHexMesh", env, timeout)
    check = _run(["checkMesh"], case, "checkMesh", env, timeout)
    wall["mesh_s"] = time.perf_counter() - t0
    cells = int(re.search(r"cells:\s+(\d+)", check).group(1))
    t0 = time.perf_counter()
    mpi = ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", str(nproc)]
    if nproc > 1:
        _run(["decomposePar", "-force"], case, "decomposePar", env, timeout)
        log = _run(mpi + ["simpleFoam", "-parallel"], case, "simpleFoam", env, timeout)
        _run(["reconstructPar", "-latestTime"], case, "reconstructPar", env, timeout)
    else:
        log = _run(["simpleFoam"], case, "simpleFoam", env, timeout)
    wall["solve_s"] = time.perf_counter() - t0
    _run(["postProcess", "-func", "writeCellCentres", "-latestTime"], case, "centres", env, timeout)
    _run(["postProcess", "-func", "writeCellVolumes", "-latestTime"], case, "volumes", env, timeout)
    last = max((d for d in os.listdir(case) if re.fullmatch(r"\d+", d)), key=int)
    # Δp history from the inlet patch average
    dat = next(pathlib.Path(case, "postProcessing", "pInlet").rglob("*.dat"))
    hist = np.loadtxt(dat, comments="#")
    it, p_in = hist[:, 0], RHO * hist[:, 1]
    late = it >= 0.8 * it[-1]
    # the interior gradient from volume-weighted layer means of p over the fluid cells
    p = RHO * _internal_field(os.path.join(case, last, "p"))
    c = _internal_field(os.path.join(case, last, "C"))
    vol = _internal_field(os.path.join(case, last, "V"))
    edges = np.arange(-PLENUM, Z_TOP + 1e-9, 1e-3)
    k = np.clip(np.digitize(c[:, 2], edges) - 1, 0, len(edges) - 2)
    wsum = np.bincount(k, vol, len(edges) - 1)
    p_layer = np.bincount(k, vol * p, len(edges) - 1) / np.maximum(wsum, 1e-30)
    fluid_frac = wsum / (BOX[0] * BOX[1] * 1e-3)
    zc = 0.5 * (edges[1:] + edges[:-1])
    m = (zc >= 0.2 * H) & (zc <= 0.8 * H)
    grad = -float(np.polyfit(zc[m], p_layer[m], 1)[0])
    eps_in = float(fluid_frac[m].mean())
    res = {
        k2: float(v) for k2, v in re.findall(r"Solving for (Ux|Uy|Uz|p), Initial residual = ([0-9.eE+-]+)", log)[-4:]
    }
    if keep is None:
        shutil.rmtree(case, ignore_errors=True)
    ergun = ergun_pressure_drop(u_s, packing)
    return {
        "cells_per_diameter": n_cells,
        "surface_level": level,
        "u_s": u_s,
        "cells": cells,
        "iterations": int(it[-1]),
        "dp_pa": float(p_in[late].mean()),
        "dp_drift_last20pct_pa": float(p_in[late].max() - p_in[late].min()),
        "dp_over_ergun": float(p_in[late].mean() / ergun),
        "ergun_pa": ergun,
        "voidage": eps,
        "interior_gradient_pa_m": grad,
        "interior_voidage_mesh": eps_in,
        "interior_ergun_pa_m": float(analysis.ergun_gradient(u_s, eps_in, D_V, PHI, RHO, MU)),
        "final_initial_residuals": res,
        "wall_s": wall,
        "case": case if keep is not None else None,
        "dp_history": [[float(a), float(b)] for a, b in zip(it[::10], p_in[::10])],
    }


def _case(packing, n: int, u: float, args) -> dict:
    keep = None if args.keep is None else pathlib.Path(args.keep) / f"dp{n}_l{args.level}_u{u:g}"
    r = run_case(packing, n, u, level=args.level, iters=args.iters, nproc=args.np, keep=keep)
    print(
        f"u_s = {u:g} m/s, d/Δ = {n} (level {args.level}): {r['cells']:,} cells, Δp = {r['dp_pa']:.1f} Pa "
        f"= {r['dp_over_ergun']:.2f} × Ergun (drift {r['dp_drift_last20pct_pa']:.2f} Pa), interior "
        f"{r['interior_gradient_pa_m']:.0f} Pa/m vs Ergun {r['interior_ergun_pa_m']:.0f} at ε = "
        f"{r['interior_voidage_mesh']:.3f}; mesh {r['wall_s']['mesh_s']:.0f} s, solve "
        f"{r['wall_s']['solve_s']:.0f} s",
        file=sys.stderr,
    )
    return r


def u_mf(points, n_particles: int) -> dict:
    """Δp = a u + b u² through the points of one mesh and where it reaches the bed weight."""
    a, b = fit_quadratic([r["u_s"] for r in points], [r["dp_pa"] for r in points])
    weight = bed_weight(n_particles)
    return {"a": a, "b": b, "u_mf": crossing(a, b, weight), "weight_pa": weight}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--u", default="1.0", help="superficial velocities u_s (m/s), comma-separated; default 1.0")
    ap.add_argument("--cells", default="8", help="cells per particle diameter of the base mesh, e.g. 8,10")
    ap.add_argument(
        "--level",
        type=int,
        default=1,
        help="extra refinement levels at the particle surfaces (default 1: d/Δ doubled there)",
    )
    ap.add_argument("--iters", type=int, default=800, help="SIMPLE iterations per case (default 800)")
    ap.add_argument("--np", type=int, default=2, help="MPI processes for simpleFoam (1: serial)")
    ap.add_argument("--keep", default=None, help="keep the case directories under DIR")
    ap.add_argument("--json", action="store_true", help="print the result JSON")
    args = ap.parse_args(argv)
    if not available():
        print(
            "skipped: OpenFOAM (blockMesh, snappyHexMesh, simpleFoam) not found on PATH "
            "(Debian: apt-get install openfoam)",
            file=sys.stderr,
        )
        return 0
    packing = io.read_final_frame(ensure_packing("pour_h50"))
    out, umf = [], {}
    velocities = [float(v) for v in args.u.split(",")]
    for n in (int(s) for s in args.cells.split(",")):
        pts = [_case(packing, n, u, args) for u in velocities]
        out += pts
        if len(pts) >= 2:
            umf[n] = u_mf(pts, len(packing["position"]))
            print(
                f"d/Δ = {n}: Δp = {umf[n]['a']:.2f} u + {umf[n]['b']:.2f} u², U_mf = {umf[n]['u_mf']:.3f} m/s "
                f"(weight {umf[n]['weight_pa']:.1f} Pa)",
                file=sys.stderr,
            )
    dest = ROOT / "experiments" / "out" / "packed_bed_openfoam.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    doc = {"case": "packed-bed-openfoam", "u_s": velocities, "surface_level": args.level, "results": out, "u_mf": umf}
    dest.write_text(json.dumps(doc, indent=1))
    if args.json:
        print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
