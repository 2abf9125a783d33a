//! The pipeline: the configured stages run in order over each batch, fused (no copy
//! between stages), plus the per-channel intake checks (sequence, time, readings) that
//! make every gap, repeat and failed reading visible. One code path for `process` (files)
//! and the live drivers.

use inclino_sdk::model::wrap_360;
use inclino_sdk::{
    Batch, ChannelShare, Columns, Event, EventKind, EventLevel, Flag, InputColumns, RawInput,
    SiteContext, Stage, StageError,
};

use crate::registry::{Registry, StageBuildError};
use crate::site::Site;

pub struct Pipeline {
    stages: Vec<Box<dyn Stage>>,
    /// What the stages declared they write (`StagePlugin::ACCESS`).
    writes: Vec<Columns>,
    declination_deg: Option<f64>,
}

impl Pipeline {
    /// Builds every configured stage for input with `inputs` columns.
    pub fn build(
        site: &Site,
        inputs: InputColumns,
        registry: &Registry,
    ) -> Result<Pipeline, StageBuildError> {
        Self::build_for_share(site, inputs, ChannelShare::default(), registry)
    }

    /// Builds the stages of a pipeline that takes the `share` of the site's channels.
    pub fn build_for_share(
        site: &Site,
        inputs: InputColumns,
        share: ChannelShare,
        registry: &Registry,
    ) -> Result<Pipeline, StageBuildError> {
        let context = SiteContext {
            inputs,
            share,
            ..site.context.clone()
        };
        check_order(site, registry)?;
        let stages = site
            .stages
            .iter()
            .map(|spec| registry.build(spec, &context))
            .collect::<Result<_, _>>()?;
        let writes = site
            .stages
            .iter()
            .filter_map(|spec| registry.access(&spec.type_name))
            .flat_map(|a| a.writes.iter().copied())
            .collect();
        Ok(Pipeline {
            stages,
            writes,
            declination_deg: context.reference.declination_deg,
        })
    }

    /// What the stages learned (`Stage::learned`): (stage index, stage type, slot, line).
    pub fn learned(&self) -> Vec<(usize, &'static str, u32, String)> {
        let mut out = Vec::new();
        let mut lines = Vec::new();
        for (index, stage) in self.stages.iter().enumerate() {
            lines.clear();
            stage.learned(&mut lines);
            out.extend(
                lines
                    .drain(..)
                    .map(|(slot, line)| (index, stage.type_name(), slot, line)),
            );
        }
        out
    }

    /// Gives stage `index` back what it learned for `slot`; `Ok(false)` when that stage
    /// is not of `type_name` (the site changed: it learns afresh).
    pub(crate) fn restore(
        &mut self,
        index: usize,
        type_name: &str,
        slot: u32,
        line: &str,
    ) -> Result<bool, String> {
        match self.stages.get_mut(index) {
            Some(stage) if stage.type_name() == type_name => {
                stage.restore(slot, line).map(|()| true)
            }
            _ => Ok(false),
        }
    }

    /// The stage type names in order.
    pub fn stage_names(&self) -> Vec<&'static str> {
        self.stages.iter().map(|s| s.type_name()).collect()
    }

    /// Whether a stage declares it writes `columns` (the results' optional columns).
    pub fn writes(&self, columns: Columns) -> bool {
        self.writes.contains(&columns)
    }

    /// Runs every stage over the batch, then derives the true azimuth and puts the
    /// batch's events in time order.
    pub fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        for stage in &mut self.stages {
            stage.process(batch)?;
        }
        sort_events_by_time(&mut batch.events);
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

/// The stage order against what each stage declares it reads and writes
/// (`StagePlugin::ACCESS`, docs/architecture.md): a stage that reads the raw signals after
/// one that corrects them would be silently wrong (the health stage's full scales are
/// mapped through the raw calibration), and one that reads a result no stage before it
/// writes would find it empty. A type the registry does not know is left to
/// `Registry::build`, which refuses it.
fn check_order(site: &Site, registry: &Registry) -> Result<(), StageBuildError> {
    let mut corrected_by: Option<&str> = None;
    let mut written: Vec<Columns> = Vec::new();
    for spec in &site.stages {
        let Some(access) = registry.access(&spec.type_name) else {
            continue;
        };
        let refuse = |message: String| StageBuildError {
            line: spec.line,
            index: spec.index,
            type_name: spec.type_name.clone(),
            message,
        };
        if access.reads(Columns::RawTriads)
            && let Some(before) = corrected_by
        {
            return Err(refuse(format!(
                "must come before `{before}`: it reads the raw signals, which `{before}` corrects"
            )));
        }
        if let Some(missing) = access
            .reads
            .iter()
            .find(|c| c.is_result() && !written.contains(c))
        {
            return Err(refuse(format!(
                "it reads {}, which no stage before it writes{}",
                missing.words(),
                after(registry, *missing)
            )));
        }
        if access.corrects() {
            corrected_by.get_or_insert(spec.type_name.as_str());
        }
        written.extend(access.writes.iter().copied());
    }
    Ok(())
}

/// `: put it after `T`` for the types that make `columns` (write them without reading
/// them), or nothing when no registered type does.
fn after(registry: &Registry, columns: Columns) -> String {
    let makers: Vec<String> = registry
        .declarations()
        .into_iter()
        .filter(|(_, a)| a.writes(columns) && !a.reads(columns))
        .map(|(n, _)| format!("`{n}`"))
        .collect();
    if makers.is_empty() {
        String::new()
    } else {
        format!(": put it after {}", makers.join(" or "))
    }
}

/// Sorts events by `t_s`, equal times in the order they were raised. The runtime's (a
/// gap, found as samples are taken) come before the stages' (found when the batch is
/// processed) whatever their times, and a channel's vanishing is dated when it became
/// overdue, before the sample that found it. Insertion sort: nearly sorted already,
/// stable, and it allocates nothing (a slice's stable sort may).
fn sort_events_by_time(events: &mut [Event]) {
    for i in 1..events.len() {
        let mut j = i;
        while j > 0 && events[j - 1].t_s.total_cmp(&events[j].t_s).is_gt() {
            events.swap(j - 1, j);
            j -= 1;
        }
    }
}

/// Samples per batch: large enough to amortise the per-batch work, small enough to stay in
/// cache.
pub const BATCH_SAMPLES: usize = 4096;

/// The sensor-health flags counted per sample, with the names the status output uses.
pub const HEALTH_FLAGS: [(Flag, &str); 7] = [
    (Flag::INVALID_INPUT, "invalid_input"),
    (Flag::SATURATED, "saturated"),
    (Flag::STUCK, "stuck"),
    (Flag::SPIKE, "spike"),
    (Flag::GAP, "gap"),
    (Flag::TIME_BACKWARDS, "time_backwards"),
    (Flag::CHANNEL_APPEARED, "channel_appeared"),
];

/// Steps the nominal step is taken from: the mean of those of the last `NOMINAL_STEPS`
/// within half the median either side of it. Not the smallest step ever seen: a polled
/// sensor's timestamps jitter, and the smallest of thousands of jittered steps is far
/// shorter than the period, which made every longer step a gap. The median ignores gaps
/// (up to 15 of the 31) and follows a real change of rate after 16 steps; the mean of
/// the steps around it takes the jitter out (the stamps' own jitter enters only at the
/// two ends of the span: +-j of the period over 31 steps is 2 j / 31 of it)
/// (docs/health-on-real-signals.md).
pub(crate) const NOMINAL_STEPS: usize = 31;

/// Time order and gaps per channel slot, from the samples' own time.
#[derive(Debug, Clone)]
pub(crate) struct GapDetector {
    gap_factor: f64,
    last_t_s: Vec<f64>,
    /// Per slot, its last `NOMINAL_STEPS` steps (a ring; each step after refused samples
    /// divided among them): their median is the nominal sampling interval.
    steps_s: Vec<[f64; NOMINAL_STEPS]>,
    /// Per slot: steps in the ring (up to `NOMINAL_STEPS`) and where the next goes.
    steps_len: Vec<u8>,
    steps_next: Vec<u8>,
    /// Per slot: the smallest step in the ring (`+inf` while empty).
    steps_min: Vec<f64>,
    /// Samples refused for their time since the slot's last accepted one: they came in
    /// between, so the next step may be that many nominal steps longer without a gap.
    refused: Vec<u32>,
}

/// A sample whose time does not advance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimeOrderError {
    pub previous_t_s: f64,
}

/// A sample's step from its channel's previous one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TimeStep {
    /// The step is beyond `gap_factor` nominal steps.
    pub gap: bool,
    /// s; NaN for a channel's first sample.
    pub step_s: f64,
    /// The channel's nominal step before this sample, s (NaN while unknown, and when
    /// neither the gap decision nor the caller needed it: `GapDetector::observe`).
    pub nominal_s: f64,
}

impl GapDetector {
    pub fn new(slots: usize, gap_factor: f64) -> Self {
        Self {
            gap_factor,
            last_t_s: vec![f64::NAN; slots],
            steps_s: vec![[0.0; NOMINAL_STEPS]; slots],
            steps_len: vec![0; slots],
            steps_next: vec![0; slots],
            steps_min: vec![f64::INFINITY; slots],
            refused: vec![0; slots],
        }
    }

    /// The time of `slot`'s newest sample (`NaN` before the first).
    pub fn last_t_s(&self, slot: usize) -> f64 {
        self.last_t_s[slot]
    }

    /// The nominal step of `slot` (`NOMINAL_STEPS`; the median is the lower middle of an
    /// even number), NaN before its first step.
    pub(crate) fn nominal_s(&self, slot: usize) -> f64 {
        let n = usize::from(self.steps_len[slot]);
        if n == 0 {
            return f64::NAN;
        }
        let mut v = self.steps_s[slot];
        let v = &mut v[..n];
        let median = *v.select_nth_unstable_by((n - 1) / 2, f64::total_cmp).1;
        let (mut sum, mut count) = (0.0, 0.0);
        for step in v.iter().filter(|s| (**s - median).abs() <= 0.5 * median) {
            sum += step;
            count += 1.0;
        }
        sum / count
    }

    fn record_step(&mut self, slot: usize, step_s: f64) {
        let next = usize::from(self.steps_next[slot]);
        let full = usize::from(self.steps_len[slot]) == NOMINAL_STEPS;
        let replaced = self.steps_s[slot][next];
        self.steps_s[slot][next] = step_s;
        self.steps_next[slot] = ((next + 1) % NOMINAL_STEPS) as u8;
        if !full {
            self.steps_len[slot] += 1;
        }
        let min = &mut self.steps_min[slot];
        if full && replaced <= *min {
            // The smallest left the ring: look again (one step in 31 on a jittered clock).
            *min = self.steps_s[slot]
                .iter()
                .fold(f64::INFINITY, |m, s| m.min(*s));
        } else {
            *min = min.min(step_s);
        }
    }

    /// A lower bound of `nominal_s(slot)`, cheap: the nominal step is a mean of some of
    /// the ring's steps, so no less than the smallest of them (less a margin for the
    /// rounding of the mean of up to 31 terms); `+inf` for an empty ring.
    #[inline]
    fn nominal_lower_bound(&self, slot: usize) -> f64 {
        self.steps_min[slot] * (1.0 - 1e-12)
    }

    /// Records a sample of `slot` at `t_s`: its step (a `gap` or not), or an error when
    /// time does not increase within the channel (the channel's newest time is kept).
    /// The step's `nominal_s` is worked out (a median of 31) only when the gap decision
    /// needs it or `want_nominal` (an event will carry it); otherwise it is NaN. A step no
    /// longer than `gap_factor` times the smallest step in the ring is no gap whatever the
    /// nominal step, which is most steps: the decision is the same as with the nominal
    /// step worked out every time (`lazy_nominal_decides_as_the_full_rule`).
    pub(crate) fn observe(
        &mut self,
        slot: usize,
        t_s: f64,
        want_nominal: bool,
    ) -> Result<TimeStep, TimeOrderError> {
        let last = self.last_t_s[slot];
        self.last_t_s[slot] = t_s;
        if last.is_nan() {
            return Ok(TimeStep {
                gap: false,
                step_s: f64::NAN,
                nominal_s: self.nominal_s(slot),
            });
        }
        let dt = t_s - last;
        if dt.is_nan() || dt <= 0.0 {
            self.last_t_s[slot] = last;
            self.refused[slot] = self.refused[slot].saturating_add(1);
            return Err(TimeOrderError { previous_t_s: last });
        }
        let between = f64::from(std::mem::take(&mut self.refused[slot]));
        let surely_no_gap = self.gap_factor <= 0.0
            || dt <= self.gap_factor * self.nominal_lower_bound(slot) * (1.0 + between);
        let nominal_s = if want_nominal || !surely_no_gap {
            self.nominal_s(slot)
        } else {
            f64::NAN
        };
        let gap = !surely_no_gap
            && nominal_s.is_finite()
            && dt > self.gap_factor * nominal_s * (1.0 + between);
        self.record_step(slot, dt / (1.0 + between));
        Ok(TimeStep {
            gap,
            step_s: dt,
            nominal_s,
        })
    }
}

/// Per-channel sequence numbers: a jump is a gap (counted), a repeat or a step back a
/// duplicate (dropped, counted), so every sample reaches the results exactly once.
#[derive(Debug, Clone)]
pub(crate) struct SequenceTracker {
    next: Vec<Option<u64>>,
}

/// What a sample's sequence number says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SequenceVerdict {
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

    pub(crate) fn observe(&mut self, slot: usize, seq: u64) -> SequenceVerdict {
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

/// What the runtime checks on every sample before the stages, the same in `process` and
/// live: its sequence number (a jump is a gap, a repeat a duplicate), its time (a step
/// beyond the gap factor is a gap, one that does not advance is out of order) and the
/// readings of the triads its sensor has (NaN or infinite: set to NaN, flagged
/// `invalid_input`, so no stage ever sees an infinity). A gap is flagged on the sample
/// after it. A sequence jump (samples known lost) is reported by one `gap` event each; a
/// gap seen only in the time steps raises one when the channel had none for
/// `TIME_GAP_QUIET_SAMPLES` samples, so a jittery clock, which can flag many, is one event
/// and its flags, not an event a sample.
#[derive(Debug, Clone)]
pub struct Intake {
    sequence: SequenceTracker,
    gaps: GapDetector,
    /// Per slot: accelerometer, magnetometer, gyro present in its sensor and the input.
    triads: Vec<[bool; 3]>,
    /// Per slot: samples since its last time-only gap.
    since_time_gap: Vec<u32>,
}

/// Samples without a time-only gap before another raises an event.
pub(crate) const TIME_GAP_QUIET_SAMPLES: u32 = 100;

/// A sample at `seq`, `t_s` of a channel whose newest is `position` (seq, time) was
/// taken before: its seq is not newer, and its time does not go on (a seq stepping back
/// while time goes on is a restarted source, a new stream). The rule `Intake::admit`
/// applies, and the one a subscriber de-duplicates results by.
#[inline]
pub(crate) fn already_taken(position: (u64, f64), seq: u64, t_s: f64) -> bool {
    // "Time does not go on", so that a NaN time counts as not going on, as in
    // `Intake::admit`.
    seq <= position.0 && t_s.partial_cmp(&position.1) != Some(std::cmp::Ordering::Greater)
}

/// What `Intake::admit` decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Admission {
    /// Process it (its flags are set). `missing`: samples its sequence number says were
    /// lost just before it; `backwards`: its time is not after the channel's newest (that
    /// time), flagged `time_backwards`; `restarted`: its source began its sequence
    /// numbers again (a `source_restart` event is in the batch).
    Take {
        missing: u64,
        backwards: Option<f64>,
        restarted: bool,
    },
    /// Seen before (same or older sequence number): not to be processed again.
    Duplicate,
}

impl Intake {
    pub fn new(site: &SiteContext, gap_factor: f64, inputs: InputColumns) -> Self {
        let n = site.channels.len();
        Self {
            sequence: SequenceTracker::new(n),
            gaps: GapDetector::new(n, gap_factor),
            triads: site
                .channels
                .iter()
                .map(|c| {
                    [
                        c.sensor.accelerometer.is_some(),
                        c.sensor.magnetometer.is_some() && inputs.magnetometer,
                        c.sensor.gyro.is_some() && inputs.gyro,
                    ]
                })
                .collect(),
            since_time_gap: vec![u32::MAX; n],
        }
    }

    /// Where `slot` stands: its newest sequence number and newest time (`None` before
    /// its first sample). What a checkpoint keeps.
    pub fn position(&self, slot: usize) -> Option<(u64, f64)> {
        let t_s = self.gaps.last_t_s(slot);
        let next = self.sequence.next[slot]?;
        (!t_s.is_nan()).then(|| (next - 1, t_s))
    }

    /// Continues `slot` after `seq` at `t_s` (a checkpoint's position): what comes next
    /// is judged against it, so a restart's missed samples are a counted gap and the
    /// ones already taken are repeats.
    pub(crate) fn resume_at(&mut self, slot: usize, seq: u64, t_s: f64) {
        self.sequence.next[slot] = Some(seq.saturating_add(1));
        self.gaps.last_t_s[slot] = t_s;
    }

    /// Checks one sample of a known slot, setting its flags; a gap's event goes into
    /// `batch` (before the sample, which the caller pushes).
    pub fn admit(&mut self, s: &mut RawInput, batch: &mut Batch) -> Admission {
        let slot = s.slot as usize;
        let mut restarted = false;
        let (first_missing, missing) = match self.sequence.observe(slot, s.seq) {
            // A step back in seq with time going on is a restarted source (its counter
            // began again): a new stream. With time not going on it is a repeat.
            SequenceVerdict::Duplicate if s.t_s > self.gaps.last_t_s(slot) => {
                let expected = self.sequence.expected(slot);
                self.sequence.restart(slot, s.seq);
                restarted = true;
                batch.push_event(
                    Event::new(
                        EventKind::SourceRestart,
                        EventLevel::Warning,
                        s.channel,
                        s.seq,
                        s.t_s,
                    )
                    .with_values(&[expected as f64, s.seq as f64]),
                );
                // A stream begins at seq 0 (every inclino source): one first met further on
                // lost its first samples (a subscriber not yet connected to the new
                // publisher misses its first batches), counted like any gap.
                (0.0, s.seq)
            }
            SequenceVerdict::Duplicate => return Admission::Duplicate,
            SequenceVerdict::Gap {
                first_missing,
                missing,
            } => (first_missing as f64, missing),
            SequenceVerdict::InOrder => (f64::NAN, 0),
        };
        // A sequence gap's event carries the nominal step; a time gap works it out.
        let (step, backwards) = match self.gaps.observe(slot, s.t_s, missing > 0) {
            Ok(step) => (step, None),
            // Time that does not advance is a logger or link fault: flagged, kept.
            Err(e) => (
                TimeStep {
                    gap: false,
                    step_s: s.t_s - e.previous_t_s,
                    nominal_s: f64::NAN,
                },
                Some(e.previous_t_s),
            ),
        };
        if backwards.is_some() {
            s.flags |= Flag::TIME_BACKWARDS.0;
        }
        let quiet = &mut self.since_time_gap[slot];
        let time_only = step.gap && missing == 0;
        let evented = missing > 0 || (time_only && *quiet >= TIME_GAP_QUIET_SAMPLES);
        *quiet = if time_only {
            0
        } else {
            quiet.saturating_add(1)
        };
        if missing > 0 || step.gap {
            s.flags |= Flag::GAP.0;
        }
        if evented {
            batch.push_event(
                Event::new(EventKind::Gap, EventLevel::Warning, s.channel, s.seq, s.t_s)
                    .with_values(&[
                        first_missing,
                        if missing > 0 {
                            missing as f64
                        } else {
                            f64::NAN
                        },
                        step.step_s,
                        step.nominal_s,
                    ]),
            );
        }
        let triads = self.triads.get(slot).copied().unwrap_or([true; 3]);
        for (present, reading) in triads.iter().zip([&mut s.accel, &mut s.mag, &mut s.gyro]) {
            if !present {
                continue;
            }
            for x in reading.iter_mut() {
                if !x.is_finite() {
                    *x = f64::NAN;
                    s.flags |= Flag::INVALID_INPUT.0;
                }
            }
        }
        if !s.temp_c.is_finite() {
            // The temperature stage flags it when it needs one.
            s.temp_c = f64::NAN;
        }
        Admission::Take {
            missing,
            backwards,
            restarted,
        }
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
        let gap = |g: &mut GapDetector, slot, t| g.observe(slot, t, false).map(|s| s.gap);
        assert_eq!(gap(&mut g, 0, 0.0), Ok(false));
        assert_eq!(gap(&mut g, 0, 1.0), Ok(false));
        assert_eq!(gap(&mut g, 1, 0.5), Ok(false));
        assert_eq!(gap(&mut g, 0, 2.1), Ok(false));
        let step = g.observe(0, 4.1, false).unwrap();
        // The nominal step: the mean of the steps around their median, 1.0 and 1.1.
        assert!(step.gap && (step.step_s - 2.0).abs() < 1e-12);
        assert!((step.nominal_s - 1.05).abs() < 1e-12, "{}", step.nominal_s);
        assert_eq!(gap(&mut g, 0, 5.1), Ok(false));
        assert_eq!(
            g.observe(0, 5.1, false),
            Err(TimeOrderError { previous_t_s: 5.1 })
        );
        assert_eq!(
            g.observe(0, 5.0, false),
            Err(TimeOrderError { previous_t_s: 5.1 })
        );
        // Two samples came in between with wrong times: 3 steps is no gap, 5 is.
        assert_eq!(gap(&mut g, 0, 8.1), Ok(false));
        assert_eq!(
            g.observe(0, 7.0, false),
            Err(TimeOrderError { previous_t_s: 8.1 })
        );
        assert_eq!(gap(&mut g, 0, 12.1), Ok(true));
    }

    /// A polled sensor's clock: 10 Hz stamps jittered by up to +-20 % of the period
    /// (uniform), 20 000 of them, with the stamps of 3 samples missing at five places.
    /// The jittered steps (0.06 to 0.14 s) are no gap at the default factor of 1.5; the
    /// real gaps (0.36 to 0.44 s) are found, each on the sample after it, and only they.
    /// (The smallest step ever seen, the rule before, is about 0.06 s here: every step
    /// over 0.09 s, most of them, a gap.) A clock jittering by +-j of its period needs a
    /// `gap_factor` above 1 + 2 j.
    #[test]
    fn a_jittery_clock_is_no_gap_and_real_gaps_are_found() {
        let mut rng = inclino_sdk::rng::Rng::new(17);
        let mut g = GapDetector::new(1, 1.5);
        let missing = [3000, 7000, 11_000, 15_000, 19_000];
        let mut flagged = Vec::new();
        let mut smallest = f64::INFINITY;
        let mut last = f64::NAN;
        for k in 0..20_000usize {
            if missing.iter().any(|m| (*m..*m + 3).contains(&k)) {
                continue;
            }
            let t = k as f64 * 0.1 + rng.uniform(-0.02, 0.02);
            smallest = smallest.min(t - last);
            last = t;
            if g.observe(0, t, false).unwrap().gap {
                flagged.push(k);
            }
        }
        let want: Vec<usize> = missing.iter().map(|m| m + 3).collect();
        assert_eq!(flagged, want);
        assert!((g.nominal_s(0) - 0.1).abs() < 0.01, "{}", g.nominal_s(0));
        assert!(smallest < 0.065, "{smallest}");
    }

    /// The rule before the lazy nominal step: worked out at every sample.
    fn observe_full(
        g: &mut GapDetector,
        slot: usize,
        t_s: f64,
    ) -> Result<TimeStep, TimeOrderError> {
        let last = g.last_t_s[slot];
        g.last_t_s[slot] = t_s;
        let nominal_s = g.nominal_s(slot);
        if last.is_nan() {
            return Ok(TimeStep {
                gap: false,
                step_s: f64::NAN,
                nominal_s,
            });
        }
        let dt = t_s - last;
        if dt.is_nan() || dt <= 0.0 {
            g.last_t_s[slot] = last;
            g.refused[slot] = g.refused[slot].saturating_add(1);
            return Err(TimeOrderError { previous_t_s: last });
        }
        let between = f64::from(std::mem::take(&mut g.refused[slot]));
        let gap = g.gap_factor > 0.0
            && nominal_s.is_finite()
            && dt > g.gap_factor * nominal_s * (1.0 + between);
        g.record_step(slot, dt / (1.0 + between));
        Ok(TimeStep {
            gap,
            step_s: dt,
            nominal_s,
        })
    }

    /// Jittered clocks, gaps of every length, steps right at the gap threshold, times
    /// going back or repeating, NaN times and rate changes: the lazy nominal step gives
    /// the same gap decision as working it out at every sample, and the same nominal
    /// step bit for bit wherever it is given.
    #[test]
    fn lazy_nominal_decides_as_the_full_rule() {
        let mut rng = inclino_sdk::rng::Rng::new(23);
        for gap_factor in [1.5, 1.0, 3.0, 0.0] {
            let mut lazy = GapDetector::new(4, gap_factor);
            let mut full = lazy.clone();
            let mut t = [0.0f64; 4];
            let (mut gaps, mut computed) = (0, 0);
            for k in 0..200_000usize {
                let slot = k % 4;
                let period = if (k / 50_000) % 2 == 0 { 0.1 } else { 1.0 };
                let r = rng.uniform(0.0, 1.0);
                let step = if r < 0.01 {
                    period * rng.uniform(1.0, 6.0)
                } else if r < 0.02 {
                    // Right at the threshold: a gap or not by a few ulps.
                    full.nominal_s(slot) * gap_factor * (1.0 + rng.uniform(-1e-15, 1e-15))
                } else if r < 0.025 {
                    -period * rng.uniform(0.0, 2.0)
                } else if r < 0.027 {
                    0.0
                } else {
                    period * (1.0 + rng.uniform(-0.2, 0.2))
                };
                let time = if r > 0.9995 { f64::NAN } else { t[slot] + step };
                if time.is_finite() && step.is_finite() {
                    t[slot] = time;
                }
                let want = r > 0.999;
                let a = lazy.observe(slot, time, want);
                let b = observe_full(&mut full, slot, time);
                match (a, b) {
                    (Ok(a), Ok(b)) => {
                        assert_eq!(a.gap, b.gap, "sample {k}: {a:?} vs {b:?}");
                        assert_eq!(a.step_s.to_bits(), b.step_s.to_bits(), "sample {k}");
                        if want || a.gap || !a.nominal_s.is_nan() {
                            assert_eq!(a.nominal_s.to_bits(), b.nominal_s.to_bits(), "sample {k}");
                            computed += 1;
                        }
                        gaps += usize::from(a.gap);
                    }
                    (a, b) => assert_eq!(a, b, "sample {k}"),
                }
            }
            assert_eq!(lazy.steps_s, full.steps_s);
            for slot in 0..4 {
                let n = usize::from(lazy.steps_len[slot]);
                let min = lazy.steps_s[slot][..n]
                    .iter()
                    .fold(f64::INFINITY, |m, s| m.min(*s));
                assert_eq!(lazy.steps_min[slot], min);
            }
            if gap_factor > 0.0 {
                assert!(gaps > 1000, "{gap_factor}: {gaps}");
            }
            assert!(computed > 50, "{gap_factor}: {computed}");
        }
    }

    #[test]
    fn events_in_time_order_stable() {
        let e = |t_s, seq| Event::new(EventKind::Gap, EventLevel::Info, 1, seq, t_s);
        let mut es = [e(3.0, 0), e(1.0, 1), e(3.0, 2), e(2.0, 3), e(1.0, 4)];
        sort_events_by_time(&mut es);
        let order: Vec<u64> = es.iter().map(|e| e.seq).collect();
        assert_eq!(order, [1, 4, 3, 0, 2]);
    }

    fn input(slot: u32, seq: u64, t_s: f64, accel: [f64; 3]) -> RawInput {
        RawInput {
            slot,
            channel: slot + 1,
            seq,
            t_s,
            temp_c: f64::INFINITY,
            accel,
            mag: [f64::INFINITY; 3],
            gyro: [f64::NAN; 3],
            flags: 0,
        }
    }

    /// A dropout, a duplicate, time going back, an infinite reading: each flagged on its
    /// sample, one `gap` event for the dropout, the duplicate refused; a triad the sensor
    /// lacks is not a failed reading.
    #[test]
    fn intake_flags_each_fault_of_the_stream() {
        let site = SiteContext {
            channels: vec![inclino_sdk::ChannelContext {
                id: 1,
                sensor_path: "s".into(),
                sensor: inclino_sdk::SensorCalibration {
                    kind: Default::default(),
                    accelerometer: Some(Default::default()),
                    ..Default::default()
                },
                installation_azimuth_deg: None,
                uncertainty: Default::default(),
            }],
            ..Default::default()
        };
        let all = InputColumns {
            magnetometer: true,
            gyro: true,
            temperature: true,
        };
        let mut intake = Intake::new(&site, 1.5, all);
        let mut batch = Batch::with_capacity(8);
        let ok = [0.0, 0.0, 1.0];
        let mut admit = |s: &mut RawInput| intake.admit(s, &mut batch);
        let mut s = input(0, 0, 0.0, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: None,
                restarted: false
            }
        );
        assert_eq!(s.flags, 0);
        assert!(s.mag[0].is_infinite(), "no magnetometer: left alone");
        assert!(s.temp_c.is_nan());
        let mut s = input(0, 1, 0.1, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: None,
                restarted: false
            }
        );
        // seq 2..4 lost: a gap of 3, flagged on seq 5.
        let mut s = input(0, 5, 0.5, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 3,
                backwards: None,
                restarted: false
            }
        );
        assert_eq!(s.flags, Flag::GAP.0);
        let mut s = input(0, 5, 0.5, ok);
        assert_eq!(admit(&mut s), Admission::Duplicate);
        let mut s = input(0, 6, 0.3, [f64::NEG_INFINITY, 0.0, 1.0]);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: Some(0.5),
                restarted: false
            }
        );
        assert_eq!(s.flags, Flag::TIME_BACKWARDS.0 | Flag::INVALID_INPUT.0);
        assert!(s.accel[0].is_nan());
        // A time step of 4 nominal steps without a sequence jump, with one sample in
        // between (the one out of order): a gap too, beyond the 2 x 1.5 steps allowed.
        let mut s = input(0, 7, 0.9, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: None,
                restarted: false
            }
        );
        assert_eq!(s.flags, Flag::GAP.0);
        // Another right after: flagged, but one event says so for a jittery clock.
        let mut s = input(0, 8, 1.3, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: None,
                restarted: false
            }
        );
        assert_eq!(s.flags, Flag::GAP.0);
        // The source started again: seq 0 while its time goes on is a new stream.
        let mut s = input(0, 0, 9.0, ok);
        assert_eq!(
            admit(&mut s),
            Admission::Take {
                missing: 0,
                backwards: None,
                restarted: true
            }
        );
        let mut s = input(0, 1, 9.1, ok);
        assert!(matches!(admit(&mut s), Admission::Take { missing: 0, .. }));
        // ... and its first samples again (time not going on) are repeats.
        let mut s = input(0, 0, 9.0, ok);
        assert_eq!(admit(&mut s), Admission::Duplicate);
        let restart = batch
            .events
            .iter()
            .find(|e| e.kind == EventKind::SourceRestart);
        assert_eq!(
            restart.map(|e| [e.values[0], e.values[1]]),
            Some([9.0, 0.0])
        );
        let gaps: Vec<[f64; 4]> = batch
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Gap)
            .map(|e| [e.values[0], e.values[1], e.values[2], e.values[3]])
            .collect();
        assert_eq!(gaps.len(), 2);
        assert_eq!(gaps[0][..2], [2.0, 3.0]);
        assert!((gaps[0][2] - 0.4).abs() < 1e-12 && (gaps[0][3] - 0.1).abs() < 1e-12);
        assert!(gaps[1][0].is_nan() && gaps[1][1].is_nan());
        assert!((gaps[1][2] - 0.4).abs() < 1e-12);
    }

    fn order(stages: &[&str]) -> Result<(), String> {
        let site = Site::in_memory("order", Default::default(), Vec::new(), stages);
        check_order(&site, &Registry::builtin()).map_err(|e| e.to_string())
    }

    #[test]
    fn the_stage_order_is_checked_from_the_declarations() {
        let shipped = [
            "health",
            "temperature",
            "misalignment",
            "orientation",
            "deviation",
            "anomaly",
            "uncertainty",
            "tilt_rate",
            "movement",
            "external",
        ];
        assert_eq!(order(&shipped), Ok(()));
        assert_eq!(order(&[]), Ok(()));
        // Unknown types are left to the build, which names them.
        assert_eq!(order(&["kalman", "health"]), Ok(()));
        let e = order(&["temperature", "misalignment", "health"]).unwrap_err();
        assert!(
            e.contains("stage 3 (type = \"health\")")
                && e.contains(
                    "must come before `temperature`: it reads the raw signals, which `temperature` corrects"
                ),
            "{e}"
        );
        let e = order(&["misalignment", "temperature"]).unwrap_err();
        assert!(
            e.contains("stage 2") && e.contains("before `misalignment`"),
            "{e}"
        );
        let e = order(&["misalignment", "deviation", "orientation"]).unwrap_err();
        assert!(
            e.contains("type = \"deviation\"")
                && e.contains(
                    "reads the angles, which no stage before it writes: put it after `orientation`"
                ),
            "{e}"
        );
        let e = order(&["misalignment", "movement"]).unwrap_err();
        assert!(
            e.contains("reads the tilts") && e.contains("`orientation`"),
            "{e}"
        );
        let e = order(&["external", "orientation"]).unwrap_err();
        assert!(e.contains("type = \"external\""), "{e}");
    }

    #[test]
    fn every_builtin_stage_declares_what_it_touches() {
        let registry = Registry::builtin();
        for (name, access) in registry.declarations() {
            assert!(
                !access.reads.is_empty(),
                "`{name}` declares nothing it reads"
            );
        }
        let only = |c: Columns| -> Vec<&str> {
            registry
                .declarations()
                .into_iter()
                .filter(|(_, a)| a.writes(c) && !a.reads(c))
                .map(|(n, _)| n)
                .collect()
        };
        // One maker of each result group, and one stage that applies the calibration.
        for c in [
            Columns::Angles,
            Columns::Tilts,
            Columns::Uncertainty,
            Columns::Movement,
        ] {
            assert_eq!(only(c).len(), 1, "{c:?}: {:?}", only(c));
        }
        assert_eq!(only(Columns::CalibratedTriads).len(), 1);
    }

    #[test]
    fn the_calibration_warning_names_the_stage_that_applies_it() {
        let sensor = inclino_sdk::SensorCalibration {
            accelerometer: Some(inclino_sdk::TriadCalibration {
                offset: [0.01, 0.0, 0.0],
                ..Default::default()
            }),
            ..Default::default()
        };
        let declared = Registry::builtin().declarations();
        let warnings = |stages: &[&str]| {
            Site::in_memory("w", Default::default(), vec![sensor.clone()], stages)
                .warnings(&declared)
        };
        let w = warnings(&["health", "orientation"]);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("there is no `misalignment` stage")
                && w[0].ends_with("Add [[stages]] type = \"misalignment\" before `orientation`"),
            "{w:?}"
        );
        assert_eq!(
            warnings(&["misalignment", "orientation"]),
            Vec::<String>::new()
        );
        // Nothing declares applying it: nothing to suggest.
        assert_eq!(
            Site::in_memory(
                "w",
                Default::default(),
                vec![sensor.clone()],
                &["orientation"]
            )
            .warnings(&[]),
            Vec::<String>::new()
        );
    }
}
