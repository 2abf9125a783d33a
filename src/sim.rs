//! Synthetic sensors and runs from the forward model, for tests, the shipped example data
//! and benchmarks: a sensor with known errors, rotary-table, thermal, turn and swing runs,
//! and raw samples of a structure. Deterministic for a seed (no global RNG).

use inclino_sdk::model::{self, Mat3, Orientation, Vec3};
pub use inclino_sdk::rng::Rng;
use inclino_sdk::{SensorCalibration, TemperatureCoefficients, TriadCalibration};

/// Magnitudes of the sensor errors to draw (the ranges the project promises to handle).
#[derive(Debug, Clone, Copy)]
pub struct ErrorRanges {
    /// Zero signal, fraction of the amplitude `K |v|`.
    pub offset_ratio: f64,
    /// Transfer-coefficient mismatch, fraction.
    pub gain_mismatch: f64,
    /// Axis misalignment, degrees.
    pub misalignment_deg: f64,
    /// Offset drift, fraction of amplitude per K (linear) and per K^2 (quadratic), either sign.
    pub temp_offset: [f64; 2],
    /// Scale drift per K and per K^2, either sign.
    pub temp_scale: [f64; 2],
    /// Hard iron, fraction of the Earth field.
    pub hard_iron_ratio: f64,
}

impl Default for ErrorRanges {
    fn default() -> Self {
        Self {
            offset_ratio: 0.05,
            gain_mismatch: 0.05,
            misalignment_deg: 2.0,
            temp_offset: [2e-4, 4e-6],
            temp_scale: [3e-4, 5e-6],
            hard_iron_ratio: 0.2,
        }
    }
}

/// A triad with random errors: `S = diag(K_i) (I + M)`, `M` off-diagonal misalignments.
/// `gain` is the nominal raw units per unit field, `amplitude` the field magnitude.
pub(crate) fn random_triad(
    rng: &mut Rng,
    gain: f64,
    amplitude: f64,
    e: &ErrorRanges,
) -> TriadCalibration {
    let mis = e.misalignment_deg.to_radians();
    let mut matrix = [[0.0; 3]; 3];
    let mut offset = [0.0; 3];
    let mut t_offset = [[0.0; 2]; 3];
    let mut t_scale = [[0.0; 2]; 3];
    for i in 0..3 {
        let k = gain * (1.0 + rng.uniform(-e.gain_mismatch, e.gain_mismatch));
        for (j, m) in matrix[i].iter_mut().enumerate() {
            *m = if i == j {
                k
            } else {
                k * rng.uniform(-mis, mis)
            };
        }
        let full_scale = gain * amplitude;
        offset[i] = full_scale * rng.uniform(-e.offset_ratio, e.offset_ratio);
        t_offset[i] = [
            full_scale * rng.uniform(-e.temp_offset[0], e.temp_offset[0]),
            full_scale * rng.uniform(-e.temp_offset[1], e.temp_offset[1]),
        ];
        t_scale[i] = [
            rng.uniform(-e.temp_scale[0], e.temp_scale[0]),
            rng.uniform(-e.temp_scale[1], e.temp_scale[1]),
        ];
    }
    TriadCalibration {
        offset,
        matrix,
        hard_iron: None,
        soft_iron: None,
        deviation: None,
        temperature: Some(TemperatureCoefficients {
            reference_c: 20.0,
            offset: t_offset,
            scale: t_scale,
        }),
    }
}

/// A sensor's true errors: accelerometer (raw volts, 2.5 V/g nominal) and magnetometer
/// (raw counts, 0.1 per nT nominal) with hard iron of the mounting.
pub fn random_sensor(rng: &mut Rng, field_nt: f64, e: &ErrorRanges) -> SensorCalibration {
    let accelerometer = random_triad(rng, 2.5, 1.0, e);
    let mut magnetometer = random_triad(rng, 0.1, field_nt, e);
    let h = e.hard_iron_ratio * field_nt;
    magnetometer.hard_iron = Some([
        rng.uniform(-h, h) / 3f64.sqrt(),
        rng.uniform(-h, h) / 3f64.sqrt(),
        rng.uniform(-h, h) / 3f64.sqrt(),
    ]);
    SensorCalibration {
        kind: Default::default(),
        serial: Some("SIM".into()),
        accelerometer: Some(accelerometer),
        magnetometer: Some(magnetometer),
        gyro: None,
    }
}

/// The same triad as the lab sees it: no mounting hard iron.
pub fn in_the_lab(t: &TriadCalibration) -> TriadCalibration {
    TriadCalibration {
        hard_iron: None,
        ..t.clone()
    }
}

/// A table position: sighting, zenith, azimuth in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TablePosition {
    pub sighting_deg: f64,
    pub zenith_deg: f64,
    pub azimuth_deg: f64,
}

impl TablePosition {
    pub fn orientation(&self) -> Orientation {
        Orientation::from_deg(self.azimuth_deg, self.zenith_deg, self.sighting_deg)
    }
}

/// Rotary-table positions at unequal steps: five zenith angles, seven sighting angles each,
/// and for a field triad three azimuths, all jittered by up to `jitter_deg`.
pub fn table_positions(rng: &mut Rng, with_azimuth: bool, jitter_deg: f64) -> Vec<TablePosition> {
    let mut j = |x: f64| x + rng.uniform(-jitter_deg, jitter_deg);
    let mut out = Vec::new();
    let azimuths: &[f64] = if with_azimuth {
        &[15.0, 135.0, 250.0]
    } else {
        &[0.0]
    };
    for &az in azimuths {
        for zen in [12.0, 55.0, 90.0, 125.0, 168.0] {
            for sig in [0.0, 50.0, 105.0, 160.0, 210.0, 265.0, 320.0] {
                out.push(TablePosition {
                    sighting_deg: j(sig).rem_euclid(360.0),
                    zenith_deg: j(zen),
                    azimuth_deg: if with_azimuth {
                        j(az).rem_euclid(360.0)
                    } else {
                        0.0
                    },
                });
            }
        }
    }
    out
}

/// The raw signal of a triad seeing `v` (ideal body frame) at `temp_c`, with white noise of
/// standard deviation `noise` raw units per axis.
pub fn raw_signal(
    t: &TriadCalibration,
    v: &Vec3,
    temp_c: f64,
    noise: f64,
    rng: &mut Rng,
) -> [f64; 3] {
    let u = t.forward_at(v, temp_c);
    [
        u[0] + noise * rng.normal(),
        u[1] + noise * rng.normal(),
        u[2] + noise * rng.normal(),
    ]
}

/// A uniformly random orientation with zenith in [zmin, zmax] degrees.
pub fn random_orientation(rng: &mut Rng, zmin_deg: f64, zmax_deg: f64) -> Orientation {
    Orientation::from_deg(
        rng.uniform(0.0, 360.0),
        rng.uniform(zmin_deg, zmax_deg),
        rng.uniform(0.0, 360.0),
    )
}

/// Body gravity and field for an orientation at the site.
pub fn body_vectors(o: &Orientation, gravity: f64, field_nt: f64, dip_deg: f64) -> (Vec3, Vec3) {
    (
        o.to_body(&model::gravity_fixed(gravity)),
        o.to_body(&model::field_fixed(field_nt, dip_deg.to_radians())),
    )
}

/// A soft-iron distortion of the mounting (symmetric, small): `t' = (I + M) t`.
pub fn random_soft_iron(rng: &mut Rng, magnitude: f64) -> Mat3 {
    let mut m = Mat3::identity();
    for i in 0..3 {
        for j in i..3 {
            let x = rng.uniform(-magnitude, magnitude);
            m[(i, j)] += x;
            if i != j {
                m[(j, i)] += x;
            }
        }
    }
    m
}
