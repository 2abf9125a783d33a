//! Spikes on one axis, causally (each sample is judged when it arrives: a stage cannot
//! wait for the next one).
//!
//! A reading `x` is a spike when it is beyond a threshold `D` away from *both*
//!
//! - `a`, the axis's last accepted reading: `|x - a| > D_jump` (it jumped), and
//! - `m`, the median of the axis's last `W` readings: `|x - m| > D_window` (it is an
//!   outlier against the recent level),
//!
//! with `D_jump = max(T sigma, K q) + M motion` and `D_window = max(T max(s_W, sigma),
//! K q) + M motion`: `sigma` the axis's noise without the quantisation's share
//! (`sqrt(sigma_learned^2 - q^2 / 12)`), `s_W` the window's own scale `(MAD - q) /
//! 0.6745` (a window flickering between two levels has a MAD of a quantum that is not
//! noise), `q` its quantum and `motion` how far it moved over its last update
//! (both learned, `learn`; the motion is `max(|a - a_L|, |a_L - a_2L|)` less what noise
//! and a quantum's flicker explain, `3 sqrt(2) sigma + q`), `K = 2.5` (`QUANTUM_FLOOR`: a
//! step of one or two quanta is never a spike) and `M = 2` (`MOTION_FACTOR`: a held
//! output that moves steps by its speed times its update period at each update). See
//! docs/health-on-real-signals.md.
//!
//! `sigma` is the axis's white-noise level, learned from second differences of accepted
//! readings at the axis's lag `L` (`learn::SignalModel::lag`: 1 for an output updated
//! every sample, one more than its hold for a held one, so that the readings compared are
//! of different updates): `x - 2 a_L + a_2L` has a standard deviation of `sqrt(6) sigma`
//! for white noise and none from a steady drift or ramp, so settlement, a temperature
//! cycle or an anomaly's ramp do not raise it. A mean of `|d2|` (exponential over about
//! 1000 of them once there are that many), each clipped at `T sqrt(6)` sigmas so that no single reading moves it
//! much. It starts from the median of the first `NOISE_START` once the axis's hold is
//! known (`SignalModel::known`); until then every reading is accepted, not judged.
//!
//! Why two conditions. The jump alone would also flag the sample after a spike (it jumps
//! back) and every sample of a fast but genuine change; the window alone flags the first
//! samples of any change, however smooth, until the median follows. Together:
//!
//! - a spike of any length up to `(W - 1) / 2` samples is flagged on every sample (they
//!   are measured from the last accepted reading and the median ignores them), and the
//!   reading after it is not (the median never moved);
//! - a ramp, however long, is not flagged unless it moves more than `D` in one sample; a
//!   step or ramp that does is flagged on its first samples until the window's median and
//!   scale follow it, at most `(W + 1) / 2` samples (no causal test can tell the start of
//!   a real fast change from a spike);
//! - noise that grows (vibration) raises `s_W` within half a window, so it is not flagged.
//!
//! After a gap or a restarted source the reference (the window, the last accepted
//! readings) starts again (`restart`): what came before an outage says nothing about the
//! first reading after it. The learned noise, quantum and hold are kept.
//!
//! On white Gaussian noise a false spike needs two deviations of `T = 20` sigmas: never, in
//! any run there will be. State is fixed-size: a few numbers, and a ring of `W` readings
//! the caller allocates once (`W` at most `MAX_SPIKE_WINDOW`); the median and scale are
//! computed only for a reading that jumped, so a quiet axis costs a comparison a sample.

use crate::learn::SignalModel;

/// The longest window.
pub const MAX_SPIKE_WINDOW: usize = 31;

/// Accepted readings the noise level is averaged over.
const NOISE_SAMPLES: f64 = 1000.0;
/// E|d2| / sigma for white noise: `sqrt(6) sqrt(2 / pi)`.
const D2_MEAN_ABS_PER_SIGMA: f64 = 1.954_410_047_611_245;
/// Median |N(0, 1)|.
const MAD_PER_SIGMA: f64 = 0.674_489_750_196_081_7;
/// Second differences the first noise level is the median of.
const NOISE_START: usize = 9;
/// K: no change below this many quanta is a spike.
pub const QUANTUM_FLOOR: f64 = 2.5;
/// M: the last update's movement, this many times, is added to the threshold.
pub const MOTION_FACTOR: f64 = 2.0;

/// The detector's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpikeParams {
    /// Readings in the window, 3..=MAX_SPIKE_WINDOW.
    pub window: usize,
    /// The threshold T in noise sigmas.
    pub sigmas: f64,
}

/// A spike found: the window's median (raw) and how far out it was, in sigmas (the smaller
/// of the two tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spike {
    pub median: f64,
    pub sigmas: f64,
}

/// One axis's state, besides its ring of the last `W` readings (the caller's, so that
/// many axes' rings sit in one allocation).
#[derive(Debug, Clone, Copy)]
pub struct SpikeAxis {
    /// The last accepted reading.
    accepted: f64,
    /// The readings at lag `L` and `2 L` before the newest noise sample, newest first.
    lagged: [f64; 2],
    /// Accepted readings since the newest noise sample.
    since_lagged: u32,
    /// Exponential mean of |d2|, raw units (NaN until it starts), and the number of
    /// |d2| in it (up to `NOISE_SAMPLES`).
    mean_abs_d2: f64,
    noise_n: f64,
    /// The first |d2|, for the start.
    first: [f64; NOISE_START],
    firsts: u32,
    /// Readings in the ring (up to `W`) and where the next goes.
    len: u32,
    next: u32,
}

impl Default for SpikeAxis {
    fn default() -> Self {
        Self {
            accepted: f64::NAN,
            lagged: [f64::NAN; 2],
            since_lagged: 0,
            mean_abs_d2: f64::NAN,
            noise_n: 0.0,
            first: [0.0; NOISE_START],
            firsts: 0,
            len: 0,
            next: 0,
        }
    }
}

/// The median of `v` (reordered in place); the upper middle for an even length.
fn median(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

impl SpikeAxis {
    /// Forgets everything.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// Starts the reference again (after a gap, a restarted source, a silence): the
    /// window and the accepted readings; the noise level is kept.
    pub fn restart(&mut self) {
        *self = Self {
            mean_abs_d2: self.mean_abs_d2,
            noise_n: self.noise_n,
            first: self.first,
            firsts: self.firsts,
            ..Self::default()
        };
    }

    /// The last accepted reading (NaN before the first, or after a restart).
    #[inline]
    pub fn accepted(&self) -> f64 {
        self.accepted
    }

    /// The learned noise sigma, raw units (NaN while warming up).
    #[inline]
    pub fn sigma(&self) -> f64 {
        self.mean_abs_d2 * (1.0 / D2_MEAN_ABS_PER_SIGMA)
    }

    #[inline]
    fn push(&mut self, p: &SpikeParams, ring: &mut [f64], x: f64) {
        if let Some(slot) = ring.get_mut(self.next as usize) {
            *slot = x;
        }
        self.next += 1;
        if self.next as usize >= p.window {
            self.next = 0;
        }
        if (self.len as usize) < p.window {
            self.len += 1;
        }
    }

    #[inline]
    fn accept(&mut self, p: &SpikeParams, model: &SignalModel, x: f64) {
        self.accepted = x;
        self.since_lagged += 1;
        if !model.known() || (self.since_lagged < model.lag() && self.lagged[0].is_finite()) {
            return;
        }
        self.since_lagged = 0;
        let [l1, l2] = self.lagged;
        self.lagged = [x, l1];
        if !l2.is_finite() {
            return;
        }
        let d2 = (x - 2.0 * l1 + l2).abs();
        if self.mean_abs_d2.is_finite() {
            let sigma = self.sigma();
            // A steady signal's first noise is taken whole, else it could never be learned.
            let d2 = if sigma > 0.0 {
                d2.min(p.sigmas * 6f64.sqrt() * sigma)
            } else {
                d2
            };
            // A plain mean until there are `NOISE_SAMPLES`: a held output gives one a
            // hold, and its first estimate must not take thousands of samples to settle.
            self.noise_n = (self.noise_n + 1.0).min(NOISE_SAMPLES);
            self.mean_abs_d2 += (d2 - self.mean_abs_d2) / self.noise_n;
        } else {
            self.first[self.firsts as usize] = d2;
            self.firsts += 1;
            if self.firsts as usize == NOISE_START {
                let med = median(&mut self.first);
                self.mean_abs_d2 = med / (MAD_PER_SIGMA * 6f64.sqrt()) * D2_MEAN_ABS_PER_SIGMA;
                self.noise_n = NOISE_START as f64;
            }
        }
    }

    /// How far the accepted readings moved over the last update beyond what noise and
    /// a quantum's flicker explain, raw units: `max(|a - a_L|, |a_L - a_2L|) - 3 sqrt(2)
    /// sigma - q`, at least 0.
    #[inline]
    fn motion(&self, quantum: f64) -> f64 {
        let [l1, l2] = self.lagged;
        let m = (self.accepted - l1).abs().max((l1 - l2).abs())
            - 3.0 * std::f64::consts::SQRT_2 * self.sigma()
            - quantum;
        if m > 0.0 { m } else { 0.0 }
    }

    /// Judges a finite reading and records it; `Some` when it is a spike. `ring` is this
    /// axis's, `p.window` long, untouched by anyone else; `model` the axis's signal model,
    /// which has already seen `x`; `max_quantum` the coarsest quantum the axis can have
    /// (raw units; infinite when unknown).
    pub fn observe(
        &mut self,
        p: &SpikeParams,
        ring: &mut [f64],
        x: f64,
        model: &SignalModel,
        max_quantum: f64,
    ) -> Option<Spike> {
        if (self.len as usize) < p.window || !self.mean_abs_d2.is_finite() {
            self.push(p, ring, x);
            self.accept(p, model, x);
            return None;
        }
        let quantum = model.quantum().min(max_quantum);
        // The noise without the quantisation's own share (`q^2 / 12`, in the learned
        // level): a reading that flickers between two levels has a level of about half a
        // quantum, but never jumps by more than one.
        let sigma = (self.sigma().powi(2) - quantum * quantum / 12.0)
            .max(0.0)
            .sqrt();
        let jump = (x - self.accepted).abs();
        let t = p.sigmas;
        let floor = QUANTUM_FLOOR * quantum;
        let moving = MOTION_FACTOR * self.motion(quantum);
        let spike = if jump > (t * sigma).max(floor) + moving {
            let mut w = [0.0; MAX_SPIKE_WINDOW];
            let w = &mut w[..p.window];
            w.copy_from_slice(&ring[..p.window]);
            let m = median(w);
            for v in w.iter_mut() {
                *v = (*v - m).abs();
            }
            // A window flickering between two levels has a MAD of one quantum that is
            // not noise.
            let scale = ((median(w) - quantum).max(0.0) / MAD_PER_SIGMA).max(sigma);
            let out = (x - m).abs();
            (out > (t * scale).max(floor) + moving).then(|| {
                // In sigmas, or in T-ths of the quantum floor where that is larger.
                let unit = |s: f64| s.max(floor / t).max(f64::MIN_POSITIVE);
                Spike {
                    median: m,
                    sigmas: (jump / unit(sigma)).min(out / unit(scale)),
                }
            })
        } else {
            None
        };
        self.push(p, ring, x);
        if spike.is_none() {
            self.accept(p, model, x);
        }
        spike
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::rng::Rng;

    const P: SpikeParams = SpikeParams {
        window: 9,
        sigmas: 20.0,
    };

    /// One axis's model and detector, as the stage runs them.
    struct Detector {
        model: SignalModel,
        axis: SpikeAxis,
        ring: Vec<f64>,
        max_quantum: f64,
    }

    impl Detector {
        fn new(max_quantum: f64) -> Self {
            Self {
                model: SignalModel::default(),
                axis: SpikeAxis::default(),
                ring: vec![0.0; P.window],
                max_quantum,
            }
        }

        fn observe(&mut self, x: f64) -> Option<Spike> {
            self.model.observe(x);
            self.axis
                .observe(&P, &mut self.ring, x, &self.model, self.max_quantum)
        }
    }

    /// Runs readings through one axis; the indices flagged.
    fn flagged_with(xs: &[f64], max_quantum: f64) -> Vec<usize> {
        let mut d = Detector::new(max_quantum);
        xs.iter()
            .enumerate()
            .filter_map(|(k, x)| d.observe(*x).map(|_| k))
            .collect()
    }

    fn flagged(xs: &[f64]) -> Vec<usize> {
        flagged_with(xs, f64::INFINITY)
    }

    fn noise(n: usize, sigma: f64, seed: u64) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        (0..n).map(|_| 2.5 + sigma * rng.normal()).collect()
    }

    /// The learned sigma of white noise is the noise's own, within 10 % (1000-sample
    /// exponential mean of |d2|: about 3 % of relative scatter).
    #[test]
    fn learns_the_white_noise_level() {
        let sigma = 2.5e-5;
        let xs = noise(20_000, sigma, 1);
        let mut d = Detector::new(f64::INFINITY);
        for x in &xs {
            assert!(d.observe(*x).is_none());
        }
        assert!(
            (d.axis.sigma() / sigma - 1.0).abs() < 0.1,
            "{}",
            d.axis.sigma()
        );
    }

    /// Spikes of 1, 2 and 4 samples of 100 sigma: every spiking sample flagged, the sample
    /// after each not; a negative spike too.
    #[test]
    fn flags_every_sample_of_a_short_spike_and_not_the_next() {
        let sigma = 1.0;
        let mut xs = noise(3000, sigma, 2);
        for (start, len, size) in [(500, 1, 100.0), (1000, 2, 100.0), (1500, 4, -100.0)] {
            for x in &mut xs[start..start + len] {
                *x += size;
            }
        }
        let want: Vec<usize> = [500, 1000, 1001, 1500, 1501, 1502, 1503].into();
        assert_eq!(flagged(&xs), want);
    }

    /// A ramp of 10 sigma a sample (half the threshold) for 200 samples, from flat and
    /// back to flat: nothing flagged, and the noise level is not raised by it.
    #[test]
    fn a_ramp_slower_than_the_threshold_is_not_a_spike() {
        let sigma = 1.0;
        let mut xs = noise(2000, sigma, 3);
        for (k, x) in xs.iter_mut().enumerate() {
            *x += 10.0 * (k.clamp(500, 700) - 500) as f64;
        }
        let mut d = Detector::new(f64::INFINITY);
        for x in &xs {
            assert!(d.observe(*x).is_none());
        }
        assert!(
            (d.axis.sigma() / sigma - 1.0).abs() < 0.15,
            "{}",
            d.axis.sigma()
        );
    }

    /// A step of 100 sigma is flagged on its first samples only, at most (W + 1) / 2.
    #[test]
    fn a_large_step_is_flagged_until_the_median_follows() {
        let mut xs = noise(2000, 1.0, 4);
        for x in &mut xs[1000..] {
            *x += 100.0;
        }
        let f = flagged(&xs);
        assert!(!f.is_empty() && f.len() <= 5, "{f:?}");
        assert_eq!(f[0], 1000);
        assert!(f.iter().all(|k| (1000..1005).contains(k)), "{f:?}");
    }

    /// Noise that grows tenfold (vibration) is not a run of spikes.
    #[test]
    fn growing_noise_is_not_flagged() {
        let quiet = noise(2000, 1.0, 5);
        let loud = noise(2000, 10.0, 6);
        let xs: Vec<f64> = quiet.into_iter().chain(loud).collect();
        let f = flagged(&xs);
        assert!(f.len() <= 2, "{f:?}");
    }

    /// A reading that never changed until now (1000 samples: an axis without ended runs is
    /// judged after `learn::SAMPLES_TO_KNOW` samples and its first noise measured over its
    /// longest lag) jumps by 1.5 and goes on with noise of 0.01. It has shown no quantum,
    /// so the jump is judged against the coarsest quantum it could have (`max_quantum`):
    /// when that is 0.01 it is flagged, on its first samples only, and the axis learns a
    /// noise level once noise starts. With no coarsest quantum known the first change is
    /// its own quantum and not a spike (docs/health-on-real-signals.md).
    #[test]
    fn a_constant_axis_that_moves() {
        let mut xs = vec![1.0; 1000];
        xs.extend(noise(2000, 0.01, 7));
        let f = flagged_with(&xs, 0.01);
        assert!(f.contains(&1000), "{f:?}");
        assert!(f.iter().all(|k| *k < 1006), "{f:?}");
        assert!(flagged(&xs).is_empty());
    }
}
