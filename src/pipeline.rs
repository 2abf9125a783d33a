//! The pipeline: the configured stages run in order over each batch, fused (no copy
//! between stages), plus the per-channel time checks that make every gap visible.
//! One code path for `process` (files) and the live drivers.

use inclino_sdk::model::wrap_360;
use inclino_sdk::{Batch, Flag, InputColumns, SiteContext, Stage, StageError};

use crate::registry::{Registry, StageBuildError};
use crate::site::Site;

pub struct Pipeline {
    stages: Vec<Box<dyn Stage>>,
    declination_deg: Option<f64>,
}

impl Pipeline {
    /// Builds every configured stage for input with `inputs` columns.
    pub fn build(
        site: &Site,
        inputs: InputColumns,
        registry: &Registry,
    ) -> Result<Pipeline, StageBuildError> {
        let context = SiteContext {
            inputs,
            ..site.context.clone()
        };
        let stages = site
            .stages
            .iter()
            .map(|spec| registry.build(spec, &context))
            .collect::<Result<_, _>>()?;
        Ok(Pipeline {
            stages,
            declination_deg: context.reference.declination_deg,
        })
    }

    /// The stage type names in order.
    pub fn stage_names(&self) -> Vec<&'static str> {
        self.stages.iter().map(|s| s.type_name()).collect()
    }

    /// Runs every stage over the batch, then derives the true azimuth.
    pub fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for stage in &mut self.stages {
            stage.process(batch)?;
        }
        if let Some(d) = self.declination_deg {
            let r = &mut batch.results;
            for (t, a) in r.true_azimuth_deg.iter_mut().zip(&r.azimuth_deg) {
                *t = if a.is_finite() {
                    wrap_360(a + d)
                } else {
                    f64::NAN
                };
            }
        }
        Ok(())
    }
}

/// Time order and gaps per channel slot, from the samples' own time.
#[derive(Debug, Clone)]
pub struct GapDetector {
    gap_factor: f64,
    last_t_s: Vec<f64>,
    /// Smallest step seen so far per slot: the nominal sampling interval.
    nominal_dt_s: Vec<f64>,
}

/// A sample whose time does not advance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeOrderError {
    pub previous_t_s: f64,
}

impl GapDetector {
    pub fn new(slots: usize, gap_factor: f64) -> Self {
        Self {
            gap_factor,
            last_t_s: vec![f64::NAN; slots],
            nominal_dt_s: vec![f64::INFINITY; slots],
        }
    }

    /// The time of `slot`'s last sample (`NaN` before the first).
    pub fn last_t_s(&self, slot: usize) -> f64 {
        self.last_t_s[slot]
    }

    /// Records a sample of `slot` at `t_s`: its flags (`gap`), or an error when time does
    /// not increase within the channel.
    pub fn observe(&mut self, slot: usize, t_s: f64) -> Result<u32, TimeOrderError> {
        let last = self.last_t_s[slot];
        self.last_t_s[slot] = t_s;
        if last.is_nan() {
            return Ok(0);
        }
        let dt = t_s - last;
        if dt.is_nan() || dt <= 0.0 {
            self.last_t_s[slot] = last;
            return Err(TimeOrderError { previous_t_s: last });
        }
        let nominal = self.nominal_dt_s[slot];
        let gap = self.gap_factor > 0.0 && nominal.is_finite() && dt > self.gap_factor * nominal;
        if dt < nominal {
            self.nominal_dt_s[slot] = dt;
        }
        Ok(if gap { Flag::GAP.0 } else { 0 })
    }
}

/// Per-channel sequence numbers: a jump is a gap (counted), a repeat or a step back a
/// duplicate (dropped, counted), so every sample reaches the results exactly once.
#[derive(Debug, Clone)]
pub struct SequenceTracker {
    next: Vec<Option<u64>>,
}

/// What a sample's sequence number says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceVerdict {
    InOrder,
    /// `missing` samples before this one, from `first_missing` on.
    Gap {
        first_missing: u64,
        missing: u64,
    },
    /// Already seen (or older than what was seen): not to be processed again.
    Duplicate,
}

impl SequenceTracker {
    pub fn new(slots: usize) -> Self {
        Self {
            next: vec![None; slots],
        }
    }

    /// The seq expected next on `slot` (0 before the first).
    pub fn expected(&self, slot: usize) -> u64 {
        self.next[slot].unwrap_or(0)
    }

    /// The source of `slot` began again at `seq` (a restart, not a duplicate).
    pub fn restart(&mut self, slot: usize, seq: u64) {
        self.next[slot] = Some(seq + 1);
    }

    pub fn observe(&mut self, slot: usize, seq: u64) -> SequenceVerdict {
        let verdict = match self.next[slot] {
            None => SequenceVerdict::InOrder,
            Some(next) if seq == next => SequenceVerdict::InOrder,
            Some(next) if seq > next => SequenceVerdict::Gap {
                first_missing: next,
                missing: seq - next,
            },
            Some(_) => return SequenceVerdict::Duplicate,
        };
        self.next[slot] = Some(seq + 1);
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequence_gaps_and_duplicates() {
        let mut s = SequenceTracker::new(2);
        assert_eq!(s.observe(0, 5), SequenceVerdict::InOrder);
        assert_eq!(s.observe(0, 6), SequenceVerdict::InOrder);
        assert_eq!(s.observe(1, 0), SequenceVerdict::InOrder);
        assert_eq!(
            s.observe(0, 9),
            SequenceVerdict::Gap {
                first_missing: 7,
                missing: 2
            }
        );
        assert_eq!(s.observe(0, 9), SequenceVerdict::Duplicate);
        assert_eq!(s.observe(0, 3), SequenceVerdict::Duplicate);
        assert_eq!(s.observe(0, 10), SequenceVerdict::InOrder);
    }

    #[test]
    fn gaps_and_time_order() {
        let mut g = GapDetector::new(2, 1.5);
        assert_eq!(g.observe(0, 0.0), Ok(0));
        assert_eq!(g.observe(0, 1.0), Ok(0));
        assert_eq!(g.observe(1, 0.5), Ok(0));
        assert_eq!(g.observe(0, 2.1), Ok(0));
        assert_eq!(g.observe(0, 4.1), Ok(Flag::GAP.0));
        assert_eq!(g.observe(0, 5.1), Ok(0));
        assert_eq!(g.observe(0, 5.1), Err(TimeOrderError { previous_t_s: 5.1 }));
        assert_eq!(g.observe(0, 6.1), Ok(0));
    }
}
