#!/usr/bin/env python3
"""A 500-channel monitoring site for the Rerun overview's screenshot (docs/rerun-monitoring.md).

Writes into OUT_DIR a site file (site.toml: 500 channels on a 25 x 20 grid, 4 m apart, in
five groups "zone A".."zone E", a `movement` stage, one tilt alarm rule, a csv source), an
ideal sensor and the raw samples (raw.csv) of one day, a scan every 120 s from
2026-12-01 00:00 UTC, with the monitoring tests' sensor noise (5 micro-g per axis,
quantised to 1 micro-g; tests/integration/monitoring_structure.py):

  - a settlement trough from hour 8 to hour 22 around channel 189 (x 36 m, y 32 m): each
    sensor tilts toward its centre by 2.6 mm/m x exp(-(d / 7 m)^2) at the end (the centre
    reaches action, its neighbours alarm and alert);
  - channel 12 creeps to 0.42 mm/m (near its alert threshold, still normal);
  - channels 77 and 403 stop giving samples at hour 20 (no data after 30 minutes);
  - every other channel is quiet.

Usage: monitoring_site.py OUT_DIR [--speed 1000]
Then: inclino baseline over the first 6 hours and inclino run --rrd (docs/rerun-monitoring.md).
"""

import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "integration"))
from monitoring_structure import ACCEL_NOISE_G, ACCEL_QUANTUM_G, MAG_QUANTUM_NT, body_vectors, quantise  # noqa: E402

START_S = 1_796_083_200.0  # 2026-12-01 00:00:00 UTC
DT_S = 120.0
HOURS = 24.0
ROWS, COLS, SPACING_M = 25, 20, 4.0
ZONES = "ABCDE"
CENTRE_M = (36.0, 32.0)
TROUGH_MM_PER_M, TROUGH_WIDTH_M = 2.6, 7.0
TROUGH_HOURS = (8.0, 22.0)
CREEP_CHANNEL, CREEP_MM_PER_M = 12, 0.42
SILENT = {77: 20.0, 403: 20.0}


def mm_per_m_to_deg(x):
    return np.degrees(np.arctan(np.asarray(x) / 1000.0))


def channels():
    """(id, x north m, y east m, zone) in site order."""
    out = []
    for r in range(ROWS):
        for c in range(COLS):
            out.append((r * COLS + c + 1, r * SPACING_M, c * SPACING_M, ZONES[c // 4]))
    return out


def site_toml(speed, detail):
    lines = [
        "# A 500-channel foundation raft for the Rerun overview (scripts/monitoring_site.py).",
        "[site]",
        'name = "raft-500"',
        'baseline = "baseline.toml"',
        "[site.reference]",
        "field_nt = 50000.0",
        "dip_deg = 65.0",
        "",
    ]
    for cid, x, y, zone in channels():
        lines += [
            "[[channels]]",
            f"id = {cid}",
            'sensor = "sensors/RAFT.toml"',
            f"position_m = [{x}, {y}, 0.0]",
            f'group = "zone {zone}"',
            "",
        ]
    lines += [
        "[[stages]]",
        'type = "health"',
        "stuck_samples = 0         # quiet, quantised channels repeat readings",
        "spike_sigmas = 20.0",
        "",
        "[[stages]]",
        'type = "orientation"',
        "",
        "[[stages]]",
        'type = "movement"',
        "smoothing_samples = 15    # 30 minutes at a scan every 2 minutes",
        "no_data_s = 1800",
        "",
        "[[alarms]]",
        'channels = "all"',
        'quantity = "tilt"',
        'unit = "mm_per_m"',
        "levels = { alert = 0.5, alarm = 1.0, action = 2.0 }",
        "persistence_s = 1800",
        "hysteresis = 0.1",
        "",
        "[source]",
        'type = "csv"',
        'path = "raw.csv"',
        f"speed = {speed}",
        "",
        "[rerun]",
        "structure_rate_hz = 0.0016666666666666668   # the state every 10 minutes of data",
        f"detail_channels = [{detail}]",
        "",
    ]
    return "\n".join(lines)


def main():
    args = sys.argv[1:]
    out = args[0]
    speed = args[args.index("--speed") + 1] if "--speed" in args else "1000"
    os.makedirs(os.path.join(out, "sensors"), exist_ok=True)
    with open(os.path.join(out, "sensors", "RAFT.toml"), "w") as f:
        f.write('# An ideal triad pair (raw = g and nT in the body frame).\nserial = "RAFT"\n[accelerometer]\n[magnetometer]\n')
    centre = min(channels(), key=lambda c: math.hypot(c[1] - CENTRE_M[0], c[2] - CENTRE_M[1]))[0]
    with open(os.path.join(out, "site.toml"), "w") as f:
        f.write(site_toml(speed, centre))
    rng = np.random.default_rng(20261217)
    t = np.arange(0.0, HOURS * 3600.0, DT_S)
    ramp = np.clip((t / 3600.0 - TROUGH_HOURS[0]) / (TROUGH_HOURS[1] - TROUGH_HOURS[0]), 0.0, 1.0)
    columns = []
    for cid, x, y, _ in channels():
        base = rng.uniform(-0.3, 0.3, 2)
        dx, dy = CENTRE_M[0] - x, CENTRE_M[1] - y
        d = math.hypot(dx, dy)
        m = TROUGH_MM_PER_M * math.exp(-((d / TROUGH_WIDTH_M) ** 2)) * ramp
        ux, uy = (dx / d, dy / d) if d > 0 else (1.0, 0.0)
        t1 = base[0] + mm_per_m_to_deg(m * ux)
        t2 = base[1] + mm_per_m_to_deg(m * uy)
        if cid == CREEP_CHANNEL:
            t1 = t1 + mm_per_m_to_deg(CREEP_MM_PER_M * t / t[-1])
        g, mag = body_vectors(t1, t2)
        g = quantise(g + rng.normal(0.0, ACCEL_NOISE_G, g.shape), ACCEL_QUANTUM_G)
        mag = quantise(mag + rng.normal(0.0, 5.0, mag.shape), MAG_QUANTUM_NT)
        keep = t < SILENT.get(cid, HOURS) * 3600.0
        columns.append((cid, keep, g, mag))
    temp = np.round(12.0 + 2.0 * np.sin(2.0 * math.pi * t / 86400.0), 2)
    with open(os.path.join(out, "raw.csv"), "w") as f:
        f.write("channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n")
        for k in range(len(t)):
            ts = START_S + t[k]
            for cid, keep, g, mag in columns:
                if keep[k]:
                    f.write(
                        "%d,%.1f,%.6f,%.6f,%.6f,%.0f,%.0f,%.0f,%.2f\n"
                        % (cid, ts, g[k, 0], g[k, 1], g[k, 2], mag[k, 0], mag[k, 1], mag[k, 2], temp[k])
                    )
    print(f"{out}: 500 channels, {len(t)} scans; trough centre ch {centre}")


if __name__ == "__main__":
    main()
