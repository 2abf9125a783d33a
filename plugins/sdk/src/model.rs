//! The orientation model of docs/math.md: Euler-Krylov 3-2-3 rotation from the fixed frame
//! (x north, y east, z down) to the body (axes 1, 2, 3), and the angles recovered from
//! ideal body components.
//!
//! Angles are radians here; degrees only at the interfaces (files, CLI, Rerun).

use nalgebra::{Matrix3, Vector3};

/// A 3-vector in the body or a fixed frame.
pub type Vec3 = Vector3<f64>;
/// A 3x3 matrix (rotation, sensitivity).
pub type Mat3 = Matrix3<f64>;

/// Earth rotation rate, deg/h (docs/math.md).
pub const EARTH_RATE_DEG_PER_H: f64 = 15.041;

const TAU: f64 = std::f64::consts::TAU;

/// Rotation about axis 3 by `x` rad: `[[cos, sin, 0], [-sin, cos, 0], [0, 0, 1]]`.
pub fn a3(x: f64) -> Mat3 {
    let (s, c) = x.sin_cos();
    Mat3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Rotation about axis 2 by `x` rad: `[[cos, 0, -sin], [0, 1, 0], [sin, 0, cos]]`.
pub fn a2(x: f64) -> Mat3 {
    let (s, c) = x.sin_cos();
    Mat3::new(c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)
}

/// An orientation as the three Euler-Krylov angles, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orientation {
    /// alpha: rotation about the fixed vertical, from north towards east.
    pub azimuth_rad: f64,
    /// theta: inclination of body axis 3 from the downward vertical, [0, pi].
    pub zenith_rad: f64,
    /// phi: rotation about body axis 3 (toolface).
    pub sighting_rad: f64,
}

impl Orientation {
    /// From degrees (azimuth, zenith, sighting).
    pub fn from_deg(azimuth_deg: f64, zenith_deg: f64, sighting_deg: f64) -> Self {
        Self {
            azimuth_rad: azimuth_deg.to_radians(),
            zenith_rad: zenith_deg.to_radians(),
            sighting_rad: sighting_deg.to_radians(),
        }
    }

    /// The matrix that maps a fixed-frame vector into the body:
    /// `v_B = A3(phi) A2(theta) A3(alpha) v_fixed`.
    pub fn fixed_to_body(&self) -> Mat3 {
        a3(self.sighting_rad) * a2(self.zenith_rad) * a3(self.azimuth_rad)
    }

    /// A fixed-frame vector as the body sees it.
    pub fn to_body(&self, v_fixed: &Vec3) -> Vec3 {
        self.fixed_to_body() * v_fixed
    }

    /// A body vector expressed in the fixed frame (the transpose rotation).
    pub fn to_fixed(&self, v_body: &Vec3) -> Vec3 {
        self.fixed_to_body().transpose() * v_body
    }
}

/// Gravity in the fixed frame, `(0, 0, G)`; `G` in g.
pub fn gravity_fixed(gravity: f64) -> Vec3 {
    Vec3::new(0.0, 0.0, gravity)
}

/// Earth magnetic field in the magnetic fixed frame: `F (cos I, 0, sin I)`, F in nT, dip I
/// positive down.
pub fn field_fixed(field_nt: f64, dip_rad: f64) -> Vec3 {
    let (s, c) = dip_rad.sin_cos();
    Vec3::new(field_nt * c, 0.0, field_nt * s)
}

/// Earth rate in the geographic fixed frame: `15.041 deg/h (cos lat, 0, -sin lat)`.
pub fn earth_rate_fixed(latitude_rad: f64) -> Vec3 {
    let (s, c) = latitude_rad.sin_cos();
    Vec3::new(EARTH_RATE_DEG_PER_H * c, 0.0, -EARTH_RATE_DEG_PER_H * s)
}

/// Unit direction of gravity in the body for a rotary-table position: the paper's
/// `b = (-cos phi sin theta, sin phi sin theta, cos theta)`.
pub fn gravity_direction(zenith_rad: f64, sighting_rad: f64) -> Vec3 {
    let (st, ct) = zenith_rad.sin_cos();
    let (sp, cp) = sighting_rad.sin_cos();
    Vec3::new(-cp * st, sp * st, ct)
}

/// Wraps an angle into [0, 2 pi).
pub fn wrap_two_pi(x: f64) -> f64 {
    let r = x.rem_euclid(TAU);
    // rem_euclid can return TAU itself for tiny negative inputs.
    if r >= TAU { 0.0 } else { r }
}

/// Wraps an angle in degrees into [0, 360).
pub fn wrap_360(x_deg: f64) -> f64 {
    let r = x_deg.rem_euclid(360.0);
    if r >= 360.0 { 0.0 } else { r }
}

/// Wraps an angle in degrees into [-180, 180).
pub fn wrap_180(x_deg: f64) -> f64 {
    wrap_360(x_deg + 180.0) - 180.0
}

/// Zenith angle theta from body gravity components: `atan2(sqrt(g1^2 + g2^2), g3)`, [0, pi].
pub fn zenith_rad(g: &Vec3) -> f64 {
    g[0].hypot(g[1]).atan2(g[2])
}

/// Sighting angle phi from body gravity components: `atan2(g2, -g1)`, [0, 2 pi).
pub fn sighting_rad(g: &Vec3) -> f64 {
    wrap_two_pi(g[1].atan2(-g[0]))
}

/// Azimuth alpha of the fixed frame's x axis, from body components `t` of a reference
/// vector that lies in the fixed x-z plane (the magnetic field for magnetic azimuth, the
/// Earth rate for geographic azimuth), given theta and phi. [0, 2 pi).
///
/// `atan2(-(t1 sin phi + t2 cos phi), (t1 cos phi - t2 sin phi) cos theta + t3 sin theta)`.
/// The paper prints `cos phi sin theta` in the first term of the denominator; the rotation
/// model gives `cos phi cos theta` (the denominator is the north component `F cos I cos
/// alpha`). See docs/math.md and the test `paper_misprint_gives_wrong_azimuth`.
pub fn azimuth_rad(t: &Vec3, zenith_rad: f64, sighting_rad: f64) -> f64 {
    let (st, ct) = zenith_rad.sin_cos();
    let (sp, cp) = sighting_rad.sin_cos();
    let east = -(t[0] * sp + t[1] * cp);
    let north = (t[0] * cp - t[1] * sp) * ct + t[2] * st;
    wrap_two_pi(east.atan2(north))
}

/// Biaxial tilt: `(asin(g1/|g|), asin(g2/|g|))`, radians. Positive when the axis points
/// below the horizontal (towards gravity). Computed as the equal `atan2(g1, hypot(g2, g3))`:
/// asin near +-1 rounds to about 1e-6 deg; atan2 keeps full precision everywhere.
pub fn tilt_rad(g: &Vec3) -> (f64, f64) {
    (g[0].atan2(g[1].hypot(g[2])), g[1].atan2(g[0].hypot(g[2])))
}

/// The ideal gravity vector two tilt angles imply (a tilt-only sensor, docs/math.md,
/// "Tilt-only sensors"): `g = (sin t1, sin t2, sqrt(1 - sin^2 t1 - sin^2 t2))`, in g, axis 3
/// pointing down (towards gravity), so that `tilt_rad(g)` gives the tilts back. `None`
/// when the angles imply no such vector (`sin^2 t1 + sin^2 t2 > 1`) or are not finite.
pub fn gravity_of_tilts(tilt1_rad: f64, tilt2_rad: f64) -> Option<[f64; 3]> {
    let (s1, s2) = (tilt1_rad.sin(), tilt2_rad.sin());
    let rest = 1.0 - s1 * s1 - s2 * s2;
    (rest >= 0.0).then(|| [s1, s2, rest.sqrt()])
}

/// Tilt as a slope in mm/m (`1000 tan(tilt)`), the unit structural monitoring reports.
pub fn tilt_mm_per_m(tilt_rad: f64) -> f64 {
    1000.0 * tilt_rad.tan()
}

/// Dip seen by the sensor: `asin((g . t) / (|g| |t|))`, radians, positive down. Computed as
/// the equal `atan2(g . t, |g x t|)`, which keeps full precision near +-90 deg.
pub fn dip_rad(g: &Vec3, t: &Vec3) -> f64 {
    g.dot(t).atan2(g.cross(t).norm())
}

/// Every angle and quality figure of one sample, radians where an angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Angles {
    pub zenith_rad: f64,
    pub sighting_rad: f64,
    /// `None` without a reference vector (no magnetometer).
    pub azimuth_rad: Option<f64>,
    /// `alpha + phi`, [0, 2 pi); `None` without a reference vector.
    pub heading_rad: Option<f64>,
    pub tilt1_rad: f64,
    pub tilt2_rad: f64,
    /// |g| in the accelerometer's unit (g).
    pub gravity: f64,
    /// |t| in the magnetometer's unit (nT).
    pub field: Option<f64>,
    pub dip_rad: Option<f64>,
}

/// All angles from ideal body components (gravity `g`, optional field `t`).
pub fn angles(g: &Vec3, t: Option<&Vec3>) -> Angles {
    let zenith = zenith_rad(g);
    let sighting = sighting_rad(g);
    let (tilt1, tilt2) = tilt_rad(g);
    let azimuth = t.map(|t| azimuth_rad(t, zenith, sighting));
    Angles {
        zenith_rad: zenith,
        sighting_rad: sighting,
        azimuth_rad: azimuth,
        heading_rad: azimuth.map(|a| wrap_two_pi(a + sighting)),
        tilt1_rad: tilt1,
        tilt2_rad: tilt2,
        gravity: g.norm(),
        field: t.map(|t| t.norm()),
        dip_rad: t.map(|t| dip_rad(g, t)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    fn angle_close(a: f64, b: f64, tol: f64) -> bool {
        let d = wrap_two_pi(a - b);
        d <= tol || TAU - d <= tol
    }

    #[test]
    fn rotation_is_orthonormal() {
        let r = Orientation::from_deg(37.0, 81.0, 203.0).fixed_to_body();
        assert!((r * r.transpose() - Mat3::identity()).norm() < 1e-15);
        assert!(close(r.determinant(), 1.0, 1e-15));
    }

    #[test]
    fn gravity_direction_matches_rotation_model() {
        for &(z, s) in &[(10.0, 20.0), (95.0, 300.0), (170.0, 1.0)] {
            let o = Orientation::from_deg(123.0, z, s);
            let g = o.to_body(&gravity_fixed(1.0));
            let b = gravity_direction(o.zenith_rad, o.sighting_rad);
            assert!((g - b).norm() < 1e-15, "{g} vs {b}");
        }
    }

    #[test]
    fn angles_round_trip_on_a_grid() {
        let dip = 66.31_f64.to_radians();
        for az in (0..360).step_by(17) {
            for ze in [0.7, 5.0, 45.0, 89.0, 90.0, 91.0, 135.0, 179.3] {
                for si in (0..360).step_by(23) {
                    let o = Orientation::from_deg(az as f64, ze, si as f64);
                    let g = o.to_body(&gravity_fixed(1.0));
                    let t = o.to_body(&field_fixed(50_000.0, dip));
                    let a = angles(&g, Some(&t));
                    assert!(close(a.zenith_rad, o.zenith_rad, 1e-12));
                    assert!(angle_close(a.sighting_rad, o.sighting_rad, 1e-12));
                    assert!(angle_close(a.azimuth_rad.unwrap(), o.azimuth_rad, 1e-10));
                    assert!(close(a.dip_rad.unwrap(), dip, 1e-12));
                    assert!(close(a.field.unwrap(), 50_000.0, 1e-9));
                }
            }
        }
    }

    /// The paper's printed denominator, `(t1 cos phi sin theta - t2 sin phi cos theta + t3 sin
    /// theta)`, kept only to show it is wrong.
    fn azimuth_as_printed(t: &Vec3, zenith: f64, sighting: f64) -> f64 {
        let (st, ct) = zenith.sin_cos();
        let (sp, cp) = sighting.sin_cos();
        let east = -(t[0] * sp + t[1] * cp);
        let north = t[0] * cp * st - t[1] * sp * ct + t[2] * st;
        wrap_two_pi(east.atan2(north))
    }

    #[test]
    fn paper_misprint_gives_wrong_azimuth() {
        let dip = 66.31_f64.to_radians();
        let o = Orientation::from_deg(40.0, 30.0, 70.0);
        let t = o.to_body(&field_fixed(50_000.0, dip));
        let printed = azimuth_as_printed(&t, o.zenith_rad, o.sighting_rad);
        let ours = azimuth_rad(&t, o.zenith_rad, o.sighting_rad);
        assert!(angle_close(ours, o.azimuth_rad, 1e-12));
        // The printed form misses by degrees here, not by rounding.
        assert!(!angle_close(printed, o.azimuth_rad, 1.0_f64.to_radians()));
    }

    #[test]
    fn heading_is_finite_and_right_at_the_vertical() {
        let dip = 66.31_f64.to_radians();
        for &(az, si) in &[(10.0, 20.0), (200.0, 300.0)] {
            for ze in [0.0, 1e-9, 1e-4, 0.3] {
                let o = Orientation::from_deg(az, ze, si);
                let g = o.to_body(&gravity_fixed(1.0));
                let t = o.to_body(&field_fixed(50_000.0, dip));
                let a = angles(&g, Some(&t));
                let h = a.heading_rad.unwrap();
                assert!(h.is_finite());
                // Exactly at theta = 0 only alpha + phi is defined; it must still be right.
                assert!(
                    angle_close(h, (az + si).to_radians(), 1e-6),
                    "heading {} at zenith {ze}",
                    h.to_degrees()
                );
            }
        }
    }

    #[test]
    fn tilts_round_trip_through_their_gravity_vector() {
        let mut worst: f64 = 0.0;
        for i in -40..=40 {
            for j in -40..=40 {
                let (t1, t2) = (i as f64 * 1.1, j as f64 * 1.1);
                let g = gravity_of_tilts(t1.to_radians(), t2.to_radians()).unwrap();
                let n = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
                assert!((n - 1.0).abs() < 1e-15, "|g| = {n}");
                let (b1, b2) = tilt_rad(&Vec3::from(g));
                worst = worst
                    .max((b1.to_degrees() - t1).abs())
                    .max((b2.to_degrees() - t2).abs());
            }
        }
        assert!(worst < 1e-12, "worst {worst} deg");
        // 60 and 60 degrees: sin^2 + sin^2 = 1.5, no gravity vector has them.
        assert!(gravity_of_tilts(60f64.to_radians(), 60f64.to_radians()).is_none());
        assert!(gravity_of_tilts(f64::NAN, 0.0).is_none());
    }

    #[test]
    fn tilt_and_mm_per_m() {
        // Body axis 1 pointing 1 mrad below the horizontal: g1 = sin(1 mrad).
        let g = Vec3::new(1e-3_f64.sin(), 0.0, 1e-3_f64.cos());
        let (t1, t2) = tilt_rad(&g);
        assert!(close(t1, 1e-3, 1e-15));
        assert!(close(t2, 0.0, 1e-15));
        assert!(close(tilt_mm_per_m(t1), 1000.0 * 1e-3_f64.tan(), 1e-12));
    }

    #[test]
    fn wraps() {
        assert_eq!(wrap_360(-1e-20), 0.0);
        assert_eq!(wrap_360(360.0), 0.0);
        assert!(close(wrap_180(190.0), -170.0, 1e-12));
        assert!(wrap_two_pi(-1e-300) < TAU);
    }
}
