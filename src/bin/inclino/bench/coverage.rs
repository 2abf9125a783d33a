//! Which samples a set holds, compressed: per channel, per stream (one run of a source,
//! whose sequence numbers began at 0), the runs of consecutive sequence numbers. A soak's
//! 180 M results fit in a few kB, and two sets (the results, the archive) compare run by
//! run.
//!
//! A stream is known by its origin, `t_s - seq * step_s`: a simulator stamps tick `k`
//! `t0 + k * step_s`, so the origin is its `t0`, the same for every sample of a run and
//! different for a restarted source (its `t0` is later by at least the first run's
//! length). A sample stamped early (the `time_backwards` fault) lowers the origin by its
//! step back, so streams are matched within `tolerance_s`.

/// Inclusive runs of sequence numbers, sorted, disjoint and not adjacent.
pub type Runs = Vec<(u64, u64)>;

/// One stream of a channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    /// Its origin, s (the largest seen: an early stamp only lowers it).
    pub origin_t_s: f64,
    pub runs: Runs,
}

/// What `Coverage::insert` found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inserted {
    /// A sample not held before.
    New,
    /// Held already (same channel, stream and sequence number): a duplicate.
    Duplicate,
    /// A channel id outside 1..=channels.
    Unknown,
}

/// The samples of channels `1..=channels`.
#[derive(Debug, Clone)]
pub struct Coverage {
    step_s: f64,
    tolerance_s: f64,
    /// Index `channel - 1`.
    pub channels: Vec<Vec<Stream>>,
    /// Samples held (each once).
    pub samples: u64,
    pub duplicates: u64,
    /// New samples that arrived below their stream's newest sequence number.
    pub out_of_order: u64,
    pub unknown: u64,
}

impl Coverage {
    pub fn new(channels: usize, step_s: f64, tolerance_s: f64) -> Self {
        Coverage {
            step_s,
            tolerance_s,
            channels: vec![Vec::new(); channels],
            samples: 0,
            duplicates: 0,
            out_of_order: 0,
            unknown: 0,
        }
    }

    /// Adds one sample.
    #[inline]
    pub fn insert(&mut self, channel: u32, seq: u64, t_s: f64) -> Inserted {
        let Some(streams) = (channel as usize)
            .checked_sub(1)
            .and_then(|i| self.channels.get_mut(i))
        else {
            self.unknown += 1;
            return Inserted::Unknown;
        };
        let origin = t_s - seq as f64 * self.step_s;
        let tolerance = self.tolerance_s;
        // Nearly always the newest stream.
        let index = match streams.last() {
            Some(s) if (s.origin_t_s - origin).abs() <= tolerance => streams.len() - 1,
            _ => match find_stream(streams, origin, tolerance) {
                Some(i) => i,
                None => {
                    streams.push(Stream {
                        origin_t_s: origin,
                        runs: Vec::new(),
                    });
                    streams.len() - 1
                }
            },
        };
        let stream = &mut streams[index];
        if origin > stream.origin_t_s {
            stream.origin_t_s = origin;
        }
        let runs = &mut stream.runs;
        match runs.last_mut() {
            None => runs.push((seq, seq)),
            Some(last) if last.1.checked_add(1) == Some(seq) => last.1 = seq,
            Some(last) if seq > last.1 => runs.push((seq, seq)),
            Some(_) => {
                if !insert_inside(runs, seq) {
                    self.duplicates += 1;
                    return Inserted::Duplicate;
                }
                self.out_of_order += 1;
            }
        }
        self.samples += 1;
        Inserted::New
    }

    /// Streams of all channels.
    pub fn streams(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }

    /// The stream of `channel` (1-based) matching `origin_t_s`.
    pub fn stream(&self, channel: usize, origin_t_s: f64) -> Option<&Stream> {
        let streams = self.channels.get(channel.checked_sub(1)?)?;
        find_stream(streams, origin_t_s, self.tolerance_s).map(|i| &streams[i])
    }

    /// Holes inside streams (between runs): how many, and the samples in them.
    pub fn holes(&self) -> (u64, u64) {
        let (mut holes, mut samples) = (0, 0);
        for s in self.channels.iter().flatten() {
            for w in s.runs.windows(2) {
                holes += 1;
                samples += w[1].0 - w[0].1 - 1;
            }
        }
        (holes, samples)
    }
}

fn find_stream(streams: &[Stream], origin: f64, tolerance: f64) -> Option<usize> {
    streams
        .iter()
        .enumerate()
        .map(|(i, s)| (i, (s.origin_t_s - origin).abs()))
        .filter(|(_, d)| *d <= tolerance)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// Adds `seq` (not above the last run's end) to `runs`; `false` when it is held already.
fn insert_inside(runs: &mut Runs, seq: u64) -> bool {
    // The first run starting after seq.
    let i = runs.partition_point(|r| r.0 <= seq);
    if i > 0 && runs[i - 1].1 >= seq {
        return false;
    }
    let joins_before = i > 0 && runs[i - 1].1 + 1 == seq;
    let joins_after = i < runs.len() && runs[i].0 == seq + 1;
    match (joins_before, joins_after) {
        (true, true) => {
            runs[i - 1].1 = runs[i].1;
            runs.remove(i);
        }
        (true, false) => runs[i - 1].1 = seq,
        (false, true) => runs[i].0 = seq,
        (false, false) => runs.insert(i, (seq, seq)),
    }
    true
}

/// The parts of `a` not in `b`.
pub fn minus(a: &[(u64, u64)], b: &[(u64, u64)]) -> Runs {
    let mut out = Vec::new();
    let mut j = 0;
    for &(lo, hi) in a {
        let mut start = lo;
        while j < b.len() && b[j].1 < start {
            j += 1;
        }
        let mut k = j;
        while start <= hi {
            match b.get(k) {
                Some(&(blo, bhi)) if blo <= hi => {
                    if blo > start {
                        out.push((start, blo - 1));
                    }
                    if bhi >= hi {
                        break;
                    }
                    start = bhi + 1;
                    k += 1;
                }
                _ => {
                    out.push((start, hi));
                    break;
                }
            }
        }
    }
    out
}

/// A run of samples one set holds and another lacks.
#[derive(Debug, Clone, PartialEq)]
pub struct Lack {
    pub channel: u32,
    pub origin_t_s: f64,
    pub first_seq: u64,
    pub last_seq: u64,
}

impl Lack {
    pub fn samples(&self) -> u64 {
        self.last_seq - self.first_seq + 1
    }

    /// The time stamps of its first and last sample, s.
    pub fn t_s(&self, step_s: f64) -> (f64, f64) {
        (
            self.origin_t_s + self.first_seq as f64 * step_s,
            self.origin_t_s + self.last_seq as f64 * step_s,
        )
    }
}

/// What `a` holds and `b` lacks.
pub fn lacking(a: &Coverage, b: &Coverage) -> Vec<Lack> {
    let mut out = Vec::new();
    for (i, streams) in a.channels.iter().enumerate() {
        for s in streams {
            let missing = match b.stream(i + 1, s.origin_t_s) {
                Some(t) => minus(&s.runs, &t.runs),
                None => s.runs.clone(),
            };
            out.extend(missing.into_iter().map(|(lo, hi)| Lack {
                channel: i as u32 + 1,
                origin_t_s: s.origin_t_s,
                first_seq: lo,
                last_seq: hi,
            }));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_grow_merge_and_refuse_duplicates() {
        let mut c = Coverage::new(2, 0.01, 1.5);
        let t = |seq: u64| 1000.0 + seq as f64 * 0.01;
        for seq in [0, 1, 2, 5, 6, 4, 3, 9] {
            assert_eq!(c.insert(1, seq, t(seq)), Inserted::New, "seq {seq}");
        }
        assert_eq!(c.channels[0][0].runs, vec![(0, 6), (9, 9)]);
        assert_eq!(c.insert(1, 4, t(4)), Inserted::Duplicate);
        assert_eq!(c.insert(1, 9, t(9)), Inserted::Duplicate);
        assert_eq!(c.insert(3, 0, 0.0), Inserted::Unknown);
        // 4 and 3 came after 6.
        assert_eq!((c.samples, c.duplicates, c.out_of_order), (8, 2, 2));
        assert_eq!(c.holes(), (1, 2));
        // An early stamp stays in its stream; a restarted source is a new one.
        assert_eq!(c.insert(1, 10, t(10) - 1.0), Inserted::New);
        assert_eq!(c.insert(1, 0, 2000.0), Inserted::New);
        assert_eq!(c.channels[0].len(), 2);
        assert_eq!(c.channels[0][0].origin_t_s, 1000.0);
        assert_eq!(c.channels[0][0].runs, vec![(0, 6), (9, 10)]);
    }

    #[test]
    fn minus_keeps_exactly_what_b_lacks() {
        let a = vec![(0, 10), (20, 30), (40, 40)];
        let b = vec![(2, 3), (5, 22), (28, 35), (40, 40)];
        assert_eq!(minus(&a, &b), vec![(0, 1), (4, 4), (23, 27)]);
        assert_eq!(minus(&a, &[]), a);
        assert_eq!(minus(&[], &b), vec![]);
        assert_eq!(minus(&a, &[(0, 100)]), vec![]);
        // Against a brute-force set difference.
        let mut rng = inclino_sdk::rng::Rng::new(3);
        for _ in 0..200 {
            let mut sets = [Vec::new(), Vec::new()];
            let mut runs: [Runs; 2] = [Vec::new(), Vec::new()];
            for (set, r) in sets.iter_mut().zip(runs.iter_mut()) {
                let mut c = Coverage::new(1, 1.0, 0.1);
                for seq in 0..60u64 {
                    if rng.unit() < 0.6 {
                        set.push(seq);
                        c.insert(1, seq, seq as f64);
                    }
                }
                *r = c.channels[0].first().map_or(Vec::new(), |s| s.runs.clone());
            }
            let expected: Vec<u64> = sets[0]
                .iter()
                .copied()
                .filter(|s| !sets[1].contains(s))
                .collect();
            let got: Vec<u64> = minus(&runs[0], &runs[1])
                .iter()
                .flat_map(|r| r.0..=r.1)
                .collect();
            assert_eq!(got, expected);
        }
    }

    #[test]
    fn lacking_matches_streams_by_origin() {
        let mut a = Coverage::new(1, 0.01, 1.5);
        let mut b = Coverage::new(1, 0.01, 1.5);
        for seq in 0..100u64 {
            a.insert(1, seq, 1000.0 + seq as f64 * 0.01);
            a.insert(1, seq, 3000.0 + seq as f64 * 0.01);
            if !(40..50).contains(&seq) {
                b.insert(1, seq, 1000.0 + seq as f64 * 0.01);
            }
        }
        let l = lacking(&a, &b);
        assert_eq!(l.len(), 2);
        assert_eq!(
            (l[0].first_seq, l[0].last_seq, l[0].samples()),
            (40, 49, 10)
        );
        assert_eq!((l[1].origin_t_s, l[1].samples()), (3000.0, 100));
        assert_eq!(l[0].t_s(0.01), (1000.4, 1000.49));
        assert!(lacking(&b, &a).is_empty());
    }
}
