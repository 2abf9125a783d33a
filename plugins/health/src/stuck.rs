//! A stuck element: one that stops moving while its own history says it should move, or
//! while the other elements of its triad move (docs/health-on-real-signals.md).
//!
//! **Its own history.** A converter with noise `sigma` against its quantum `q` repeats a
//! reading at its next update with a probability of at most `p = q / (2 sigma sqrt(pi))`
//! (two readings are equal when their difference, of standard deviation `sqrt(2)
//! sigma`, rounds to zero; for `sigma >= 0.6 q` this bounds the exact figure, which
//! depends on where the true value sits between two levels, from above). `n` updates of
//! one reading in a row happen by chance with `p^(n - 1)`: a run is stuck once that is
//! below `P_FALSE`, counting updates of `hold + 1` samples for a held output (its update
//! period may not be a whole number of samples), and never before `stuck_samples`.
//! `sigma` here is the noise without the quantisation's own share (`q^2 / 12`, which the
//! learned noise includes). Below `MIN_NOISE_QUANTA` quanta of noise a reading may repeat
//! for as long as the quantity stands still (a fine tilt sensor on a still foundation
//! repeats its reading for hours): its own history cannot call it stuck.
//!
//! **Its triad.** A run of at least `stuck_samples` is stuck when, since it began,
//! another element of the triad moved by `TRIAD_MOVE` of its own steps (its noise or
//! quantum, whichever is larger) and the triad's calibrated magnitude changed by
//! `TRIAD_NORM` of the largest element step: a triad that turns keeps its magnitude, so
//! an element that stays put while the others move is right only when the turn is about
//! its own axis (or it lies along the field, where a turn changes it to second order),
//! and then the magnitude stays. One that stays put while the vector turns away from it
//! breaks the magnitude. What it cannot see: an element at right angles to the field
//! (its freezing changes the magnitude to second order only), and a field whose
//! magnitude itself changes along one element's axis alone (a magnetic anomaly exactly
//! along one element: the others would be called stuck; real anomalies have all three
//! components).

/// A run this improbable from the noise is stuck.
pub const P_FALSE: f64 = 1e-7;
/// Noise, in quanta (without the quantisation's share), below which an element's own
/// history cannot call it stuck.
pub const MIN_NOISE_QUANTA: f64 = 0.6;
/// Steps the other elements of a triad must move by.
pub const TRIAD_MOVE: f64 = 10.0;
/// Element steps the triad's magnitude must change by.
pub const TRIAD_NORM: f64 = 8.0;

/// The run length, samples, from which an element is stuck by its own history; `None`
/// when its history cannot tell (noise below `MIN_NOISE_QUANTA` quanta, or not learned
/// yet). `sigma` the learned noise and `quantum` the quantum, raw units; `hold` samples.
pub fn own_history_samples(min_samples: u32, sigma: f64, quantum: f64, hold: u32) -> Option<u32> {
    if !(sigma.is_finite() && sigma > 0.0) {
        return None;
    }
    let q = quantum.max(0.0);
    let noise_sq = sigma * sigma - q * q / 12.0;
    if noise_sq.is_nan() || noise_sq <= 0.0 || noise_sq < (MIN_NOISE_QUANTA * q).powi(2) {
        return None;
    }
    let p = (q / (2.0 * std::f64::consts::PI.sqrt() * noise_sq.sqrt())).min(1.0);
    let updates = if p > 0.0 {
        1.0 + (P_FALSE.ln() / p.ln()).ceil()
    } else {
        1.0
    };
    let per_update = if hold > 1 { hold + 1 } else { 1 };
    let samples = (updates * f64::from(per_update)).min(f64::from(u32::MAX));
    Some((samples as u32).max(min_samples))
}

/// One element of a triad, for the triad rule.
#[derive(Debug, Clone, Copy)]
pub struct ElementNow {
    /// Raw reading now and when the candidate's run began.
    pub now: f64,
    pub at_start: f64,
    /// Its step, raw units: the larger of its noise and quantum (NaN while learning).
    pub step: f64,
    /// Its gain: raw units per physical unit along its axis.
    pub gain: f64,
}

/// Whether element `e` of a triad is stuck by the triad rule: the other two moved, and
/// the magnitude changed from `norm_at_start` to `norm_now` (physical units).
pub fn triad_says_stuck(
    e: usize,
    elements: &[ElementNow; 3],
    norm_now: f64,
    norm_at_start: f64,
) -> bool {
    let mut largest = 0.0f64;
    for el in elements {
        if !(el.step.is_finite() && el.step > 0.0 && el.gain > 0.0) {
            return false;
        }
        largest = largest.max(el.step / el.gain);
    }
    let triad_moved = elements
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != e)
        .any(|(_, el)| (el.now - el.at_start).abs() >= TRIAD_MOVE * el.step);
    triad_moved && (norm_now - norm_at_start).abs() >= TRIAD_NORM * largest
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unquantised noise: the configured minimum. Noise of 3 quanta: p = 0.094, 8 updates.
    /// One quantum: 14 updates; held 20 samples: 14 x 21. Noise of 0.3 quanta: never.
    #[test]
    fn own_history_thresholds() {
        assert_eq!(own_history_samples(10, 1e-5, 1e-12, 1), Some(10));
        assert_eq!(own_history_samples(10, 3.0, 1.0, 1), Some(10));
        let one = (1.0f64 + 1.0 / 12.0).sqrt();
        assert_eq!(own_history_samples(2, one, 1.0, 1), Some(14));
        assert_eq!(own_history_samples(2, one, 1.0, 20), Some(14 * 21));
        assert_eq!(own_history_samples(10, 0.3, 1.0, 1), None);
        assert_eq!(own_history_samples(10, f64::NAN, 1.0, 1), None);
    }

    /// The bound on p holds where it is used: the exact probability of a repeat at the
    /// worst place (the true value at a level's centre), summed over levels, is below it
    /// from 0.6 quanta of noise up.
    #[test]
    fn the_repeat_bound_is_conservative() {
        // Phi by a high-order series is not at hand; integrate the normal density.
        let phi = |x: f64| {
            let n = 4000;
            let (a, h) = (-10.0, (x + 10.0) / n as f64);
            (0..n)
                .map(|k| {
                    let t = a + (k as f64 + 0.5) * h;
                    (-0.5 * t * t).exp() * h
                })
                .sum::<f64>()
                / (2.0 * std::f64::consts::PI).sqrt()
        };
        for sigma in [0.6, 0.8, 1.0, 2.0, 5.0] {
            let exact: f64 = (-40..=40)
                .map(|k: i32| {
                    let lo = (f64::from(k) - 0.5) / sigma;
                    let p = phi(lo + 1.0 / sigma) - phi(lo);
                    p * p
                })
                .sum();
            let bound = 1.0 / (2.0 * std::f64::consts::PI.sqrt() * sigma);
            assert!(exact < bound, "sigma {sigma}: {exact} vs {bound}");
        }
    }
}
