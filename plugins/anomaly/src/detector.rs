//! One channel's anomaly detector: its reference, the CUSUM statistics, the end test, the
//! anomaly-vector estimate and the residual monitor that says when the estimate no longer
//! holds. Pure state and arithmetic, no batch: the stage feeds it one observation at a time.
//! See the crate documentation for the method and the reasons behind each default.

use crate::vector::{self, Corrected};

/// Samples whose half-window medians may differ by this many standard errors of their
/// difference (noise) and still count as one stationary anomaly.
const STATIONARY_Z: f64 = 4.0;
/// Samples a doubted estimate's residuals are averaged over before they can show it wrong
/// (1 s at 10 Hz: the mean of 10 residuals of 1 nT noise has 0.3 nT of scatter).
const PREVIOUS_SAMPLES: u32 = 10;
/// Standard error of a median of Gaussian samples, per `sigma / sqrt(n)`.
const MEDIAN_EFFICIENCY: f64 = 1.2533;

/// The detector's settings (from `AnomalyConfig`, angles in radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Learn the reference from the first `reference_samples` clean samples (else: given).
    pub learn: bool,
    pub reference_samples: u64,
    pub min_sigma_nt: f64,
    pub min_sigma_dip_rad: f64,
    /// CUSUM drift and threshold, in sigma.
    pub k: f64,
    pub h: f64,
    pub end_samples: u32,
    pub end_z: f64,
    /// Samples of the anomaly-vector window.
    pub window: usize,
    /// How often (samples) a filling window is tested for stationarity.
    pub check_every: usize,
    /// The change of the anomaly vector that matters, nT.
    pub change_nt: f64,
    /// Time constant of the reference's slow tracking while quiet, s (0: fixed reference).
    pub track_tau_s: f64,
}

/// The levelled field and the azimuth reference of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VectorObservation {
    /// `A2(theta)^T A3(phi)^T t_B` (see `vector`).
    pub h: [f64; 3],
    /// Sine and cosine of the reference azimuth alpha_ref (magnetic frame).
    pub sin_ref: f64,
    pub cos_ref: f64,
}

/// One sample as the detector sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub t_s: f64,
    /// |T|, nT.
    pub field_nt: f64,
    /// Dip seen by the sensor, radians.
    pub dip_rad: f64,
    /// No invalid input and |g| within its tolerance: only such samples move the state.
    pub clean: bool,
    /// When the channel has an azimuth reference and the sample's azimuth is defined.
    pub vector: Option<VectorObservation>,
}

/// What one step found.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Outcome {
    /// An anomaly is active at this sample.
    pub active: bool,
    /// Add to the magnetic azimuth (radians): a stationary anomaly is known.
    pub correction_rad: Option<f64>,
    /// `[d|T| nT, d dip deg, statistic, threshold]` (`EventKind::AnomalyOnset`).
    pub onset: Option<[f64; 4]>,
    /// `[dT north, east, down nT, d|T| nT, d dip deg, azimuth correction deg]`.
    pub estimate: Option<[f64; 6]>,
    /// `[duration s, peak d|T| nT, peak d dip deg]`.
    pub cleared: Option<[f64; 3]>,
    /// The residual monitor found the estimate no longer explains the field and
    /// estimation began again.
    pub reestimated: bool,
}

/// Running mean and variance (Welford).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Moments {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Moments {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    fn std(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2 / (self.n - 1) as f64).sqrt()
        }
    }
}

/// Running mean and covariance of a 3-vector.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct VectorMoments {
    n: u64,
    mean: [f64; 3],
    /// Co-moments: NN, EE, DD, NE.
    m2: [f64; 4],
}

impl VectorMoments {
    fn push(&mut self, x: [f64; 3]) {
        self.n += 1;
        let n = self.n as f64;
        let d0 = [
            x[0] - self.mean[0],
            x[1] - self.mean[1],
            x[2] - self.mean[2],
        ];
        for (m, d) in self.mean.iter_mut().zip(d0) {
            *m += d / n;
        }
        let d1 = [
            x[0] - self.mean[0],
            x[1] - self.mean[1],
            x[2] - self.mean[2],
        ];
        self.m2[0] += d0[0] * d1[0];
        self.m2[1] += d0[1] * d1[1];
        self.m2[2] += d0[2] * d1[2];
        self.m2[3] += d0[0] * d1[1];
    }

    fn covariance(&self) -> [f64; 4] {
        let dof = (self.n.max(2) - 1) as f64;
        self.m2.map(|m| m / dof)
    }
}

/// The channel's reference: what it reads when nothing disturbs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub field_nt: f64,
    pub dip_rad: f64,
    pub sigma_field_nt: f64,
    pub sigma_dip_rad: f64,
    pub vector: Option<VectorReference>,
}

/// The reference field vector where an azimuth reference exists.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VectorReference {
    /// Mean field in the frame of the azimuth reference (north, east, down), nT.
    pub mean: [f64; 3],
    /// The azimuth reference's offset from the sensor's own magnetic azimuth at the
    /// reference, `eps = atan2(mean east, mean north)`, as sine and cosine.
    pub sin_eps: f64,
    pub cos_eps: f64,
    /// `T_ref = F_ref (cos I_ref, 0, sin I_ref)`, in the frame turned by `eps`.
    pub t_ref: [f64; 3],
    /// Standard deviation of each component in that frame, nT (floored).
    pub sigma: [f64; 3],
}

impl Reference {
    /// As a checkpoint keeps it: `field_nt dip_rad sigma_field_nt sigma_dip_rad`, then,
    /// with a vector reference, its mean (north, east, down, nT) and sigmas; each number
    /// in the shortest form that reads back to the same bits.
    pub fn to_line(&self) -> String {
        let mut numbers = vec![
            self.field_nt,
            self.dip_rad,
            self.sigma_field_nt,
            self.sigma_dip_rad,
        ];
        if let Some(v) = &self.vector {
            numbers.extend(v.mean);
            numbers.extend(v.sigma);
        }
        numbers
            .iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// Reads `to_line`'s text back.
    pub fn from_line(line: &str) -> Result<Reference, String> {
        let numbers: Vec<f64> = line
            .split_whitespace()
            .map(|w| {
                w.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| format!("`{w}` is not a finite number"))
            })
            .collect::<Result<_, _>>()?;
        if numbers.len() != 4 && numbers.len() != 10 {
            return Err(format!(
                "{} numbers; a reference has 4 (field_nt dip_rad sigma_field_nt sigma_dip_rad), 10 with its vector",
                numbers.len()
            ));
        }
        let sigmas = [numbers[2], numbers[3]]
            .into_iter()
            .chain(numbers.get(7..).into_iter().flatten().copied());
        if sigmas.into_iter().any(|s| s <= 0.0) {
            return Err("a sigma is not above 0".into());
        }
        let vector = (numbers.len() == 10).then(|| {
            let mut v = VectorReference {
                mean: [numbers[4], numbers[5], numbers[6]],
                sin_eps: 0.0,
                cos_eps: 1.0,
                t_ref: [0.0; 3],
                sigma: [numbers[7], numbers[8], numbers[9]],
            };
            v.set_turn();
            v.set_t_ref(numbers[0], numbers[1]);
            v
        });
        Ok(Reference {
            field_nt: numbers[0],
            dip_rad: numbers[1],
            sigma_field_nt: numbers[2],
            sigma_dip_rad: numbers[3],
            vector,
        })
    }
}

impl VectorReference {
    fn set_turn(&mut self) {
        let r = self.mean[0].hypot(self.mean[1]);
        if r > 0.0 {
            self.sin_eps = self.mean[1] / r;
            self.cos_eps = self.mean[0] / r;
        }
    }

    fn set_t_ref(&mut self, field_nt: f64, dip_rad: f64) {
        let (s, c) = dip_rad.sin_cos();
        self.t_ref = [field_nt * c, 0.0, field_nt * s];
    }

    /// `dT` of a sample: its fixed-frame field, turned by `eps`, minus `T_ref`; and the
    /// untuned fixed-frame field (for tracking).
    fn anomaly(&self, v: &VectorObservation) -> ([f64; 3], [f64; 3]) {
        let fixed = vector::to_fixed(v.h, v.sin_ref, v.cos_ref);
        let w = vector::turn(fixed, self.sin_eps, self.cos_eps);
        (
            [
                w[0] - self.t_ref[0],
                w[1] - self.t_ref[1],
                w[2] - self.t_ref[2],
            ],
            fixed,
        )
    }
}

/// An active anomaly.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Episode {
    onset_t_s: f64,
    peak_field_nt: f64,
    peak_dip_rad: f64,
    /// The end test's current block of quiet samples.
    block_count: u32,
    block_sum: [f64; 3],
    block_e_count: u32,
    block_start_t_s: f64,
    /// The anomaly-vector window (in the channel's slice of the ring storage).
    ring_len: usize,
    ring_pos: usize,
    since_check: usize,
    /// The known (held) estimate of a stationary anomaly.
    estimate: Option<[f64; 3]>,
    /// The estimate the residual monitor last doubted: it goes on correcting while a new
    /// one forms, unless what it leaves of |T| and dip shows it wrong; the sums of those
    /// residuals (nT) and their count.
    previous: Option<[f64; 3]>,
    previous_sum: [f64; 2],
    previous_n: u32,
    /// The estimate last reported by an event.
    reported: Option<[f64; 3]>,
    /// Residual monitor: CUSUMs of the corrected |T| and dip, both sides.
    residual: [f64; 4],
}

impl Episode {
    fn new(t_s: f64, d_field: f64, d_dip: f64) -> Self {
        Self {
            onset_t_s: t_s,
            peak_field_nt: d_field,
            peak_dip_rad: d_dip,
            block_count: 0,
            block_sum: [0.0; 3],
            block_e_count: 0,
            block_start_t_s: t_s,
            ring_len: 0,
            ring_pos: 0,
            since_check: 0,
            estimate: None,
            previous: None,
            previous_sum: [0.0; 2],
            previous_n: 0,
            reported: None,
            residual: [0.0; 4],
        }
    }

    fn restart_estimate(&mut self) {
        self.previous_sum = [0.0; 2];
        self.previous_n = 0;
        self.ring_len = 0;
        self.ring_pos = 0;
        self.since_check = 0;
        self.estimate = None;
        self.residual = [0.0; 4];
    }

    fn restart_block(&mut self) {
        self.block_count = 0;
        self.block_sum = [0.0; 3];
        self.block_e_count = 0;
    }
}

/// One channel's state.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelDetector {
    reference: Option<Reference>,
    learn_field: Moments,
    learn_dip: Moments,
    learn_vector: VectorMoments,
    /// Onset CUSUMs: |T| up, down; dip up, down; east up, down.
    cusum: [f64; 6],
    episode: Option<Episode>,
    last_t_s: f64,
}

fn max_abs(a: f64, b: f64) -> f64 {
    if b.abs() > a.abs() { b } else { a }
}

fn cusum_pair(s: &mut [f64], z: f64, k: f64) {
    s[0] = (s[0] + z - k).max(0.0);
    s[1] = (s[1] - z - k).max(0.0);
}

/// The median of `xs` (reordered).
fn median(xs: &mut [f64]) -> f64 {
    let n = xs.len();
    let mid = n / 2;
    let (lower, m, _) = xs.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let m = *m;
    if n % 2 == 1 {
        m
    } else {
        let below = lower.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (below + m)
    }
}

/// Median of component `c` of the window entries `from..to` (oldest first).
fn window_median(
    ring: &[[f64; 3]],
    pos: usize,
    from: usize,
    to: usize,
    c: usize,
    scratch: &mut [f64],
) -> f64 {
    let w = ring.len();
    let n = to - from;
    for (j, slot) in scratch[..n].iter_mut().enumerate() {
        *slot = ring[(pos + from + j) % w][c];
    }
    median(&mut scratch[..n])
}

impl ChannelDetector {
    /// A channel that learns its reference from its first samples.
    pub fn learning() -> Self {
        Self {
            reference: None,
            learn_field: Moments::default(),
            learn_dip: Moments::default(),
            learn_vector: VectorMoments::default(),
            cusum: [0.0; 6],
            episode: None,
            last_t_s: f64::NAN,
        }
    }

    /// A channel with a given reference (the site's values and configured sigmas).
    pub fn with_reference(reference: Reference) -> Self {
        Self {
            reference: Some(reference),
            ..Self::learning()
        }
    }

    /// The site reference as a channel reference: `sigma` from the floors, `eps = 0`.
    pub fn site_reference(p: &Params, field_nt: f64, dip_rad: f64, with_vector: bool) -> Reference {
        let sigma_e = p
            .min_sigma_nt
            .max(field_nt * dip_rad.cos() * p.min_sigma_dip_rad);
        let vector = with_vector.then(|| {
            let mut v = VectorReference {
                mean: [field_nt * dip_rad.cos(), 0.0, field_nt * dip_rad.sin()],
                sin_eps: 0.0,
                cos_eps: 1.0,
                t_ref: [0.0; 3],
                sigma: [p.min_sigma_nt, sigma_e, p.min_sigma_nt],
            };
            v.set_t_ref(field_nt, dip_rad);
            v
        });
        Reference {
            field_nt,
            dip_rad,
            sigma_field_nt: p.min_sigma_nt,
            sigma_dip_rad: p.min_sigma_dip_rad,
            vector,
        }
    }

    /// A reference learned before (kept by a checkpoint): learning is over, the CUSUMs
    /// start from zero.
    pub fn restore_reference(&mut self, reference: Reference) {
        self.reference = Some(reference);
        self.last_t_s = f64::NAN;
    }

    /// The reference, once learned (or given).
    pub fn reference(&self) -> Option<&Reference> {
        self.reference.as_ref()
    }

    /// Whether an anomaly is active.
    pub fn is_active(&self) -> bool {
        self.episode.is_some()
    }

    /// The current onset statistic (largest of the CUSUMs), in sigma.
    pub fn statistic(&self) -> f64 {
        self.cusum.iter().copied().fold(0.0, f64::max)
    }

    fn finish_learning(&mut self, p: &Params) {
        let field_nt = self.learn_field.mean;
        let dip_rad = self.learn_dip.mean;
        // The vector reference needs most of the window to have had a defined azimuth.
        let vector = (self.learn_vector.n * 2 >= self.learn_field.n).then(|| {
            let mut v = VectorReference {
                mean: self.learn_vector.mean,
                sin_eps: 0.0,
                cos_eps: 1.0,
                t_ref: [0.0; 3],
                sigma: [0.0; 3],
            };
            v.set_turn();
            v.set_t_ref(field_nt, dip_rad);
            // Covariance turned by eps: N' = c N + s E, E' = -s N + c E.
            let [nn, ee, dd, ne] = self.learn_vector.covariance();
            let (s, c) = (v.sin_eps, v.cos_eps);
            let var_n = c * c * nn + 2.0 * c * s * ne + s * s * ee;
            let var_e = s * s * nn - 2.0 * c * s * ne + c * c * ee;
            let horizontal = v.mean[0].hypot(v.mean[1]);
            v.sigma = [
                var_n.max(0.0).sqrt().max(p.min_sigma_nt),
                var_e
                    .max(0.0)
                    .sqrt()
                    .max(p.min_sigma_nt)
                    .max(horizontal * p.min_sigma_dip_rad),
                dd.max(0.0).sqrt().max(p.min_sigma_nt),
            ];
            v
        });
        self.reference = Some(Reference {
            field_nt,
            dip_rad,
            sigma_field_nt: self.learn_field.std().max(p.min_sigma_nt),
            sigma_dip_rad: self.learn_dip.std().max(p.min_sigma_dip_rad),
            vector,
        });
    }

    /// Feeds one sample. `ring` is this channel's window storage (`params.window` long),
    /// `scratch` a buffer of the same length.
    pub fn step(
        &mut self,
        p: &Params,
        x: &Observation,
        ring: &mut [[f64; 3]],
        scratch: &mut [f64],
    ) -> Outcome {
        let mut out = Outcome::default();
        let valid = x.clean && x.field_nt.is_finite() && x.dip_rad.is_finite();
        let Some(mut r) = self.reference else {
            if valid {
                self.learn_field.push(x.field_nt);
                self.learn_dip.push(x.dip_rad);
                if let Some(v) = &x.vector {
                    self.learn_vector
                        .push(vector::to_fixed(v.h, v.sin_ref, v.cos_ref));
                }
                if self.learn_field.n >= p.reference_samples {
                    self.finish_learning(p);
                    self.last_t_s = x.t_s;
                }
            }
            return out;
        };

        let d_field = x.field_nt - r.field_nt;
        let d_dip = x.dip_rad - r.dip_rad;
        let z_field = d_field / r.sigma_field_nt;
        let z_dip = d_dip / r.sigma_dip_rad;
        let vector_dt = match (&r.vector, &x.vector) {
            (Some(vr), Some(v)) => Some((vr.anomaly(v), vr.sigma[1])),
            _ => None,
        };
        let z_east = vector_dt.map(|((dt, _), sigma)| dt[1] / sigma);

        let mut started = false;
        if self.episode.is_none() {
            if !valid {
                return out;
            }
            cusum_pair(&mut self.cusum[0..2], z_field, p.k);
            cusum_pair(&mut self.cusum[2..4], z_dip, p.k);
            if let Some(z) = z_east {
                cusum_pair(&mut self.cusum[4..6], z, p.k);
            }
            let statistic = self.statistic();
            if statistic > p.h {
                self.episode = Some(Episode::new(x.t_s, d_field, d_dip));
                out.onset = Some([d_field, d_dip.to_degrees(), statistic, p.h]);
                started = true;
            } else {
                // Quiet: the reference may follow slow changes (geomagnetic variation).
                if p.track_tau_s > 0.0 {
                    let dt = x.t_s - self.last_t_s;
                    if dt > 0.0 && dt.is_finite() {
                        let w = 1.0 - (-dt / p.track_tau_s).exp();
                        r.field_nt += w * d_field;
                        r.dip_rad += w * d_dip;
                        if let (Some(vr), Some(((_, fixed), _))) = (r.vector.as_mut(), vector_dt) {
                            for (m, f) in vr.mean.iter_mut().zip(fixed) {
                                *m += w * (f - *m);
                            }
                            vr.set_turn();
                            vr.set_t_ref(r.field_nt, r.dip_rad);
                        }
                        self.reference = Some(r);
                    }
                }
                self.last_t_s = x.t_s;
                return out;
            }
        }
        self.last_t_s = x.t_s;

        out.active = true;
        let e = self.episode.as_mut().expect("active");
        if valid {
            e.peak_field_nt = max_abs(e.peak_field_nt, d_field);
            e.peak_dip_rad = max_abs(e.peak_dip_rad, d_dip);
        }

        // Correction by the known estimate (made from earlier samples only), else by the
        // previous one while a new one forms, and the residual monitor: the corrected |T|
        // and dip must stay at the reference.
        if let (Some(est), Some(v)) = (e.estimate.or(e.previous), &x.vector)
            && let Some(c) = vector::remove_anomaly(v.h, est)
        {
            out.correction_rad = Some(c.correction_rad);
            if valid {
                let res_field_nt = c.field() - r.field_nt;
                let res_dip_rad = c.dip_rad() - r.dip_rad;
                if e.estimate.is_some() {
                    let k_res = p.k.max(0.5 * p.change_nt / r.sigma_field_nt);
                    cusum_pair(
                        &mut e.residual[0..2],
                        res_field_nt / r.sigma_field_nt,
                        k_res,
                    );
                    let k_res = p.k.max(0.5 * p.change_nt / (r.field_nt * r.sigma_dip_rad));
                    cusum_pair(&mut e.residual[2..4], res_dip_rad / r.sigma_dip_rad, k_res);
                    if e.residual.iter().any(|s| *s > p.h) {
                        // The anomaly may have changed: estimate it again, correcting with
                        // this one meanwhile unless it proves wrong.
                        e.previous = e.estimate;
                        e.restart_estimate();
                        out.reestimated = true;
                    }
                } else {
                    // The previous estimate is wrong when what it leaves of |T| or of the
                    // dip (as nT across the field) averages beyond the change that
                    // matters: then correcting with it is worse than waiting.
                    e.previous_sum[0] += res_field_nt;
                    e.previous_sum[1] += res_dip_rad * r.field_nt;
                    e.previous_n += 1;
                    let n = f64::from(e.previous_n);
                    if e.previous_n >= PREVIOUS_SAMPLES
                        && e.previous_sum.iter().any(|s| (s / n).abs() > p.change_nt)
                    {
                        e.previous = None;
                    }
                }
            }
        }

        // Estimation: a window of per-sample dT; held once stationary.
        if e.estimate.is_none()
            && valid
            && let (Some(((dt, _), _)), Some(vr), Some(v)) = (vector_dt, &r.vector, &x.vector)
        {
            let w = ring.len();
            ring[e.ring_pos] = dt;
            e.ring_pos = (e.ring_pos + 1) % w;
            e.ring_len = (e.ring_len + 1).min(w);
            e.since_check += 1;
            if e.ring_len == w && e.since_check >= p.check_every {
                e.since_check = 0;
                let half = w / 2;
                let mut stationary = true;
                for c in 0..3 {
                    let a = window_median(ring, e.ring_pos, 0, half, c, scratch);
                    let b = window_median(ring, e.ring_pos, half, w, c, scratch);
                    let noise =
                        STATIONARY_Z * MEDIAN_EFFICIENCY * vr.sigma[c] * 2.0 / (w as f64).sqrt();
                    if (a - b).abs() > noise.max(p.change_nt) {
                        stationary = false;
                        break;
                    }
                }
                if stationary {
                    let est: [f64; 3] =
                        std::array::from_fn(|c| window_median(ring, e.ring_pos, 0, w, c, scratch));
                    e.estimate = Some(est);
                    e.previous = None;
                    e.residual = [0.0; 4];
                    let material = match e.reported {
                        None => true,
                        Some(old) => {
                            let d = [est[0] - old[0], est[1] - old[1], est[2] - old[2]];
                            d[0].hypot(d[1]).hypot(d[2]) > p.change_nt
                        }
                    };
                    if material {
                        e.reported = Some(est);
                        let t = [
                            vr.t_ref[0] + est[0],
                            vr.t_ref[1] + est[1],
                            vr.t_ref[2] + est[2],
                        ];
                        let d_f = t[0].hypot(t[1]).hypot(t[2]) - r.field_nt;
                        let d_i = t[2].atan2(t[0].hypot(t[1])) - r.dip_rad;
                        let correction = vector::remove_anomaly(v.h, est)
                            .map_or(f64::NAN, |c: Corrected| c.correction_rad.to_degrees());
                        out.estimate =
                            Some([est[0], est[1], est[2], d_f, d_i.to_degrees(), correction]);
                    }
                }
            }
        }

        // End: a block of `end_samples` clean samples, each within `end_z` and their mean
        // within half the CUSUM drift, on every statistic.
        if valid && !started {
            let zs = [z_field, z_dip, z_east.unwrap_or(0.0)];
            if zs.iter().all(|z| z.abs() <= p.end_z) {
                if e.block_count == 0 {
                    e.block_start_t_s = x.t_s;
                }
                e.block_count += 1;
                for (s, z) in e.block_sum.iter_mut().zip(zs) {
                    *s += z;
                }
                if z_east.is_some() {
                    e.block_e_count += 1;
                }
                if e.block_count >= p.end_samples {
                    // Hysteresis: a sustained shift of about k starts an anomaly, one of k / 2
                    // keeps it open, so a slowly fading residual does not make it flap.
                    let n = e.block_count as f64;
                    let limit = 0.5 * p.k;
                    let quiet = (e.block_sum[0] / n).abs() <= limit
                        && (e.block_sum[1] / n).abs() <= limit
                        && (e.block_e_count == 0
                            || (e.block_sum[2] / e.block_e_count as f64).abs() <= limit);
                    if quiet {
                        out.cleared = Some([
                            e.block_start_t_s - e.onset_t_s,
                            e.peak_field_nt,
                            e.peak_dip_rad.to_degrees(),
                        ]);
                        self.episode = None;
                        self.cusum = [0.0; 6];
                        out.active = false;
                        return out;
                    }
                    e.restart_block();
                }
            } else {
                e.restart_block();
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params {
            learn: true,
            reference_samples: 200,
            min_sigma_nt: 0.01,
            min_sigma_dip_rad: 1e-7,
            k: 1.0,
            h: 10.0,
            end_samples: 50,
            end_z: 4.0,
            window: 40,
            check_every: 4,
            change_nt: 5.0,
            track_tau_s: 0.0,
        }
    }

    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let u1 = self.unit().max(f64::MIN_POSITIVE);
            let u2 = self.unit();
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        }
    }

    const F: f64 = 50_000.0;
    const SIGMA_F: f64 = 1.0;
    const SIGMA_DIP: f64 = 2e-5;

    fn scalar(t_s: f64, d_field: f64, rng: &mut Rng) -> Observation {
        Observation {
            t_s,
            field_nt: F + d_field + SIGMA_F * rng.normal(),
            dip_rad: 1.1 + SIGMA_DIP * rng.normal(),
            clean: true,
            vector: None,
        }
    }

    fn run(
        det: &mut ChannelDetector,
        p: &Params,
        xs: impl Iterator<Item = Observation>,
    ) -> Vec<Outcome> {
        let mut ring = vec![[0.0; 3]; p.window];
        let mut scratch = vec![0.0; p.window];
        xs.map(|x| det.step(p, &x, &mut ring, &mut scratch))
            .collect()
    }

    #[test]
    fn learns_the_channel_reference_and_its_noise() {
        let p = params();
        let mut rng = Rng(1);
        let mut det = ChannelDetector::learning();
        run(
            &mut det,
            &p,
            (0..200).map(|i| scalar(i as f64, 37.0, &mut rng)),
        );
        let r = det.reference().expect("learned after 200 samples");
        // Mean within 4 standard errors, sigma within 4 of its own (1/sqrt(2n)).
        assert!((r.field_nt - (F + 37.0)).abs() < 4.0 * SIGMA_F / 200f64.sqrt());
        assert!((r.sigma_field_nt / SIGMA_F - 1.0).abs() < 4.0 / 400f64.sqrt());
        assert!((r.sigma_dip_rad / SIGMA_DIP - 1.0).abs() < 4.0 / 400f64.sqrt());
        assert!(r.vector.is_none());
    }

    #[test]
    fn step_onset_hold_end() {
        let p = params();
        let mut rng = Rng(2);
        let mut det = ChannelDetector::learning();
        // 200 learning, 1000 quiet, a 4-sigma step for 300, then quiet.
        let d = |i: usize| if (1200..1500).contains(&i) { 4.0 } else { 0.0 };
        let out = run(
            &mut det,
            &p,
            (0..2000).map(|i| scalar(i as f64, d(i), &mut rng)),
        );
        let onsets: Vec<usize> = (0..2000).filter(|&i| out[i].onset.is_some()).collect();
        assert_eq!(onsets.len(), 1, "onsets at {onsets:?}");
        // Expected delay (h + 1.166) / (4 - k) = 3.7 samples; S_n > h is certain by 10.
        assert!((1200..1210).contains(&onsets[0]), "onset at {}", onsets[0]);
        let cleared: Vec<usize> = (0..2000).filter(|&i| out[i].cleared.is_some()).collect();
        assert_eq!(cleared.len(), 1);
        // One block of 50 quiet samples after the step ends (a few more if one breaks).
        assert!(
            (1549..1650).contains(&cleared[0]),
            "cleared at {}",
            cleared[0]
        );
        let c = out[cleared[0]].cleared.unwrap();
        assert!(
            (c[0] - (1500.0 - onsets[0] as f64)).abs() <= 5.0,
            "duration {}",
            c[0]
        );
        assert!(c[1] > 4.0, "peak {}", c[1]);
        // Active from onset to the end, not outside.
        assert!((onsets[0]..cleared[0]).all(|i| out[i].active));
        assert!(!out[cleared[0]].active);
        assert!((200..onsets[0]).all(|i| !out[i].active));
        // No vector: nothing estimated or corrected.
        assert!(
            out.iter()
                .all(|o| o.estimate.is_none() && o.correction_rad.is_none())
        );
    }

    #[test]
    fn single_sample_spikes_do_not_raise_an_alarm() {
        let p = params();
        let mut rng = Rng(3);
        let mut det = ChannelDetector::learning();
        // A 9-sigma spike every 100 samples: a single-sample 5-sigma threshold would fire
        // each time; the CUSUM (drift 1, threshold 10) must not.
        let out = run(
            &mut det,
            &p,
            (0..5000).map(|i| {
                let spike = if i > 200 && i % 100 == 0 { 9.0 } else { 0.0 };
                scalar(i as f64, spike, &mut rng)
            }),
        );
        assert!(out.iter().all(|o| o.onset.is_none()));
    }

    #[test]
    fn tracking_follows_slow_geomagnetic_variation() {
        // 20 nT over two hours at 10 Hz (a quiet day's Sq variation is of this order).
        let mut p = params();
        p.min_sigma_nt = 0.1;
        let ramp = |i: usize| 20.0 * (i as f64 / 72_000.0);
        let sample = |i: usize, rng: &mut Rng| scalar(i as f64 * 0.1, ramp(i), rng);
        let fixed = {
            let mut rng = Rng(4);
            let mut det = ChannelDetector::learning();
            run(&mut det, &p, (0..72_000).map(|i| sample(i, &mut rng)))
        };
        assert!(
            fixed.iter().any(|o| o.onset.is_some()),
            "a fixed reference sees it"
        );
        p.track_tau_s = 120.0;
        let tracked = {
            let mut rng = Rng(4);
            let mut det = ChannelDetector::learning();
            run(&mut det, &p, (0..72_000).map(|i| sample(i, &mut rng)))
        };
        assert!(
            tracked.iter().all(|o| o.onset.is_none()),
            "a tracking one follows it"
        );
    }

    #[test]
    fn median_of_even_and_odd() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }

    /// A crane standing by a sensor (150, -100, 200 nT) at a structure that does not turn
    /// (installation azimuth 75 deg), 1 nT of magnetometer noise a component and 10
    /// micro-rad of levelling (tilt) noise, 10 Hz, the stage's default settings: the
    /// residual monitor's restarts per anomaly-hour, and the samples left uncorrected
    /// after the first estimate. `hours` of standing crane; the magnetometer's first
    /// element drifts by `drift_nt_per_min` (a temperature drift of its offset: the
    /// corrected field moves, the anomaly does not).
    fn standing_crane(hours: f64, drift_nt_per_min: f64, seed: u64) -> (usize, usize, f64, f64) {
        let (restarts, uncorrected, worst_deg, _) =
            crane_run(hours, drift_nt_per_min, seed, |_| [150.0, -100.0, 200.0]);
        (restarts, uncorrected, hours, worst_deg)
    }

    /// The run behind `standing_crane`, the anomaly `crane(i)` from sample 1000 on; also
    /// every outcome.
    fn crane_run(
        hours: f64,
        drift_nt_per_min: f64,
        seed: u64,
        crane_at: impl Fn(usize) -> [f64; 3],
    ) -> (usize, usize, f64, Vec<Outcome>) {
        let p = Params {
            learn: true,
            reference_samples: 600,
            min_sigma_nt: 0.5,
            min_sigma_dip_rad: 0.0005f64.to_radians(),
            k: 1.0,
            h: 10.0,
            end_samples: 50,
            end_z: 4.0,
            window: 100,
            check_every: 10,
            change_nt: 5.0,
            track_tau_s: 0.0,
        };
        let mut rng = Rng(seed);
        let dip = 66.31f64.to_radians();
        let t_fixed = [F * dip.cos(), 0.0, F * dip.sin()];
        let (sa, ca) = 75f64.to_radians().sin_cos();
        let onset = 1000;
        let n = onset + (hours * 36_000.0) as usize;
        let mut det = ChannelDetector::learning();
        let mut ring = vec![[0.0; 3]; p.window];
        let mut scratch = vec![0.0; p.window];
        let (mut restarts, mut uncorrected, mut known) = (0, 0, false);
        let mut worst_deg: f64 = 0.0;
        let mut outcomes = Vec::with_capacity(n);
        for i in 0..n {
            let crane = crane_at(i);
            let dt = if i >= onset { crane } else { [0.0; 3] };
            let v: [f64; 3] = std::array::from_fn(|c| t_fixed[c] + dt[c]);
            // Body frame = the levelled one turned by the azimuth: h = A3(alpha) v.
            let h = vector::turn(v, sa, ca);
            let drift = drift_nt_per_min * i as f64 / 600.0;
            let m: [f64; 3] = std::array::from_fn(|c| {
                h[c] + SIGMA_F * rng.normal() + if c == 0 { drift } else { 0.0 }
            });
            let field_nt = m[0].hypot(m[1]).hypot(m[2]);
            // Levelling noise turns the levelled field about the horizontal axes.
            let (a, b) = (1e-5 * rng.normal(), 1e-5 * rng.normal());
            let l = [m[0] + a * m[2], m[1] - b * m[2], m[2] - a * m[0] + b * m[1]];
            let x = Observation {
                t_s: i as f64 * 0.1,
                field_nt,
                dip_rad: l[2].atan2(l[0].hypot(l[1])),
                clean: true,
                vector: Some(VectorObservation {
                    h: l,
                    sin_ref: -sa,
                    cos_ref: ca,
                }),
            };
            let o = det.step(&p, &x, &mut ring, &mut scratch);
            restarts += o.reestimated as usize;
            known |= o.estimate.is_some();
            if known && o.estimate.is_none() {
                match o.correction_rad {
                    None => uncorrected += 1,
                    Some(c) => {
                        // Against the exact correction of the noise-free field.
                        let exact = vector::remove_anomaly(h, crane).unwrap().correction_rad;
                        worst_deg = worst_deg.max((c - exact).abs().to_degrees());
                    }
                }
            }
            assert!(i < onset + 10 || o.active, "the anomaly ended at {i}");
            outcomes.push(o);
        }
        (restarts, uncorrected, worst_deg, outcomes)
    }

    /// The residual monitor on a standing crane: without drift no restart in an hour (the
    /// false-restart rate is below 1 per anomaly-hour; the CUSUM's drift of `change_nt / 2`
    /// = 2.5 sigma and threshold 10 make one rarer than that by far); with a sensor drift
    /// of 1 nT/min the monitor restarts the estimate every few minutes (the drift is a real
    /// change of the corrected field), and no sample after the first estimate is left
    /// uncorrected: the doubted estimate corrects while the new one forms.
    #[test]
    fn a_standing_crane_keeps_its_correction() {
        for (hours, drift, seed) in [(5.0 / 60.0, 0.0, 21), (1.0, 0.0, 22), (1.0, 1.0, 23)] {
            let (restarts, uncorrected, hours, worst_deg) = standing_crane(hours, drift, seed);
            println!(
                "standing crane, {:.0} min, sensor drift {drift} nT/min: {restarts} restarts ({:.2} per anomaly-hour), {uncorrected} samples uncorrected after the first estimate, worst correction error {worst_deg:.4} deg",
                hours * 60.0,
                restarts as f64 / hours
            );
            assert_eq!(uncorrected, 0);
            if drift == 0.0 {
                assert_eq!(restarts, 0);
            } else {
                assert!(restarts > 0, "the drift was meant to move the residual");
            }
        }
    }

    /// The crane moves (to 400, 300, -100 nT) 5 minutes in: the residual monitor doubts
    /// the estimate within a second, the doubted one is found wrong
    /// `PREVIOUS_SAMPLES` later and the correction stops, and a new estimate of the new
    /// place is held within the window's 10 s.
    #[test]
    fn a_crane_that_moves_drops_the_doubted_estimate() {
        let moved = 1000 + 3000;
        let (restarts, _, _, out) = crane_run(0.2, 0.0, 31, |i| {
            if i < moved {
                [150.0, -100.0, 200.0]
            } else {
                [400.0, 300.0, -100.0]
            }
        });
        assert_eq!(restarts, 1);
        let doubted = (0..out.len()).find(|i| out[*i].reestimated).unwrap();
        assert!((moved..moved + 10).contains(&doubted), "{doubted}");
        let stopped = (doubted..out.len())
            .find(|i| out[*i].correction_rad.is_none())
            .unwrap();
        assert!(
            stopped <= doubted + PREVIOUS_SAMPLES as usize + 2,
            "{stopped}"
        );
        let again = (doubted..out.len())
            .find(|i| out[*i].estimate.is_some())
            .unwrap();
        assert!(again < moved + 250, "{again}");
        let e = out[again].estimate.unwrap();
        for (got, want) in e.iter().zip([400.0, 300.0, -100.0]) {
            assert!((got - want).abs() < 2.0, "{e:?}");
        }
    }
}
