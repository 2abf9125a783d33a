//! What one axis's readings are made of, learned from them (docs/health-on-real-signals.md):
//!
//! - its **quantum**, the smallest step its readings take. A converter's readings are
//!   integer multiples of its least significant bit, so every change is a multiple of it.
//!   The smallest non-zero step seen is the quantum, provided it is seen again: a step
//!   becomes the quantum after `CONFIRMATIONS` steps of that size (within `REL_TOL`), so
//!   one stray small step (a rescaled reading, a rounding) does not make a coarse axis
//!   look fine-grained. An axis whose readings are not quantised (or finer than its
//!   noise) shows ever smaller steps: its quantum tends to 0, as it should. Until one is
//!   confirmed, the smallest step seen stands in.
//! - its **hold**, the update period in samples: a logger that polls faster than the
//!   sensor updates repeats each reading for that many samples. It is the median length
//!   of the runs of identical readings, over about the last `RUN_MEMORY` runs. Runs are
//!   also made by the quantum alone (noise below one quantum repeats readings), which
//!   only makes the hold longer: it is used as the lag the noise is measured over
//!   (`spike`) and the unit a run is counted in (`stage`'s stuck rule), and both stay
//!   right with a longer lag.
//!
//! Fixed size: a few numbers and a histogram of run lengths (`MAX_HOLD` bins).

/// The longest hold told apart; longer runs share the last bin.
pub const MAX_HOLD: usize = 32;
/// Steps within this fraction of the candidate are the same step (floating-point
/// rounding of decimal readings is far smaller; steps of one and two quanta far apart).
const REL_TOL: f64 = 1e-3;
/// Steps of the candidate's size that make it the quantum.
const CONFIRMATIONS: u32 = 3;
/// Runs the hold is the median over (an exponential memory).
const RUN_MEMORY: f32 = 256.0;
/// Ended runs before the hold is known.
const RUNS_TO_KNOW: f32 = 8.0;
/// Samples after which an axis with fewer ended runs is taken as it is (a constant or
/// nearly constant reading: its hold does not matter).
pub const SAMPLES_TO_KNOW: u32 = 200;

#[derive(Debug, Clone, Copy)]
pub struct SignalModel {
    last: f64,
    /// Identical readings in a row, the newest included.
    run: u32,
    /// The confirmed quantum, raw units (infinite until one is).
    quantum: f64,
    /// The smallest step seen since the quantum was confirmed, and how often.
    candidate: f64,
    seen: u32,
    /// Decayed counts of ended runs of 1..=MAX_HOLD readings (the last: that or more).
    runs: [f32; MAX_HOLD],
    runs_total: f32,
    samples: u32,
}

impl Default for SignalModel {
    fn default() -> Self {
        Self {
            last: f64::NAN,
            run: 0,
            quantum: f64::INFINITY,
            candidate: f64::INFINITY,
            seen: 0,
            runs: [0.0; MAX_HOLD],
            runs_total: 0.0,
            samples: 0,
        }
    }
}

impl SignalModel {
    /// Records a finite reading; the number of identical readings in a row, this one
    /// included.
    #[inline]
    pub fn observe(&mut self, x: f64) -> u32 {
        self.samples = self.samples.saturating_add(1);
        if x == self.last {
            self.run = self.run.saturating_add(1);
            return self.run;
        }
        if self.last.is_finite() {
            self.step((x - self.last).abs());
            self.end_run();
        }
        self.last = x;
        self.run = 1;
        1
    }

    fn step(&mut self, d: f64) {
        if !(d > 0.0 && d.is_finite()) {
            return;
        }
        if d < self.candidate * (1.0 - REL_TOL) {
            self.candidate = d;
            self.seen = 1;
        } else if d <= self.candidate * (1.0 + REL_TOL) {
            self.seen += 1;
        } else {
            return;
        }
        if self.seen >= CONFIRMATIONS && self.candidate < self.quantum * (1.0 - REL_TOL) {
            self.quantum = self.candidate;
        }
    }

    fn end_run(&mut self) {
        let keep = 1.0 - 1.0 / RUN_MEMORY;
        for c in &mut self.runs {
            *c *= keep;
        }
        let bin = (self.run as usize).clamp(1, MAX_HOLD) - 1;
        self.runs[bin] += 1.0;
        self.runs_total = self.runs_total * keep + 1.0;
    }

    /// The identical readings in a row so far.
    #[inline]
    pub fn run(&self) -> u32 {
        self.run
    }

    /// The quantum, raw units: the confirmed one, else the smallest step seen, else 0
    /// (no step seen yet).
    #[inline]
    pub fn quantum(&self) -> f64 {
        if self.quantum.is_finite() {
            self.quantum
        } else if self.candidate.is_finite() {
            self.candidate
        } else {
            0.0
        }
    }

    /// Whether a quantum has been confirmed.
    #[inline]
    pub fn quantum_confirmed(&self) -> bool {
        self.quantum.is_finite()
    }

    /// Whether enough is known to judge readings: runs have ended, or the reading has
    /// barely changed for `SAMPLES_TO_KNOW` samples.
    #[inline]
    pub fn known(&self) -> bool {
        self.runs_total >= RUNS_TO_KNOW || self.samples >= SAMPLES_TO_KNOW
    }

    /// The hold, samples: the median run length (1 before any run ended).
    pub fn hold(&self) -> u32 {
        if self.runs_total <= 0.0 {
            return if self.samples >= SAMPLES_TO_KNOW {
                MAX_HOLD as u32
            } else {
                1
            };
        }
        let half = self.runs_total * 0.5;
        let mut sum = 0.0;
        for (k, c) in self.runs.iter().enumerate() {
            sum += c;
            if sum >= half {
                return k as u32 + 1;
            }
        }
        MAX_HOLD as u32
    }

    /// The lag, samples, over which two readings are surely from different updates: the
    /// hold, plus one for a held output (an update period that is not a whole number of
    /// samples makes runs one sample longer or shorter).
    #[inline]
    pub fn lag(&self) -> u32 {
        let h = self.hold();
        if h > 1 { h + 1 } else { 1 }
    }

    /// Forgets the current run (a restarted source's first reading starts a new one),
    /// keeping what was learned.
    pub fn restart(&mut self) {
        self.last = f64::NAN;
        self.run = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::rng::Rng;

    /// Readings `round((s + noise) / q) q`, each held `hold` samples.
    fn quantised(n: usize, q: f64, sigma: f64, hold: usize, seed: u64) -> Vec<f64> {
        let mut rng = Rng::new(seed);
        let mut v = 0.0;
        (0..n)
            .map(|k| {
                if k % hold == 0 {
                    v = ((0.37 + sigma * rng.normal()) / q).round() * q;
                }
                v
            })
            .collect()
    }

    #[test]
    fn learns_quantum_and_hold() {
        for (q, sigma, hold) in [(1e-3, 3e-3, 1), (1e-3, 3e-3, 5), (1e-6, 2e-6, 20)] {
            let mut m = SignalModel::default();
            for x in quantised(20_000, q, sigma, hold, 1) {
                m.observe(x);
            }
            assert!(m.quantum_confirmed());
            assert!(
                (m.quantum() / q - 1.0).abs() < 1e-6,
                "{} vs {q}",
                m.quantum()
            );
            assert_eq!(m.hold() as usize, hold, "q {q} sigma {sigma}");
        }
    }

    /// One stray small step does not become the quantum; three do.
    #[test]
    fn a_stray_step_is_not_the_quantum() {
        let mut m = SignalModel::default();
        for x in quantised(5000, 1e-3, 3e-3, 1, 2) {
            m.observe(x);
        }
        m.observe(0.37 + 1e-7);
        m.observe(0.37);
        assert!((m.quantum() - 1e-3).abs() < 1e-9, "{}", m.quantum());
        for _ in 0..2 {
            m.observe(0.37 + 1e-7);
            m.observe(0.37);
        }
        assert!((m.quantum() - 1e-7).abs() < 1e-12, "{}", m.quantum());
    }

    /// Continuous noise: the quantum falls far below the noise.
    #[test]
    fn unquantised_readings_have_a_tiny_quantum() {
        let mut rng = Rng::new(3);
        let mut m = SignalModel::default();
        for _ in 0..10_000 {
            m.observe(1.0 + 1e-3 * rng.normal());
        }
        assert!(m.quantum() < 1e-5, "{}", m.quantum());
        assert_eq!(m.hold(), 1);
    }
}
