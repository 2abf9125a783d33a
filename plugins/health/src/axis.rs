//! One triad's elements as the stage judges them: each element's signal model (`learn`),
//! spike detector (`spike`) and stuck rule (`stuck`), and what the triad rule needs of
//! the triad's calibration.

use inclino_sdk::{Mat3, TriadCalibration, Vec3};

use crate::learn::SignalModel;
use crate::spike::{Spike, SpikeAxis, SpikeParams};
use crate::stuck::{self, ElementNow};

/// The coarsest quantum an element can have, as a fraction of its full scale (a 10-bit
/// converter; docs/health-on-real-signals.md).
pub const MAX_QUANTUM_OF_FULL_SCALE: f64 = 1e-3;

/// What the triad rule and the spike floor need of a triad's calibration.
#[derive(Debug, Clone, Copy)]
pub struct TriadGeometry {
    soft_iron: Option<Mat3>,
    inverse: Mat3,
    offset: Vec3,
    hard_iron: Vec3,
    /// Per element: raw units per physical unit along its axis.
    gain: [f64; 3],
    /// Per element: the coarsest quantum, raw units (infinite without a full scale).
    max_quantum: [f64; 3],
}

impl TriadGeometry {
    /// `full_scale` in physical units, 0 when unknown. `None` for a singular matrix (a
    /// validated calibration never has one).
    pub fn for_triad(t: &TriadCalibration, full_scale: f64) -> Option<Self> {
        let s = t.sensitivity();
        // The calibrated field: W (S^-1 (u - o) - h), W the soft iron (identity without).
        let inverse = s.try_inverse()?;
        let soft_iron = t.soft_iron.map(|_| t.soft_iron_matrix());
        let gain: [f64; 3] = std::array::from_fn(|i| s.row(i).norm());
        Some(Self {
            soft_iron,
            inverse,
            offset: t.offset_vector(),
            hard_iron: Vec3::from(t.hard_iron.unwrap_or([0.0; 3])),
            gain,
            max_quantum: std::array::from_fn(|i| {
                if full_scale > 0.0 {
                    MAX_QUANTUM_OF_FULL_SCALE * full_scale * gain[i]
                } else {
                    f64::INFINITY
                }
            }),
        })
    }

    /// The magnitude of the field the raw readings `u` say (NaN if any is NaN).
    #[inline]
    pub fn norm(&self, u: &[f64; 3]) -> f64 {
        let v = self.inverse * (Vec3::from(*u) - self.offset) - self.hard_iron;
        match &self.soft_iron {
            Some(w) => (w * v).norm(),
            None => v.norm(),
        }
    }

    pub fn max_quantum(&self, e: usize) -> f64 {
        self.max_quantum[e]
    }
}

/// One element's state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Axis {
    pub model: SignalModel,
    pub spike: SpikeAxis,
    /// The current run was found stuck (it stays so until the reading changes).
    stuck: bool,
    /// The triad's readings when the current run began (as `trusted` gives them).
    start: [f64; 3],
    /// Samples before the triad rule may judge this element again (another element's
    /// stuck run just ended).
    triad_wait: u32,
}

/// What an element's reading is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    Fine,
    /// Stuck: identical readings in a row.
    Stuck(u32),
    Spike(Spike),
}

impl Axis {
    /// The larger of the element's noise and quantum, raw units (NaN while learning).
    fn step(&self) -> f64 {
        let sigma = self.spike.sigma();
        if sigma.is_finite() {
            sigma.max(self.model.quantum())
        } else {
            f64::NAN
        }
    }
}

/// What `judge` needs besides the element.
pub struct Judge<'a> {
    /// Runs shorter than this are never stuck (0: the check is off).
    pub stuck_samples: u32,
    pub spike: Option<&'a SpikeParams>,
    pub geometry: Option<&'a TriadGeometry>,
    /// The triad's raw readings in this sample (NaN where failed).
    pub triad: &'a [f64; 3],
}

/// Judges the finite, unsaturated reading `x` of element `e` of a triad, whose other
/// elements are `axes`' others; `ring` is the element's spike ring.
pub fn judge(axes: &mut [Axis; 3], e: usize, x: f64, ring: &mut [f64], j: &Judge) -> Verdict {
    let run = axes[e].model.observe(x);
    if run == 1 {
        if axes[e].stuck {
            // The triad's magnitude was wrong while this element was stuck, and its
            // spike detector takes up to a window to accept where it is now: the others'
            // runs are measured again once it has.
            let wait = j.spike.map_or(1, |p| p.window as u32 + 1);
            for k in (0..3).filter(|k| *k != e) {
                axes[k].triad_wait = wait;
            }
        }
        axes[e].stuck = false;
        axes[e].start = trusted(axes, e, x, j);
    }
    let waiting = axes[e].triad_wait > 0;
    if waiting {
        axes[e].triad_wait -= 1;
        if axes[e].triad_wait == 0 {
            axes[e].start = trusted(axes, e, x, j);
        }
    }
    if j.stuck_samples > 0 && run >= j.stuck_samples {
        if !axes[e].stuck {
            let a = &axes[e];
            let own = stuck::own_history_samples(
                j.stuck_samples,
                a.spike.sigma(),
                a.model.quantum(),
                a.model.hold(),
            )
            .is_some_and(|n| run >= n);
            axes[e].stuck = own || (!waiting && triad_rule(axes, e, x, j));
        }
        if axes[e].stuck {
            // A frozen value teaches the spike detector nothing.
            return Verdict::Stuck(run);
        }
    }
    let Some(p) = j.spike else {
        return Verdict::Fine;
    };
    let max_quantum = j.geometry.map_or(f64::INFINITY, |g| g.max_quantum(e));
    let a = &mut axes[e];
    match a.spike.observe(p, ring, x, &a.model, max_quantum) {
        Some(s) => Verdict::Spike(s),
        None => Verdict::Fine,
    }
}

/// The triad as the triad rule sees it: `x` for element `e`, the others' last readings
/// their spike detectors accepted (a spike on one element is not the triad moving), or
/// their raw readings when the spike check is off.
fn trusted(axes: &[Axis; 3], e: usize, x: f64, j: &Judge) -> [f64; 3] {
    std::array::from_fn(|k| {
        if k == e {
            x
        } else if j.spike.is_some() {
            axes[k].spike.accepted()
        } else {
            j.triad[k]
        }
    })
}

fn triad_rule(axes: &[Axis; 3], e: usize, x: f64, j: &Judge) -> bool {
    let Some(g) = j.geometry else {
        return false;
    };
    let now = trusted(axes, e, x, j);
    let start = &axes[e].start;
    let elements: [ElementNow; 3] = std::array::from_fn(|k| ElementNow {
        now: now[k],
        at_start: start[k],
        step: axes[k].step(),
        gain: g.gain[k],
    });
    stuck::triad_says_stuck(e, &elements, g.norm(&now), g.norm(start))
}
