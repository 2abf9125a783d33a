#!/usr/bin/env python3
"""Golden orientation data: a second, independent implementation of docs/math.md.

The Rust model builds v_B = A3(phi) A2(theta) A3(alpha) v_fixed from explicit
matrices and recovers the angles with the atan2 formulas of docs/math.md. This script
takes another route for both directions:

Forward, with scipy.spatial.transform.Rotation. A3(x) and A2(x) are the
*transposes* of the active (right-handed) rotations Rz(x), Ry(x), so

    A3(phi) A2(theta) A3(alpha) = (Rz(alpha) Ry(theta) Rz(phi))^T.

R = Rz(alpha) Ry(theta) Rz(phi) is scipy's *intrinsic* 'ZYZ' sequence with angles
(alpha, theta, phi) (equivalently extrinsic 'zyz' with (phi, theta, alpha)); it
maps body coordinates to fixed ones. The body-frame view of a fixed vector is the
inverse (passive) application: v_B = R.apply(v_fixed, inverse=True).

Inverse, by attitude reconstruction (TRIAD) and vector geometry, not by the atan2
formulas: from the body-frame g and t build the fixed frame's axes as seen in the
body (down = g/|g|, east = down x t, north = east x down), form the body-to-fixed
matrix, and read (alpha, theta, phi) back with scipy's as_euler('ZYZ'). Zenith is
the angle between body axis 3 and down; tilts are the elevations of body axes 1
and 2 below the horizontal; dip is 90 deg minus the angle between g and t. The
geographic azimuth is the same reconstruction with the Earth rate in place of t.

Writes tests/data/golden_orientation.csv (deterministic; shortest round-trip
repr of every float). Run from anywhere: python3 scripts/golden_orientation.py
"""

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

SEED = 20240611
N_RANDOM = 2000
EARTH_RATE_DEG_PER_H = 15.041  # docs/math.md
OUT = Path(__file__).resolve().parent.parent / "tests" / "data" / "golden_orientation.csv"

# (total field nT, dip deg), latitudes deg, declinations deg, gravity magnitudes g.
FIELDS = [(50_000.0, 65.0), (49_800.0, 66.6), (25_000.0, -30.0), (60_000.0, 80.0),
          (35_000.0, 0.0), (45_000.0, -72.5)]
LATITUDES = [48.5, 0.0, -33.9, 70.0, 12.25, -80.0]
DECLINATIONS = [0.0, 7.25, -12.5, 3.0]
GRAVITIES = [1.0, 1.0, 0.99985, 1.00023]


def wrap360(x_deg):
    """Wrap to [0, 360); a value that rounds up to 360 becomes 0."""
    x = np.mod(x_deg, 360.0)
    return np.where(x >= 360.0, 0.0, x)


def angle_between(u, v):
    """Angle between row vectors u and v, well conditioned at 0 and pi."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.einsum("ij,ij->i", u, v))


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation(az_rad, zen_rad, sig_rad):
    """Body-to-fixed rotation R = Rz(alpha) Ry(theta) Rz(phi) (intrinsic ZYZ)."""
    return Rotation.from_euler("ZYZ", np.column_stack([az_rad, zen_rad, sig_rad]))


def reconstruct(g_b, ref_b):
    """TRIAD: the body-to-fixed rotation from body-frame down and a reference vector
    whose horizontal part points to the frame's north (x)."""
    down = unit(g_b)
    east = unit(np.cross(down, ref_b))
    north = np.cross(east, down)
    # Columns of the fixed-to-body matrix are the fixed axes seen in the body;
    # its rows are therefore the rows of the body-to-fixed matrix.
    body_to_fixed = np.stack([north, east, down], axis=1)
    return Rotation.from_matrix(body_to_fixed)


def inputs():
    rng = np.random.default_rng(SEED)
    n = N_RANDOM
    az = rng.uniform(0.0, 360.0, n)
    zen = rng.uniform(0.5, 179.5, n)
    sig = rng.uniform(0.0, 360.0, n)
    field = rng.integers(0, len(FIELDS), n)
    lat = rng.integers(0, len(LATITUDES), n)
    dec = rng.integers(0, len(DECLINATIONS), n)
    grav = rng.integers(0, len(GRAVITIES), n)
    rows = [(az[i], zen[i], sig[i], field[i], lat[i], dec[i], grav[i]) for i in range(n)]
    # Edge rows: the zenith limits and exactly horizontal, the azimuth/sighting wrap.
    edge_angles = [0.0, 1e-9, 1e-6, 90.0, 180.0, 270.0, 359.999999, 359.999999999]
    edge_zeniths = [0.5, 0.5000001, 0.75, 45.0, 90.0, 135.0, 179.25, 179.4999999, 179.5]
    k = 0
    for z in edge_zeniths:
        for a in edge_angles:
            for s in (edge_angles[k % len(edge_angles)], edge_angles[(k + 3) % len(edge_angles)]):
                rows.append((a, z, s, k % len(FIELDS), k % len(LATITUDES),
                             k % len(DECLINATIONS), k % len(GRAVITIES)))
                k += 1
    return rows


def main():
    rows = inputs()
    az_deg = np.array([r[0] for r in rows], dtype=float)
    zen_deg = np.array([r[1] for r in rows], dtype=float)
    sig_deg = np.array([r[2] for r in rows], dtype=float)
    field_nt = np.array([FIELDS[r[3]][0] for r in rows])
    dip_deg = np.array([FIELDS[r[3]][1] for r in rows])
    lat_deg = np.array([LATITUDES[r[4]] for r in rows])
    dec_deg = np.array([DECLINATIONS[r[5]] for r in rows])
    grav = np.array([GRAVITIES[r[6]] for r in rows])
    n = len(rows)

    az, zen, sig = np.radians(az_deg), np.radians(zen_deg), np.radians(sig_deg)
    dip, lat, dec = np.radians(dip_deg), np.radians(lat_deg), np.radians(dec_deg)

    # Fixed-frame references (docs/math.md). The magnetic azimuth is alpha; the true
    # (geographic) azimuth is alpha + D, so the Earth rate is seen through it.
    g_fixed = np.column_stack([np.zeros(n), np.zeros(n), grav])
    t_fixed = field_nt[:, None] * np.column_stack([np.cos(dip), np.zeros(n), np.sin(dip)])
    w_fixed = EARTH_RATE_DEG_PER_H * np.column_stack([np.cos(lat), np.zeros(n), -np.sin(lat)])

    r_mag = rotation(az, zen, sig)
    r_geo = rotation(az + dec, zen, sig)
    g_b = r_mag.apply(g_fixed, inverse=True)
    t_b = r_mag.apply(t_fixed, inverse=True)
    w_b = r_geo.apply(w_fixed, inverse=True)

    # Hand-derived check of the mapping: gravity in the body.
    hand = grav[:, None] * np.column_stack(
        [-np.cos(sig) * np.sin(zen), np.sin(sig) * np.sin(zen), np.cos(zen)])
    assert np.allclose(g_b, hand, rtol=0, atol=1e-15), "scipy sequence does not match 3-2-3"

    # And the spec's own matrices, A3(phi) A2(theta) A3(alpha), for every row.
    def a3(x):
        c, s = np.cos(x), np.sin(x)
        return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])

    def a2(x):
        c, s = np.cos(x), np.sin(x)
        return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])

    for i in range(n):
        m = a3(sig[i]) @ a2(zen[i]) @ a3(az[i])
        assert np.allclose(m @ t_fixed[i], t_b[i], rtol=1e-13, atol=1e-10)
        assert np.allclose(m, r_mag[i].as_matrix().T, rtol=0, atol=1e-15)

    # Recover the angles by attitude reconstruction.
    e_mag = reconstruct(g_b, t_b).as_euler("ZYZ")  # (alpha, theta, phi)
    e_geo = reconstruct(g_b, w_b).as_euler("ZYZ")  # (alpha + D, theta, phi)
    axis3 = np.tile([0.0, 0.0, 1.0], (n, 1))
    zenith = np.degrees(angle_between(axis3, g_b))  # body axis 3 against down
    azimuth = wrap360(np.degrees(e_mag[:, 0]))
    sighting = wrap360(np.degrees(e_mag[:, 2]))
    geo_azimuth = wrap360(np.degrees(e_geo[:, 0]))
    heading = wrap360(azimuth + sighting)
    # Elevation of body axes 1, 2 below the horizontal = asin(g_i/|g|), evaluated as
    # the complement of the axis's angle to down (accurate near +-90 deg too).
    tilt1 = 90.0 - np.degrees(angle_between(np.tile([1.0, 0.0, 0.0], (n, 1)), g_b))
    tilt2 = 90.0 - np.degrees(angle_between(np.tile([0.0, 1.0, 0.0], (n, 1)), g_b))
    gravity = np.linalg.norm(g_b, axis=1)
    field = np.linalg.norm(t_b, axis=1)
    dip_seen = 90.0 - np.degrees(angle_between(g_b, t_b))

    # The recovered angles must be the ones we started from.
    def close_mod360(a, b, tol):
        d = np.abs(wrap360(a - b + 180.0) - 180.0)
        return np.all(d < tol)

    assert np.allclose(zenith, zen_deg, rtol=0, atol=1e-10)
    assert np.allclose(e_mag[:, 1], zen, rtol=0, atol=1e-12)
    assert close_mod360(azimuth, az_deg, 1e-9)
    assert close_mod360(sighting, sig_deg, 1e-9)
    assert close_mod360(geo_azimuth, az_deg + dec_deg, 1e-9)
    assert np.allclose(dip_seen, dip_deg, rtol=0, atol=1e-10)
    assert np.allclose(gravity, grav, rtol=1e-14, atol=0)
    assert np.allclose(field, field_nt, rtol=1e-14, atol=0)
    assert np.allclose(np.sin(np.radians(tilt1)), g_b[:, 0] / gravity, rtol=0, atol=1e-14)
    assert np.allclose(np.sin(np.radians(tilt2)), g_b[:, 1] / gravity, rtol=0, atol=1e-14)

    columns = {
        "azimuth_deg": az_deg, "zenith_deg": zen_deg, "sighting_deg": sig_deg,
        "field_nt": field_nt, "dip_deg": dip_deg, "latitude_deg": lat_deg,
        "declination_deg": dec_deg, "gravity_g": grav,
        "g1": g_b[:, 0], "g2": g_b[:, 1], "g3": g_b[:, 2],
        "t1": t_b[:, 0], "t2": t_b[:, 1], "t3": t_b[:, 2],
        "w1": w_b[:, 0], "w2": w_b[:, 1], "w3": w_b[:, 2],
        "exp_zenith_deg": zenith, "exp_sighting_deg": sighting,
        "exp_azimuth_deg": azimuth, "exp_heading_deg": heading,
        "exp_tilt1_deg": tilt1, "exp_tilt2_deg": tilt2,
        "exp_gravity": gravity, "exp_field_nt": field, "exp_dip_deg": dip_seen,
        "exp_geo_azimuth_deg": geo_azimuth,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(OUT, "w", newline="\n") as f:
        f.write(",".join(columns) + "\n")
        for i in range(n):
            f.write(",".join(repr(float(c[i])) for c in columns.values()) + "\n")
    print(f"wrote {n} rows ({N_RANDOM} random, {n - N_RANDOM} edge) to {OUT}")


if __name__ == "__main__":
    main()
