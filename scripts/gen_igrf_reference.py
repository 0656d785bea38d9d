#!/usr/bin/env python3
"""Generate the IGRF-14 reference vectors that plant/tests/igrf_reference.rs checks against.

Independent reference: ppigrf (pure-Python IGRF by K. M. Laundal, MIT licence,
`pip install ppigrf`), function igrf_gc, geocentric inputs and outputs. It reads the same
IGRF14.shc that flight/core/data/ ships (copied from ppigrf 2.1.0), so the check covers our parser,
time interpolation, Legendre recursion and field synthesis, not the coefficients themselves.

Points: geocentric radius uniform in 6500-7500 km, latitude uniform in [-89.9, 89.9] deg,
longitude uniform in [-180, 180) deg, dates uniform over 1900-2030 plus extra points in the
predictive 2025-2030 span and the exact tabulated epochs 1900, 2000, 2025 and 2030.
Dates are whole UTC seconds. Floats are written with repr() (round-trip exact).

Usage: python3 scripts/gen_igrf_reference.py [out.csv]
       (default plant/tests/data/igrf14_reference.csv, relative to the repository root)
"""

import csv
import datetime as dt
import os
import sys

import numpy as np
import ppigrf

SEED = 20250101
N_UNIFORM = 200
N_PREDICTIVE = 60
EXACT_EPOCHS = [1900, 2000, 2025, 2030]


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        root, "plant", "tests", "data", "igrf14_reference.csv")
    rng = np.random.default_rng(SEED)
    t_lo = dt.datetime(1900, 1, 1)
    t_hi = dt.datetime(2030, 1, 1)
    t_pred = dt.datetime(2025, 1, 1)

    def rand_date(lo, hi):
        span = int((hi - lo).total_seconds())
        return lo + dt.timedelta(seconds=int(rng.integers(0, span + 1)))

    dates = [rand_date(t_lo, t_hi) for _ in range(N_UNIFORM)]
    dates += [rand_date(t_pred, t_hi) for _ in range(N_PREDICTIVE)]
    for y in EXACT_EPOCHS:
        dates += [dt.datetime(y, 1, 1)] * 3

    rows = []
    for date in dates:
        r = float(rng.uniform(6500.0, 7500.0))
        lat = float(rng.uniform(-89.9, 89.9))
        lon = float(rng.uniform(-180.0, 180.0))
        theta = 90.0 - lat
        br, bt, bp = ppigrf.igrf_gc(r, theta, lon, date)
        rows.append([date.strftime("%Y-%m-%dT%H:%M:%SZ"), repr(r), repr(theta), repr(lon),
                     repr(float(np.ravel(br)[0])), repr(float(np.ravel(bt)[0])),
                     repr(float(np.ravel(bp)[0]))])

    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w", newline="") as f:
        f.write("# IGRF-14 reference, ppigrf %s igrf_gc, seed %d; regenerate with "
                "scripts/gen_igrf_reference.py\n" % (getattr(ppigrf, "__version__", "2.1.0"), SEED))
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["date_utc", "r_km", "theta_deg", "phi_deg", "br_nt", "btheta_nt", "bphi_nt"])
        w.writerows(rows)
    print("wrote %d points to %s" % (len(rows), out))


if __name__ == "__main__":
    main()
