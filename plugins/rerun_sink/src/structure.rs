//! The 3D picture of a sensor: its body axes in the site frame (x north, y east, z down),
//! from its measured angles, by the same rotation model as the pipeline
//! (`v_body = A3(phi) A2(theta) A3(alpha) v_fixed`, docs/math.md).

use inclino_sdk::model::{Orientation, Vec3};

/// Drawn lengths of body axes 1, 2 and 3, metres (axis 3, the longitudinal axis, longer).
pub const AXIS_LENGTHS_M: [f64; 3] = [1.0, 1.0, 2.0];

/// A sensor's body axes 1, 2, 3 as site-frame unit vectors, or `None` without a zenith.
///
/// Near the vertical the pipeline leaves azimuth and sighting empty but reports the
/// heading (alpha + phi), which is then the only defined turn about the vertical: it is
/// used as the azimuth with phi = 0. Without azimuth or heading (no magnetometer) the
/// sensor is drawn with azimuth 0.
pub fn body_axes(
    zenith_deg: f64,
    azimuth_deg: f64,
    sighting_deg: f64,
    heading_deg: f64,
) -> Option<[[f64; 3]; 3]> {
    if !zenith_deg.is_finite() {
        return None;
    }
    let (alpha, phi) = if azimuth_deg.is_finite() && sighting_deg.is_finite() {
        (azimuth_deg, sighting_deg)
    } else if heading_deg.is_finite() {
        (heading_deg, 0.0)
    } else {
        (
            0.0,
            if sighting_deg.is_finite() {
                sighting_deg
            } else {
                0.0
            },
        )
    };
    let o = Orientation::from_deg(alpha, zenith_deg, phi);
    let mut axes = [[0.0; 3]; 3];
    for (k, axis) in axes.iter_mut().enumerate() {
        let mut e = Vec3::zeros();
        e[k] = 1.0;
        let f = o.to_fixed(&e);
        *axis = [f[0], f[1], f[2]];
    }
    Some(axes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::model;

    #[test]
    fn axis_3_points_along_zenith_and_azimuth() {
        // Zenith 90, azimuth 30: axis 3 horizontal, 30 deg east of north.
        let a = body_axes(90.0, 30.0, 0.0, f64::NAN).unwrap();
        let (s, c) = 30f64.to_radians().sin_cos();
        for (got, want) in a[2].iter().zip([c, s, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{:?}", a[2]);
        }
        // Zenith 0: axis 3 straight down.
        let a = body_axes(0.0, f64::NAN, f64::NAN, 45.0).unwrap();
        assert!((a[2][2] - 1.0).abs() < 1e-12);
        assert!(body_axes(f64::NAN, 0.0, 0.0, 0.0).is_none());
    }

    #[test]
    fn the_drawn_axes_give_back_the_angles() {
        // Gravity seen in the body through the drawn axes reproduces zenith and sighting.
        for (az, zen, sight) in [(10.0, 85.0, 200.0), (250.0, 93.0, 17.0), (0.0, 5.0, 90.0)] {
            let axes = body_axes(zen, az, sight, f64::NAN).unwrap();
            let g = Vec3::new(axes[0][2], axes[1][2], axes[2][2]);
            let zenith = model::zenith_rad(&g).to_degrees();
            let sighting = model::sighting_rad(&g).to_degrees();
            assert!((zenith - zen).abs() < 1e-9, "{zenith} vs {zen}");
            assert!(
                (model::wrap_360(sighting) - sight).abs() < 1e-9,
                "{sighting} vs {sight}"
            );
        }
    }
}
