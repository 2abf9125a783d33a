//! The angle computation over columns, four samples at a time (`wide::f64x4`), with the
//! same mathematics as `inclino_sdk::model::angles` (the scalar reference): six atan2,
//! and sin/cos of theta and phi taken from the components themselves rather than from the
//! angles (`cos theta = g3/|g|`, `cos phi = -g1/sqrt(g1^2 + g2^2)`, ...), which is exact
//! algebra and saves two sin_cos per sample. The transcendental functions dominate this
//! work; wide's atan2 (Cephes/VCL polynomial) stays within a few 1e-16 rad of libm.
//!
//! Lanes whose inputs are NaN give NaN; the stage decides flags afterwards, per sample.

use wide::f64x4;

const TAU: f64 = std::f64::consts::TAU;

/// Inputs of one chunk: body gravity (g) and field (t) components.
pub struct Lanes {
    pub g: [f64x4; 3],
    pub t: [f64x4; 3],
}

/// Outputs of one chunk, radians (angles) or the inputs' units (norms).
pub struct AngleLanes {
    pub zenith: f64x4,
    pub sighting: f64x4,
    pub azimuth: f64x4,
    pub heading: f64x4,
    pub tilt1: f64x4,
    pub tilt2: f64x4,
    pub gravity: f64x4,
    pub field: f64x4,
    pub dip: f64x4,
}

#[inline(always)]
fn wrap_two_pi(x: f64x4) -> f64x4 {
    let tau = f64x4::splat(TAU);
    let y = x.simd_lt(f64x4::ZERO).select(x + tau, x);
    // x + tau can round to tau itself for tiny negative x.
    y.simd_ge(tau).select(y - tau, y)
}

/// Geographic or magnetic azimuth from reference-vector components `t`, given the sines
/// and cosines of theta and phi.
#[inline(always)]
pub fn azimuth(
    t: &[f64x4; 3],
    sin_theta: f64x4,
    cos_theta: f64x4,
    sin_phi: f64x4,
    cos_phi: f64x4,
) -> f64x4 {
    let east = -(t[0] * sin_phi + t[1] * cos_phi);
    let north = (t[0] * cos_phi - t[1] * sin_phi) * cos_theta + t[2] * sin_theta;
    wrap_two_pi(east.atan2(north))
}

/// sin and cos of theta and phi from gravity components.
#[inline(always)]
pub fn theta_phi_sin_cos(g: &[f64x4; 3]) -> (f64x4, f64x4, f64x4, f64x4, f64x4, f64x4) {
    let horizontal = (g[0] * g[0] + g[1] * g[1]).sqrt();
    let norm = (horizontal * horizontal + g[2] * g[2]).sqrt();
    let sin_theta = horizontal / norm;
    let cos_theta = g[2] / norm;
    // At the exact vertical phi is atan2(+-0, -+0): 0 or pi, so sin 0 and cos +-1.
    let vertical = horizontal.simd_eq(f64x4::ZERO);
    let sin_phi = vertical.select(f64x4::ZERO, g[1] / horizontal);
    let cos_phi = vertical.select(
        (-g[0]).is_sign_negative().select(-f64x4::ONE, f64x4::ONE),
        -g[0] / horizontal,
    );
    (horizontal, norm, sin_theta, cos_theta, sin_phi, cos_phi)
}

/// Every angle of four samples.
#[inline(always)]
pub fn angles(l: &Lanes) -> AngleLanes {
    let g = &l.g;
    let t = &l.t;
    let (horizontal, norm, sin_theta, cos_theta, sin_phi, cos_phi) = theta_phi_sin_cos(g);
    let zenith = horizontal.atan2(g[2]);
    let sighting = wrap_two_pi(g[1].atan2(-g[0]));
    let azimuth = azimuth(t, sin_theta, cos_theta, sin_phi, cos_phi);
    let heading = wrap_two_pi(azimuth + sighting);
    let tilt1 = g[0].atan2((g[1] * g[1] + g[2] * g[2]).sqrt());
    let tilt2 = g[1].atan2((g[0] * g[0] + g[2] * g[2]).sqrt());
    let field = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    let dot = g[0] * t[0] + g[1] * t[1] + g[2] * t[2];
    let c0 = g[1] * t[2] - g[2] * t[1];
    let c1 = g[2] * t[0] - g[0] * t[2];
    let c2 = g[0] * t[1] - g[1] * t[0];
    let dip = dot.atan2((c0 * c0 + c1 * c1 + c2 * c2).sqrt());
    AngleLanes {
        zenith,
        sighting,
        azimuth,
        heading,
        tilt1,
        tilt2,
        gravity: norm,
        field,
        dip,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{self, Orientation};
    use proptest::prelude::*;

    fn lane(v: [f64; 4]) -> f64x4 {
        f64x4::new(v)
    }

    fn diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]
        /// The vector kernel against the scalar libm reference, over the orientation space
        /// and field directions: every angle within 1e-9 deg (it is in fact ~1e-13).
        #[test]
        fn kernel_matches_scalar_reference(
            az in 0.0f64..360.0, zen in 0.0f64..180.0, sig in 0.0f64..360.0,
            dip in -89.0f64..89.0, gmag in 0.5f64..2.0, fmag in 1.0f64..1e5,
        ) {
            let o = Orientation::from_deg(az, zen, sig);
            let g = o.to_body(&model::gravity_fixed(gmag));
            let t = o.to_body(&model::field_fixed(fmag, dip.to_radians()));
            let reference = model::angles(&g, Some(&t));
            let l = Lanes {
                g: [lane([g[0]; 4]), lane([g[1]; 4]), lane([g[2]; 4])],
                t: [lane([t[0]; 4]), lane([t[1]; 4]), lane([t[2]; 4])],
            };
            let k = angles(&l);
            let tol = 1e-9_f64.to_radians();
            let first = |x: f64x4| x.to_array()[0];
            prop_assert!(diff(first(k.zenith), reference.zenith_rad) < tol);
            prop_assert!(diff(first(k.sighting), reference.sighting_rad) < tol);
            prop_assert!(diff(first(k.tilt1), reference.tilt1_rad) < tol);
            prop_assert!(diff(first(k.tilt2), reference.tilt2_rad) < tol);
            prop_assert!(diff(first(k.dip), reference.dip_rad.unwrap()) < tol);
            prop_assert!(diff(first(k.heading), reference.heading_rad.unwrap()) < tol);
            prop_assert!((first(k.gravity) - reference.gravity).abs() < 1e-14 * gmag);
            prop_assert!((first(k.field) - reference.field.unwrap()).abs() < 1e-12 * fmag);
            // Azimuth is ill-conditioned at the vertical by nature; compare where defined.
            if zen > 0.01 && zen < 179.99 {
                prop_assert!(diff(first(k.azimuth), reference.azimuth_rad.unwrap()) < tol);
            }
        }
    }

    #[test]
    fn exact_vertical_is_finite() {
        let z = f64x4::ZERO;
        let l = Lanes {
            g: [z, z, f64x4::ONE],
            t: [
                f64x4::splat(20_000.0),
                f64x4::splat(-1000.0),
                f64x4::splat(45_000.0),
            ],
        };
        let k = angles(&l);
        for v in [
            k.zenith, k.sighting, k.azimuth, k.heading, k.tilt1, k.tilt2, k.dip,
        ] {
            assert!(v.to_array().iter().all(|x| x.is_finite()));
        }
        let want = model::angles(
            &model::Vec3::new(0.0, 0.0, 1.0),
            Some(&model::Vec3::new(20_000.0, -1000.0, 45_000.0)),
        );
        assert!(diff(k.heading.to_array()[0], want.heading_rad.unwrap()) < 1e-12);
    }
}
