"""The fluidized-bed report of a run file: the seed's Figs. 9–13, 15–17 and their numbers.

    ibmdem run experiments/bed_h50_cpu.toml --out bed.h5 --set time.end=4.0 \\
        --set output.interval=0.002 --set output.fields_every=25
    python experiments/bed_analysis.py bed.h5 [--t0 0.3] [--out experiments/out] [--name bed]

Δp mean against the bed weight, its Welch spectrum and dominant frequency (Fig. 11), bed height,
tracked particles and their vertical frequency (Fig. 17), mean |ω| (Fig. 16, one run), snapshots
(Figs. 9–10), particle velocity profiles (Fig. 15) and, with gas snapshots, gas vertical-velocity
profiles (Fig. 13) and the mid-plane gas field (Fig. 12) — the definitions are in
``ibmdem_jax/report/bed.py``; ``ibmdem plot`` makes the same figures. Writes
``<name>_report.json`` and ``<name>_*.png``; prints the JSON (profiles left out).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ibmdem_jax.report import bed as bed_report  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("--t0", type=float, default=0.3, help="start of the averaging window, s")
    ap.add_argument("--out", default="experiments/out")
    ap.add_argument("--name", default="bed")
    a = ap.parse_args(argv)
    res = bed_report.analyse(a.run, a.out, a.t0, a.name)
    print(json.dumps({k: v for k, v in res.items() if k not in ("particle_profiles", "gas_profiles")}, indent=1))


if __name__ == "__main__":
    main()
