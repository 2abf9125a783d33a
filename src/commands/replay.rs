//! `inclino replay`: archived raw samples back on a site's raw service, at their own
//! timing scaled by `--speed`, or as fast as the subscribers take them (`max`: the raw
//! publisher waits for a full subscriber, so the pipeline's pace sets the replay's).
//!
//! `--channels N` fans the recording out to N channels with ids 1..=N: output channel i
//! replays the recording's channel number `(i - 1) mod k` (k distinct channels, in order of
//! first appearance), each with that channel's own `seq`. `--loop K` plays it K times; pass
//! l (from 0) adds `l * period` to `t_s`, where the period is the recording's span plus
//! its shortest per-channel mean step, and `l * (last seq + 1)` to each channel's `seq`, so
//! time and sequence numbers go on without a gap or a repeat.
//!
//! A truncated, damaged or unclosed (`.partial`) file is refused, naming the file, the
//! byte and record batch where the damage starts and what is sound before it; with
//! `--allow-damaged` that sound part is replayed, each such file warned about on stderr
//! and counted in the summary.
//!
//! After the last batch it stays up for `inclino_ipc::PUBLISHER_LINGER`: iceoryx2 discards
//! the samples of a publisher that left before its subscribers took them.

use std::collections::HashMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use inclino_ipc::{Delivery, Limits, OpenError, PublishError, RawSample, RawTopic, SiteServices};

use crate::archive::{ArchiveError, read_recover};
use crate::live::{Pacer, RAW_GRACE, Speed};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Publish(#[from] PublishError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error("{0}")]
    Option(String),
}

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub recording: Vec<PathBuf>,
    pub site: String,
    pub speed: Speed,
    pub channels: Option<u32>,
    pub loops: u64,
    pub wait_for_subscribers: usize,
    pub quiet: bool,
    pub allow_damaged: bool,
}

/// `--speed`: a factor above 0, or `max`.
pub fn parse_speed(text: &str) -> Result<Speed, String> {
    if text == "max" {
        return Ok(Speed::Named(crate::live::source::SpeedName::Max));
    }
    match text.parse::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
        _ => Err(format!(
            "`{text}`: give a factor above 0 (1, 10, ...) or `max`"
        )),
    }
}

/// How a recording is laid out on the output channels and over the loops.
struct Plan {
    /// Recording channel id -> output channel ids.
    copies: HashMap<u32, Vec<u32>>,
    /// Recording channel id -> last seq + 1.
    seq_period: HashMap<u32, u64>,
    /// Source seconds per loop.
    period_s: f64,
    t_min: f64,
    channels_out: usize,
}

fn plan(samples: &[RawSample], channels: Option<u32>) -> Plan {
    let mut order = Vec::new();
    let mut stats: HashMap<u32, (f64, f64, u64, u64)> = HashMap::new();
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in samples {
        t_min = t_min.min(s.t_s);
        t_max = t_max.max(s.t_s);
        let e = stats.entry(s.channel).or_insert_with(|| {
            order.push(s.channel);
            (s.t_s, s.t_s, 0, 0)
        });
        e.0 = e.0.min(s.t_s);
        e.1 = e.1.max(s.t_s);
        e.2 += 1;
        e.3 = e.3.max(s.seq + 1);
    }
    let step = stats
        .values()
        .filter(|(_, _, n, _)| *n > 1)
        .map(|(lo, hi, n, _)| (hi - lo) / (*n - 1) as f64)
        .filter(|s| *s > 0.0)
        .fold(f64::INFINITY, f64::min);
    let step = if step.is_finite() { step } else { 1.0 };
    let mut copies: HashMap<u32, Vec<u32>> = HashMap::new();
    let channels_out = match channels {
        None => {
            for id in &order {
                copies.insert(*id, vec![*id]);
            }
            order.len()
        }
        Some(n) => {
            for i in 0..n {
                let id = order[i as usize % order.len()];
                copies.entry(id).or_default().push(i + 1);
            }
            n as usize
        }
    };
    Plan {
        copies,
        seq_period: stats.iter().map(|(id, e)| (*id, e.3)).collect(),
        period_s: (t_max - t_min) + step,
        t_min,
        channels_out,
    }
}

pub fn replay(o: &ReplayOptions) -> Result<String, ReplayError> {
    if o.loops == 0 {
        return Err(ReplayError::Option(
            "--loop 0: give 1 or more passes".into(),
        ));
    }
    if o.channels == Some(0) {
        return Err(ReplayError::Option("--channels 0: give 1 or more".into()));
    }
    let mut samples = Vec::new();
    let mut damaged_files = 0usize;
    let mut damaged_samples = 0u64;
    for f in &o.recording {
        let recovered = read_recover(f)?;
        if let Some(damage) = recovered.damage {
            if !o.allow_damaged {
                return Err(ReplayError::Option(format!(
                    "{}: {damage}; nothing was replayed (`--allow-damaged` replays the sound part)",
                    f.display()
                )));
            }
            eprintln!(
                "inclino replay: warning: {}: {damage}; replaying the {} samples before the damage",
                f.display(),
                recovered.samples.len()
            );
            damaged_files += 1;
            damaged_samples += recovered.samples.len() as u64;
        }
        samples.extend(recovered.samples);
    }
    if samples.is_empty() {
        return Err(ReplayError::Option(format!(
            "{}: the recording holds no samples",
            o.recording
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let plan = plan(&samples, o.channels);

    let (node, _) = inclino_ipc::node(&format!("inclino-replay-{}", std::process::id()))?;
    let names = SiteServices::for_site(&o.site);
    let raw = RawTopic::open(&node, &names.raw, Limits::RAW)?;
    let wall_per_s = o.speed.wall_per_source_s();
    // As fast as possible: wait for the pipeline (back-pressure) rather than drop.
    let grace = if wall_per_s == 0.0 {
        Duration::from_secs(10)
    } else {
        RAW_GRACE
    };
    let source_id = (u64::from(std::process::id()) << 8) | 3;
    let mut publisher = raw.publisher(source_id, 4096, Delivery::WaitForSlowSubscriber(grace))?;
    if !raw.wait_for_subscribers(&node, o.wait_for_subscribers, || true) {
        return Ok("replay: stopped before any subscriber came\n".into());
    }

    let tick_s = 0.01;
    let tty = std::io::stderr().is_terminal();
    let status_every = Duration::from_secs(if tty { 1 } else { 10 });
    let per_pass: u64 = samples
        .iter()
        .map(|s| plan.copies.get(&s.channel).map_or(0, Vec::len) as u64)
        .sum();
    let total = per_pass * o.loops;
    let pacer = Pacer::new(tick_s, wall_per_s);
    let start = Instant::now();
    let mut last_status = Instant::now();
    let mut buffer: Vec<RawSample> = Vec::with_capacity(4096);
    let mut published: u64 = 0;
    let mut current_tick: u64 = 0;
    let mut stopped = false;
    let mut flush = |buffer: &mut Vec<RawSample>, published: &mut u64| -> Result<(), ReplayError> {
        if !buffer.is_empty() {
            publisher.publish(buffer)?;
            *published += buffer.len() as u64;
            buffer.clear();
        }
        Ok(())
    };
    'passes: for pass in 0..o.loops {
        let t_offset = pass as f64 * plan.period_s;
        for s in &samples {
            let t_s = s.t_s + t_offset;
            if pacer.paced() {
                let tick = ((t_s - plan.t_min) / tick_s).floor().max(0.0) as u64;
                if tick > current_tick {
                    flush(&mut buffer, &mut published)?;
                    current_tick = tick;
                    if !pacer.wait_for(&node, tick) {
                        stopped = true;
                        break 'passes;
                    }
                }
            }
            let Some(ids) = plan.copies.get(&s.channel) else {
                continue;
            };
            let seq = s.seq + pass * plan.seq_period[&s.channel];
            for id in ids {
                buffer.push(RawSample {
                    t_s,
                    seq,
                    channel: *id,
                    ..*s
                });
                if buffer.len() >= 4096 {
                    flush(&mut buffer, &mut published)?;
                    if node.wait(Duration::ZERO).is_err() {
                        stopped = true;
                        break 'passes;
                    }
                }
            }
            if !o.quiet && last_status.elapsed() >= status_every {
                last_status = Instant::now();
                let el = start.elapsed().as_secs_f64();
                let line = format!(
                    "replay: {published} of {total} samples ({:.0} %), pass {} of {}, {:.0} samples/s",
                    100.0 * published as f64 / total.max(1) as f64,
                    pass + 1,
                    o.loops,
                    published as f64 / el.max(1e-9)
                );
                if tty {
                    eprint!("\r{line}");
                } else {
                    eprintln!("{line}");
                }
            }
        }
    }
    if !stopped {
        flush(&mut buffer, &mut published)?;
    }
    let wall = start.elapsed().as_secs_f64();
    if !stopped {
        inclino_ipc::linger(&node);
    }
    if !o.quiet && tty {
        eprintln!();
    }
    let drops = publisher.drops();
    if drops.batches > 0 {
        eprintln!(
            "inclino replay: warning: {} batches ({} samples) were dropped for subscribers that did not keep up",
            drops.batches, drops.samples
        );
    }
    Ok(format!(
        "replayed {published} samples ({} file(s), {} channel(s), {} pass(es)) in {wall:.2} s, {:.0} samples/s{}; dropped for slow subscribers: {} batches ({} samples){}\n",
        o.recording.len(),
        plan.channels_out,
        o.loops,
        published as f64 / wall.max(1e-9),
        if stopped { "; stopped early" } else { "" },
        drops.batches,
        drops.samples,
        if damaged_files > 0 {
            format!(
                "; damaged: {damaged_files} file(s), replayed up to the damage ({damaged_samples} samples)"
            )
        } else {
            String::new()
        }
    ))
}
