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

use inclino::archive::{ArchiveError, read_recover};
use inclino::live::{Pacer, RAW_GRACE, Speed};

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
    #[error(transparent)]
    SiteLock(#[from] inclino_ipc::SiteLockError),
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
        return Ok(Speed::Named(inclino::live::source::SpeedName::Max));
    }
    match text.parse::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
        _ => Err(format!(
            "`{text}`: give a factor above 0 (1, 10, ...) or `max`"
        )),
    }
}

/// How a recording is laid out on the output channels and over the loops, in dense
/// tables so that the publishing loop does no lookup by channel id.
pub struct Plan {
    /// Per recording sample: the index of its channel among the recording's channels.
    channel_index: Vec<u32>,
    /// Per recording channel: its output ids, as a range of `output_ids`.
    copies: Vec<std::ops::Range<usize>>,
    output_ids: Vec<u32>,
    /// Per recording channel: last seq + 1, added to `seq` on every pass.
    seq_period: Vec<u64>,
    /// Source seconds per loop.
    pub period_s: f64,
    pub t_min: f64,
    pub channels_out: usize,
    /// Samples published per pass.
    pub per_pass: u64,
}

impl Plan {
    /// Lays `samples` (not empty) out on `channels` output channels (`None`: their own ids).
    pub fn new(samples: &[RawSample], channels: Option<u32>) -> Plan {
        let mut index_of: HashMap<u32, u32> = HashMap::new();
        let mut order = Vec::new();
        let mut stats: Vec<(f64, f64, u64, u64)> = Vec::new();
        let mut channel_index = Vec::with_capacity(samples.len());
        let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in samples {
            t_min = t_min.min(s.t_s);
            t_max = t_max.max(s.t_s);
            let k = *index_of.entry(s.channel).or_insert_with(|| {
                order.push(s.channel);
                stats.push((s.t_s, s.t_s, 0, 0));
                (order.len() - 1) as u32
            });
            channel_index.push(k);
            let e = &mut stats[k as usize];
            e.0 = e.0.min(s.t_s);
            e.1 = e.1.max(s.t_s);
            e.2 += 1;
            e.3 = e.3.max(s.seq + 1);
        }
        let step = stats
            .iter()
            .filter(|(_, _, n, _)| *n > 1)
            .map(|(lo, hi, n, _)| (hi - lo) / (*n - 1) as f64)
            .filter(|s| *s > 0.0)
            .fold(f64::INFINITY, f64::min);
        let step = if step.is_finite() { step } else { 1.0 };
        let mut ids_per_channel: Vec<Vec<u32>> = vec![Vec::new(); order.len()];
        let channels_out = match channels {
            None => {
                for (k, id) in order.iter().enumerate() {
                    ids_per_channel[k].push(*id);
                }
                order.len()
            }
            Some(n) => {
                for i in 0..n {
                    ids_per_channel[i as usize % order.len()].push(i + 1);
                }
                n as usize
            }
        };
        let mut output_ids = Vec::new();
        let copies = ids_per_channel
            .iter()
            .map(|ids| {
                let start = output_ids.len();
                output_ids.extend_from_slice(ids);
                start..output_ids.len()
            })
            .collect::<Vec<_>>();
        let per_pass = channel_index
            .iter()
            .map(|k| copies[*k as usize].len() as u64)
            .sum();
        Plan {
            channel_index,
            copies,
            output_ids,
            seq_period: stats.iter().map(|e| e.3).collect(),
            period_s: (t_max - t_min) + step,
            t_min,
            channels_out,
            per_pass,
        }
    }

    /// Calls `emit` with every output sample of recording sample `i` in pass `pass`.
    #[inline]
    pub fn expand(
        &self,
        samples: &[RawSample],
        i: usize,
        pass: u64,
        mut emit: impl FnMut(RawSample),
    ) {
        let s = &samples[i];
        let k = self.channel_index[i] as usize;
        let t_s = s.t_s + pass as f64 * self.period_s;
        let seq = s.seq + pass * self.seq_period[k];
        for id in &self.output_ids[self.copies[k].clone()] {
            emit(RawSample {
                t_s,
                seq,
                channel: *id,
                ..*s
            });
        }
    }
}

/// One pass laid out on the output channels, in publishing order: pass `l` publishes
/// it with `l * period_s` added to `t_s` and `l * seq_period` to `seq`, a copy a batch
/// and no lookup a sample.
struct PassImage {
    samples: Vec<RawSample>,
    /// Per sample: its recording channel's last seq + 1.
    seq_period: Vec<u64>,
}

/// Output samples a pass may hold for `PassImage` (104 B each: 218 MB); a longer pass is
/// laid out sample by sample as it goes (`Plan::expand`).
const IMAGE_LIMIT: u64 = 1 << 21;

impl PassImage {
    /// The pass of `plan`, or `None` when it is longer than `IMAGE_LIMIT`.
    fn new(samples: &[RawSample], plan: &Plan) -> Option<PassImage> {
        if plan.per_pass > IMAGE_LIMIT {
            return None;
        }
        let mut image = PassImage {
            samples: Vec::with_capacity(plan.per_pass as usize),
            seq_period: Vec::with_capacity(plan.per_pass as usize),
        };
        for i in 0..samples.len() {
            let period = plan.seq_period[plan.channel_index[i] as usize];
            plan.expand(samples, i, 0, |s| {
                image.samples.push(s);
                image.seq_period.push(period);
            });
        }
        Some(image)
    }
}

/// What a replay loop did.
#[derive(Debug, Clone, Copy, Default)]
pub struct Published {
    pub samples: u64,
    /// Stopped by a signal before the end.
    pub stopped: bool,
}

/// Publishes `loops` passes of `samples` laid out by `plan`, paced by `pacer`, in batches
/// of about `BATCH` samples; `progress(published, pass)` is called between batches.
pub fn publish_passes(
    samples: &[RawSample],
    plan: &Plan,
    loops: u64,
    pacer: &Pacer,
    node: &inclino_ipc::iceoryx2::node::Node<inclino_ipc::iceoryx2::prelude::ipc::Service>,
    publisher: &mut inclino_ipc::BatchPublisher<RawSample>,
    mut progress: impl FnMut(u64, u64),
) -> Result<Published, ReplayError> {
    if !pacer.paced()
        && let Some(image) = PassImage::new(samples, plan)
    {
        return publish_image(&image, plan, loops, node, publisher, progress);
    }
    let tick_s = 0.01;
    let batch = BATCH;
    let mut buffer: Vec<RawSample> =
        Vec::with_capacity(batch + plan.copies.iter().map(|r| r.len()).max().unwrap_or(1));
    let mut published = Published::default();
    let mut current_tick: u64 = 0;
    let mut flush =
        |buffer: &mut Vec<RawSample>, published: &mut Published| -> Result<(), ReplayError> {
            if !buffer.is_empty() {
                publisher.publish(buffer)?;
                published.samples += buffer.len() as u64;
                buffer.clear();
            }
            Ok(())
        };
    for pass in 0..loops {
        let t_offset = pass as f64 * plan.period_s;
        for i in 0..samples.len() {
            if pacer.paced() {
                let tick = ((samples[i].t_s + t_offset - plan.t_min) / tick_s)
                    .floor()
                    .max(0.0) as u64;
                if tick > current_tick {
                    flush(&mut buffer, &mut published)?;
                    current_tick = tick;
                    if !pacer.wait_for(node, tick) {
                        published.stopped = true;
                        return Ok(published);
                    }
                }
            }
            plan.expand(samples, i, pass, |s| buffer.push(s));
            if buffer.len() >= batch {
                flush(&mut buffer, &mut published)?;
                progress(published.samples, pass);
                if node.wait(Duration::ZERO).is_err() {
                    published.stopped = true;
                    return Ok(published);
                }
            }
        }
    }
    flush(&mut buffer, &mut published)?;
    Ok(published)
}

/// As fast as the subscribers take them: each pass's image in batches of `BATCH`, the
/// first pass copied as it is, the later ones with their time and sequence offsets
/// added as they are copied (the same sums as `Plan::expand`'s).
fn publish_image(
    image: &PassImage,
    plan: &Plan,
    loops: u64,
    node: &inclino_ipc::iceoryx2::node::Node<inclino_ipc::iceoryx2::prelude::ipc::Service>,
    publisher: &mut inclino_ipc::BatchPublisher<RawSample>,
    mut progress: impl FnMut(u64, u64),
) -> Result<Published, ReplayError> {
    let mut published = Published::default();
    for pass in 0..loops {
        let t_offset = pass as f64 * plan.period_s;
        for (chunk, periods) in image
            .samples
            .chunks(BATCH)
            .zip(image.seq_period.chunks(BATCH))
        {
            if pass == 0 {
                publisher.publish(chunk)?;
            } else {
                publisher.publish_with(chunk.len(), |i| {
                    let s = &chunk[i];
                    RawSample {
                        t_s: s.t_s + t_offset,
                        seq: s.seq + pass * periods[i],
                        ..*s
                    }
                })?;
            }
            published.samples += chunk.len() as u64;
            progress(published.samples, pass);
            if node.wait(Duration::ZERO).is_err() {
                published.stopped = true;
                return Ok(published);
            }
        }
    }
    Ok(published)
}

/// Samples a published batch holds at most.
pub const BATCH: usize = 4096;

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
    let plan = Plan::new(&samples, o.channels);

    // One raw publisher a site: a replay into a running acquisition would mix the streams.
    let _lock = inclino_ipc::lock_site(&o.site, inclino_ipc::Publishes::Raw)?;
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
    let mut publisher = raw.publisher(source_id, BATCH, Delivery::WaitForSlowSubscriber(grace))?;
    if !raw.wait_for_subscribers(&node, o.wait_for_subscribers, || true) {
        return Ok("replay: stopped before any subscriber came\n".into());
    }

    let tty = std::io::stderr().is_terminal();
    let status_every = Duration::from_secs(if tty { 1 } else { 10 });
    let total = plan.per_pass * o.loops;
    let pacer = Pacer::new(0.01, wall_per_s);
    let start = Instant::now();
    let mut last_status = Instant::now();
    let progress = move |published: u64, pass: u64| {
        if o.quiet || last_status.elapsed() < status_every {
            return;
        }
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
    };
    let result = publish_passes(
        &samples,
        &plan,
        o.loops,
        &pacer,
        &node,
        &mut publisher,
        progress,
    )?;
    let (published, stopped) = (result.samples, result.stopped);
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
