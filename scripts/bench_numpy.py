#!/usr/bin/env python3
"""numpy twin of the `process` benchmark (benches/process.rs): the same per-sample
mathematics as the stages temperature -> misalignment -> orientation -> deviation ->
anomaly, vectorised, on the samples the bench wrote.

Usage: python3 scripts/bench_numpy.py DIR [--repeats 5] [--chunk 16384]

DIR (written by the bench; all little-endian):
  meta.json    samples, channels, site reference and stage tolerances
  slot.u32     channel slot per sample
  raw.f64      7 columns of `samples` values: temp_c, a1, a2, a3, m1, m2, m3
  params.f64   per channel 61 values: accelerometer then magnetometer, 28 each
               (reference_c, offset[3], temperature offset [o1, o2] x 3, temperature
               scale [s1, s2] x 3, matrix row-major [9], hard_iron[3]), deviation A..E
Writes to DIR:
  numpy_results.f64  9 columns: zenith, azimuth, sighting, heading, tilt1, tilt2 (deg),
                     |g|, |t| (nT), dip (deg); NaN where the pipeline leaves a cell empty
  numpy_flags.u32    flag bits (near_vertical 1, anomaly 2, gravity 8)
Prints one JSON line: {"numpy_samples_per_s": ..., ...}, from the best of the repeats of
the mathematics alone (no file I/O). Exits 3, saying what to install, when numpy is
missing.

Per sample, as the Rust does: one gather of the channel's calibration (the Rust looks it
up per slot), the temperature polynomials per axis, v = S^-1 (u - o) - h for both triads,
zenith, sighting, azimuth, heading, two tilts, |g|, |t|, dip, the deviation curve and the
field checks. Formulas and operation order follow docs/math.md and the stage code so that the
results agree with the pipeline to rounding (the bench asserts 1e-9 deg).
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

INSTALL = (
    f"numpy is not installed for {sys.executable}: install it with "
    f"`{sys.executable} -m pip install 'numpy>=2.4,<3'` "
    "(in a clone, ./scripts/test puts it in .venv: `source .venv/bin/activate`)"
)
try:
    import numpy as np
except ImportError:
    print(f"bench_numpy.py: {INSTALL}", file=sys.stderr)
    sys.exit(3)
# A folder named numpy on the path (beside the script, or the current folder) imports as
# an empty namespace package when the real one is missing.
if not hasattr(np, "fromfile"):
    where = list(getattr(np, "__path__", []))
    print(
        f"bench_numpy.py: {INSTALL}; `import numpy` found only the folder {where}",
        file=sys.stderr,
    )
    sys.exit(3)

TAU = 2.0 * math.pi
# Rust's f64::to_degrees and to_radians constants.
TO_DEG = 57.2957795130823208767981548141051703
TO_RAD = math.pi / 180.0

# Flag bits (plugins/sdk/src/flags.rs).
NEAR_VERTICAL = 1 << 0
ANOMALY = 1 << 1
GRAVITY = 1 << 3

TRIAD = 28  # parameters per triad in params.f64
PARAMS = 2 * TRIAD + 5


def wrap(x, period):
    """Rust's wrap_two_pi / wrap_360 (`rem_euclid`, and `period` itself becomes 0), for x
    in [-period, 2 period), which holds at every use here (an atan2, a sum of two wrapped
    angles, an angle plus a deviation). There the Rust's fmod is exact (x, or x - period),
    so this gives the same bits without numpy's slower fmod."""
    r = np.where(x < 0.0, x + period, x)
    return np.where(r >= period, r - period, r)


def calibration_table(params):
    """Per channel, the numbers the stages precompute at build time, one row per
    quantity (so that gathering by slot gives contiguous rows): per triad reference_c,
    zero[3], o1[3], o2[3], s1[3], s2[3], S^-1 row-major [9], hard_iron[3]; then A..E."""
    rows = []
    for t in range(2):
        p = params[:, t * TRIAD:(t + 1) * TRIAD]
        off = p[:, 4:10].reshape(-1, 3, 2)
        scale = p[:, 10:16].reshape(-1, 3, 2)
        inverse = np.linalg.inv(p[:, 16:25].reshape(-1, 3, 3)).reshape(-1, 9)
        rows += [p[:, 0:1], p[:, 1:4], off[:, :, 0], off[:, :, 1], scale[:, :, 0],
                 scale[:, :, 1], inverse, p[:, 25:28]]
    rows.append(params[:, 2 * TRIAD:])
    return np.ascontiguousarray(np.concatenate(rows, axis=1).T)


def correct(cal, base, temp, u):
    """Temperature stage then misalignment stage for one triad; `u` is 3 raw rows."""
    dt = temp - cal[base]
    d = []
    for i in range(3):
        zero = cal[base + 1 + i]
        o1, o2 = cal[base + 4 + i], cal[base + 7 + i]
        s1, s2 = cal[base + 10 + i], cal[base + 13 + i]
        corrected = zero + (u[i] - zero - o1 * dt - o2 * dt * dt) / (1.0 + s1 * dt + s2 * dt * dt)
        d.append(corrected - zero)
    m = cal[base + 16:base + 25]
    h = cal[base + 25:base + 28]
    return [m[3 * i] * d[0] + m[3 * i + 1] * d[1] + m[3 * i + 2] * d[2] - h[i] for i in range(3)]


def deviation_deg(cal, a_deg):
    """delta(a) = A + B sin a + C cos a + D sin 2a + E cos 2a, degrees."""
    dev = 2 * TRIAD
    a = a_deg * TO_RAD
    a2 = 2.0 * a
    return (cal[dev] + cal[dev + 1] * np.sin(a) + cal[dev + 2] * np.cos(a)
            + cal[dev + 3] * np.sin(a2) + cal[dev + 4] * np.cos(a2))


def process(table, meta, slot, temp, accel, mag, out, flags):
    """The per-sample mathematics for one chunk; writes `out` (9 rows) and `flags`."""
    cal = np.take(table, slot, axis=1)  # the one calibration gather per sample
    g1, g2, g3 = correct(cal, 0, temp, accel)
    t1, t2, t3 = correct(cal, TRIAD, temp, mag)

    # Orientation (docs/math.md "Angles from corrected body components").
    gravity = np.sqrt(g1 * g1 + g2 * g2 + g3 * g3)
    zenith = np.arctan2(np.hypot(g1, g2), g3)
    sighting = wrap(np.arctan2(g2, -g1), TAU)
    tilt1 = np.arctan2(g1, np.hypot(g2, g3))
    tilt2 = np.arctan2(g2, np.hypot(g1, g3))
    st, ct = np.sin(zenith), np.cos(zenith)
    sp, cp = np.sin(sighting), np.cos(sighting)
    east = -(t1 * sp + t2 * cp)
    north = (t1 * cp - t2 * sp) * ct + t3 * st
    azimuth = wrap(np.arctan2(east, north), TAU)
    heading = wrap(azimuth + sighting, TAU)
    field = np.sqrt(t1 * t1 + t2 * t2 + t3 * t3)
    cx = g2 * t3 - g3 * t2
    cy = g3 * t1 - g1 * t3
    cz = g1 * t2 - g2 * t1
    dip = np.arctan2(g1 * t1 + g2 * t2 + g3 * t3, np.sqrt(cx * cx + cy * cy + cz * cz))

    limit = meta["near_vertical_deg"] * TO_RAD
    near_top = zenith < limit
    near_bottom = zenith > math.pi - limit
    near = near_top | near_bottom
    azimuth_deg = np.where(near, np.nan, azimuth * TO_DEG)
    heading_deg = np.where(near_bottom, np.nan, heading * TO_DEG)

    # Deviation: read at the azimuth, or at the heading where only the heading exists.
    delta = deviation_deg(cal, np.where(near, heading_deg, azimuth_deg))
    out[0] = zenith * TO_DEG
    out[1] = wrap(azimuth_deg + delta, 360.0)
    out[2] = np.where(near, np.nan, sighting * TO_DEG)
    out[3] = wrap(heading_deg + delta, 360.0)
    out[4] = tilt1 * TO_DEG
    out[5] = tilt2 * TO_DEG
    out[6] = gravity
    out[7] = field
    out[8] = dip_deg = dip * TO_DEG

    # Anomaly: the field checks against the site reference.
    flags[:] = near * NEAR_VERTICAL
    flags |= (np.abs(gravity - meta["gravity"]) > meta["gravity_tolerance"]) * np.uint32(GRAVITY)
    magnetic = (np.abs(field - meta["field_nt"]) > meta["field_tolerance_nt"]) | (
        np.abs(dip_deg - meta["dip_deg"]) > meta["dip_tolerance_deg"])
    flags |= magnetic * np.uint32(ANOMALY)


def run(table, meta, slot, raw, out, flags, chunk):
    n = slot.shape[0]
    for s in range(0, n, chunk):
        e = min(s + chunk, n)
        process(table, meta, slot[s:e], raw[0, s:e], raw[1:4, s:e], raw[4:7, s:e],
                out[:, s:e], flags[s:e])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--chunk", type=int, default=1 << 14,
                    help="samples per vectorised step (cache-sized; default 16384, the fastest here)")
    args = ap.parse_args()

    d = args.dir
    meta = json.loads((d / "meta.json").read_text())
    n, channels = meta["samples"], meta["channels"]
    if meta["param_columns"] != PARAMS:
        sys.exit(f"bench_numpy.py: {PARAMS} parameters per channel expected, "
                 f"meta.json says {meta['param_columns']}")
    slot = np.fromfile(d / "slot.u32", dtype="<u4").astype(np.intp)
    raw = np.fromfile(d / "raw.f64", dtype="<f8").reshape(7, n)
    params = np.fromfile(d / "params.f64", dtype="<f8").reshape(channels, PARAMS)
    if slot.shape[0] != n or slot.max() >= channels:
        sys.exit("bench_numpy.py: slot.u32 does not match meta.json")

    table = calibration_table(params)
    out = np.empty((9, n))
    flags = np.empty(n, dtype=np.uint32)
    best = math.inf
    with np.errstate(invalid="ignore"):
        for _ in range(max(args.repeats, 1)):
            t0 = time.perf_counter()
            run(table, meta, slot, raw, out, flags, args.chunk)
            best = min(best, time.perf_counter() - t0)
    out.astype("<f8").tofile(d / "numpy_results.f64")
    flags.astype("<u4").tofile(d / "numpy_flags.u32")
    print(json.dumps({
        "numpy_samples_per_s": n / best,
        "best_s": best,
        "samples": n,
        "repeats": args.repeats,
        "chunk": args.chunk,
        "numpy": np.__version__,
    }))


if __name__ == "__main__":
    main()
