//! Aggregates of result columns by channel and interval, read from the archive: the one
//! implementation behind `inclino query` and `inclino report` (docs/results-archive.md,
//! "Query" and "Reports"). Only the day folders of the range are listed and opened; every
//! file read is checked (schema, row group CRC-32s).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use arrow_array::{Float64Array, UInt32Array};
use inclino_ipc::OrientationSample;

use super::{RESULT_F64, ReadError, column, day_range, list_files, read_batches};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stat {
    Mean,
    Min,
    Max,
    /// A percentile, 0..=100 (linear between the two nearest ranks).
    P(f64),
}

impl Stat {
    pub fn name(&self) -> String {
        match self {
            Stat::Mean => "mean".into(),
            Stat::Min => "min".into(),
            Stat::Max => "max".into(),
            Stat::P(p) => format!("p{p}"),
        }
    }
}

/// `1h`, `1d`, `15m`, `30s`, `3600` (seconds): the interval, seconds.
pub fn parse_every(text: &str) -> Result<f64, String> {
    let bad = || format!("--every `{text}`: give a number with s, m, h or d (`1h`, `1d`, `15m`)");
    let (n, unit) = match text.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&text[..i], c),
        _ => (text, 's'),
    };
    let n: f64 = n.parse().map_err(|_| bad())?;
    let factor = match unit {
        's' => 1.0,
        'm' => 60.0,
        'h' => 3600.0,
        'd' => 86_400.0,
        _ => return Err(bad()),
    };
    let s = n * factor;
    if !(s.is_finite() && s > 0.0) {
        return Err(bad());
    }
    Ok(s)
}

/// Whether `t_s` is in `from <= t_s < to` (a NaN time is in no range).
pub fn inside(t_s: f64, from: Option<f64>, to: Option<f64>) -> bool {
    from.is_none_or(|a| t_s >= a) && to.is_none_or(|b| t_s < b)
}

/// The value at `q` (0..=1) of sorted values, linear between the two nearest ranks (as
/// numpy's default and DuckDB's `quantile_cont`).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let (a, b) = (sorted[lo], sorted[hi]);
    a + (b - a) * (pos - lo as f64)
}

/// One column's finite values in one (channel, interval).
#[derive(Debug, Clone)]
pub struct Cell {
    /// The values used (finite ones).
    pub n: u64,
    pub sum: f64,
    pub min: f64,
    pub max: f64,
    /// Every value, when percentiles were asked for (sorted by `finish`).
    pub values: Vec<f64>,
}

impl Default for Cell {
    fn default() -> Self {
        Self {
            n: 0,
            sum: 0.0,
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            values: Vec::new(),
        }
    }
}

impl Cell {
    pub fn stat(&self, s: Stat) -> f64 {
        match s {
            Stat::Mean => self.sum / self.n as f64,
            Stat::Min => self.min,
            Stat::Max => self.max,
            Stat::P(p) => quantile(&self.values, p / 100.0),
        }
    }
}

/// One (channel, interval): its results, flagged ones, highest alarm level, and a cell a
/// column asked for.
#[derive(Debug, Clone, Default)]
pub struct Bucket {
    /// Results in the interval (whatever their values).
    pub rows: u64,
    /// Results with any flag bit of the spec's `flag_mask` set.
    pub flagged: u64,
    /// The highest `alarm_level` of 0..=3 (`None`: no rule evaluated one).
    pub alarm_level: Option<u32>,
    pub cells: Vec<Cell>,
}

/// What one channel showed over the whole range.
#[derive(Debug, Clone, Default)]
pub struct ChannelTotals {
    pub rows: u64,
    /// Results with each flag bit set, by bit.
    pub flag_bits: [u64; 32],
    pub first_t_s: f64,
    pub last_t_s: f64,
    /// The first positive intervals between consecutive results (up to `INTERVALS_KEPT`).
    pub intervals: Vec<f64>,
    last_seen: f64,
}

/// Intervals between results a channel keeps to estimate its sample interval.
pub const INTERVALS_KEPT: usize = 4096;

impl ChannelTotals {
    /// The median of the intervals kept: the channel's sample interval, s.
    pub fn sample_interval_s(&self) -> Option<f64> {
        let mut v = self.intervals.clone();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| quantile(&v, 0.5))
    }
}

/// What to aggregate.
#[derive(Debug, Clone)]
pub struct AggregateSpec {
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
    pub every_s: f64,
    /// Sorted channel ids (`None`: every channel).
    pub channels: Option<Vec<u32>>,
    /// Indices into `RESULT_F64`.
    pub columns: Vec<usize>,
    /// Keep every value (for percentiles).
    pub keep_values: bool,
    /// The flag bits a bucket's `flagged` counts.
    pub flag_mask: u32,
}

#[derive(Debug, Clone, Default)]
pub struct Aggregates {
    /// (channel, interval index) -> bucket; interval `k` starts at `k x every_s`.
    pub buckets: BTreeMap<(u32, i64), Bucket>,
    pub channels: BTreeMap<u32, ChannelTotals>,
    /// Results read (in the files, before the range and channels are applied).
    pub rows_read: u64,
    pub files: Vec<PathBuf>,
    pub days: usize,
}

/// Reads the results of the range from the archive `dir` and aggregates them.
pub fn aggregate(dir: &Path, spec: &AggregateSpec) -> Result<Aggregates, ReadError> {
    let (from_day, to_day) = day_range(spec.from_s, spec.to_s);
    let files = list_files(dir, from_day, to_day)?;
    let mut out = Aggregates {
        days: count_days(&files.results),
        ..Default::default()
    };
    // Column by column, batch by batch: a file's rows are never all in memory (a day of
    // 500 channels at 1 Hz is 43 M rows), and a channel's open bucket is kept at hand (the
    // rows come in time order, the channels interleaved).
    let mut acc = Accumulator::default();
    for f in &files.results {
        read_batches::<OrientationSample>(f, |b| {
            let schema = |reason: String| ReadError::Schema {
                path: f.to_owned(),
                reason,
            };
            let channel = column::<UInt32Array>(b, "channel").map_err(schema)?;
            let t_s = column::<Float64Array>(b, "t_s").map_err(schema)?;
            let flags = column::<UInt32Array>(b, "flags").map_err(schema)?;
            let alarm = column::<UInt32Array>(b, "alarm_level").map_err(schema)?;
            let values: Vec<&Float64Array> = spec
                .columns
                .iter()
                .map(|&i| column::<Float64Array>(b, RESULT_F64[i]))
                .collect::<Result<_, _>>()
                .map_err(schema)?;
            out.rows_read += b.num_rows() as u64;
            for i in 0..b.num_rows() {
                let r = Sample {
                    channel: channel.value(i),
                    t_s: t_s.value(i),
                    flags: flags.value(i),
                    alarm_level: alarm.value(i),
                };
                acc.add(&mut out, spec, r, |c| values[c].value(i));
            }
            Ok(())
        })?;
    }
    acc.close(&mut out);
    out.files = files.results;
    if spec.keep_values {
        for b in out.buckets.values_mut() {
            for c in &mut b.cells {
                c.values.sort_by(f64::total_cmp);
            }
        }
    }
    Ok(out)
}

/// The fields of a result every aggregate uses.
#[derive(Clone, Copy)]
struct Sample {
    channel: u32,
    t_s: f64,
    flags: u32,
    alarm_level: u32,
}

/// Each channel's open bucket and totals, so that a row costs one hash lookup; a bucket
/// goes into (or comes back out of) the ordered map only when the channel's interval
/// changes, so every cell sums its values in the order they were read.
#[derive(Default)]
struct Accumulator {
    slot_of: HashMap<u32, usize>,
    open: Vec<(u32, i64, Bucket)>,
    totals: Vec<ChannelTotals>,
}

impl Accumulator {
    /// One result into its bucket and its channel's totals, where the spec's range and
    /// channels take it; `value(c)` is the spec's `c`-th column.
    fn add(
        &mut self,
        out: &mut Aggregates,
        spec: &AggregateSpec,
        r: Sample,
        value: impl Fn(usize) -> f64,
    ) {
        if !inside(r.t_s, spec.from_s, spec.to_s) {
            return;
        }
        if spec
            .channels
            .as_ref()
            .is_some_and(|c| c.binary_search(&r.channel).is_err())
        {
            return;
        }
        let k = (r.t_s / spec.every_s).floor() as i64;
        let new_bucket = || Bucket {
            cells: vec![Cell::default(); spec.columns.len()],
            ..Default::default()
        };
        let slot = match self.slot_of.get(&r.channel) {
            Some(&slot) => slot,
            None => {
                let slot = self.open.len();
                self.slot_of.insert(r.channel, slot);
                let bucket = out
                    .buckets
                    .remove(&(r.channel, k))
                    .unwrap_or_else(new_bucket);
                self.open.push((r.channel, k, bucket));
                self.totals.push(ChannelTotals {
                    first_t_s: r.t_s,
                    last_t_s: r.t_s,
                    last_seen: r.t_s,
                    ..Default::default()
                });
                slot
            }
        };
        let (channel, open_k, bucket) = &mut self.open[slot];
        if *open_k != k {
            let next = out
                .buckets
                .remove(&(*channel, k))
                .unwrap_or_else(new_bucket);
            let done = std::mem::replace(bucket, next);
            out.buckets.insert((*channel, *open_k), done);
            *open_k = k;
        }
        let b = bucket;
        b.rows += 1;
        if r.flags & spec.flag_mask != 0 {
            b.flagged += 1;
        }
        if r.alarm_level <= 3 {
            b.alarm_level = Some(
                b.alarm_level
                    .map_or(r.alarm_level, |l| l.max(r.alarm_level)),
            );
        }
        for (ci, c) in b.cells.iter_mut().enumerate() {
            let x = value(ci);
            if !x.is_finite() {
                continue;
            }
            c.n += 1;
            c.sum += x;
            c.min = c.min.min(x);
            c.max = c.max.max(x);
            if spec.keep_values {
                c.values.push(x);
            }
        }
        let t = &mut self.totals[slot];
        t.rows += 1;
        if r.flags != 0 {
            for (bit, n) in t.flag_bits.iter_mut().enumerate() {
                *n += u64::from(r.flags >> bit & 1);
            }
        }
        t.first_t_s = t.first_t_s.min(r.t_s);
        t.last_t_s = t.last_t_s.max(r.t_s);
        let dt = r.t_s - t.last_seen;
        if dt > 0.0 && t.intervals.len() < INTERVALS_KEPT {
            t.intervals.push(dt);
        }
        t.last_seen = r.t_s;
    }

    /// The open buckets and the totals into `out`.
    fn close(self, out: &mut Aggregates) {
        for ((channel, k, bucket), totals) in self.open.into_iter().zip(self.totals) {
            out.buckets.insert((channel, k), bucket);
            out.channels.insert(channel, totals);
        }
    }
}

/// `YYYY-MM-DDTHH:MM:SSZ` of Unix seconds (whole seconds).
pub fn utc(t_s: f64) -> String {
    let s = t_s.floor() as i64;
    let (y, m, d) = crate::results_archive::civil_from_days(s.div_euclid(86_400));
    let r = s.rem_euclid(86_400);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        r / 3600,
        r % 3600 / 60,
        r % 60
    )
}

fn count_days(files: &[PathBuf]) -> usize {
    let mut days: Vec<&Path> = files.iter().filter_map(|f| f.parent()).collect();
    days.dedup();
    days.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parses() {
        assert_eq!(parse_every("1h").unwrap(), 3600.0);
        assert_eq!(parse_every("1d").unwrap(), 86_400.0);
        assert_eq!(parse_every("90").unwrap(), 90.0);
        assert!(parse_every("0h").is_err() && parse_every("1w").is_err());
    }

    #[test]
    fn quantiles_are_linear_between_ranks() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 5.0);
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.95) - 4.8).abs() < 1e-12);
        assert_eq!(quantile(&[7.0], 0.95), 7.0);
    }
}
