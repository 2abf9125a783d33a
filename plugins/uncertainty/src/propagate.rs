//! Linear propagation of the corrected body vectors' covariance to the angles, through the
//! analytic Jacobian of the angle functions of `inclino_sdk::model` (docs/math.md "Angles
//! from corrected body components"); a test holds it to central differences of those functions.
//!
//! The corrected vector is `v = S^-1 (u - o) - h`; an error `du` of the raw signal (the
//! fit's error in `o` and `S` seen at this field, plus the reading's noise) moves it by
//! `S^-1 du`, so `Cov(v) = S^-1 diag(var u_i) S^-T`. Accelerometer and magnetometer errors
//! are independent, so the angle variances add: `var = J_g Cov(g) J_g^T + J_t Cov(t) J_t^T`.

use inclino_sdk::uncertainty::TriadUncertainty;
use inclino_sdk::{Mat3, Vec3};

/// `Cov(v)` of a triad corrected with `s_inv = S^-1` whose raw signals saw `v_plus_h` (the
/// corrected vector plus any hard iron: the field the sensing elements felt).
pub fn body_covariance(
    s_inv: &Mat3,
    t: &TriadUncertainty,
    v_plus_h: &Vec3,
    noise_factor: f64,
) -> Mat3 {
    let v = [v_plus_h[0], v_plus_h[1], v_plus_h[2]];
    let d = Vec3::new(
        t.raw_variance(0, &v, noise_factor),
        t.raw_variance(1, &v, noise_factor),
        t.raw_variance(2, &v, noise_factor),
    );
    s_inv * Mat3::from_diagonal(&d) * s_inv.transpose()
}

/// Gradients of the angles with respect to the body components, radians per unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobians {
    /// d theta / d g.
    pub zenith_g: Vec3,
    /// d phi / d g.
    pub sighting_g: Vec3,
    /// d alpha / d g (through theta and phi) and d alpha / d t.
    pub azimuth_g: Vec3,
    pub azimuth_t: Vec3,
}

/// The analytic Jacobians at gravity `g` and field `t` (any units; `t` may be absent).
///
/// - `theta = atan2(rho, g3)`, `rho = hypot(g1, g2)`: `d theta/d g = (g1 g3 / rho, g2 g3 /
///   rho, -rho) / |g|^2`.
/// - `phi = atan2(g2, -g1)`: `d phi/d g = (g2, -g1, 0) / rho^2`.
/// - `alpha = atan2(E, N)`, `E = -(t1 sin phi + t2 cos phi)`, `N = p cos theta + t3 sin
///   theta`, `p = t1 cos phi - t2 sin phi`: `d alpha = (N dE - E dN) / (E^2 + N^2)` with
///   `dE/dt = (-sin phi, -cos phi, 0)`, `dN/dt = (cos phi cos theta, -sin phi cos theta,
///   sin theta)`, `dE/d phi = -p`, `dN/d phi = E cos theta`, `dN/d theta = -p sin theta +
///   t3 cos theta`.
///
/// At `rho = 0` (the vertical) phi and alpha are not defined and their gradients are not
/// finite; the stage asks for them only where the orientation stage gave the angle.
pub fn jacobians(g: &Vec3, t: Option<&Vec3>) -> Jacobians {
    let (g1, g2, g3) = (g[0], g[1], g[2]);
    let rho2 = g1 * g1 + g2 * g2;
    let rho = rho2.sqrt();
    let n2 = rho2 + g3 * g3;
    let zenith_g = Vec3::new(g1 * g3 / rho, g2 * g3 / rho, -rho) / n2;
    let sighting_g = Vec3::new(g2, -g1, 0.0) / rho2;
    let (azimuth_g, azimuth_t) = match t {
        Some(t) => {
            let theta = rho.atan2(g3);
            let phi = g2.atan2(-g1);
            let (st, ct) = theta.sin_cos();
            let (sp, cp) = phi.sin_cos();
            let p = t[0] * cp - t[1] * sp;
            let e = -(t[0] * sp + t[1] * cp);
            let n = p * ct + t[2] * st;
            let d = e * e + n * n;
            let de_dt = Vec3::new(-sp, -cp, 0.0);
            let dn_dt = Vec3::new(cp * ct, -sp * ct, st);
            let da_dt = (de_dt * n - dn_dt * e) / d;
            let da_dphi = (-p * n - e * e * ct) / d;
            let da_dtheta = -e * (-p * st + t[2] * ct) / d;
            (zenith_g * da_dtheta + sighting_g * da_dphi, da_dt)
        }
        None => (Vec3::from_element(f64::NAN), Vec3::from_element(f64::NAN)),
    };
    Jacobians {
        zenith_g,
        sighting_g,
        azimuth_g,
        azimuth_t,
    }
}

/// `sqrt(j^T C j)`.
pub fn sd(j: &Vec3, c: &Mat3) -> f64 {
    j.dot(&(c * j)).max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model::{self, Orientation, wrap_180};

    /// Central differences of the SDK's own angle functions, step `h` per component.
    fn numeric(g: &Vec3, t: &Vec3, h_g: f64, h_t: f64) -> Jacobians {
        let angles = |g: &Vec3, t: &Vec3| {
            let a = model::angles(g, Some(t));
            [a.zenith_rad, a.sighting_rad, a.azimuth_rad.unwrap()]
        };
        let diff = |a: f64, b: f64, h: f64| wrap_180((a - b).to_degrees()).to_radians() / (2.0 * h);
        let mut j = Jacobians {
            zenith_g: Vec3::zeros(),
            sighting_g: Vec3::zeros(),
            azimuth_g: Vec3::zeros(),
            azimuth_t: Vec3::zeros(),
        };
        for k in 0..3 {
            let (mut up, mut down) = (*g, *g);
            up[k] += h_g;
            down[k] -= h_g;
            let (p, m) = (angles(&up, t), angles(&down, t));
            j.zenith_g[k] = diff(p[0], m[0], h_g);
            j.sighting_g[k] = diff(p[1], m[1], h_g);
            j.azimuth_g[k] = diff(p[2], m[2], h_g);
            let (mut up, mut down) = (*t, *t);
            up[k] += h_t;
            down[k] -= h_t;
            let (p, m) = (angles(g, &up), angles(g, &down));
            j.azimuth_t[k] = diff(p[2], m[2], h_t);
        }
        j
    }

    #[test]
    fn analytic_jacobian_matches_central_differences_over_the_orientation_space() {
        let (field, dip) = (50_000.0, 66.2f64.to_radians());
        let mut worst: f64 = 0.0;
        for az in (0..360).step_by(23) {
            for ze in [1.0, 7.0, 30.0, 60.0, 89.0, 90.0, 120.0, 160.0, 178.0] {
                for si in (0..360).step_by(31) {
                    let o = Orientation::from_deg(az as f64, ze, si as f64);
                    // Gravity not of unit length, to test the general form.
                    let g = o.to_body(&model::gravity_fixed(0.98));
                    let t = o.to_body(&model::field_fixed(field, dip));
                    let a = jacobians(&g, Some(&t));
                    let n = numeric(&g, &t, 1e-6, 1e-3);
                    for (x, y) in [
                        (a.zenith_g, n.zenith_g),
                        (a.sighting_g, n.sighting_g),
                        (a.azimuth_g, n.azimuth_g),
                        (a.azimuth_t, n.azimuth_t),
                    ] {
                        let scale = y.norm().max(1e-12);
                        worst = worst.max((x - y).norm() / scale);
                    }
                }
            }
        }
        assert!(worst < 1e-5, "worst relative difference {worst:e}");
    }

    #[test]
    fn covariance_through_an_ideal_triad() {
        // S = 2 I: Cov(v) = diag(var u) / 4, var u with the predictive factor 6 / 4.
        let mut covariance = [[[0.0; 4]; 4]; 3];
        for (i, c) in covariance.iter_mut().enumerate() {
            c[0][0] = (i + 1) as f64;
        }
        let t = TriadUncertainty {
            covariance,
            noise: [0.0; 3],
            dof: 6,
        };
        let c = body_covariance(
            &(Mat3::identity() * 0.5),
            &t,
            &Vec3::new(0.0, 0.0, 1.0),
            1.0,
        );
        let want = Vec3::new(0.25, 0.5, 0.75) * 1.5;
        assert!((c - Mat3::from_diagonal(&want)).norm() < 1e-15);
        // Zenith at 90 deg (g along axis 1): theta moves with g3 only, by -1/|g| per unit.
        let j = jacobians(&Vec3::new(-1.0, 0.0, 0.0), None);
        assert!((j.zenith_g - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-15);
        assert!((sd(&j.zenith_g, &c) - (0.75f64 * 1.5).sqrt()).abs() < 1e-15);
        assert!(j.azimuth_g[0].is_nan());
    }
}
