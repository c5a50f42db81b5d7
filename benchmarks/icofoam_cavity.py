"""OpenFOAM icoFoam peer: the icoFoam cavity tutorial set-up as an n^3 cube (lid 1 m/s, nu = 0.01),
written from scratch (the Debian package ships no tutorials). Used by ``fluid_step.py``; run alone:
``python benchmarks/icofoam_cavity.py 64 5`` prints seconds per step (ExecutionTime differences)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile

HEADER = "FoamFile {{ version 2.0; format ascii; class {cls}; object {obj}; }}\n"

FILES = {
    "system/controlDict": (
        "dictionary",
        "controlDict",
        """application icoFoam; startFrom startTime; startTime 0;
stopAt endTime; endTime @END@; deltaT @DT@; writeControl timeStep; writeInterval 100000;
purgeWrite 0; writeFormat binary; writePrecision 6; writeCompression off; timeFormat general;
timePrecision 6; runTimeModifiable false;
""",
    ),
    "system/fvSchemes": (
        "dictionary",
        "fvSchemes",
        """ddtSchemes { default Euler; }
gradSchemes { default Gauss linear; grad(p) Gauss linear; }
divSchemes { default none; div(phi,U) Gauss linear; }
laplacianSchemes { default Gauss linear orthogonal; }
interpolationSchemes { default linear; }
snGradSchemes { default orthogonal; }
""",
    ),
    "system/fvSolution": (
        "dictionary",
        "fvSolution",
        """solvers {
  p { solver @PSOLVER@; @PEXTRA@ tolerance 1e-06; relTol 0.05; }
  pFinal { $p; relTol 0; }
  U { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-05; relTol 0; }
}
PISO { nCorrectors 2; nNonOrthogonalCorrectors 0; pRefCell 0; pRefValue 0; }
""",
    ),
    "system/blockMeshDict": (
        "dictionary",
        "blockMeshDict",
        """convertToMeters 0.1;
vertices ( (0 0 0) (1 0 0) (1 1 0) (0 1 0) (0 0 1) (1 0 1) (1 1 1) (0 1 1) );
blocks ( hex (0 1 2 3 4 5 6 7) (@N@ @N@ @N@) simpleGrading (1 1 1) );
edges ();
boundary (
  movingWall { type wall; faces ( (3 7 6 2) ); }
  fixedWalls { type wall; faces ( (0 4 7 3) (2 6 5 1) (1 5 4 0) (0 3 2 1) (4 5 6 7) ); }
);
mergePatchPairs ();
""",
    ),
    "constant/transportProperties": ("dictionary", "transportProperties", "nu [0 2 -1 0 0 0 0] 0.01;\n"),
    "0/U": (
        "volVectorField",
        "U",
        """dimensions [0 1 -1 0 0 0 0]; internalField uniform (0 0 0);
boundaryField { movingWall { type fixedValue; value uniform (1 0 0); }
                fixedWalls { type noSlip; } }
""",
    ),
    "0/p": (
        "volScalarField",
        "p",
        """dimensions [0 2 -2 0 0 0 0]; internalField uniform 0;
boundaryField { movingWall { type zeroGradient; } fixedWalls { type zeroGradient; } }
""",
    ),
}


def available() -> bool:
    return shutil.which("icoFoam") is not None and shutil.which("blockMesh") is not None


def seconds_per_step(
    n: int = 64, steps: int = 5, dt: float = 5e-4, solver: str = "PCG", timeout: float = 900.0
) -> dict:
    """Run blockMesh + icoFoam on one core; return per-step seconds (median of step differences)."""
    pextra = "preconditioner DIC;" if solver == "PCG" else "smoother GaussSeidel;"
    with tempfile.TemporaryDirectory(prefix="icofoam_") as case:
        for rel, (cls, obj, body) in FILES.items():
            path = os.path.join(case, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            text = body
            for key, val in {
                "@N@": n,
                "@END@": steps * dt,
                "@DT@": dt,
                "@PSOLVER@": solver,
                "@PEXTRA@": pextra,
            }.items():
                text = text.replace(key, str(val))
            with open(path, "w") as f:
                f.write(HEADER.format(cls=cls, obj=obj) + text)
        env = dict(os.environ, OMP_NUM_THREADS="1")
        env.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")  # Debian package layout
        subprocess.run(["blockMesh", "-case", case], check=True, capture_output=True, env=env, timeout=timeout)
        out = subprocess.run(
            ["icoFoam", "-case", case], check=True, capture_output=True, text=True, env=env, timeout=timeout
        ).stdout
    times = [float(x) for x in re.findall(r"ExecutionTime = ([0-9.eE+-]+) s", out)]
    if len(times) < 3:
        raise RuntimeError("icoFoam produced too few time steps:\n" + out[-2000:])
    diffs = sorted(b - a for a, b in zip(times[1:-1], times[2:])) or [times[-1] - times[0]]
    return {
        "s_per_step": diffs[len(diffs) // 2],
        "steps": len(times),
        "first_step_s": times[0],
        "cells": n**3,
        "solver": solver,
    }


def main(argv=None):
    import json
    import time

    args = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("--")]
    as_json = "--json" in (sys.argv[1:] if argv is None else argv)
    n = int(args[0]) if args else 64
    steps = int(args[1]) if len(args) > 1 else 5
    if not available():
        print("skipped: OpenFOAM icoFoam not found on PATH (Debian: apt-get install openfoam)", file=sys.stderr)
        return
    t0 = time.perf_counter()
    r = seconds_per_step(n, steps)
    if as_json:
        print(
            json.dumps(
                {
                    "case": "icofoam-cavity",
                    "device": "cpu:1 core (OpenFOAM)",
                    "runtime_s": round(time.perf_counter() - t0, 2),
                    "metrics": {f"icofoam_step_ms_n{n}": {"value": 1e3 * r["s_per_step"], "unit": "ms"}},
                }
            )
        )
    else:
        print(r)


if __name__ == "__main__":
    main()
