//! Saturation of a sensing element. An element measures the projection of the field it
//! sees on its own sensitive axis, and that is what its range limits; the raw signal is
//! `u_i = o_i + S_i . (v + h)` (row `S_i` of the calibration matrix: the element's axis
//! scaled by its sensitivity, `h` the mounting's hard iron for a magnetometer), so the
//! element's reading in physical units is `(u_i - o_i) / |S_i|`. That is what is compared
//! with the full scale, from the raw signal: the corrected body components mix the three
//! elements (misalignment) and have the hard iron removed, so one clipped element could
//! hide below the full scale there. The temperature terms (1e-4 of the reading per K) are
//! left out: a full scale is a data-sheet figure, not known to that precision.

use inclino_sdk::TriadCalibration;

/// One element's limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElementLimit {
    /// Zero signal, raw units.
    offset: f64,
    /// |S_i|: raw units per g, nT or deg/h along the element's axis.
    sensitivity: f64,
    /// The full scale in g, nT or deg/h.
    pub full_scale: f64,
}

impl ElementLimit {
    /// The limits of a triad's three elements; `None` when `full_scale` is 0 (off).
    pub fn for_triad(t: &TriadCalibration, full_scale: f64) -> Option<[ElementLimit; 3]> {
        if full_scale <= 0.0 {
            return None;
        }
        Some(std::array::from_fn(|i| {
            let row = t.matrix[i];
            ElementLimit {
                offset: t.offset[i],
                sensitivity: (row[0] * row[0] + row[1] * row[1] + row[2] * row[2]).sqrt(),
                full_scale,
            }
        }))
    }

    /// The element's reading for raw signal `u`, in g, nT or deg/h.
    #[inline]
    pub fn reading(&self, u: f64) -> f64 {
        (u - self.offset) / self.sensitivity
    }

    /// At or beyond the full scale.
    #[inline]
    pub fn saturated(&self, u: f64) -> bool {
        self.reading(u).abs() >= self.full_scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An element with a gain of 2.5 V/g, misaligned by 1 deg, offset 0.1 V: a true 1.5 g
    /// along its own axis reads 1.5 g whatever the misalignment; 2 g saturates at a full
    /// scale of 2 g, 1.999 g does not.
    #[test]
    fn element_reading_is_the_projection_on_its_axis() {
        let a = 1f64.to_radians();
        let t = TriadCalibration {
            offset: [0.1, -0.2, 0.05],
            matrix: [
                [2.5 * a.cos(), 2.5 * a.sin(), 0.0],
                [0.0, 2.4, 0.0],
                [0.0, 0.0, 2.6],
            ],
            ..Default::default()
        };
        let [e0, e1, _] = ElementLimit::for_triad(&t, 2.0).unwrap();
        // The field along element 0's axis (cos a, sin a, 0) with 1.5 g.
        let v = [1.5 * a.cos(), 1.5 * a.sin(), 0.0];
        let u0 = 0.1 + t.matrix[0][0] * v[0] + t.matrix[0][1] * v[1];
        assert!((e0.reading(u0) - 1.5).abs() < 1e-12);
        assert!(!e0.saturated(u0));
        assert!(e0.saturated(0.1 + 2.5 * 2.0));
        assert!(e0.saturated(0.1 - 2.5 * 2.0));
        assert!(!e0.saturated(0.1 + 2.5 * 1.999));
        assert!(e1.saturated(-0.2 - 2.4 * 2.5));
        assert_eq!(ElementLimit::for_triad(&t, 0.0), None);
    }
}
