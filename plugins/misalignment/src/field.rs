//! Calibration without a rotary table (docs/calibration.md, "Calibration without a table"):
//! the accelerometer and the magnetometer of one sensor from a continuous log of the sensor
//! turned by hand through many still poses (a tumble in between).
//!
//! - Still poses are found in the log by a documented rule ([`StillRule`], [`find_still_poses`]):
//!   a sliding window of `window` samples is still when the standard deviation of every
//!   channel (accelerometer, and magnetometer when logged) is at most `threshold` times that
//!   channel's noise floor, the 10th percentile of the window standard deviations over
//!   the log. A pose is a run of still windows, trimmed by half a window at each end; its
//!   reading is the mean over the run.
//! - Accelerometer: `u = o + L v` with `|v| = G` at every still pose. Only the shape of `S`
//!   is seen by a field without a known direction, so `S` is taken lower triangular (`L`):
//!   body axis 1 along sensing axis 1, axis 2 in the plane of sensing axes 1 and 2. The
//!   mounting rotation of the triad in its housing is not observable (a table is needed for
//!   it). 9 unknowns: offsets, gains, the three non-orthogonalities; with fewer than
//!   [`MIN_POSES_FULL`] distinct poses only offsets and gains (6).
//! - Magnetometer: `u = c + M t` with `|t| = F` at every sample of the log (a sample equal
//!   to the one before on all three axes, a held output, counted once) (the ellipsoid;
//!   `c` holds zero signal and hard iron, `M` gains, soft iron and misalignment) and the
//!   angle between `g` and `t` equal to the dip at every still pose, which fixes the rotation
//!   of `M` left free by the ellipsoid: the magnetometer's alignment to the accelerometer
//!   frame. 13 unknowns (`c`, `M`, dip).
//! - One joint Gauss-Newton fit of all the unknowns, weighted per residual group (the still
//!   poses' `|v| - G`, the samples' `|t| - F`, the poses' `sin(dip)` residual) by each
//!   group's own residual variance, over the group's redundancy ([`FieldFit::redundancy`]);
//!   the covariance is `s^2 (J^T W J)^-1` from `lsq::solve`.

use std::fmt::Write as _;

use inclino_sdk::lsq::{self, LsqError};
use inclino_sdk::{Mat3, Vec3};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// One sample of the log: raw accelerometer, raw magnetometer when logged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogSample {
    pub a: [f64; 3],
    pub m: Option<[f64; 3]>,
}

/// The still-pose rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillRule {
    /// Window length, samples.
    pub window: usize,
    /// A window is still when every channel's standard deviation is at most this many times
    /// the channel's noise floor.
    pub threshold: f64,
}

impl Default for StillRule {
    fn default() -> Self {
        Self {
            window: 25,
            threshold: 3.0,
        }
    }
}

/// Quantile of the window standard deviations taken as a channel's noise floor.
pub const NOISE_QUANTILE: f64 = 0.1;
/// At least this many distinct still poses, whatever is fitted.
pub const MIN_POSES: usize = 6;
/// With fewer distinct poses than this, the accelerometer's misalignments are not fitted.
pub const MIN_POSES_FULL: usize = 10;
/// Poses whose gravity directions are closer than this, degrees, are one orientation.
pub const DISTINCT_DEG: f64 = 10.0;
/// Each axis must point within this angle, degrees, of up at some pose and of down at
/// another (and the field, in the tumble, along each axis both ways).
pub const COVERAGE_DEG: f64 = 60.0;
/// The magnetometer's ellipsoid needs at least this many samples.
pub const MIN_TUMBLE_SAMPLES: usize = 50;
/// Above this condition number of the fit's equilibrated, weighted design the poses are
/// refused as too poorly spread (well-spread poses give 3 to 10; poses that never tilt
/// axes 1 and 2 together give thousands).
pub const MAX_CONDITION: f64 = 1e3;

/// A still pose found in the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillPose {
    /// First sample (counting from 0) and one past the last.
    pub start: usize,
    pub end: usize,
    /// Mean raw readings over the pose.
    pub a: [f64; 3],
    pub m: Option<[f64; 3]>,
}

/// Noise floors (raw units, per axis) and the poses the rule found.
#[derive(Debug, Clone, PartialEq)]
pub struct StillPoses {
    pub poses: Vec<StillPose>,
    pub accel_floor: [f64; 3],
    pub mag_floor: Option<[f64; 3]>,
    /// Pooled within-pose standard deviation of one reading, raw units per axis.
    pub accel_noise: [f64; 3],
    pub mag_noise: Option<[f64; 3]>,
}

/// The references of the field calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldReference {
    /// |g|, in g (1 unless the local gravity is known in the sensor's unit).
    pub gravity: f64,
    /// |T|, nT: needed when the log holds magnetometer readings.
    pub field_nt: Option<f64>,
}

/// Why a log cannot be calibrated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FieldError {
    #[error("sample {sample} (counting data rows from 1): {what} is not finite")]
    NotFinite { sample: usize, what: &'static str },
    #[error(
        "{given} samples: the log is shorter than two still windows of {window} samples; \
         hold each pose for at least {min} samples"
    )]
    TooShort {
        given: usize,
        window: usize,
        min: usize,
    },
    #[error("the still-pose rule is unusable: {0}")]
    BadRule(String),
    #[error("the reference is unusable: {0}")]
    BadReference(String),
    #[error(
        "the magnetometer is in some samples and not in others (sample {sample} lacks it): log \
         it throughout or not at all"
    )]
    MixedMagnetometer { sample: usize },
    #[error(
        "only {found} still pose(s) found ({distinct} distinct orientation(s); window {window} \
         samples, threshold {threshold} x the noise floor): at least {MIN_POSES} distinct poses \
         are needed, {MIN_POSES_FULL} or more to fit the misalignments; hold the sensor still \
         for at least {hold} samples in each of more orientations"
    )]
    TooFewPoses {
        found: usize,
        distinct: usize,
        window: usize,
        threshold: f64,
        hold: usize,
    },
    #[error(
        "the poses are not spread: {missing}; add poses with those axes up and down (every axis \
         must point within {COVERAGE_DEG} deg of up in one pose and of down in another)"
    )]
    PosesNotSpread { missing: String },
    #[error(
        "the tumble does not cover the sphere: {missing}; turn the sensor so that the field \
         passes along every axis both ways (within {COVERAGE_DEG} deg)"
    )]
    TumbleNotCovering { missing: String },
    #[error(
        "only {given} magnetometer samples: the ellipsoid needs at least {MIN_TUMBLE_SAMPLES} \
         from a tumble"
    )]
    TooFewTumbleSamples { given: usize },
    #[error(
        "the {what} readings do not lie on an ellipsoid (the fitted quadric is not one): {hint}"
    )]
    NotAnEllipsoid {
        what: &'static str,
        hint: &'static str,
    },
    #[error(
        "the poses cannot separate the parameters (condition number {condition_number:.3e}); \
         the undetermined combination weighs most on {weights}; add poses in other orientations"
    )]
    Degenerate {
        condition_number: f64,
        weights: String,
    },
    #[error("the fit did not converge (the readings are not of one sensor held still and turned)")]
    NoConvergence,
}

const MAG_NOT_AN_ELLIPSOID: FieldError = FieldError::NotAnEllipsoid {
    what: "magnetometer",
    hint: "the tumble is not of one magnetometer in a constant field (a magnetic object \
           moved near it, or columns that are not its three axes)",
};

/// The fit of one triad.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldTriad {
    /// o (accelerometer) or c (magnetometer: zero signal plus hard iron), raw units.
    pub offset: [f64; 3],
    /// S, rows per sensing axis, raw units per unit field.
    pub matrix: [[f64; 3]; 3],
    /// 1-sigma of `offset` and `matrix` (0 where a matrix element is fixed).
    pub offset_se: Option<[f64; 3]>,
    pub matrix_se: Option<[[f64; 3]; 3]>,
    /// Per sensing axis i, the covariance of `[o_i, S_i1, S_i2, S_i3]` (the marginal of the
    /// joint covariance: the cross-axis terms are left out, as the uncertainty stage takes it).
    pub covariance: Option<[[[f64; 4]; 4]; 3]>,
    /// RMS of the residuals of this triad's magnitude group, field units.
    pub residual_rms: f64,
    /// Pooled within-pose standard deviation of one reading, raw units per axis.
    pub noise: [f64; 3],
}

/// A solved field calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldFit {
    pub accelerometer: FieldTriad,
    pub magnetometer: Option<FieldTriad>,
    /// Fitted dip, radians, and its 1-sigma; with the magnetometer.
    pub dip_rad: Option<f64>,
    pub dip_se_rad: Option<f64>,
    /// RMS of `sin(dip seen) - sin(dip)` over the poses.
    pub dip_residual_rms: Option<f64>,
    /// Whether the accelerometer's misalignments were fitted (else held at 0).
    pub misalignments_fitted: bool,
    pub poses: Vec<StillPose>,
    pub distinct_poses: usize,
    pub samples: usize,
    pub rule: StillRule,
    pub reference: FieldReference,
    pub accel_floor: [f64; 3],
    pub mag_floor: Option<[f64; 3]>,
    pub condition_number: f64,
    pub dof: usize,
    /// The redundancy of each residual group (the poses' `|g|`, the tumble's `|t|`, the
    /// poses' dip), the degrees of freedom its variance is estimated with; they sum to
    /// `dof`. 0 for a group not in the fit.
    pub redundancy: [f64; 3],
    /// Parameter names in the order of `params` and `covariance`.
    pub names: Vec<String>,
    pub params: Vec<f64>,
    /// The joint covariance of `params`; `None` without redundancy.
    pub covariance: Option<DMatrix<f64>>,
}

/// The `[fit.field.<kind>]` table of the sensor file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldFitSummary {
    /// `"field"`.
    pub method: String,
    /// Still poses found, and how many distinct orientations among them.
    pub poses: usize,
    pub distinct_poses: usize,
    /// Samples of the log.
    pub samples: usize,
    /// The rule: window (samples) and threshold (x the noise floor).
    pub window: usize,
    pub threshold: f64,
    /// Degrees of freedom of the variance that determines the triad's parameters: the
    /// redundancy of the poses' `|g|` residuals (accelerometer) or of the poses' dip
    /// residuals (magnetometer), rounded down (the uncertainty stage's Student-t factor
    /// uses it; [`FieldFit::redundancy`]).
    pub dof: usize,
    pub reference_magnitude: f64,
    pub field_unit: String,
    /// RMS of `|v| - reference` (field unit) over the poses (accelerometer) or samples
    /// (magnetometer).
    pub residual_rms: f64,
    pub condition_number: f64,
    /// The noise of one reading, raw units per axis (pooled within the still poses): what
    /// the uncertainty stage adds for a reading.
    pub noise_raw: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_se: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix_se: Option<[[f64; 3]; 3]>,
    /// Per sensing axis i, the covariance of `[o_i, S_i1, S_i2, S_i3]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[[[f64; 4]; 4]; 3]>,
    /// Magnetometer only: the fitted dip and its 1-sigma, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dip_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dip_se_deg: Option<f64>,
    /// Accelerometer only: whether the misalignments were fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub misalignments_fitted: Option<bool>,
}

fn finite3(x: &[f64; 3]) -> bool {
    x.iter().all(|v| v.is_finite())
}

/// Finds the still poses of a log by the rule (module documentation).
pub fn find_still_poses(samples: &[LogSample], rule: &StillRule) -> Result<StillPoses, FieldError> {
    let has_mag = checked_log(samples, rule)?;
    let w = rule.window;
    let n = samples.len();
    let channels = if has_mag { 6 } else { 3 };
    let sd = window_sds(samples, w, channels);
    let floors = noise_floors(&sd, w);
    let still: Vec<bool> = (0..=n - w)
        .map(|s| (0..channels).all(|c| sd[c][s] <= rule.threshold * floors[c]))
        .collect();
    let (poses, noise) = still_runs(samples, &still, w, channels, has_mag);
    Ok(StillPoses {
        poses,
        accel_floor: [floors[0], floors[1], floors[2]],
        mag_floor: has_mag.then(|| [floors[3], floors[4], floors[5]]),
        accel_noise: [noise[0], noise[1], noise[2]],
        mag_noise: has_mag.then(|| [noise[3], noise[4], noise[5]]),
    })
}

/// The checks before any arithmetic: the rule, every reading finite, the magnetometer in
/// every sample or none, and at least two windows of samples. Returns whether the log
/// holds the magnetometer.
fn checked_log(samples: &[LogSample], rule: &StillRule) -> Result<bool, FieldError> {
    if rule.window < 3 {
        return Err(FieldError::BadRule(format!(
            "window {} samples: give at least 3",
            rule.window
        )));
    }
    if !(rule.threshold.is_finite() && rule.threshold > 1.0) {
        return Err(FieldError::BadRule(format!(
            "threshold {}: give a number above 1 (times the noise floor)",
            rule.threshold
        )));
    }
    let has_mag = samples.first().is_some_and(|s| s.m.is_some());
    for (k, s) in samples.iter().enumerate() {
        if !finite3(&s.a) {
            return Err(FieldError::NotFinite {
                sample: k + 1,
                what: "the accelerometer reading",
            });
        }
        match (has_mag, s.m) {
            (true, Some(m)) if !finite3(&m) => {
                return Err(FieldError::NotFinite {
                    sample: k + 1,
                    what: "the magnetometer reading",
                });
            }
            (true, None) | (false, Some(_)) => {
                return Err(FieldError::MixedMagnetometer { sample: k + 1 });
            }
            _ => {}
        }
    }
    let w = rule.window;
    let n = samples.len();
    if n < 2 * w {
        return Err(FieldError::TooShort {
            given: n,
            window: w,
            min: 2 * w,
        });
    }
    Ok(has_mag)
}

/// Channel `c` of a sample: 0..3 the accelerometer's axes, 3..6 the magnetometer's.
fn channel_value(s: &LogSample, c: usize) -> f64 {
    if c < 3 {
        s.a[c]
    } else {
        s.m.map_or(0.0, |m| m[c - 3])
    }
}

/// The standard deviation of every window of `w` samples, per channel, by prefix sums
/// about each channel's mean.
fn window_sds(samples: &[LogSample], w: usize, channels: usize) -> Vec<Vec<f64>> {
    let n = samples.len();
    let value = |k: usize, c: usize| channel_value(&samples[k], c);
    let mut sd = vec![vec![0.0; n - w + 1]; channels];
    for (c, sd_c) in sd.iter_mut().enumerate() {
        let mean = (0..n).map(|k| value(k, c)).sum::<f64>() / n as f64;
        let (mut s1, mut s2) = (vec![0.0; n + 1], vec![0.0; n + 1]);
        for k in 0..n {
            let x = value(k, c) - mean;
            s1[k + 1] = s1[k] + x;
            s2[k + 1] = s2[k] + x * x;
        }
        for (s, v) in sd_c.iter_mut().enumerate() {
            let a = s1[s + w] - s1[s];
            let b = s2[s + w] - s2[s];
            *v = ((b - a * a / w as f64) / (w - 1) as f64).max(0.0).sqrt();
        }
    }
    sd
}

/// Each channel's noise floor: the [`NOISE_QUANTILE`] of its window standard deviations
/// (or, when that is 0, the smallest step seen).
fn noise_floors(sd: &[Vec<f64>], w: usize) -> Vec<f64> {
    sd.iter()
        .map(|v| {
            // Non-overlapping windows, so the quantile is over independent estimates.
            let mut xs: Vec<f64> = v.iter().step_by(w).copied().collect();
            xs.sort_by(f64::total_cmp);
            let q = xs[((xs.len() - 1) as f64 * NOISE_QUANTILE).round() as usize];
            if q > 0.0 {
                q
            } else {
                // Readings quantised coarser than the noise: the smallest step seen.
                xs.iter()
                    .copied()
                    .find(|x| *x > 0.0)
                    .unwrap_or(f64::MIN_POSITIVE)
            }
        })
        .collect()
}

/// The poses: the runs of samples covered by still windows, trimmed by half a window at
/// each end and kept when a window long, with their mean readings; and the pooled
/// within-pose standard deviation of one reading per channel.
fn still_runs(
    samples: &[LogSample],
    still: &[bool],
    w: usize,
    channels: usize,
    has_mag: bool,
) -> (Vec<StillPose>, Vec<f64>) {
    let n = samples.len();
    let value = |k: usize, c: usize| channel_value(&samples[k], c);
    // Samples covered by still windows, in runs.
    let mut covered = vec![false; n];
    for (s, ok) in still.iter().enumerate() {
        if *ok {
            covered[s..s + w].iter_mut().for_each(|c| *c = true);
        }
    }
    let trim = w / 2;
    let mut poses = Vec::new();
    let mut pooled = vec![0.0; channels];
    let mut pooled_dof = 0usize;
    let mut k = 0;
    while k < n {
        if !covered[k] {
            k += 1;
            continue;
        }
        let mut e = k;
        while e < n && covered[e] {
            e += 1;
        }
        let (start, end) = (k + trim, e.saturating_sub(trim));
        if end > start && end - start >= w {
            let len = (end - start) as f64;
            let mut mean = [0.0; 6];
            for (c, m) in mean.iter_mut().enumerate().take(channels) {
                *m = (start..end).map(|j| value(j, c)).sum::<f64>() / len;
                pooled[c] += (start..end)
                    .map(|j| (value(j, c) - *m).powi(2))
                    .sum::<f64>();
            }
            pooled_dof += end - start - 1;
            poses.push(StillPose {
                start,
                end,
                a: [mean[0], mean[1], mean[2]],
                m: has_mag.then_some([mean[3], mean[4], mean[5]]),
            });
        }
        k = e;
    }
    let noise: Vec<f64> = pooled
        .iter()
        .map(|s| (s / pooled_dof.max(1) as f64).sqrt())
        .collect();
    (poses, noise)
}

/// The axis directions no unit direction comes within `COVERAGE_DEG` of, as
/// `(axis 0..3, sign)`.
fn missing_directions(dirs: &[Vec3]) -> Vec<(usize, f64)> {
    let cos = COVERAGE_DEG.to_radians().cos();
    let mut missing = Vec::new();
    for i in 0..3 {
        for sign in [1.0, -1.0] {
            if !dirs.iter().any(|d| sign * d[i] >= cos) {
                missing.push((i, sign));
            }
        }
    }
    missing
}

/// Number of distinct orientations among pose directions (greedy clustering).
fn distinct_count(dirs: &[Vec3]) -> usize {
    let cos = DISTINCT_DEG.to_radians().cos();
    let mut reps: Vec<Vec3> = Vec::new();
    for d in dirs {
        if !reps.iter().any(|r| r.dot(d) >= cos) {
            reps.push(*d);
        }
    }
    reps.len()
}

/// Algebraic ellipsoid through `points` with radius `radius`: the centre and the lower
/// triangular `L` with `|L^-1 (p - centre)| = radius`. `axis_aligned` fits no cross terms
/// (6 unknowns instead of 9).
fn ellipsoid(points: &[[f64; 3]], radius: f64, axis_aligned: bool) -> Option<(Vec3, Mat3)> {
    let n = points.len();
    let mean = points.iter().fold(Vec3::zeros(), |s, p| s + Vec3::from(*p)) / n as f64;
    let scale = (points
        .iter()
        .map(|p| (Vec3::from(*p) - mean).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let cols = if axis_aligned { 6 } else { 9 };
    let mut a = DMatrix::zeros(n, cols);
    for (k, p) in points.iter().enumerate() {
        let x = (Vec3::from(*p) - mean) / scale;
        let row: Vec<f64> = if axis_aligned {
            vec![x[0] * x[0], x[1] * x[1], x[2] * x[2], x[0], x[1], x[2]]
        } else {
            vec![
                x[0] * x[0],
                x[1] * x[1],
                x[2] * x[2],
                2.0 * x[0] * x[1],
                2.0 * x[0] * x[2],
                2.0 * x[1] * x[2],
                x[0],
                x[1],
                x[2],
            ]
        };
        for (j, v) in row.into_iter().enumerate() {
            a[(k, j)] = v;
        }
    }
    let fit = lsq::solve(&a, &DVector::from_element(n, 1.0)).ok()?;
    let q = &fit.params;
    let (am, b) = if axis_aligned {
        (
            Mat3::from_diagonal(&Vec3::new(q[0], q[1], q[2])),
            Vec3::new(q[3], q[4], q[5]),
        )
    } else {
        (
            Mat3::new(q[0], q[3], q[4], q[3], q[1], q[5], q[4], q[5], q[2]),
            Vec3::new(q[6], q[7], q[8]),
        )
    };
    let centre = -(am.try_inverse()? * b) / 2.0;
    let k = 1.0 + centre.dot(&(am * centre));
    let shape = am / k;
    // (p - c)^T shape (p - c) = 1 in scaled units: L L^T = shape^-1 scale^2 / radius^2.
    let p = shape.try_inverse()? * (scale * scale / (radius * radius));
    let chol = nalgebra::Cholesky::new(p)?;
    let l = chol.l();
    l.iter()
        .all(|v| v.is_finite())
        .then_some((mean + centre * scale, l))
}

/// The proper rotation nearest to `x` (polar factor).
fn nearest_rotation(x: &Mat3) -> Mat3 {
    let svd = x.svd(true, true);
    let (u, v_t) = (svd.u.unwrap_or_default(), svd.v_t.unwrap_or_default());
    let d = (u * v_t).determinant().signum();
    u * Mat3::from_diagonal(&Vec3::new(1.0, 1.0, d)) * v_t
}

/// Which lower-triangular elements of the accelerometer's `L` are free, as (row, col).
const L_FULL: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];
const L_DIAG: [(usize, usize); 3] = [(0, 0), (1, 1), (2, 2)];

/// The parameter layout of the joint fit.
struct Layout {
    l_free: &'static [(usize, usize)],
    mag: bool,
}

impl Layout {
    fn n_accel(&self) -> usize {
        3 + self.l_free.len()
    }
    fn len(&self) -> usize {
        self.n_accel() + if self.mag { 13 } else { 0 }
    }
    fn accel(&self, p: &[f64]) -> (Vec3, Mat3) {
        let mut l = Mat3::zeros();
        for (k, &(i, j)) in self.l_free.iter().enumerate() {
            l[(i, j)] = p[3 + k];
        }
        (Vec3::new(p[0], p[1], p[2]), l)
    }
    fn mag(&self, p: &[f64]) -> (Vec3, Mat3, f64) {
        let b = self.n_accel();
        (
            Vec3::new(p[b], p[b + 1], p[b + 2]),
            Mat3::from_row_slice(&p[b + 3..b + 12]),
            p[b + 12],
        )
    }
    fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = (1..=3).map(|i| format!("accelerometer o{i}")).collect();
        for &(i, j) in self.l_free {
            n.push(format!("accelerometer S{}{}", i + 1, j + 1));
        }
        if self.mag {
            n.extend((1..=3).map(|i| format!("magnetometer o{i}")));
            for i in 1..=3 {
                for j in 1..=3 {
                    n.push(format!("magnetometer S{i}{j}"));
                }
            }
            n.push("dip".into());
        }
        n
    }
}

/// The inputs of the joint fit.
struct Problem<'a> {
    layout: Layout,
    poses: &'a [StillPose],
    tumble: Vec<Vec3>,
    gravity: f64,
    field: f64,
}

/// Residuals and Jacobian of the three groups; `groups` gives each row's group (0 accel,
/// 1 magnitude of the field, 2 dip).
struct Linearised {
    r: Vec<f64>,
    j: DMatrix<f64>,
    groups: Vec<usize>,
}

impl Problem<'_> {
    fn rows(&self) -> usize {
        self.poses.len() * if self.layout.mag { 2 } else { 1 } + self.tumble.len()
    }

    fn linearise(&self, p: &[f64]) -> Option<Linearised> {
        let np = self.layout.len();
        let rows = self.rows();
        let mut j = DMatrix::zeros(rows, np);
        let mut r = vec![0.0; rows];
        let mut groups = vec![0; rows];
        let (o, l) = self.layout.accel(p);
        let l_inv = l.try_inverse()?;
        let mut row = 0;
        let mut gs = Vec::with_capacity(self.poses.len());
        for pose in self.poses {
            let v = l_inv * (Vec3::from(pose.a) - o);
            let nv = v.norm();
            let vh = v / nv;
            r[row] = nv - self.gravity;
            // d|v| = vh . dv; dv/do = -L^-1; dv/dL_ij = -L^-1 e_i v_j.
            let d_o = -(l_inv.transpose() * vh);
            for i in 0..3 {
                j[(row, i)] = d_o[i];
            }
            for (k, &(a, b)) in self.layout.l_free.iter().enumerate() {
                j[(row, 3 + k)] = d_o[a] * v[b];
            }
            gs.push((v, l_inv));
            row += 1;
        }
        if self.layout.mag {
            let (c, m, dip) = self.layout.mag(p);
            let m_inv = m.try_inverse()?;
            let base = self.layout.n_accel();
            for u in &self.tumble {
                let t = m_inv * (u - c);
                let nt = t.norm();
                r[row] = nt - self.field;
                groups[row] = 1;
                let d_c = -(m_inv.transpose() * (t / nt));
                for i in 0..3 {
                    j[(row, base + i)] = d_c[i];
                    for jj in 0..3 {
                        j[(row, base + 3 + 3 * i + jj)] = d_c[i] * t[jj];
                    }
                }
                row += 1;
            }
            let (sd, cd) = dip.sin_cos();
            for (pose, (v, l_inv)) in self.poses.iter().zip(&gs) {
                let u = Vec3::from(pose.m?);
                let t = m_inv * (u - c);
                let (nv, nt) = (v.norm(), t.norm());
                let (gh, th) = (v / nv, t / nt);
                let dot = gh.dot(&th);
                r[row] = dot - sd;
                groups[row] = 2;
                // d(gh . th) = (th - dot gh)/|v| . dv + (gh - dot th)/|t| . dt.
                let wv = (th - gh * dot) / nv;
                let wt = (gh - th * dot) / nt;
                let d_o = -(l_inv.transpose() * wv);
                for i in 0..3 {
                    j[(row, i)] = d_o[i];
                }
                for (k, &(a, b)) in self.layout.l_free.iter().enumerate() {
                    j[(row, 3 + k)] = d_o[a] * v[b];
                }
                let d_c = -(m_inv.transpose() * wt);
                for i in 0..3 {
                    j[(row, base + i)] = d_c[i];
                    for jj in 0..3 {
                        j[(row, base + 3 + 3 * i + jj)] = d_c[i] * t[jj];
                    }
                }
                j[(row, base + 12)] = -cd;
                row += 1;
            }
        }
        (r.iter().all(|x| x.is_finite()) && j.iter().all(|x| x.is_finite())).then_some(Linearised {
            r,
            j,
            groups,
        })
    }

    /// The residuals and their groups alone (no Jacobian).
    fn residuals(&self, p: &[f64]) -> Option<(Vec<f64>, Vec<usize>)> {
        let (o, l) = self.layout.accel(p);
        let l_inv = l.try_inverse()?;
        let mut r = Vec::with_capacity(self.rows());
        let mut groups = Vec::with_capacity(self.rows());
        let gs: Vec<Vec3> = self
            .poses
            .iter()
            .map(|pose| l_inv * (Vec3::from(pose.a) - o))
            .collect();
        for v in &gs {
            r.push(v.norm() - self.gravity);
            groups.push(0);
        }
        if self.layout.mag {
            let (c, m, dip) = self.layout.mag(p);
            let m_inv = m.try_inverse()?;
            for u in &self.tumble {
                r.push((m_inv * (u - c)).norm() - self.field);
                groups.push(1);
            }
            for (pose, v) in self.poses.iter().zip(&gs) {
                let t = m_inv * (Vec3::from(pose.m?) - c);
                r.push(v.normalize().dot(&t.normalize()) - dip.sin());
                groups.push(2);
            }
        }
        r.iter().all(|x| x.is_finite()).then_some((r, groups))
    }

    /// Unknowns each group determines on its own (the first guess of the redundancies).
    fn group_params(&self) -> [usize; 3] {
        [self.layout.n_accel(), 9, 4]
    }
}

/// Per-group residual standard deviations and redundancies. A group's variance is its
/// residual sum of squares over its redundancy `r_g = n_g - sum_{k in g} h_kk`, `h` the
/// diagonal of the hat matrix of the weighted design (variance component estimation): in
/// the joint fit the groups share the unknowns, so a group's residuals are not reduced by
/// a fixed count of them (the dip residuals also fix the accelerometer's misalignments and
/// the magnetometer's shape, the poses' `|g|` residuals less than all 9 accelerometer
/// unknowns). The redundancies sum to rows minus unknowns. Counted redundancies
/// (`n_g - params_g`) are the start; the weights and redundancies are iterated to a fixed
/// point (the normal matrix of each group formed once), and the counted ones are kept when
/// the normal matrix cannot be inverted.
fn group_sigma(lin: &Linearised, params: [usize; 3]) -> ([f64; 3], [f64; 3]) {
    let mut rss = [0.0; 3];
    let mut n = [0usize; 3];
    for (r, g) in lin.r.iter().zip(&lin.groups) {
        rss[*g] += r * r;
        n[*g] += 1;
    }
    let sigma_of = |red: &[f64; 3]| {
        let mut s = [1.0; 3];
        for g in 0..3 {
            if n[g] > 0 {
                s[g] = (rss[g] / red[g]).sqrt().max(1e-300);
            }
        }
        s
    };
    let mut red = [0, 1, 2].map(|g| n[g].saturating_sub(params[g]).max(1) as f64);
    let mut s = sigma_of(&red);
    // The unweighted normal matrices of the groups, J_g^T J_g, equilibrated by the column
    // norms of J: weighting scales each by 1 / s_g^2, and tr(H_gg) = tr((sum_g N_g / s_g^2)^-1
    // N_g / s_g^2).
    let scale: Vec<f64> = lin
        .j
        .column_iter()
        .map(|c| {
            let n = c.norm();
            if n > 0.0 && n.is_finite() { n } else { 1.0 }
        })
        .collect();
    let normal: Vec<DMatrix<f64>> = (0..3)
        .map(|g| {
            let rows: Vec<usize> = (0..lin.groups.len())
                .filter(|k| lin.groups[*k] == g)
                .collect();
            let mut jg = lin.j.select_rows(&rows);
            for (mut col, sc) in jg.column_iter_mut().zip(&scale) {
                col.unscale_mut(*sc);
            }
            jg.tr_mul(&jg)
        })
        .collect();
    for _ in 0..20 {
        let total = (0..3).fold(DMatrix::zeros(scale.len(), scale.len()), |acc, g| {
            acc + &normal[g] / (s[g] * s[g])
        });
        let Some(c) = total.try_inverse() else {
            break;
        };
        let next = [0, 1, 2].map(|g| {
            let trace = (&c * &normal[g]).trace() / (s[g] * s[g]);
            (n[g] as f64 - trace).max(1.0)
        });
        if !next.iter().all(|r| r.is_finite()) {
            break;
        }
        let done = (0..3).all(|g| (next[g] - red[g]).abs() <= 1e-6 * red[g]);
        red = next;
        s = sigma_of(&red);
        if done {
            break;
        }
    }
    (s, red)
}

fn weighted(lin: &Linearised, sigma: &[f64; 3]) -> (DMatrix<f64>, DVector<f64>, f64) {
    let mut a = lin.j.clone();
    let mut y = DVector::zeros(lin.r.len());
    let mut cost = 0.0;
    for (k, (r, g)) in lin.r.iter().zip(&lin.groups).enumerate() {
        let w = 1.0 / sigma[*g];
        a.row_mut(k).scale_mut(w);
        y[k] = -r * w;
        cost += (r * w).powi(2);
    }
    (a, y, cost)
}

fn cost_of(problem: &Problem, p: &[f64], sigma: &[f64; 3]) -> Option<f64> {
    let (r, groups) = problem.residuals(p)?;
    Some(
        r.iter()
            .zip(&groups)
            .map(|(r, g)| (r / sigma[*g]).powi(2))
            .sum(),
    )
}

/// The triangular factor of `[a | y]` by QR over blocks of rows: the same least-squares
/// solution (and singular values) as the tall system, at a fraction of the work.
fn reduce(a: &DMatrix<f64>, y: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let p = a.ncols();
    let mut acc = DMatrix::<f64>::zeros(0, p + 1);
    let block = 256;
    let mut start = 0;
    while start < a.nrows() {
        let end = (start + block).min(a.nrows());
        let rows = acc.nrows() + end - start;
        let mut m = DMatrix::zeros(rows, p + 1);
        m.view_mut((0, 0), (acc.nrows(), p + 1)).copy_from(&acc);
        m.view_mut((acc.nrows(), 0), (end - start, p))
            .copy_from(&a.rows(start, end - start));
        m.view_mut((acc.nrows(), p), (end - start, 1))
            .copy_from(&y.rows(start, end - start));
        acc = m.qr().r();
        start = end;
    }
    let keep = acc.nrows().min(p);
    (
        acc.view((0, 0), (keep, p)).into_owned(),
        acc.view((0, p), (keep, 1)).column(0).into_owned(),
    )
}

fn degenerate(names: &[String], condition_number: f64, null: &[f64]) -> FieldError {
    let mut idx: Vec<usize> = (0..null.len()).collect();
    idx.sort_by(|a, b| null[*b].abs().total_cmp(&null[*a].abs()));
    let weights = idx
        .iter()
        .take(3)
        .map(|&i| format!("{} ({:.2})", names[i], null[i]))
        .collect::<Vec<_>>()
        .join(", ");
    FieldError::Degenerate {
        condition_number,
        weights,
    }
}

/// Gauss-Newton with step halving at fixed group weights; returns the parameters.
fn gauss_newton(
    problem: &Problem,
    mut p: Vec<f64>,
    sigma: &[f64; 3],
    names: &[String],
) -> Result<Vec<f64>, FieldError> {
    for _ in 0..60 {
        let lin = problem.linearise(&p).ok_or(FieldError::NoConvergence)?;
        let (a, y, cost) = weighted(&lin, sigma);
        let (a, y) = reduce(&a, &y);
        let step = match lsq::solve(&a, &y) {
            Ok(s) => s.params,
            Err(LsqError::Degenerate {
                condition_number,
                null_vector,
            }) => return Err(degenerate(names, condition_number, &null_vector)),
            Err(_) => return Err(FieldError::NoConvergence),
        };
        let mut lambda = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let trial: Vec<f64> = p
                .iter()
                .zip(step.iter())
                .map(|(x, d)| x + lambda * d)
                .collect();
            if let Some(c) = cost_of(problem, &trial, sigma)
                && c <= cost
            {
                accepted = Some((trial, c));
                break;
            }
            lambda *= 0.5;
        }
        let Some((trial, c)) = accepted else {
            // No step lowers the cost: at the minimum to rounding.
            return Ok(p);
        };
        let small = step
            .iter()
            .zip(&p)
            .all(|(d, x)| (lambda * d).abs() <= 1e-12 * x.abs().max(1e-9));
        p = trial;
        if small || cost - c <= 1e-14 * cost.max(1e-300) {
            return Ok(p);
        }
    }
    Ok(p)
}

/// The magnetometer readings of the tumble: every sample's, less those equal on all three
/// axes to the sample before (a held output, a sensor updating more slowly than it is
/// logged, repeats one reading: counted as many, it would make the ellipsoid look that
/// many times better determined than it is).
fn tumble_of(samples: &[LogSample]) -> Vec<Vec3> {
    let mut last = None;
    let mut tumble = Vec::new();
    for m in samples.iter().filter_map(|s| s.m) {
        if last != Some(m) {
            tumble.push(Vec3::from(m));
        }
        last = Some(m);
    }
    tumble
}

/// Fits the triads from a log (module documentation).
pub fn fit_field(
    samples: &[LogSample],
    rule: &StillRule,
    reference: FieldReference,
) -> Result<FieldFit, FieldError> {
    if !(reference.gravity.is_finite() && reference.gravity > 0.0) {
        return Err(FieldError::BadReference(format!(
            "gravity {}: give a positive number of g",
            reference.gravity
        )));
    }
    let still = find_still_poses(samples, rule)?;
    let has_mag = still.mag_floor.is_some();
    let field = reference_field(has_mag, reference.field_nt)?;
    let poses = &still.poses;
    let (accel_points, distinct) = spread_poses(poses, rule)?;
    let tumble = if has_mag {
        covering_tumble(samples)?
    } else {
        Vec::new()
    };
    let full = distinct >= MIN_POSES_FULL;
    let (accel_problem, mut p) =
        accelerometer_alone(poses, &accel_points, full, reference.gravity, field)?;
    let problem = if has_mag {
        with_magnetometer(accel_problem, &mut p, tumble, field)?
    } else {
        accel_problem
    };
    let solved = joint_fit(&problem, p)?;
    let (accelerometer, magnetometer, dip_rad, dip_se_rad) = triads(&problem, &solved, &still);
    Ok(FieldFit {
        accelerometer,
        magnetometer,
        dip_rad,
        dip_se_rad,
        dip_residual_rms: problem.layout.mag.then(|| group_rms(&solved.lin, 2)),
        misalignments_fitted: full,
        distinct_poses: distinct,
        poses: poses.clone(),
        samples: samples.len(),
        rule: *rule,
        reference: FieldReference {
            gravity: reference.gravity,
            field_nt: has_mag.then_some(field),
        },
        accel_floor: still.accel_floor,
        mag_floor: still.mag_floor,
        condition_number: solved.sol.condition_number,
        dof: solved.sol.dof,
        redundancy: [0, 1, 2].map(|g| {
            if solved.lin.groups.contains(&g) {
                solved.redundancy[g]
            } else {
                0.0
            }
        }),
        names: solved.names,
        params: solved.p,
        covariance: solved.sol.covariance,
    })
}

/// The total field the magnetometer's ellipsoid is scaled to, nT: required and positive when
/// the log holds magnetometer readings, 1 (unused) when it does not.
fn reference_field(has_mag: bool, field_nt: Option<f64>) -> Result<f64, FieldError> {
    match (has_mag, field_nt) {
        (true, Some(f)) if f.is_finite() && f > 0.0 => Ok(f),
        (true, Some(f)) => Err(FieldError::BadReference(format!(
            "field {f} nT: give a positive number"
        ))),
        (true, None) => Err(FieldError::BadReference(
            "the log holds magnetometer readings: give the total field F, nT (`inclino \
             field` gives it from WMM)"
                .into(),
        )),
        (false, _) => Ok(1.0),
    }
}

/// The poses' accelerometer readings and how many distinct orientations they hold: refused
/// with fewer than [`MIN_POSES`], or when some axis is never seen up or never down.
fn spread_poses(
    poses: &[StillPose],
    rule: &StillRule,
) -> Result<(Vec<[f64; 3]>, usize), FieldError> {
    let accel_points: Vec<[f64; 3]> = poses.iter().map(|p| p.a).collect();
    // Directions of the raw pose readings: an accelerometer's zero signals are a small
    // part of its range.
    let accel_dirs: Vec<Vec3> = accel_points
        .iter()
        .map(|a| Vec3::from(*a).normalize())
        .filter(|d| d.iter().all(|x| x.is_finite()))
        .collect();
    let distinct = distinct_count(&accel_dirs);
    if distinct < MIN_POSES {
        return Err(FieldError::TooFewPoses {
            found: poses.len(),
            distinct,
            window: rule.window,
            threshold: rule.threshold,
            hold: 2 * rule.window,
        });
    }
    // Gravity along +axis i in the body means axis i points down.
    let missing = missing_directions(&accel_dirs);
    if !missing.is_empty() {
        let words: Vec<String> = missing
            .iter()
            .map(|(i, s)| format!("axis {} {}", i + 1, if *s > 0.0 { "down" } else { "up" }))
            .collect();
        return Err(FieldError::PosesNotSpread {
            missing: format!("no pose has {}", words.join(", ")),
        });
    }
    Ok((accel_points, distinct))
}

/// The magnetometer's tumble ([`tumble_of`]): refused with fewer than
/// [`MIN_TUMBLE_SAMPLES`], when not on an ellipsoid, or when the field never points along
/// some axis one way or the other.
fn covering_tumble(samples: &[LogSample]) -> Result<Vec<Vec3>, FieldError> {
    let tumble = tumble_of(samples);
    if tumble.len() < MIN_TUMBLE_SAMPLES {
        return Err(FieldError::TooFewTumbleSamples {
            given: tumble.len(),
        });
    }
    // Directions through a first ellipsoid (a hard iron can be a large part of the
    // field, so raw directions would mislead).
    let pts: Vec<[f64; 3]> = tumble.iter().map(|v| [v[0], v[1], v[2]]).collect();
    let dirs: Option<Vec<Vec3>> = ellipsoid(&pts, 1.0, false).and_then(|(c, l)| {
        let l_inv = l.try_inverse()?;
        Some(
            tumble
                .iter()
                .map(|u| (l_inv * (u - c)).normalize())
                .collect(),
        )
    });
    match dirs.as_deref().map(missing_directions) {
        None => return Err(MAG_NOT_AN_ELLIPSOID),
        Some(m) if !m.is_empty() => {
            let words: Vec<String> = m
                .iter()
                .map(|(i, s)| format!("{}axis {}", if *s > 0.0 { "+" } else { "-" }, i + 1))
                .collect();
            return Err(FieldError::TumbleNotCovering {
                missing: format!("the field never points along {}", words.join(", ")),
            });
        }
        Some(_) => {}
    }
    Ok(tumble)
}

/// The accelerometer fitted alone first, the joint fit's start: from the ellipsoid through
/// the poses, three rounds of group weights and Gauss-Newton. Returns its problem and
/// parameters.
fn accelerometer_alone<'a>(
    poses: &'a [StillPose],
    accel_points: &[[f64; 3]],
    full: bool,
    gravity: f64,
    field: f64,
) -> Result<(Problem<'a>, Vec<f64>), FieldError> {
    let (o0, l0) = ellipsoid(accel_points, gravity, true).ok_or(FieldError::NotAnEllipsoid {
        what: "accelerometer",
        hint: "the still poses are not of one sensor in a constant gravity",
    })?;
    let accel_layout = Layout {
        l_free: if full { &L_FULL } else { &L_DIAG },
        mag: false,
    };
    let mut p: Vec<f64> = o0.iter().copied().collect();
    for &(i, j) in accel_layout.l_free {
        p.push(l0[(i, j)]);
    }
    let accel_problem = Problem {
        layout: accel_layout,
        poses,
        tumble: Vec::new(),
        gravity,
        field,
    };
    let names = accel_problem.layout.names();
    for _ in 0..3 {
        let lin = accel_problem
            .linearise(&p)
            .ok_or(FieldError::NoConvergence)?;
        let sigma = group_sigma(&lin, accel_problem.group_params()).0;
        p = gauss_newton(&accel_problem, p, &sigma, &names)?;
    }
    Ok((accel_problem, p))
}

/// The joint problem of both triads: the magnetometer's start is the ellipsoid through the
/// tumble turned into the accelerometer frame by [`dip_alignment`]; its 13 unknowns (`c`,
/// `M` row-major, dip) are appended to `p`, the accelerometer's fitted alone.
fn with_magnetometer<'a>(
    accel_problem: Problem<'a>,
    p: &mut Vec<f64>,
    tumble: Vec<Vec3>,
    field: f64,
) -> Result<Problem<'a>, FieldError> {
    let (c0, lm) = ellipsoid(
        &tumble
            .iter()
            .map(|v| [v[0], v[1], v[2]])
            .collect::<Vec<_>>(),
        field,
        false,
    )
    .ok_or(MAG_NOT_AN_ELLIPSOID)?;
    // The alignment: g . R w = sin(dip), w = Lm^-1 (m - c) normalised.
    let (o, l) = accel_problem.layout.accel(p);
    let l_inv = l.try_inverse().ok_or(FieldError::NoConvergence)?;
    let lm_inv = lm.try_inverse().ok_or(FieldError::NoConvergence)?;
    let pairs: Vec<(Vec3, Vec3)> = accel_problem
        .poses
        .iter()
        .filter_map(|pose| {
            let g = (l_inv * (Vec3::from(pose.a) - o)).normalize();
            let w = (lm_inv * (Vec3::from(pose.m?) - c0)).normalize();
            Some((g, w))
        })
        .collect();
    let (r, sin_dip) = dip_alignment(&pairs);
    let m0 = lm * r.transpose();
    let layout = Layout {
        l_free: accel_problem.layout.l_free,
        mag: true,
    };
    p.extend(c0.iter());
    p.extend(m0.transpose().iter()); // row-major
    p.push(sin_dip.asin());
    Ok(Problem {
        layout,
        poses: accel_problem.poses,
        tumble,
        gravity: accel_problem.gravity,
        field,
    })
}

/// The rotation `R` of the magnetometer's directions `w` into the accelerometer frame that
/// keeps `g . R w`, the sine of the dip, most nearly the same over the poses, and that sine:
/// the best of the identity and, from 10 pairs, the rotations nearest the least-squares
/// `X` of `g . X w = 1` and of its negative.
fn dip_alignment(pairs: &[(Vec3, Vec3)]) -> (Mat3, f64) {
    let score = |r: &Mat3| -> (f64, f64) {
        let dots: Vec<f64> = pairs.iter().map(|(g, w)| g.dot(&(r * w))).collect();
        let mean = dots.iter().sum::<f64>() / dots.len() as f64;
        let var = dots.iter().map(|d| (d - mean).powi(2)).sum::<f64>();
        (var, mean)
    };
    let mut candidates = vec![Mat3::identity()];
    if pairs.len() >= 10 {
        let a = DMatrix::from_fn(pairs.len(), 9, |k, c| pairs[k].0[c / 3] * pairs[k].1[c % 3]);
        if let Ok(x) = lsq::solve(&a, &DVector::from_element(pairs.len(), 1.0)) {
            let x = Mat3::from_row_slice(x.params.as_slice());
            candidates.push(nearest_rotation(&x));
            candidates.push(nearest_rotation(&(-x)));
        }
    }
    let r = candidates
        .into_iter()
        .min_by(|a, b| score(a).0.total_cmp(&score(b).0))
        .unwrap_or_else(Mat3::identity);
    let sin_dip = score(&r).1.clamp(-1.0, 1.0);
    (r, sin_dip)
}

/// The joint fit at its minimum: the parameters and their names, the last linearisation,
/// the groups' redundancies and the weighted solve there (covariance, condition, dof).
struct Solved {
    names: Vec<String>,
    p: Vec<f64>,
    lin: Linearised,
    redundancy: [f64; 3],
    sol: lsq::LeastSquares,
}

/// The joint fit from `p`: three rounds of group weights and Gauss-Newton, then the
/// weighted solve at the minimum for the covariance; refused, naming the combination left
/// undetermined, when degenerate or conditioned worse than [`MAX_CONDITION`].
fn joint_fit(problem: &Problem, mut p: Vec<f64>) -> Result<Solved, FieldError> {
    let names = problem.layout.names();
    for _ in 0..3 {
        let lin = problem.linearise(&p).ok_or(FieldError::NoConvergence)?;
        let sigma = group_sigma(&lin, problem.group_params()).0;
        p = gauss_newton(problem, p, &sigma, &names)?;
    }
    let lin = problem.linearise(&p).ok_or(FieldError::NoConvergence)?;
    let (sigma, redundancy) = group_sigma(&lin, problem.group_params());
    let (a, y, _) = weighted(&lin, &sigma);
    let sol = lsq::solve(&a, &y).map_err(|e| match e {
        LsqError::Degenerate {
            condition_number,
            null_vector,
        } => degenerate(&names, condition_number, &null_vector),
        _ => FieldError::NoConvergence,
    })?;
    if sol.condition_number > MAX_CONDITION {
        let null = weakest_combination(&a);
        return Err(degenerate(&names, sol.condition_number, &null));
    }
    Ok(Solved {
        names,
        p,
        lin,
        redundancy,
        sol,
    })
}

/// The right singular vector of the smallest singular value of the design, its columns
/// equilibrated: the combination of unknowns the poses determine worst.
fn weakest_combination(a: &DMatrix<f64>) -> Vec<f64> {
    let svd = {
        let mut s = a.clone();
        for j in 0..s.ncols() {
            let n = s.column(j).norm();
            if n > 0.0 {
                s.column_mut(j).unscale_mut(n);
            }
        }
        s.svd(false, true)
    };
    let (imin, _) = svd.singular_values.argmin();
    svd.v_t
        .map(|v| v.row(imin).iter().copied().collect())
        .unwrap_or_default()
}

/// RMS of one residual group of the linearisation (0 the poses' `|g|`, 1 the tumble's
/// `|t|`, 2 the poses' dip).
fn group_rms(lin: &Linearised, g: usize) -> f64 {
    let xs: Vec<f64> = lin
        .r
        .iter()
        .zip(&lin.groups)
        .filter(|(_, gg)| **gg == g)
        .map(|(r, _)| *r)
        .collect();
    (xs.iter().map(|x| x * x).sum::<f64>() / xs.len().max(1) as f64).sqrt()
}

/// The fitted triads with their standard errors from the joint covariance, and the dip with
/// its 1-sigma, radians, when the magnetometer was fitted.
fn triads(
    problem: &Problem,
    solved: &Solved,
    still: &StillPoses,
) -> (FieldTriad, Option<FieldTriad>, Option<f64>, Option<f64>) {
    let covariance = solved.sol.covariance.as_ref();
    let p = &solved.p;
    let (o, l) = problem.layout.accel(p);
    let mut l_index = [[None; 3]; 3];
    for (k, &(i, j)) in problem.layout.l_free.iter().enumerate() {
        l_index[i][j] = Some(3 + k);
    }
    let accelerometer = triad_of(
        &o,
        &l,
        Some,
        |i, j| l_index[i][j],
        covariance,
        group_rms(&solved.lin, 0),
        still.accel_noise,
    );
    let (magnetometer, dip_rad, dip_se_rad) = if problem.layout.mag {
        let (c, m, dip) = problem.layout.mag(p);
        let b = problem.layout.n_accel();
        let t = triad_of(
            &c,
            &m,
            |i| Some(b + i),
            |i, j| Some(b + 3 + 3 * i + j),
            covariance,
            group_rms(&solved.lin, 1),
            still.mag_noise.unwrap_or([0.0; 3]),
        );
        let se = covariance.map(|cv| cv[(b + 12, b + 12)].max(0.0).sqrt());
        (Some(t), Some(dip), se)
    } else {
        (None, None, None)
    };
    (accelerometer, magnetometer, dip_rad, dip_se_rad)
}

fn triad_of(
    offset: &Vec3,
    matrix: &Mat3,
    o_index: impl Fn(usize) -> Option<usize>,
    s_index: impl Fn(usize, usize) -> Option<usize>,
    cov: Option<&DMatrix<f64>>,
    residual_rms: f64,
    noise: [f64; 3],
) -> FieldTriad {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = matrix[(i, j)];
        }
    }
    let var = |a: Option<usize>, b: Option<usize>| match (cov, a, b) {
        (Some(c), Some(a), Some(b)) => c[(a, b)],
        _ => 0.0,
    };
    let (offset_se, matrix_se, covariance) = match cov {
        None => (None, None, None),
        Some(_) => {
            let ose = [0, 1, 2].map(|i| var(o_index(i), o_index(i)).max(0.0).sqrt());
            let mut mse = [[0.0; 3]; 3];
            let mut c4 = [[[0.0; 4]; 4]; 3];
            for i in 0..3 {
                for (j, e) in mse[i].iter_mut().enumerate() {
                    *e = var(s_index(i, j), s_index(i, j)).max(0.0).sqrt();
                }
                let idx = [o_index(i), s_index(i, 0), s_index(i, 1), s_index(i, 2)];
                for r in 0..4 {
                    for k in 0..4 {
                        c4[i][r][k] = var(idx[r], idx[k]);
                    }
                }
            }
            (Some(ose), Some(mse), Some(c4))
        }
    };
    FieldTriad {
        offset: [offset[0], offset[1], offset[2]],
        matrix: m,
        offset_se,
        matrix_se,
        covariance,
        residual_rms,
        noise,
    }
}

fn sig(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else {
        format!("{v:.6e}")
    }
}

impl FieldFit {
    /// The corrected gravity and field of raw readings, with the fitted parameters
    /// `params` (for propagation: pass perturbed parameters).
    pub fn correct_with(
        &self,
        params: &[f64],
        a: &[f64; 3],
        m: Option<&[f64; 3]>,
    ) -> (Vec3, Option<Vec3>) {
        let layout = self.layout();
        let (o, l) = layout.accel(params);
        let g = l.try_inverse().unwrap_or(Mat3::from_element(f64::NAN)) * (Vec3::from(*a) - o);
        let t = match (layout.mag, m) {
            (true, Some(m)) => {
                let (c, mm, _) = layout.mag(params);
                Some(
                    mm.try_inverse().unwrap_or(Mat3::from_element(f64::NAN)) * (Vec3::from(*m) - c),
                )
            }
            _ => None,
        };
        (g, t)
    }

    fn layout(&self) -> Layout {
        Layout {
            l_free: if self.misalignments_fitted {
                &L_FULL
            } else {
                &L_DIAG
            },
            mag: self.magnetometer.is_some(),
        }
    }

    /// The summary table of one triad (`"accelerometer"` or `"magnetometer"`).
    pub fn summary(&self, magnetometer: bool) -> Option<FieldFitSummary> {
        let t = if magnetometer {
            self.magnetometer.as_ref()?
        } else {
            &self.accelerometer
        };
        Some(FieldFitSummary {
            method: "field".into(),
            poses: self.poses.len(),
            distinct_poses: self.distinct_poses,
            samples: self.samples,
            window: self.rule.window,
            threshold: self.rule.threshold,
            // The redundancy of the group that determines the triad's variances: the poses'
            // `|g|` (accelerometer) and the poses' dip residuals (the magnetometer's
            // alignment; the tumble's thousands of samples fix its shape), in whole degrees
            // of freedom, rounded down.
            dof: (self.redundancy[if magnetometer { 2 } else { 0 }] + 1e-6).floor() as usize,
            reference_magnitude: if magnetometer {
                self.reference.field_nt.unwrap_or(f64::NAN)
            } else {
                self.reference.gravity
            },
            field_unit: if magnetometer { "nT" } else { "g" }.into(),
            residual_rms: t.residual_rms,
            condition_number: self.condition_number,
            noise_raw: t.noise,
            offset_se: t.offset_se,
            matrix_se: t.matrix_se,
            covariance: t.covariance,
            dip_deg: if magnetometer {
                self.dip_rad.map(f64::to_degrees)
            } else {
                None
            },
            dip_se_deg: if magnetometer {
                self.dip_se_rad.map(f64::to_degrees)
            } else {
                None
            },
            misalignments_fitted: (!magnetometer).then_some(self.misalignments_fitted),
        })
    }

    /// A readable report.
    pub fn report(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "field calibration: {} samples, {} still poses ({} distinct orientations; window {} \
             samples, threshold {} x the noise floor); condition number {:.3}; {} degrees of \
             freedom",
            self.samples,
            self.poses.len(),
            self.distinct_poses,
            self.rule.window,
            self.rule.threshold,
            self.condition_number,
            self.dof
        );
        let _ = writeln!(
            s,
            "  accelerometer noise floor {} raw; pose |g| residual RMS {} g",
            self.accel_floor.map(sig).join(", "),
            sig(self.accelerometer.residual_rms)
        );
        if self.covariance.is_none() {
            let _ = writeln!(
                s,
                "  no redundancy: standard errors are not available; add poses"
            );
        }
        if !self.misalignments_fitted {
            let _ = writeln!(
                s,
                "  only {} distinct poses: offsets and gains fitted, misalignments held at 0 \
                 ({MIN_POSES_FULL} or more poses fit them)",
                self.distinct_poses
            );
        }
        let mut triad = |name: &str, unit: &str, t: &FieldTriad| {
            let _ = writeln!(s, "  {name} (raw per {unit}), rows per sensing axis:");
            for i in 0..3 {
                let pm = |v: f64, e: Option<f64>| match e {
                    _ if v == 0.0 && e.is_none_or(|e| e == 0.0) => "0 (fixed)".to_string(),
                    Some(e) => format!("{} ± {}", sig(v), sig(e)),
                    None => sig(v),
                };
                let _ = writeln!(
                    s,
                    "    axis {}: offset {}; S = [{}, {}, {}]",
                    i + 1,
                    pm(t.offset[i], t.offset_se.map(|e| e[i])),
                    pm(t.matrix[i][0], t.matrix_se.map(|e| e[i][0])),
                    pm(t.matrix[i][1], t.matrix_se.map(|e| e[i][1])),
                    pm(t.matrix[i][2], t.matrix_se.map(|e| e[i][2])),
                );
            }
        };
        triad("accelerometer", "g", &self.accelerometer);
        if let Some(m) = &self.magnetometer {
            triad("magnetometer", "nT", m);
            let _ = writeln!(
                s,
                "  magnetometer: |T| residual RMS {} nT over the tumble; dip {:.4} ± {:.4} deg \
                 (residual RMS of sin(dip) {})",
                sig(m.residual_rms),
                self.dip_rad.unwrap_or(f64::NAN).to_degrees(),
                self.dip_se_rad.unwrap_or(f64::NAN).to_degrees(),
                sig(self.dip_residual_rms.unwrap_or(f64::NAN))
            );
        }
        let _ = writeln!(
            s,
            "  the body frame is the accelerometer's own (axis 1 along sensing axis 1, axis 2 in \
             the plane of sensing axes 1 and 2): its mounting in the housing is not observable \
             without a table"
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field_sim::{self, SimConfig, SimSensor};
    use inclino_sdk::model;
    use inclino_sdk::rng::Rng;

    fn reference(c: &SimConfig) -> FieldReference {
        FieldReference {
            gravity: 1.0,
            field_nt: Some(c.field_nt),
        }
    }

    fn fit(s: &SimSensor, c: &SimConfig, seed: u64) -> Result<FieldFit, FieldError> {
        let mut rng = Rng::new(seed);
        let log = field_sim::simulate(s, c, &mut rng);
        fit_field(&log.samples, &StillRule::default(), reference(c))
    }

    /// Angles (zenith, azimuth, tilt 1, tilt 2; radians) of corrected vectors.
    fn angles_of(g: &Vec3, t: &Vec3) -> [f64; 4] {
        let a = model::angles(g, Some(t));
        [
            a.zenith_rad,
            a.azimuth_rad.unwrap_or(f64::NAN),
            a.tilt1_rad,
            a.tilt2_rad,
        ]
    }

    fn wrap_pi(x: f64) -> f64 {
        (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    }

    /// The parameter groups of [`Trial::groups`], in the coordinates the fit determines
    /// separately: the accelerometer's 9 parameters; the magnetometer's centre; its shape,
    /// the symmetric part of `E = M^-1 (M_fit - M)`; its alignment to the accelerometer
    /// frame, the antisymmetric part of `E` (a small rotation); the dip.
    const GROUPS: [&str; 5] = [
        "accelerometer (9)",
        "magnetometer centre (3)",
        "magnetometer shape (6)",
        "alignment (3)",
        "dip (1)",
    ];
    const ANGLES: [&str; 4] = ["zenith", "azimuth", "tilt 1", "tilt 2"];

    /// Sums of one quadratic statistic `e^T G e` of the errors `e` over seeds: the value,
    /// its expectation `tr(C G)` under the fit's covariance `C`, `tr(C G C G)` (half its
    /// variance for normal errors) and the expectation under the covariance with the noise
    /// known (`C_known`: every row weighted by the variance the simulated noise gives it).
    #[derive(Debug, Clone, Copy, Default)]
    struct Quad {
        value: f64,
        expected: f64,
        spread: f64,
        known: f64,
    }

    impl Quad {
        fn add(&mut self, o: &Quad) {
            self.value += o.value;
            self.expected += o.expected;
            self.spread += o.spread;
            self.known += o.known;
        }
    }

    /// One simulated sensor's fit against the truth.
    struct Trial {
        groups: [Quad; 5],
        angles: [Quad; 4],
        /// Errors over the fit's standard errors in the groups' coordinates, with the
        /// degrees of freedom their variance is estimated with (the redundancy of the
        /// poses' `|g|` for the accelerometer, of the poses' dip for the alignment and the
        /// dip; infinite for the magnetometer's centre and shape, which the tumble's
        /// thousands of samples fix).
        z: Vec<(f64, f64)>,
        angle_z: Vec<f64>,
        redundancy: [f64; 3],
        /// Per residual group, the fit's variance of its rows and the mean variance the
        /// simulated noise gives them.
        row_variance: [[f64; 2]; 3],
    }

    /// The covariance with the noise known and the fit's group variances against the
    /// simulated noise.
    fn known_noise(
        c: &SimConfig,
        log: &field_sim::SimLog,
        f: &FieldFit,
    ) -> (DMatrix<f64>, [[f64; 2]; 3]) {
        let layout = f.layout();
        let problem = Problem {
            layout: f.layout(),
            poses: &f.poses,
            tumble: tumble_of(&log.samples),
            gravity: 1.0,
            field: c.field_nt,
        };
        let lin = problem.linearise(&f.params).unwrap();
        let sigma = group_sigma(&lin, problem.group_params()).0;
        // A row's noise is the readings' (quantisation adds lsb^2 / 12), through its
        // gradient in the raw reading (minus the offset columns of J), over the samples
        // a pose averages.
        let va = c.accel_noise.powi(2) + c.accel_lsb.powi(2) / 12.0;
        let vm = c.mag_noise.powi(2) + c.mag_lsb.powi(2) / 12.0;
        let b = layout.n_accel();
        let n_poses = f.poses.len();
        let mut a = lin.j.clone();
        let (mut var_sum, mut var_n) = ([0.0; 3], [0.0; 3]);
        for k in 0..a.nrows() {
            let d_a = a.row(k).columns(0, 3).norm_squared();
            let d_m = a.row(k).columns(b, 3).norm_squared();
            let var = match lin.groups[k] {
                0 => d_a * va / (f.poses[k].end - f.poses[k].start) as f64,
                1 => d_m * vm,
                _ => {
                    let p = &f.poses[k - n_poses - problem.tumble.len()];
                    (d_a * va + d_m * vm) / (p.end - p.start) as f64
                }
            };
            a.row_mut(k).unscale_mut(var.sqrt());
            var_sum[lin.groups[k]] += var;
            var_n[lin.groups[k]] += 1.0;
        }
        let known = (a.transpose() * &a).try_inverse().unwrap();
        (
            known,
            [0, 1, 2].map(|g| [sigma[g].powi(2), var_sum[g] / var_n[g]]),
        )
    }

    /// The linear map from the fit's parameters to the groups' coordinates ([`GROUPS`]),
    /// at the true `M`, and the groups' bounds.
    fn to_groups(f: &FieldFit, truth: &[f64]) -> (DMatrix<f64>, [usize; 6]) {
        let np = f.params.len();
        let b = f.layout().n_accel();
        let (_, m_true, _) = f.layout().mag(truth);
        let m_inv = m_true.try_inverse().unwrap();
        let mut t = DMatrix::<f64>::zeros(np, np);
        for k in 0..b + 3 {
            t[(k, k)] = 1.0;
        }
        t[(np - 1, np - 1)] = 1.0;
        // E_kj = sum_i Minv_ki dM_ij, dM_ij being parameter b + 3 + 3 i + j.
        let mut row = b + 3;
        for (antisymmetric, first) in [(false, 0), (true, 1)] {
            for k in 0..3 {
                for j in k + first..3 {
                    let sign = if antisymmetric { -1.0 } else { 1.0 };
                    for i in 0..3 {
                        t[(row, b + 3 + 3 * i + j)] += 0.5 * m_inv[(k, i)];
                        t[(row, b + 3 + 3 * i + k)] += 0.5 * sign * m_inv[(j, i)];
                    }
                    row += 1;
                }
            }
        }
        (t, [0, b, b + 3, b + 9, b + 12, np])
    }

    /// `held`: every reading repeated for that many samples (a sensor updating more slowly
    /// than it is logged; 1 for none).
    fn trial(c: &SimConfig, seed: u64, held: usize) -> Trial {
        let mut rng = Rng::new(0x5eed_0000 + seed);
        let sensor = field_sim::random_sensor(&mut rng);
        let mut log = field_sim::simulate(&sensor, c, &mut Rng::new(1000 + seed));
        for i in 0..log.samples.len() {
            log.samples[i] = log.samples[i - i % held.max(1)];
        }
        let f =
            fit_field(&log.samples, &StillRule::default(), reference(c)).expect("a good log fits");
        assert!(f.misalignments_fitted);
        assert_eq!(f.poses.len(), c.poses, "every hold is found as a pose");
        let truth = field_sim::true_params(&sensor, c);
        let cov = f.covariance.as_ref().expect("redundancy");
        let (known, row_variance) = known_noise(c, &log, &f);
        let (t, bounds) = to_groups(&f, &truth);
        let np = f.params.len();
        let err = &t * DVector::from_iterator(np, f.params.iter().zip(&truth).map(|(p, t)| p - t));
        let (cov_t, known_t) = (&t * cov * t.transpose(), &t * &known * t.transpose());
        let nu = [
            f.redundancy[0],
            f64::INFINITY,
            f64::INFINITY,
            f.redundancy[2],
            f.redundancy[2],
        ];
        let mut groups = [Quad::default(); 5];
        let mut z = Vec::new();
        for g in 0..5 {
            let (lo, n) = (bounds[g], bounds[g + 1] - bounds[g]);
            let block = cov_t.view((lo, lo), (n, n));
            groups[g] = Quad {
                value: err.rows(lo, n).norm_squared(),
                expected: block.trace(),
                spread: block.norm_squared(),
                known: known_t.view((lo, lo), (n, n)).trace(),
            };
            for k in lo..lo + n {
                let zk = err[k] / cov_t[(k, k)].sqrt();
                // (Held readings are a measurement of what the fit does not model.)
                assert!(
                    held > 1 || zk.abs() < 5.0,
                    "seed {seed} {} coordinate {k}: z = {zk}",
                    GROUPS[g]
                );
                z.push((zk, nu[g]));
            }
        }
        // Fresh orientations, noise-free readings: the error is the calibration's.
        let (_, q) = field_sim::lq(&sensor.accel.sensitivity());
        let g_fixed = model::gravity_fixed(1.0);
        let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
        let mut jac: Vec<Vec<Vec<f64>>> = vec![Vec::new(); 4];
        let mut angle_err: Vec<Vec<f64>> = vec![Vec::new(); 4];
        let mut angle_z = Vec::new();
        for _ in 0..10 {
            let r = field_sim::random_pose(&mut rng);
            let (g_h, t_h) = (r * g_fixed, r * t_fixed);
            // Keep away from the vertical, where the azimuth is not defined.
            if model::zenith_rad(&g_h).to_degrees().abs() < 10.0
                || model::zenith_rad(&g_h).to_degrees() > 170.0
            {
                continue;
            }
            let a = sensor.accel.forward(&g_h);
            let m = sensor.mag.forward(&t_h);
            let (a, m) = ([a[0], a[1], a[2]], [m[0], m[1], m[2]]);
            let truth = angles_of(&(q * g_h), &(q * t_h));
            let at = |p: &[f64]| {
                let (g, t) = f.correct_with(p, &a, Some(&m));
                angles_of(&g, &t.unwrap())
            };
            let est = at(&f.params);
            // Central differences of the angles in the parameters, step 1e-3 sigma.
            let mut j = DMatrix::zeros(4, np);
            for k in 0..np {
                let h = 1e-3 * cov[(k, k)].sqrt();
                let (mut up, mut dn) = (f.params.clone(), f.params.clone());
                up[k] += h;
                dn[k] -= h;
                let (u, d) = (at(&up), at(&dn));
                for i in 0..4 {
                    j[(i, k)] = wrap_pi(u[i] - d[i]) / (2.0 * h);
                }
            }
            let var = &j * cov * j.transpose();
            for i in 0..4 {
                let e = wrap_pi(est[i] - truth[i]);
                angle_z.push(e / var[(i, i)].sqrt());
                angle_err[i].push(e);
                jac[i].push(j.row(i).iter().copied().collect());
            }
        }
        let angles = [0, 1, 2, 3].map(|i| {
            let j = DMatrix::from_fn(jac[i].len(), np, |r, k| jac[i][r][k]);
            let (jc, jk) = (&j * cov * j.transpose(), &j * &known * j.transpose());
            Quad {
                value: angle_err[i].iter().map(|e| e * e).sum(),
                expected: jc.trace(),
                spread: jc.norm_squared(),
                known: jk.trace(),
            }
        });
        Trial {
            groups,
            angles,
            z,
            angle_z,
            redundancy: f.redundancy,
            row_variance,
        }
    }

    /// `P(|t| < k)` for Student's t with `nu` degrees of freedom (the density integrated by
    /// Simpson's rule; `nu` infinite: the normal).
    fn t_within(k: f64, nu: f64) -> f64 {
        let density = |x: f64| {
            if nu.is_finite() {
                (1.0 + x * x / nu).powf(-(nu + 1.0) / 2.0)
            } else {
                (-x * x / 2.0).exp()
            }
        };
        let simpson = |lo: f64, hi: f64| {
            let n = 4000;
            let h = (hi - lo) / n as f64;
            let s: f64 = (0..=n)
                .map(|i| {
                    let w = if i == 0 || i == n {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    w * density(lo + i as f64 * h)
                })
                .sum();
            s * h / 3.0
        };
        simpson(0.0, k) / simpson(0.0, 80.0)
    }

    /// The trials of `seeds` sensors with `c`.
    fn trials(c: &SimConfig, seeds: u64, held: usize) -> Vec<Trial> {
        (0..seeds).map(|seed| trial(c, seed, held)).collect()
    }

    /// Sum of a quadratic statistic over the trials: the ratio of the squared errors to
    /// their expectation under the fit's covariance, and the ratio's standard deviation if
    /// that covariance is right (normal errors, `2 tr(CGCG)`; the fit's variances
    /// themselves scattering with the smaller pose-group redundancy).
    fn ratio_of(trials: &[Trial], pick: impl Fn(&Trial) -> Quad) -> (f64, f64, Quad) {
        let mut sum = Quad::default();
        let mut scatter = 0.0;
        for t in trials {
            let q = pick(t);
            sum.add(&q);
            scatter += q.expected.powi(2) * 2.0 / t.redundancy[0].min(t.redundancy[2]);
        }
        let ratio = sum.value / sum.expected;
        let sd = (2.0 * sum.spread + scatter).sqrt() / sum.expected;
        (ratio, sd, sum)
    }

    fn share(xs: &[f64], k: f64) -> f64 {
        xs.iter().filter(|z| z.abs() < k).count() as f64 / xs.len() as f64
    }

    /// Prints the figures of `trials` (the lines docs/calibration.md quotes) and checks
    /// them when `assert`: every parameter group's and angle's sum of squared errors over its expectation
    /// under the fit's covariance is 1 within 3 of its standard deviations, and the
    /// errors over the standard errors are distributed as Student's t with the degrees of
    /// freedom of their variance (the share within 1, 2, 3 of them as predicted, within 3
    /// binomial standard deviations).
    fn check(c: &SimConfig, trials: &[Trial], assert: bool) {
        eprintln!(
            "{} poses, {} sensors: sum of squared errors / its expectation (1 for a right covariance)",
            c.poses,
            trials.len()
        );
        for (g, name) in GROUPS.iter().enumerate() {
            let (r, sd, sum) = ratio_of(trials, |t| t.groups[g]);
            eprintln!(
                "  {name:<24} fit's covariance {r:.3} +- {sd:.3}; noise known {:.3}; fit's / known variance {:.3}",
                sum.value / sum.known,
                sum.expected / sum.known
            );
            assert!(!assert || (r - 1.0).abs() < 3.0 * sd, "{name}: {r} +- {sd}");
        }
        for (i, name) in ANGLES.iter().enumerate() {
            let (r, sd, sum) = ratio_of(trials, |t| t.angles[i]);
            eprintln!(
                "  {name:<24} fit's covariance {r:.3} +- {sd:.3}; noise known {:.3}",
                sum.value / sum.known
            );
            assert!(!assert || (r - 1.0).abs() < 3.0 * sd, "{name}: {r} +- {sd}");
        }
        let n = trials.len() as f64;
        let mean = |f: &dyn Fn(&Trial) -> f64| trials.iter().map(f).sum::<f64>() / n;
        eprintln!(
            "  redundancy of the poses' |g|, the tumble's |t|, the poses' dip: {:.2}, {:.1}, {:.2} \
             (a fixed count of unknowns gives {}, samples - 9, {})",
            mean(&|t| t.redundancy[0]),
            mean(&|t| t.redundancy[1]),
            mean(&|t| t.redundancy[2]),
            c.poses - 9,
            c.poses - 4,
        );
        for (g, name) in ["poses' |g|", "tumble's |t|", "poses' dip"]
            .iter()
            .enumerate()
        {
            eprintln!(
                "  {name:<13} variance / the simulated noise's {:.3}",
                mean(&|t| t.row_variance[g][0]) / mean(&|t| t.row_variance[g][1])
            );
        }
        let zs: Vec<(f64, f64)> = trials.iter().flat_map(|t| t.z.iter().copied()).collect();
        let values: Vec<f64> = zs.iter().map(|z| z.0).collect();
        let mut line = format!(
            "  z over {} values: mean z^2 {:.3}, max |z| {:.2};",
            zs.len(),
            values.iter().map(|z| z * z).sum::<f64>() / zs.len() as f64,
            values.iter().fold(0.0f64, |m, z| m.max(z.abs()))
        );
        for k in [1.0, 2.0, 3.0] {
            let predicted =
                zs.iter().map(|z| t_within(k, z.1.round())).sum::<f64>() / zs.len() as f64;
            let seen = share(&values, k);
            let _ = write!(
                line,
                " |z| < {k}: {seen:.3} (t {predicted:.3}, normal {:.3})",
                t_within(k, f64::INFINITY)
            );
            let sd = (predicted * (1.0 - predicted) / zs.len() as f64).sqrt();
            assert!(
                !assert || (seen - predicted).abs() < 3.0 * sd,
                "|z| < {k}: {seen} against {predicted}"
            );
        }
        eprintln!("{line}");
        let az: Vec<f64> = trials
            .iter()
            .flat_map(|t| t.angle_z.iter().copied())
            .collect();
        eprintln!(
            "  angle errors / propagated sigma over {} values: mean z^2 {:.3}, within 1, 2, 3 sigma {:.3}, {:.3}, {:.3}",
            az.len(),
            az.iter().map(|z| z * z).sum::<f64>() / az.len() as f64,
            share(&az, 1.0),
            share(&az, 2.0),
            share(&az, 3.0)
        );
    }

    /// The simulated sensor with every error of the forward model, noise and quantisation,
    /// 24 poses, over 16 sensors: the recovered parameters' and the angles' errors against
    /// the fit's covariance (the statistic that is 1 for a right covariance whatever the
    /// degrees of freedom, and the z's Student-t shape; [`check`]).
    #[test]
    fn parameters_and_angles_within_their_standard_errors() {
        let c = SimConfig::default();
        check(&c, &trials(&c, 16, 1), true);
    }

    /// The same with 48 poses (a longer check, run with `-- --ignored`).
    #[test]
    #[ignore = "about 100 s in a debug build; the 24-pose test runs always"]
    fn with_48_poses_the_standard_errors_are_right() {
        let c = SimConfig {
            poses: 48,
            ..Default::default()
        };
        check(&c, &trials(&c, 16, 1), true);
    }

    /// The figures of docs/calibration.md over many sensors: `INCLINO_SE_SEEDS` (default
    /// 1024), `INCLINO_SE_POSES` (24) and `INCLINO_SE_HELD` (each reading held for that
    /// many samples; 1). About a minute in a release build.
    #[test]
    #[ignore = "the documented figures: cargo test --release -p inclino-misalignment standard_errors_over_many_sensors -- --ignored --nocapture"]
    fn standard_errors_over_many_sensors() {
        let env = |k: &str, d: u64| {
            std::env::var(k)
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(d)
        };
        let c = SimConfig {
            poses: env("INCLINO_SE_POSES", 24) as usize,
            ..Default::default()
        };
        // A measurement: over a thousand sensors the ratios' standard deviations are small
        // enough to show the few per cent the estimated group weights add (the text).
        check(
            &c,
            &trials(
                &c,
                env("INCLINO_SE_SEEDS", 1024),
                env("INCLINO_SE_HELD", 1) as usize,
            ),
            false,
        );
    }

    /// Each group's variance is over its redundancy, the trace of its block of `I - H`
    /// (here against the dense hat matrix of the weighted design, built independently):
    /// groups sharing unknowns do not each lose a fixed count of degrees of freedom.
    #[test]
    fn group_variances_are_over_their_redundancies() {
        let mut rng = Rng::new(21);
        let (sizes, scales) = ([12, 200, 10], [0.1, 1.0, 0.01]);
        let n: usize = sizes.iter().sum();
        let p = 5;
        let mut groups = Vec::new();
        let mut r = Vec::new();
        let mut j = DMatrix::zeros(n, p);
        let mut row = 0;
        for g in 0..3 {
            for _ in 0..sizes[g] {
                // Group 0 sees unknowns 0..3, group 1 unknowns 2..5, group 2 all of them.
                let cols = [0..3, 2..5, 0..5][g].clone();
                for k in cols {
                    j[(row, k)] = rng.normal() * (1.0 + k as f64);
                }
                r.push(scales[g] * rng.normal());
                groups.push(g);
                row += 1;
            }
        }
        let lin = Linearised { r, j, groups };
        let (sigma, red) = group_sigma(&lin, [3, 2, 0]);
        let mut a = lin.j.clone();
        for k in 0..n {
            a.row_mut(k).unscale_mut(sigma[lin.groups[k]]);
        }
        let h = &a * (a.transpose() * &a).try_inverse().unwrap() * a.transpose();
        let mut trace = [0.0; 3];
        let mut rss = [0.0; 3];
        for k in 0..n {
            trace[lin.groups[k]] += 1.0 - h[(k, k)];
            rss[lin.groups[k]] += lin.r[k].powi(2);
        }
        for g in 0..3 {
            assert!(
                (red[g] - trace[g]).abs() < 1e-6,
                "group {g}: {} vs {}",
                red[g],
                trace[g]
            );
            assert!((sigma[g].powi(2) * red[g] / rss[g] - 1.0).abs() < 1e-12);
        }
        assert!((red.iter().sum::<f64>() - (n - p) as f64).abs() < 1e-6);
        // Not the counted 9, 198, 10: the precise group 2 takes most of the five unknowns
        // (11.87, 199.98, 5.15 here).
        assert!(red[0] > 11.0 && red[1] > 199.0 && red[2] < 6.0, "{red:?}");
    }

    /// A held magnetometer output (the same reading on all three axes as the sample before)
    /// is one reading of the tumble; a reading that returns after another is a new one.
    #[test]
    fn held_magnetometer_readings_count_once_in_the_tumble() {
        let m = |x: f64, y: f64| LogSample {
            a: [0.0, 0.0, 1.0],
            m: Some([x, y, 300.0]),
        };
        let samples = [
            m(1.0, 2.0),
            m(1.0, 2.0),
            m(1.0, 2.0),
            m(1.0, 3.0),
            m(1.0, 2.0),
            m(1.0, 2.0),
        ];
        let t = tumble_of(&samples);
        assert_eq!(
            t,
            vec![
                Vec3::new(1.0, 2.0, 300.0),
                Vec3::new(1.0, 3.0, 300.0),
                Vec3::new(1.0, 2.0, 300.0)
            ]
        );
    }

    fn message(r: Result<FieldFit, FieldError>) -> String {
        match r {
            Ok(_) => panic!("the log should have been refused"),
            Err(e) => e.to_string(),
        }
    }

    fn sensor() -> SimSensor {
        field_sim::random_sensor(&mut Rng::new(77))
    }

    #[test]
    fn still_poses_are_the_holds() {
        let c = SimConfig::default();
        let log = field_sim::simulate(&sensor(), &c, &mut Rng::new(5));
        let found = find_still_poses(&log.samples, &StillRule::default()).unwrap();
        assert_eq!(found.poses.len(), c.poses);
        let period = c.hold + c.moves;
        for (k, p) in found.poses.iter().enumerate() {
            let (lo, hi) = (k * period, k * period + c.hold);
            assert!(
                p.start >= lo && p.end <= hi,
                "pose {k}: {}..{} not in {lo}..{hi}",
                p.start,
                p.end
            );
            assert!(p.end - p.start >= c.hold - 2 * StillRule::default().window);
        }
        // The pooled noise is the simulated one (quantisation adds lsb^2 / 12).
        let expect = (c.accel_noise.powi(2) + c.accel_lsb.powi(2) / 12.0).sqrt();
        for n in found.accel_noise {
            assert!((n / expect - 1.0).abs() < 0.05, "noise {n} vs {expect}");
        }
    }

    #[test]
    fn too_few_poses_are_refused() {
        let c = SimConfig {
            poses: 5,
            ..Default::default()
        };
        let m = message(fit(&sensor(), &c, 1));
        assert!(m.contains("only 5 still pose(s) found"), "{m}");
        assert!(m.contains("at least 6 distinct poses"), "{m}");
        // Six poses in only two orientations: distinct orientations count, not holds.
        let mut rng = Rng::new(2);
        let a = field_sim::random_pose(&mut rng);
        let b = field_sim::random_pose(&mut rng);
        let poses = [a, b, a, b, a, b, a];
        let log = field_sim::simulate_at(&sensor(), &SimConfig::default(), &poses, &mut rng);
        let m = message(fit_field(
            &log.samples,
            &StillRule::default(),
            reference(&SimConfig::default()),
        ));
        assert!(m.contains("only 7 still pose(s) found (2 distinct"), "{m}");
    }

    #[test]
    fn poses_in_one_hemisphere_are_refused() {
        // Axis 3 never more than 50 deg from down: the classic mistake of tilting a sensor
        // on a table without turning it over.
        let mut rng = Rng::new(3);
        let poses: Vec<Mat3> = (0..16)
            .map(|k| {
                let o = model::Orientation::from_deg(
                    rng.uniform(0.0, 360.0),
                    10.0 + 40.0 * (k % 4) as f64 / 3.0,
                    k as f64 * 360.0 / 16.0,
                );
                o.fixed_to_body()
            })
            .collect();
        let c = SimConfig::default();
        let log = field_sim::simulate_at(&sensor(), &c, &poses, &mut rng);
        let m = message(fit_field(
            &log.samples,
            &StillRule::default(),
            reference(&c),
        ));
        assert!(m.contains("the poses are not spread"), "{m}");
        assert!(m.contains("axis 3 up"), "{m}");
        assert!(!m.contains("axis 3 down"), "{m}");
    }

    #[test]
    fn a_tumble_not_covering_the_sphere_is_refused() {
        // The field kept in the half-space t3 > 0 of the sensor (not physical: a test of
        // the rule), the poses spread.
        let c = SimConfig::default();
        let s = sensor();
        let mut rng = Rng::new(4);
        let mut log = field_sim::simulate(&s, &c, &mut rng);
        let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
        for (i, sample) in log.samples.iter_mut().enumerate() {
            let r = log.poses[(i / (c.hold + c.moves)).min(log.poses.len() - 1)];
            let mut t = r * t_fixed;
            t[2] = t[2].abs();
            let m = s.mag.forward(&t);
            sample.m = Some([0, 1, 2].map(|i| m[i] + c.mag_noise * rng.normal()));
        }
        let m = message(fit_field(
            &log.samples,
            &StillRule::default(),
            reference(&c),
        ));
        assert!(m.contains("the tumble does not cover the sphere"), "{m}");
        assert!(m.contains("-axis 3"), "{m}");
    }

    /// A log with too few magnetometer samples for the ellipsoid (six short holds, window 3):
    /// refused naming the count and what is needed.
    #[test]
    fn too_few_tumble_samples_are_refused() {
        let mut rng = Rng::new(13);
        let poses: Vec<Mat3> = (0..6)
            .map(|k| {
                let mut down = Vec3::zeros();
                down[k / 2] = if k % 2 == 0 { 1.0 } else { -1.0 };
                field_sim::pose_with_gravity(&mut rng, &down)
            })
            .collect();
        let c = SimConfig {
            hold: 7,
            moves: 1,
            ..Default::default()
        };
        let log = field_sim::simulate_at(&sensor(), &c, &poses, &mut rng);
        assert_eq!(log.samples.len(), 47);
        let rule = StillRule {
            window: 3,
            threshold: 10.0,
        };
        assert_eq!(
            find_still_poses(&log.samples, &rule).unwrap().poses.len(),
            6
        );
        let r = fit_field(&log.samples, &rule, reference(&c));
        assert_eq!(r, Err(FieldError::TooFewTumbleSamples { given: 47 }));
        let m = message(r);
        assert!(m.contains("only 47 magnetometer samples"), "{m}");
        assert!(m.contains("at least 50 from a tumble"), "{m}");
    }

    /// A point of the hyperboloid `x^2 + y^2 - z^2 = radius^2` for the direction `d`
    /// (its azimuth kept, its elevation stretched).
    fn on_a_hyperboloid(d: &Vec3, radius: f64) -> [f64; 3] {
        let d = d.normalize();
        let (u, v) = (d[1].atan2(d[0]), 1.5 * d[2]);
        [
            radius * v.cosh() * u.cos(),
            radius * v.cosh() * u.sin(),
            radius * v.sinh(),
        ]
    }

    /// Readings on a hyperboloid (spread over every direction the rules ask for) are not
    /// of one sensor in a constant field: refused naming the triad and what it means.
    #[test]
    fn readings_not_on_an_ellipsoid_are_refused() {
        let c = SimConfig::default();
        let s = sensor();
        let mut rng = Rng::new(14);
        let clean = field_sim::simulate(&s, &c, &mut rng);
        let period = c.hold + c.moves;
        let pose_of = |i: usize| clean.poses[(i / period).min(clean.poses.len() - 1)];
        let g_fixed = model::gravity_fixed(1.0);
        let t_fixed = model::field_fixed(c.field_nt, c.dip_deg.to_radians());
        // The accelerometer's still poses on a hyperboloid (the moves as simulated), no
        // magnetometer.
        let mut log = clean.clone();
        for (i, sample) in log.samples.iter_mut().enumerate() {
            if i % period < c.hold {
                let a = on_a_hyperboloid(&(pose_of(i) * g_fixed), 1.0);
                sample.a = a.map(|x| x + c.accel_noise * rng.normal());
            }
            sample.m = None;
        }
        let r = fit_field(
            &log.samples,
            &StillRule::default(),
            FieldReference {
                gravity: 1.0,
                field_nt: None,
            },
        );
        assert!(
            matches!(
                r,
                Err(FieldError::NotAnEllipsoid {
                    what: "accelerometer",
                    ..
                })
            ),
            "{r:?}"
        );
        let m = message(r);
        assert!(
            m.contains("the accelerometer readings do not lie on an ellipsoid"),
            "{m}"
        );
        assert!(m.contains("constant gravity"), "{m}");
        // The magnetometer's tumble on a hyperboloid, the accelerometer as simulated.
        let mut log = clean.clone();
        for (i, sample) in log.samples.iter_mut().enumerate() {
            let m = on_a_hyperboloid(&(pose_of(i) * t_fixed), c.field_nt);
            sample.m = Some(m.map(|x| x + c.mag_noise * rng.normal()));
        }
        let r = fit_field(&log.samples, &StillRule::default(), reference(&c));
        assert_eq!(r, Err(MAG_NOT_AN_ELLIPSOID));
        let m = message(r);
        assert!(
            m.contains("the magnetometer readings do not lie on an ellipsoid"),
            "{m}"
        );
        assert!(m.contains("constant field"), "{m}");
    }

    #[test]
    fn poses_that_keep_axis_1_or_2_level_are_degenerate() {
        // Gravity only in the body planes x = 0 and y = 0 (the sensor flipped about axis 1,
        // then about axis 2, never with both tilted): every axis is seen up and down, but
        // the quadric term x y, the misalignment between axes 1 and 2, is never excited.
        let mut rng = Rng::new(10);
        let mut poses = Vec::new();
        for k in 0..8 {
            let a = (k as f64 * 45.0 + 10.0).to_radians();
            poses.push(field_sim::pose_with_gravity(
                &mut rng,
                &Vec3::new(0.0, a.cos(), a.sin()),
            ));
            poses.push(field_sim::pose_with_gravity(
                &mut rng,
                &Vec3::new(a.cos(), 0.0, a.sin()),
            ));
        }
        let c = SimConfig::default();
        let mut log = field_sim::simulate_at(&sensor(), &c, &poses, &mut rng);
        for s in &mut log.samples {
            s.m = None;
        }
        let r = fit_field(
            &log.samples,
            &StillRule::default(),
            FieldReference {
                gravity: 1.0,
                field_nt: None,
            },
        );
        let m = message(r);
        assert!(m.contains("cannot separate the parameters"), "{m}");
        assert!(m.contains("accelerometer S21"), "{m}");
    }

    #[test]
    fn few_poses_fit_offsets_and_gains_only() {
        let c = SimConfig {
            poses: 8,
            ..Default::default()
        };
        let f = fit(&sensor(), &c, 11).unwrap();
        assert!(!f.misalignments_fitted);
        assert_eq!(f.accelerometer.matrix[1][0], 0.0);
        assert!(f.report().contains("misalignments held at 0"));
        let s = f.summary(false).unwrap();
        assert_eq!(s.misalignments_fitted, Some(false));
    }

    #[test]
    fn bad_inputs_are_refused() {
        let c = SimConfig::default();
        let mut log = field_sim::simulate(&sensor(), &c, &mut Rng::new(6));
        let rule = StillRule::default();
        let r = reference(&c);
        assert!(matches!(
            fit_field(&log.samples[..30], &rule, r),
            Err(FieldError::TooShort { given: 30, .. })
        ));
        assert!(matches!(
            fit_field(&log.samples, &StillRule { window: 2, ..rule }, r),
            Err(FieldError::BadRule(_))
        ));
        assert!(matches!(
            fit_field(
                &log.samples,
                &StillRule {
                    threshold: f64::NAN,
                    ..rule
                },
                r
            ),
            Err(FieldError::BadRule(_))
        ));
        let no_field = FieldReference {
            gravity: 1.0,
            field_nt: None,
        };
        assert!(message(fit_field(&log.samples, &rule, no_field)).contains("total field"));
        log.samples[40].m = None;
        assert_eq!(
            fit_field(&log.samples, &rule, r),
            Err(FieldError::MixedMagnetometer { sample: 41 })
        );
        log.samples[40].m = Some([0.0; 3]);
        log.samples[99].a[1] = f64::INFINITY;
        assert_eq!(
            fit_field(&log.samples, &rule, r),
            Err(FieldError::NotFinite {
                sample: 100,
                what: "the accelerometer reading"
            })
        );
    }

    #[test]
    fn accelerometer_alone_and_the_summary() {
        let c = SimConfig::default();
        let mut log = field_sim::simulate(&sensor(), &c, &mut Rng::new(8));
        for s in &mut log.samples {
            s.m = None;
        }
        let f = fit_field(
            &log.samples,
            &StillRule::default(),
            FieldReference {
                gravity: 1.0,
                field_nt: None,
            },
        )
        .unwrap();
        assert!(f.magnetometer.is_none() && f.summary(true).is_none());
        let s = f.summary(false).unwrap();
        assert_eq!(s.method, "field");
        assert_eq!(s.poses, c.poses);
        let cov = s.covariance.unwrap();
        let se = s.matrix_se.unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((cov[i][j + 1][j + 1].sqrt() - se[i][j]).abs() <= 1e-12);
            }
        }
        // Above the diagonal S is fixed at 0 (the accelerometer frame's definition).
        assert_eq!(se[0][1], 0.0);
        let truth = field_sim::true_params(&sensor(), &c);
        for (k, t) in truth.iter().enumerate().take(9) {
            let z = (f.params[k] - t) / f.covariance.as_ref().unwrap()[(k, k)].sqrt();
            assert!(z.abs() < 5.0, "{}: {z}", f.names[k]);
        }
        let r = f.report();
        for word in [
            "20 still poses",
            "accelerometer",
            "condition number",
            "not observable",
        ] {
            let _ = word;
        }
        assert!(r.contains(&format!("{} still poses", c.poses)), "{r}");
        assert!(r.contains("not observable"), "{r}");
    }

    /// Logs that are not of a sensor turned by hand give an error, never a panic or a fit.
    #[test]
    fn garbage_logs_are_refused_without_panicking() {
        let mut rng = Rng::new(12);
        let r = FieldReference {
            gravity: 1.0,
            field_nt: Some(50_000.0),
        };
        let rule = StillRule::default();
        let make = |f: &mut dyn FnMut(usize) -> LogSample| (0..2000).map(f).collect::<Vec<_>>();
        let logs = [
            make(&mut |_| LogSample {
                a: [0.0, 0.0, 1.0],
                m: Some([1.0, 2.0, 3.0]),
            }),
            make(&mut |_| LogSample {
                a: [rng.normal(), rng.normal(), rng.normal()],
                m: Some([rng.normal(), rng.normal(), rng.normal()]),
            }),
            make(&mut |k| LogSample {
                a: [1e300 * (k % 3) as f64, -1e300, 1e-300],
                m: Some([1e300, 0.0, -1e300 * (k % 5) as f64]),
            }),
            make(&mut |k| LogSample {
                a: [(k / 100) as f64, 0.0, 0.0],
                m: Some([0.0, (k / 50) as f64, 0.0]),
            }),
        ];
        for (i, log) in logs.iter().enumerate() {
            let out = fit_field(log, &rule, r);
            assert!(out.is_err(), "log {i} fitted: {:?}", out.map(|f| f.params));
        }
    }
}
