//! Spikes on one axis, causally (each sample is judged when it arrives: a stage cannot
//! wait for the next one).
//!
//! A reading `x` is a spike when it is more than `T` noise sigmas away from *both*
//!
//! - `a`, the axis's last accepted reading: `|x - a| > T sigma` (it jumped), and
//! - `m`, the median of the axis's last `W` readings: `|x - m| > T max(s_W, sigma)`, `s_W`
//!   the window's own scale `MAD / 0.6745` (it is an outlier against the recent level).
//!
//! `sigma` is the axis's white-noise level, learned from second differences of accepted
//! readings (`x - 2 a_1 + a_2` has a standard deviation of `sqrt(6) sigma` for white noise
//! and none from a steady drift or ramp, so settlement, a temperature cycle or an
//! anomaly's ramp do not raise it): an exponential mean of `|d2|` over about 1000 accepted
//! readings, each clipped at `T sqrt(6)` sigmas so that no single reading moves it much.
//! It starts from the median `|d2|` of the first `W` readings, which are all accepted.
//!
//! Why two conditions. The jump alone would also flag the sample after a spike (it jumps
//! back) and every sample of a fast but genuine change; the window alone flags the first
//! samples of any change, however smooth, until the median follows. Together:
//!
//! - a spike of any length up to `(W - 1) / 2` samples is flagged on every sample (they
//!   are measured from the last accepted reading and the median ignores them), and the
//!   reading after it is not (the median never moved);
//! - a ramp, however long, is not flagged unless it moves more than `T sigma` in one
//!   sample; a step or ramp that does is flagged on its first samples until the window's
//!   median and scale follow it, at most `(W + 1) / 2` samples (no causal test can tell the
//!   start of a real fast change from a spike);
//! - noise that grows (vibration) raises `s_W` within half a window, so it is not flagged.
//!
//! On white Gaussian noise a false spike needs two deviations of `T = 20` sigmas: never, in
//! any run there will be. State is fixed-size: a few numbers, and a ring of `W` readings
//! the caller allocates once (`W` at most `MAX_SPIKE_WINDOW`); the median and scale are
//! computed only for a reading that jumped, so a quiet axis costs a comparison a sample.

/// The longest window.
pub const MAX_SPIKE_WINDOW: usize = 31;

/// Accepted readings the noise level is averaged over.
const NOISE_SAMPLES: f64 = 1000.0;
/// E|d2| / sigma for white noise: `sqrt(6) sqrt(2 / pi)`.
const D2_MEAN_ABS_PER_SIGMA: f64 = 1.954_410_047_611_245;
/// Median |N(0, 1)|.
const MAD_PER_SIGMA: f64 = 0.674_489_750_196_081_7;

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
    /// The last two accepted readings, newest first.
    accepted: [f64; 2],
    /// Exponential mean of |d2|, raw units (NaN until the window first fills).
    mean_abs_d2: f64,
    /// Readings in the ring (up to `W`) and where the next goes.
    len: u32,
    next: u32,
}

impl Default for SpikeAxis {
    fn default() -> Self {
        Self {
            accepted: [f64::NAN; 2],
            mean_abs_d2: f64::NAN,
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
    /// Forgets everything (a channel that comes back after a silence starts afresh).
    pub fn reset(&mut self) {
        *self = Self::default();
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
    fn accept(&mut self, p: &SpikeParams, x: f64) {
        let [a1, a2] = self.accepted;
        if self.mean_abs_d2.is_finite() && a2.is_finite() {
            let d2 = (x - 2.0 * a1 + a2).abs();
            let sigma = self.sigma();
            // A steady signal's first noise is taken whole, else it could never be learned.
            let d2 = if sigma > 0.0 {
                d2.min(p.sigmas * 6f64.sqrt() * sigma)
            } else {
                d2
            };
            self.mean_abs_d2 += (d2 - self.mean_abs_d2) * (1.0 / NOISE_SAMPLES);
        }
        self.accepted = [x, a1];
    }

    /// The first noise level: median |d2| over the full window.
    fn start_noise(&mut self, p: &SpikeParams, ring: &[f64]) {
        let n = p.window;
        let mut d2 = [0.0; MAX_SPIKE_WINDOW];
        // The ring in time order starts at `next` once full.
        let next = self.next as usize;
        let at = |k: usize| ring[(next + k) % n];
        for (k, d) in d2.iter_mut().enumerate().take(n - 2) {
            *d = (at(k + 2) - 2.0 * at(k + 1) + at(k)).abs();
        }
        let med = median(&mut d2[..n - 2]);
        self.mean_abs_d2 = med / (MAD_PER_SIGMA * 6f64.sqrt()) * D2_MEAN_ABS_PER_SIGMA;
    }

    /// Judges a finite reading and records it; `Some` when it is a spike. `ring` is this
    /// axis's, `p.window` long, untouched by anyone else.
    pub fn observe(&mut self, p: &SpikeParams, ring: &mut [f64], x: f64) -> Option<Spike> {
        if (self.len as usize) < p.window {
            self.push(p, ring, x);
            self.accept(p, x);
            if self.len as usize == p.window {
                self.start_noise(p, ring);
            }
            return None;
        }
        let sigma = self.sigma();
        let jump = (x - self.accepted[0]).abs();
        let t = p.sigmas;
        let spike = if jump > t * sigma {
            let mut w = [0.0; MAX_SPIKE_WINDOW];
            let w = &mut w[..p.window];
            w.copy_from_slice(&ring[..p.window]);
            let m = median(w);
            for v in w.iter_mut() {
                *v = (*v - m).abs();
            }
            let scale = (median(w) / MAD_PER_SIGMA).max(sigma);
            let out = (x - m).abs();
            (out > t * scale).then(|| Spike {
                median: m,
                sigmas: (jump / sigma).min(out / scale),
            })
        } else {
            None
        };
        self.push(p, ring, x);
        if spike.is_none() {
            self.accept(p, x);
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

    /// Runs readings through one axis; the indices flagged.
    fn flagged(xs: &[f64]) -> Vec<usize> {
        let mut a = SpikeAxis::default();
        let mut ring = vec![0.0; P.window];
        xs.iter()
            .enumerate()
            .filter_map(|(k, x)| a.observe(&P, &mut ring, *x).map(|_| k))
            .collect()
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
        let mut a = SpikeAxis::default();
        let mut ring = vec![0.0; P.window];
        for x in &xs {
            assert!(a.observe(&P, &mut ring, *x).is_none());
        }
        assert!((a.sigma() / sigma - 1.0).abs() < 0.1, "{}", a.sigma());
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
        let mut a = SpikeAxis::default();
        let mut ring = vec![0.0; P.window];
        for x in &xs {
            assert!(a.observe(&P, &mut ring, *x).is_none());
        }
        assert!((a.sigma() / sigma - 1.0).abs() < 0.15, "{}", a.sigma());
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

    /// A reading that never changed until now: its first different value is a jump from a
    /// zero noise level, flagged; the axis learns a noise level once noise starts.
    #[test]
    fn a_constant_axis_that_moves() {
        let mut xs = vec![1.0; 100];
        xs.extend(noise(2000, 0.01, 7).iter().map(|x| x - 1.5));
        let f = flagged(&xs);
        assert!(f.contains(&100), "{f:?}");
        assert!(f.iter().all(|k| *k < 106), "{f:?}");
    }
}
