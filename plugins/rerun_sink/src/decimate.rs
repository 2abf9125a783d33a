//! Decimation to a display rate with min/max envelopes, on a grid of sample time shared
//! by every channel.
//!
//! Sample time is cut into intervals of `1 / rate` seconds from t = 0. One row holds an
//! interval for every channel: per channel the interval's last sample (a real result),
//! the interval's min and max of each quantity, and the OR of its flags, so a flag raised
//! by one sample is never hidden and a spike between two points still shows in the
//! envelope. A row's time is the latest `t_s` in it. Rate 0 keeps every sample: a row per
//! distinct `t_s` (to the nanosecond, the timeline's resolution), which is one row per
//! scan for a logger that samples its channels together.
//!
//! Rows go out once the stream is `SLACK` intervals past them, so the channels of one scan
//! (which arrive over a few batches) share a row; a sample for a row already sent starts
//! a new row at that interval and is counted as late.

use std::collections::BTreeMap;

/// How many quantities a point carries: the plotted ones (`crate::layout::QUANTITIES`),
/// then the tilt change (`crate::layout::CHANGE`).
pub const Q: usize = 9;

/// Intervals a row waits after the newest one before it is sent.
pub const SLACK: i64 = 2;

/// One channel's part of a row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// Samples folded into it: 0 (no sample of the channel in this interval), 1 (no
    /// decimation here), or more.
    pub count: u32,
    /// The last sample's values (NaN: absent).
    pub value: [f64; Q],
    /// Minimum and maximum over the interval's finite values (NaN when none).
    pub min: [f64; Q],
    pub max: [f64; Q],
    /// OR of the interval's flag bits.
    pub flags: u32,
}

impl Default for Point {
    fn default() -> Self {
        Self {
            count: 0,
            value: [f64::NAN; Q],
            min: [f64::NAN; Q],
            max: [f64::NAN; Q],
            flags: 0,
        }
    }
}

impl Point {
    fn add(&mut self, value: &[f64; Q], flags: u32) {
        self.count += 1;
        self.value = *value;
        // f64::min and max return the other operand when one is NaN.
        for ((lo, hi), v) in self.min.iter_mut().zip(&mut self.max).zip(value) {
            *lo = lo.min(*v);
            *hi = hi.max(*v);
        }
        self.flags |= flags;
    }
}

/// One interval for every channel (indexed by slot).
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The interval's index on the grid (or the time in ns at rate 0).
    pub key: i64,
    /// The latest sample time in the row, s.
    pub t_s: f64,
    pub points: Vec<Point>,
}

impl Row {
    /// Whether any channel's point folds more than one sample.
    pub fn decimated(&self) -> bool {
        self.points.iter().any(|p| p.count > 1)
    }
}

/// The rows not yet sent.
#[derive(Debug, Clone)]
pub struct Intervals {
    rate_hz: f64,
    open: BTreeMap<i64, Row>,
    /// Keys at or below this have been sent.
    sent_through: Option<i64>,
    newest: Option<i64>,
    /// Samples that came for a row already sent.
    pub late: u64,
}

impl Intervals {
    pub fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            open: BTreeMap::new(),
            sent_through: None,
            newest: None,
            late: 0,
        }
    }

    /// The interval of a sample time (or its time in ns at rate 0). `t_s` must be finite.
    pub fn key(&self, t_s: f64) -> i64 {
        if self.rate_hz > 0.0 {
            (t_s * self.rate_hz).floor() as i64
        } else {
            (t_s * 1e9).round() as i64
        }
    }

    /// Takes one sample of channel `slot` among `channels`.
    pub fn push(&mut self, slot: usize, channels: usize, t_s: f64, value: &[f64; Q], flags: u32) {
        let key = self.key(t_s);
        if self.sent_through.is_some_and(|s| key <= s) {
            self.late += 1;
        }
        self.newest = Some(self.newest.map_or(key, |n| n.max(key)));
        let row = self.open.entry(key).or_insert_with(|| Row {
            key,
            t_s,
            points: Vec::with_capacity(channels),
        });
        if row.points.len() < channels.max(slot + 1) {
            row.points.resize(channels.max(slot + 1), Point::default());
        }
        row.t_s = row.t_s.max(t_s);
        row.points[slot].add(value, flags);
    }

    /// The rows the stream is well past (all of them with `all`), in time order.
    pub fn take(&mut self, all: bool) -> Vec<Row> {
        let Some(newest) = self.newest else {
            return Vec::new();
        };
        // At rate 0 a key is a time in ns: wait for two distinct later times instead.
        let keep_from = if all {
            i64::MAX
        } else if self.rate_hz > 0.0 {
            newest - SLACK + 1
        } else {
            let mut later = self.open.keys().rev().take(SLACK as usize);
            later.nth(SLACK as usize - 1).copied().unwrap_or(i64::MIN)
        };
        let keep = self.open.split_off(&keep_from);
        let done = std::mem::replace(&mut self.open, keep);
        if let Some(last) = done.keys().next_back() {
            self.sent_through = Some(self.sent_through.map_or(*last, |s| s.max(*last)));
        }
        done.into_values().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64) -> [f64; Q] {
        let mut a = [f64::NAN; Q];
        a[0] = x;
        a[1] = -x;
        a
    }

    #[test]
    fn every_sample_at_rate_zero_one_row_per_scan() {
        let mut d = Intervals::new(0.0);
        for tick in 0..5 {
            for slot in 0..3 {
                d.push(
                    slot,
                    3,
                    100.0 + f64::from(tick) * 0.1,
                    &v(f64::from(tick * 10 + slot as i32)),
                    0,
                );
            }
        }
        let rows = d.take(false);
        assert_eq!(rows.len(), 3, "the two newest scans wait");
        for (tick, r) in rows.iter().enumerate() {
            assert!((r.t_s - (100.0 + tick as f64 * 0.1)).abs() < 1e-12);
            assert!(!r.decimated());
            for (slot, p) in r.points.iter().enumerate() {
                assert_eq!((p.count, p.value[0]), (1, (tick * 10 + slot) as f64));
            }
        }
        assert_eq!(d.take(true).len(), 2);
        assert_eq!(d.late, 0);
    }

    #[test]
    fn one_point_per_interval_with_its_extremes_and_flags() {
        // 100 Hz samples of two channels to 10 Hz: intervals of 10 samples; a spike.
        let mut d = Intervals::new(10.0);
        for i in 0..35u32 {
            let t = f64::from(i) * 0.01 + 0.0001;
            let x = if i == 13 { 50.0 } else { f64::from(i) };
            let flags = if i == 14 { 0b100 } else { 0 };
            d.push(0, 2, t, &v(x), flags);
            d.push(1, 2, t, &v(1.0), 0);
        }
        let rows = d.take(true);
        assert_eq!(rows.len(), 4);
        let p = rows[1].points[0];
        assert_eq!(p.count, 10);
        assert!(rows[1].decimated());
        assert_eq!(p.value[0], 19.0, "the last sample of the interval");
        assert!((rows[1].t_s - 0.1901).abs() < 1e-12);
        assert_eq!(
            (p.min[0], p.max[0]),
            (10.0, 50.0),
            "the spike is in the envelope"
        );
        assert_eq!((p.min[1], p.max[1]), (-50.0, -10.0));
        assert_eq!(p.flags, 0b100, "a flag of one sample marks the point");
        assert!(p.value[2].is_nan() && p.min[2].is_nan() && p.max[2].is_nan());
        assert_eq!(rows[0].points[0].flags, 0);
        assert_eq!(rows[3].points[0].count, 5);
        assert_eq!(rows.iter().map(|r| r.points[1].count).sum::<u32>(), 35);
    }

    #[test]
    fn rows_wait_for_the_slack_and_late_samples_are_counted() {
        let mut d = Intervals::new(1.0);
        d.push(0, 2, 0.5, &v(1.0), 0);
        d.push(0, 2, 1.5, &v(2.0), 0);
        assert!(
            d.take(false).is_empty(),
            "interval 0 waits until the stream is at 2"
        );
        d.push(0, 2, 2.5, &v(3.0), 0);
        let rows = d.take(false);
        assert_eq!(rows.iter().map(|r| r.key).collect::<Vec<_>>(), vec![0]);
        // Channel 1's sample of interval 0 comes after row 0 went out: a new row, counted.
        d.push(1, 2, 0.7, &v(9.0), 0);
        assert_eq!(d.late, 1);
        let rows = d.take(true);
        assert_eq!(rows[0].key, 0);
        assert_eq!(rows[0].points[0].count, 0);
        assert_eq!(rows[0].points[1].value[0], 9.0);
    }

    #[test]
    fn absent_values_do_not_hide_present_ones() {
        let mut d = Intervals::new(1.0);
        d.push(0, 1, 0.1, &v(3.0), 0);
        d.push(0, 1, 0.2, &[f64::NAN; Q], 0);
        let p = d.take(true)[0].points[0];
        assert!(p.value[0].is_nan(), "the last sample had none");
        assert_eq!((p.min[0], p.max[0]), (3.0, 3.0));
    }
}
