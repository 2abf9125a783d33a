"""A synthetic structure for the monitoring tests (tests/integration/monitoring.rs), written
as raw samples of ideal sensors (raw = g and nT in the body frame), quantised and noisy.

Four channels, a sample every 10 s over four days:
  1: still, then from day 1.0 a settlement ramp of 0.8 mm/m a day on tilt1 until day 2.5
     (1.2 mm/m), still after; its sensor is swapped at day 3.0 when --swap is given (the
     new sensor sits 0.3 deg off the old one's reading, rows after the swap are written to
     a second file);
  2: a step of 1.5 mm/m on tilt2 at day 1.5, back at day 2.5;
  3: a daily thermal cycle: tilt1 follows temperature by 0.05 mm/m per C (+-0.4 mm/m);
  4: quiet, with single-sample spikes every 3 hours, a crane standing by it for 20 minutes
     at day 2.0 (150, -100, 200 nT), and no rows at all for 2 hours from day 3.2.
Noise: 5 micro-g and 5 nT per axis, quantised to 1 micro-g and 1 nT.

Usage: monitoring_structure.py OUT.csv [--swap OUT_AFTER.csv] [--days N] [--truth TRUTH.csv]
"""

import math
import sys

import numpy as np

DT_S = 10.0
DAY_S = 86400.0
FIELD_NT = 50000.0
DIP_DEG = 65.0
ACCEL_NOISE_G = 5e-6
ACCEL_QUANTUM_G = 1e-6
MAG_NOISE_NT = 5.0
MAG_QUANTUM_NT = 1.0
SWAP_DAY = 3.0
SWAP_OFFSET_DEG = 0.3


def mm_per_m_to_deg(x):
    return np.degrees(np.arctan(np.asarray(x) / 1000.0))


def temperature_c(t):
    return 15.0 + 8.0 * np.sin(2.0 * math.pi * t / DAY_S)


def true_tilts_deg(channel, t):
    """Tilt1, tilt2 of the structure at the channel, degrees (before any sensor offset)."""
    base = {1: (0.20, -0.10), 2: (-0.35, 0.15), 3: (0.05, 0.40), 4: (0.10, 0.10)}[channel]
    t1 = np.full_like(t, base[0])
    t2 = np.full_like(t, base[1])
    day = t / DAY_S
    if channel == 1:
        ramp = np.clip(day - 1.0, 0.0, 1.5) * 0.8
        t1 = t1 + mm_per_m_to_deg(ramp)
    elif channel == 2:
        step = np.where((day >= 1.5) & (day < 2.5), 1.5, 0.0)
        t2 = t2 + mm_per_m_to_deg(step)
    elif channel == 3:
        t1 = t1 + mm_per_m_to_deg(0.05 * (temperature_c(t) - 15.0))
    return t1, t2


def body_vectors(t1_deg, t2_deg, extra_fixed_nt=None):
    """Gravity (g) and field (nT) in the body frame of a sensor with these tilts, heading 0."""
    s1 = np.sin(np.radians(t1_deg))
    s2 = np.sin(np.radians(t2_deg))
    g = np.stack([s1, s2, np.sqrt(1.0 - s1 * s1 - s2 * s2)], axis=-1)
    # Fixed-frame axes seen in the body: down is g; north is body x made horizontal.
    x = np.zeros_like(g)
    x[..., 0] = 1.0
    north = x - (np.sum(x * g, axis=-1, keepdims=True)) * g
    north /= np.linalg.norm(north, axis=-1, keepdims=True)
    east = np.cross(g, north)
    dip = math.radians(DIP_DEG)
    fn, fe, fd = FIELD_NT * math.cos(dip), 0.0, FIELD_NT * math.sin(dip)
    if extra_fixed_nt is not None:
        fn = fn + extra_fixed_nt[:, 0:1]
        fe = fe + extra_fixed_nt[:, 1:2]
        fd = fd + extra_fixed_nt[:, 2:3]
    m = fn * north + fe * east + fd * g
    return g, m


def quantise(v, q):
    return np.round(v / q) * q


def main():
    args = sys.argv[1:]
    out = args[0]
    swap_out = args[args.index("--swap") + 1] if "--swap" in args else None
    days = float(args[args.index("--days") + 1]) if "--days" in args else 4.0
    truth_out = args[args.index("--truth") + 1] if "--truth" in args else None
    rng = np.random.default_rng(20261216)
    t = np.arange(0.0, days * DAY_S, DT_S)
    rows_before = []
    rows_after = []
    truth = []
    for channel in (1, 2, 3, 4):
        t1, t2 = true_tilts_deg(channel, t)
        keep = np.ones_like(t, dtype=bool)
        sensor_t1 = t1.copy()
        if channel == 1 and swap_out:
            # The new sensor reads 0.3 deg more on tilt1 (mounted differently).
            sensor_t1 = np.where(t >= SWAP_DAY * DAY_S, t1 + SWAP_OFFSET_DEG, t1)
        extra = np.zeros((len(t), 3))
        if channel == 4:
            crane = (t >= 2.0 * DAY_S) & (t < 2.0 * DAY_S + 1200.0)
            extra[crane] = [150.0, -100.0, 200.0]
            keep &= ~((t >= 3.2 * DAY_S) & (t < 3.2 * DAY_S + 7200.0))
        g, m = body_vectors(sensor_t1, t2, extra)
        g = g + rng.normal(0.0, ACCEL_NOISE_G, g.shape)
        m = m + rng.normal(0.0, MAG_NOISE_NT, m.shape)
        if channel == 4:
            spikes = (np.arange(len(t)) % 1080) == 500
            g[spikes, 0] += 0.01
        g = quantise(g, ACCEL_QUANTUM_G)
        m = quantise(m, MAG_QUANTUM_NT)
        temp = np.round(temperature_c(t), 2)
        for k in np.nonzero(keep)[0]:
            row = "%d,%r,%r,%r,%r,%r,%r,%r,%r" % (
                channel, float(t[k]), float(g[k, 0]), float(g[k, 1]), float(g[k, 2]),
                float(m[k, 0]), float(m[k, 1]), float(m[k, 2]), float(temp[k]))
            if swap_out and channel == 1 and t[k] >= SWAP_DAY * DAY_S:
                rows_after.append((t[k], channel, row))
            else:
                rows_before.append((t[k], channel, row))
        for k in range(0, len(t)):
            truth.append("%d,%r,%r,%r" % (channel, float(t[k]), float(t1[k]), float(t2[k])))
    header = "channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n"
    for path, rows in ((out, rows_before), (swap_out, rows_after)):
        if path is None:
            continue
        rows.sort(key=lambda r: (r[0], r[1]))
        with open(path, "w") as f:
            f.write(header)
            f.write("\n".join(r[2] for r in rows))
            f.write("\n")
    if truth_out:
        with open(truth_out, "w") as f:
            f.write("channel,t_s,tilt1_deg,tilt2_deg\n")
            f.write("\n".join(truth))
            f.write("\n")


if __name__ == "__main__":
    main()
