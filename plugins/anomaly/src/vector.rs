//! The field vector in the fixed frame, the anomaly vector and the corrected azimuth,
//! derived from the rotation model of `inclino_sdk::model` (docs/math.md, "Frames and angles").
//!
//! With `v_B = A3(phi) A2(theta) A3(alpha) v_fixed`, the body field `t_B` *levelled* by the
//! accelerometer's theta and phi is `h = A2(theta)^T A3(phi)^T t_B`; it is the fixed-frame
//! field turned about the vertical by the (unknown) azimuth: `t_fixed = A3(alpha)^T h`, so
//!
//! - `t_fixed(alpha) = (cos a h1 - sin a h2, sin a h1 + cos a h2, h3)` (north, east, down);
//! - the magnetic azimuth is the alpha that leaves no east component:
//!   `alpha_m = atan2(-h2, h1)` (the azimuth formula of docs/math.md: `h1` is its denominator,
//!   `-h2` its numerator);
//! - removing a known anomaly `dT` (fixed frame) means finding the alpha for which
//!   `t_fixed(alpha) - dT` has no east component: `r sin(alpha - alpha_m) = dT_E` with
//!   `r = hypot(h1, h2)` the horizontal field the sensor sees. So
//!   `alpha = alpha_m + asin(dT_E / r)`, the branch whose corrected north component
//!   `sqrt(r^2 - dT_E^2) - dT_N` is positive. Only the east component of `dT` moves the
//!   azimuth: the north and down components lie in the magnetic meridian plane.
//!
//! docs/math.md gives the fixed-point iteration (`alpha_{k+1} = azimuth(t_B - C(alpha_k)
//! dT)`); their fixed point satisfies exactly the equation above, so the stage uses the
//! closed form and the tests hold it to the iteration and to the rotation model.

/// Sines and cosines of the zenith theta and the sighting phi, from body gravity without
/// trigonometric functions: `theta = atan2(hypot(g1, g2), g3)`, `phi = atan2(g2, -g1)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Level {
    pub sin_theta: f64,
    pub cos_theta: f64,
    pub sin_phi: f64,
    pub cos_phi: f64,
}

impl Level {
    /// `None` when gravity is not finite, zero, or exactly vertical (phi undefined).
    pub fn from_gravity(g: [f64; 3]) -> Option<Level> {
        let horizontal = g[0].hypot(g[1]);
        let norm = horizontal.hypot(g[2]);
        if !(norm.is_finite() && norm > 0.0 && horizontal > 0.0) {
            return None;
        }
        Some(Level {
            sin_theta: horizontal / norm,
            cos_theta: g[2] / norm,
            sin_phi: g[1] / horizontal,
            cos_phi: -g[0] / horizontal,
        })
    }

    /// `h = A2(theta)^T A3(phi)^T t`: the body field in the frame that differs from the
    /// fixed one only by the azimuth.
    pub fn levelled(&self, t: [f64; 3]) -> [f64; 3] {
        let (st, ct, sp, cp) = (self.sin_theta, self.cos_theta, self.sin_phi, self.cos_phi);
        let u1 = cp * t[0] - sp * t[1];
        let u2 = sp * t[0] + cp * t[1];
        [ct * u1 + st * t[2], u2, -st * u1 + ct * t[2]]
    }
}

/// `A3(alpha)^T h` for `alpha` given by its sine and cosine: the fixed-frame vector (north,
/// east, down) of a levelled vector when the sensor's azimuth is alpha.
#[inline]
pub fn to_fixed(h: [f64; 3], sin_alpha: f64, cos_alpha: f64) -> [f64; 3] {
    [
        cos_alpha * h[0] - sin_alpha * h[1],
        sin_alpha * h[0] + cos_alpha * h[1],
        h[2],
    ]
}

/// `A3(eps) v`: a fixed-frame vector seen from a frame turned by `eps` about the vertical
/// (from north towards east).
#[inline]
pub fn turn(v: [f64; 3], sin_eps: f64, cos_eps: f64) -> [f64; 3] {
    [
        cos_eps * v[0] + sin_eps * v[1],
        -sin_eps * v[0] + cos_eps * v[1],
        v[2],
    ]
}

/// The magnetic azimuth of a levelled field, radians in (-pi, pi].
pub fn magnetic_azimuth(h: [f64; 3]) -> f64 {
    (-h[1]).atan2(h[0])
}

/// The corrected field after removing `dt` (fixed frame) at the corrected azimuth, and the
/// azimuth correction `alpha - alpha_m` (radians) that puts it in the meridian plane. `None`
/// when no azimuth removes the anomaly's east component (|dT_E| at least the horizontal
/// field) or the corrected field would point south (an anomaly larger than the Earth's
/// horizontal field).
pub fn remove_anomaly(h: [f64; 3], dt: [f64; 3]) -> Option<Corrected> {
    let r = h[0].hypot(h[1]);
    let s = dt[1] / r;
    // NaN (no horizontal field, an absent component) fails both tests.
    if s.is_nan() || s.abs() >= 1.0 {
        return None;
    }
    let north = r * (1.0 - s * s).sqrt() - dt[0];
    if north.is_nan() || north <= 0.0 {
        return None;
    }
    Some(Corrected {
        correction_rad: s.asin(),
        north,
        down: h[2] - dt[2],
    })
}

/// What `remove_anomaly` gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corrected {
    /// Add to the magnetic azimuth.
    pub correction_rad: f64,
    /// The corrected field's north and down components (its east one is zero), nT.
    pub north: f64,
    pub down: f64,
}

impl Corrected {
    /// |T| of the corrected field.
    pub fn field(&self) -> f64 {
        self.north.hypot(self.down)
    }

    /// Dip of the corrected field, radians.
    pub fn dip_rad(&self) -> f64 {
        self.down.atan2(self.north)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{self, Orientation, Vec3, wrap_two_pi};

    fn angle_diff(a: f64, b: f64) -> f64 {
        let d = wrap_two_pi(a - b);
        d.min(std::f64::consts::TAU - d)
    }

    fn body(o: &Orientation, v: [f64; 3]) -> [f64; 3] {
        let b = o.to_body(&Vec3::from(v));
        [b[0], b[1], b[2]]
    }

    #[test]
    fn levelled_field_is_the_fixed_one_turned_by_the_azimuth() {
        let t_fixed = [20_000.0, 0.0, 46_000.0];
        for &(az, ze, si) in &[
            (37.0, 81.0, 203.0),
            (300.0, 12.0, 5.0),
            (150.0, 170.0, 90.0),
        ] {
            let o = Orientation::from_deg(az, ze, si);
            let g = body(&o, [0.0, 0.0, 1.0]);
            let t = body(&o, t_fixed);
            let level = Level::from_gravity(g).unwrap();
            let h = level.levelled(t);
            let (s, c) = o.azimuth_rad.sin_cos();
            let back = to_fixed(h, s, c);
            for k in 0..3 {
                assert!((back[k] - t_fixed[k]).abs() < 1e-8, "{back:?}");
            }
            // The azimuth formula of the SDK reads the same alpha off h.
            let sdk = model::azimuth_rad(&Vec3::from(t), o.zenith_rad, o.sighting_rad);
            assert!(angle_diff(magnetic_azimuth(h), sdk) < 1e-12);
            assert!(angle_diff(sdk, o.azimuth_rad) < 1e-12);
        }
    }

    /// The closed form against the fixed-point iteration (docs/math.md) and against the truth: a
    /// body field made by the rotation model from `T + dT` at a known azimuth.
    #[test]
    fn closed_form_equals_the_fixed_point_and_recovers_the_azimuth() {
        let t_earth = model::field_fixed(50_945.0, 66.31_f64.to_radians());
        let anomalies = [
            [300.0, -800.0, 150.0],
            [-2000.0, 1500.0, -900.0],
            [0.0, 3000.0, 0.0],
            [50.0, -40.0, 30.0],
        ];
        for (n, dt) in anomalies.iter().enumerate() {
            for &(az, ze, si) in &[
                (10.0, 90.0, 40.0),
                (222.0, 35.0, 300.0),
                (359.0, 140.0, 0.5),
            ] {
                let o = Orientation::from_deg(az, ze, si);
                let total = [t_earth[0] + dt[0], t_earth[1] + dt[1], t_earth[2] + dt[2]];
                let g = body(&o, [0.0, 0.0, 1.0]);
                let t = body(&o, total);
                let level = Level::from_gravity(g).unwrap();
                let h = level.levelled(t);
                let measured = magnetic_azimuth(h);
                let c = remove_anomaly(h, *dt).unwrap();
                let closed = measured + c.correction_rad;
                assert!(
                    angle_diff(closed, o.azimuth_rad) < 1e-10,
                    "anomaly {n}: {} vs {az}",
                    closed.to_degrees()
                );
                // The corrected field is the Earth's.
                assert!((c.field() - 50_945.0).abs() < 1e-6);
                assert!((c.dip_rad() - 66.31_f64.to_radians()).abs() < 1e-12);
                // Fixed point: remove C(alpha_k) dT in the body, recompute the azimuth.
                let mut alpha = measured;
                for _ in 0..60 {
                    let ok = Orientation {
                        azimuth_rad: alpha,
                        zenith_rad: o.zenith_rad,
                        sighting_rad: o.sighting_rad,
                    };
                    let dt_body = ok.to_body(&Vec3::from(*dt));
                    let corrected = Vec3::from(t) - dt_body;
                    alpha = model::azimuth_rad(&corrected, o.zenith_rad, o.sighting_rad);
                }
                assert!(angle_diff(alpha, closed) < 1e-10, "fixed point disagrees");
                // And the uncorrected azimuth is off by the anomaly's declination.
                let expected = dt[1].atan2(t_earth[0] + dt[0]);
                assert!(angle_diff(o.azimuth_rad - measured, expected) < 1e-10);
            }
        }
    }

    #[test]
    fn anomaly_beyond_the_horizontal_field_is_not_corrected() {
        let h = [20_000.0, 0.0, 46_000.0];
        assert!(remove_anomaly(h, [0.0, 25_000.0, 0.0]).is_none());
        assert!(remove_anomaly(h, [21_000.0, 0.0, 0.0]).is_none());
        assert!(remove_anomaly(h, [0.0, 0.0, 0.0]).is_some());
    }

    #[test]
    fn level_is_undefined_only_at_the_exact_vertical() {
        assert!(Level::from_gravity([0.0, 0.0, 1.0]).is_none());
        assert!(Level::from_gravity([f64::NAN, 0.0, 1.0]).is_none());
        assert!(Level::from_gravity([1e-9, 0.0, 1.0]).is_some());
    }
}
