//! `inclino report`: a static HTML report of a period of a results archive
//! (docs/results-archive.md, "Reports"): per channel the change since baseline with the
//! alarm levels, temperature, data availability and health; the alarm episodes with their
//! acknowledgements; a site map coloured by change.
//!
//! - `mod.rs` gathers: the aggregates come from `results_archive::aggregate`, the code of
//!   `inclino query` (so the report's numbers are the query's), the episodes from the
//!   archive's events, the acknowledgements from the events and the ack journal;
//! - `svg.rs` draws the plots (plotters' SVG backend), `html.rs` writes the page.

mod html;
mod svg;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use inclino_sdk::{AlarmLevel, AlarmQuantity, AlarmUnit, EventKind};

use crate::notify::ack::{AckError, AckRecord, read_journal};
use crate::results_archive::aggregate::{
    AggregateSpec, Aggregates, Bucket, ChannelTotals, aggregate, parse_every,
};
use crate::results_archive::{ReadError, day_range, list_files, read_events};
use crate::site::{Site, SiteError};

/// The columns the report aggregates, indices into `RESULT_F64`.
pub const CHANGE: usize = 17;
pub const TEMP: usize = 11;
/// Plots a report draws when the site has more channels (`--plots`).
pub const DEFAULT_PLOTS: usize = 24;

#[derive(Debug, Clone)]
pub struct ReportOptions {
    pub archive: PathBuf,
    /// The site file: alarm levels, groups, positions, the unit of its tilt rule.
    pub config: Option<PathBuf>,
    pub from_s: Option<f64>,
    pub to_s: Option<f64>,
    pub every: String,
    /// The notifier's acknowledgement journal (who acknowledged, the note).
    pub acks: Option<PathBuf>,
    /// `deg`, `arcsec` or `mm_per_m` (default: the unit of the site's tilt rule, else deg).
    pub unit: Option<String>,
    pub plots: usize,
    pub output: PathBuf,
    pub pdf: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{0}")]
    Option(String),
    #[error("--from {from} is not before --to {to}")]
    Range { from: f64, to: f64 },
    #[error("{archive}: cannot read the archive: {source}")]
    Archive {
        archive: PathBuf,
        source: std::io::Error,
    },
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error("{archive}: no results {range}: nothing to report")]
    Empty { archive: PathBuf, range: String },
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error("--acks: {0}")]
    Acks(#[from] AckError),
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("plot of {what}: {reason}")]
    Plot { what: String, reason: String },
    #[error("--pdf {path}: {reason}")]
    Pdf { path: PathBuf, reason: String },
}

/// One channel of the report.
#[derive(Debug, Clone)]
pub struct ChannelReport {
    pub id: u32,
    pub group: Option<String>,
    /// `[[channels]] position_m` (x north, y east, z down).
    pub position_m: Option<[f64; 3]>,
    /// Alert, alarm, action of the channel's tilt rule, degrees.
    pub thresholds_deg: [Option<f64>; 3],
    pub totals: ChannelTotals,
    /// Its intervals, in order: (interval index, bucket).
    pub buckets: Vec<(i64, Bucket)>,
    /// The change of the last interval with one (mean), degrees.
    pub last_change_deg: f64,
    /// The highest interval mean of the change in the period, degrees.
    pub max_change_deg: f64,
    /// The highest alarm level in the period (`None`: no rule evaluates it).
    pub max_level: Option<u32>,
    /// The share of expected results present over the period.
    pub availability: f64,
    /// Whether the report draws its plots.
    pub plotted: bool,
}

impl ChannelReport {
    /// The share of expected results present in interval `k` of the report.
    pub fn bucket_availability(&self, r: &Report, k: i64, b: &Bucket) -> f64 {
        let Some(dt) = self.totals.sample_interval_s() else {
            return 1.0;
        };
        let start = (k as f64 * r.every_s).max(r.from_s);
        let end = ((k + 1) as f64 * r.every_s).min(r.to_s);
        let expected = ((end - start) / dt).max(1.0);
        (b.rows as f64 / expected).min(1.0)
    }
}

/// An acknowledgement of an episode.
#[derive(Debug, Clone)]
pub struct Ack {
    pub number: u64,
    pub t_s: f64,
    pub level: Option<AlarmLevel>,
    pub by: Option<String>,
    pub note: Option<String>,
}

/// A channel's time above normal under one rule.
#[derive(Debug, Clone)]
pub struct Episode {
    pub channel: u32,
    pub quantity: Option<AlarmQuantity>,
    pub unit: Option<AlarmUnit>,
    /// `None`: raised before the period.
    pub start_s: Option<f64>,
    /// `None`: still raised at the period's end.
    pub end_s: Option<f64>,
    pub peak_level: u32,
    /// The highest value its events carried, in `unit`.
    pub peak_value: f64,
    pub acks: Vec<Ack>,
}

#[derive(Debug, Clone)]
pub struct Report {
    pub site: Option<String>,
    pub archive: PathBuf,
    pub from_s: f64,
    pub to_s: f64,
    pub every_s: f64,
    pub every: String,
    pub unit: AlarmUnit,
    pub channels: Vec<ChannelReport>,
    pub episodes: Vec<Episode>,
    /// How the plotted channels were chosen, in words.
    pub plot_rule: String,
    pub rows_read: u64,
    pub files: usize,
    pub days: usize,
}

/// Degrees of a value of a tilt unit.
pub fn to_deg(unit: AlarmUnit, v: f64) -> f64 {
    match unit {
        AlarmUnit::Arcsec | AlarmUnit::ArcsecPerDay => v / inclino_sdk::alarm::ARCSEC_PER_DEG,
        AlarmUnit::MmPerM | AlarmUnit::MmPerMPerDay => (v / 1000.0).atan().to_degrees(),
        AlarmUnit::Deg | AlarmUnit::Mm => v,
    }
}

fn parse_unit(text: &str) -> Result<AlarmUnit, ReportError> {
    AlarmUnit::from_name(text)
        .filter(|u| u.is_angle())
        .ok_or_else(|| {
            ReportError::Option(format!("--unit `{text}`: give deg, arcsec or mm_per_m"))
        })
}

/// The range in words, for messages.
fn range_words(from: Option<f64>, to: Option<f64>) -> String {
    use crate::results_archive::aggregate::utc;
    match (from, to) {
        (Some(a), Some(b)) => format!("from {} to {}", utc(a), utc(b)),
        (Some(a), None) => format!("from {}", utc(a)),
        (None, Some(b)) => format!("before {}", utc(b)),
        (None, None) => "at all".into(),
    }
}

/// Reads the archive's period and everything the report shows.
pub fn gather(o: &ReportOptions) -> Result<Report, ReportError> {
    let every_s = parse_every(&o.every).map_err(ReportError::Option)?;
    if let (Some(from), Some(to)) = (o.from_s, o.to_s)
        && from >= to
    {
        return Err(ReportError::Range { from, to });
    }
    if let Err(source) = std::fs::read_dir(&o.archive) {
        return Err(ReportError::Archive {
            archive: o.archive.clone(),
            source,
        });
    }
    let site = o.config.as_deref().map(Site::load).transpose()?;
    let agg: Aggregates = aggregate(
        &o.archive,
        &AggregateSpec {
            from_s: o.from_s,
            to_s: o.to_s,
            every_s,
            channels: None,
            columns: vec![CHANGE, TEMP],
            keep_values: false,
            flag_mask: inclino_sdk::Flag::HEALTH_BITS,
        },
    )?;
    if agg.channels.is_empty() {
        return Err(ReportError::Empty {
            archive: o.archive.clone(),
            range: range_words(o.from_s, o.to_s),
        });
    }
    let first = agg
        .channels
        .values()
        .map(|t| t.first_t_s)
        .fold(f64::INFINITY, f64::min);
    let last = agg
        .channels
        .values()
        .map(|t| t.last_t_s)
        .fold(f64::NEG_INFINITY, f64::max);
    let from_s = o.from_s.unwrap_or(first);
    let to_s = o.to_s.unwrap_or_else(|| {
        // Through the last result's interval.
        let dt = agg
            .channels
            .values()
            .filter_map(ChannelTotals::sample_interval_s)
            .fold(f64::INFINITY, f64::min);
        last + if dt.is_finite() { dt } else { 1.0 }
    });

    let mut keys = site.as_ref().map_or_else(SiteKeys::default, SiteKeys::of);
    if let Some(u) = &o.unit {
        keys.unit = parse_unit(u)?;
    }

    let mut by_channel: BTreeMap<u32, Vec<(i64, Bucket)>> = BTreeMap::new();
    let rows_read = agg.rows_read;
    let (files, days) = (agg.files.len(), agg.days);
    for ((ch, k), b) in agg.buckets {
        by_channel.entry(ch).or_default().push((k, b));
    }
    let mut channels: Vec<ChannelReport> = Vec::new();
    for (id, totals) in &agg.channels {
        let buckets = by_channel.remove(id).unwrap_or_default();
        channels.push(channel_report(*id, totals, buckets, &keys, (from_s, to_s)));
    }
    let plot_rule = choose_plotted(&mut channels, o.plots);
    let episodes = episodes(&o.archive, o.from_s, o.to_s, o.acks.as_deref())?;
    Ok(Report {
        site: site.map(|s| s.context.name.clone()),
        archive: o.archive.clone(),
        from_s,
        to_s,
        every_s,
        every: o.every.clone(),
        unit: keys.unit,
        channels,
        episodes,
        plot_rule,
        rows_read,
        files,
        days,
    })
}

/// What the site file gives the report: the unit of its tilt rules (degrees without
/// one), each channel's tilt thresholds (in degrees), group and position.
struct SiteKeys {
    unit: AlarmUnit,
    thresholds: BTreeMap<u32, [Option<f64>; 3]>,
    groups: BTreeMap<u32, String>,
    positions: BTreeMap<u32, [f64; 3]>,
}

impl Default for SiteKeys {
    fn default() -> Self {
        SiteKeys {
            unit: AlarmUnit::Deg,
            thresholds: BTreeMap::new(),
            groups: BTreeMap::new(),
            positions: BTreeMap::new(),
        }
    }
}

impl SiteKeys {
    fn of(site: &Site) -> Self {
        let mut keys = SiteKeys::default();
        let ctx = &site.context;
        let mut unit_set = false;
        for rule in &ctx.monitoring.alarms {
            if rule.quantity != AlarmQuantity::Tilt {
                continue;
            }
            if !unit_set {
                keys.unit = rule.unit;
                unit_set = true;
            }
            for slot in &rule.slots {
                if let Some(c) = ctx.channels.get(*slot as usize) {
                    keys.thresholds.insert(
                        c.id,
                        rule.thresholds.map(|t| t.map(|v| to_deg(rule.unit, v))),
                    );
                }
            }
        }
        for (slot, c) in ctx.channels.iter().enumerate() {
            if let Some(g) = ctx.monitoring.channel(slot).group {
                keys.groups.insert(c.id, g);
            }
            if let Some(Some(p)) = site.positions.get(slot) {
                keys.positions.insert(c.id, *p);
            }
        }
        keys
    }
}

/// A channel's numbers over the period: its last and largest change, highest level and
/// availability.
fn channel_report(
    id: u32,
    totals: &ChannelTotals,
    buckets: Vec<(i64, Bucket)>,
    keys: &SiteKeys,
    (from_s, to_s): (f64, f64),
) -> ChannelReport {
    let last_change_deg = buckets
        .iter()
        .rev()
        .find(|(_, b)| b.cells[0].n > 0)
        .map_or(f64::NAN, |(_, b)| b.cells[0].sum / b.cells[0].n as f64);
    let max_change_deg = buckets
        .iter()
        .filter(|(_, b)| b.cells[0].n > 0)
        .map(|(_, b)| b.cells[0].sum / b.cells[0].n as f64)
        .fold(f64::NAN, f64::max);
    let max_level = buckets.iter().filter_map(|(_, b)| b.alarm_level).max();
    let expected = totals
        .sample_interval_s()
        .map(|dt| ((to_s - from_s) / dt).max(1.0));
    let availability = expected.map_or(1.0, |e| (totals.rows as f64 / e).min(1.0));
    ChannelReport {
        id,
        group: keys.groups.get(&id).cloned(),
        position_m: keys.positions.get(&id).copied(),
        thresholds_deg: keys.thresholds.get(&id).copied().unwrap_or([None; 3]),
        totals: totals.clone(),
        buckets,
        last_change_deg,
        max_change_deg,
        max_level,
        availability,
        plotted: false,
    }
}

/// Every channel's plots when there are at most `n` channels; otherwise each channel that
/// reached alert or above, then the largest changes (highest interval mean) up to `n`.
fn choose_plotted(channels: &mut [ChannelReport], n: usize) -> String {
    if channels.len() <= n {
        for c in channels.iter_mut() {
            c.plotted = true;
        }
        return format!(
            "every channel's plots ({} channels, at most {n})",
            channels.len()
        );
    }
    let mut over = 0;
    for c in channels.iter_mut() {
        if c.max_level.is_some_and(|l| l >= 1) {
            c.plotted = true;
            over += 1;
        }
    }
    let mut rest: Vec<usize> = (0..channels.len())
        .filter(|i| !channels[*i].plotted)
        .collect();
    // Largest first; channels without a change (no `movement` stage) last, by id.
    let key = |i: &usize| {
        let v = channels[*i].max_change_deg.abs();
        if v.is_nan() { f64::NEG_INFINITY } else { v }
    };
    rest.sort_by(|a, b| key(b).total_cmp(&key(a)).then(a.cmp(b)));
    let mut largest = 0;
    for i in rest.into_iter().take(n.saturating_sub(over)) {
        channels[i].plotted = true;
        largest += 1;
    }
    format!(
        "{} channels: plots of the {over} that reached alert or above and of the {largest} next largest changes (at most {n} in all unless more reached alert)",
        channels.len()
    )
}

/// The alarm episodes of the period from the archive's events, with the
/// acknowledgements (`alarm_acknowledged` events, and the journal's records when given).
fn episodes(
    archive: &Path,
    from: Option<f64>,
    to: Option<f64>,
    journal: Option<&Path>,
) -> Result<Vec<Episode>, ReportError> {
    use crate::results_archive::aggregate::inside;
    let (a, b) = day_range(from, to);
    let files = list_files(archive, a, b)?;
    let mut events = Vec::new();
    for f in &files.events {
        events.extend(
            read_events(f)?
                .into_iter()
                .filter(|e| inside(e.t_s, from, to)),
        );
    }
    events.sort_by(|x, y| x.t_s.total_cmp(&y.t_s));
    let records: Vec<AckRecord> = match journal {
        Some(p) => read_journal(p)?,
        None => Vec::new(),
    };
    let mut out: Vec<Episode> = Vec::new();
    // (channel, quantity code) -> index of its open episode.
    let mut open: BTreeMap<(u32, u32), usize> = BTreeMap::new();
    let mut acked = std::collections::BTreeSet::new();
    let ack_of = |out: &mut Vec<Episode>, channel: u32, ack: Ack| {
        // The channel's episode open at the acknowledgement, else its latest before it.
        if let Some(e) = out
            .iter_mut()
            .rev()
            .find(|e| e.channel == channel && e.start_s.is_none_or(|s| s <= ack.t_s))
        {
            e.acks.push(ack);
        }
    };
    for e in &events {
        let kind = e.kind;
        let q = e.values[4];
        let key = (e.channel, if q.is_finite() { q as u32 } else { 0 });
        let new_level = e.values[0];
        if kind == EventKind::AlarmRaised as u32 || kind == EventKind::AlarmLevelChanged as u32 {
            let i = *open.entry(key).or_insert_with(|| {
                out.push(Episode {
                    channel: e.channel,
                    quantity: AlarmQuantity::from_value(q),
                    unit: AlarmUnit::from_value(e.values[5]),
                    start_s: (kind == EventKind::AlarmRaised as u32).then_some(e.t_s),
                    end_s: None,
                    peak_level: 0,
                    peak_value: f64::NAN,
                    acks: Vec::new(),
                });
                out.len() - 1
            });
            let ep = &mut out[i];
            if new_level.is_finite() {
                ep.peak_level = ep.peak_level.max(new_level as u32);
            }
            ep.peak_value = ep.peak_value.max(e.values[2]);
        } else if kind == EventKind::AlarmCleared as u32 {
            let i = match open.remove(&key) {
                Some(i) => i,
                None => {
                    // Raised before the period.
                    out.push(Episode {
                        channel: e.channel,
                        quantity: AlarmQuantity::from_value(q),
                        unit: AlarmUnit::from_value(e.values[5]),
                        start_s: None,
                        end_s: None,
                        peak_level: e.values[1].max(0.0) as u32,
                        peak_value: f64::NAN,
                        acks: Vec::new(),
                    });
                    out.len() - 1
                }
            };
            out[i].end_s = Some(e.t_s);
        } else if kind == EventKind::AlarmAcknowledged as u32 {
            let number = e.values[1] as u64;
            let rec = records.iter().find(|r| r.number == number);
            acked.insert(number);
            ack_of(
                &mut out,
                e.channel,
                Ack {
                    number,
                    t_s: e.t_s,
                    level: AlarmLevel::from_value(e.values[0]),
                    by: rec.map(|r| r.by.clone()),
                    note: rec.and_then(|r| r.note.clone()),
                },
            );
        }
    }
    // Journal records of the period whose event the archive lacks.
    for r in &records {
        if acked.contains(&r.number) || !inside(r.at_unix_s, from, to) {
            continue;
        }
        ack_of(
            &mut out,
            r.channel,
            Ack {
                number: r.number,
                t_s: r.at_unix_s,
                level: AlarmLevel::from_name(&r.level),
                by: Some(r.by.clone()),
                note: r.note.clone(),
            },
        );
    }
    Ok(out)
}

/// Writes the report (and the PDF when asked); the summary line.
pub fn report(o: &ReportOptions) -> Result<String, ReportError> {
    let started = std::time::Instant::now();
    let r = gather(o)?;
    let page = html::page(&r)?;
    crate::atomic::write_atomic(&o.output, page.as_bytes()).map_err(|source| {
        ReportError::Write {
            path: o.output.clone(),
            source,
        }
    })?;
    let mut said = format!(
        "report of {} channels ({} plotted), {} alarm episodes, from {} results read in {} file(s) of {} day folder(s), into {} ({} KB) in {:.3} s\n",
        r.channels.len(),
        r.channels.iter().filter(|c| c.plotted).count(),
        r.episodes.len(),
        r.rows_read,
        r.files,
        r.days,
        o.output.display(),
        page.len() / 1024,
        started.elapsed().as_secs_f64()
    );
    if let Some(pdf) = &o.pdf {
        print_pdf(&o.output, pdf)?;
        said.push_str(&format!("PDF {}\n", pdf.display()));
    }
    Ok(said)
}

/// The browsers that print a page to PDF headless, in the order tried.
const BROWSERS: [&str; 4] = [
    "chromium",
    "chromium-browser",
    "google-chrome",
    "google-chrome-stable",
];

fn find_browser() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    BROWSERS.iter().find_map(|b| {
        std::env::split_paths(&path)
            .map(|d| d.join(b))
            .find(|p| p.is_file())
    })
}

fn print_pdf(html: &Path, pdf: &Path) -> Result<(), ReportError> {
    let err = |reason: String| ReportError::Pdf {
        path: pdf.to_owned(),
        reason,
    };
    let browser = find_browser().ok_or_else(|| {
        err(format!(
            "no headless browser to print with: install Chromium (`apt-get install chromium`) or Google Chrome (one of {} on PATH); the HTML report is written and prints from any browser",
            BROWSERS.join(", ")
        ))
    })?;
    let html = std::fs::canonicalize(html).map_err(|e| err(e.to_string()))?;
    let profile = tempfile_dir().map_err(|e| err(e.to_string()))?;
    let out = std::process::Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-pdf-header-footer",
            // Nothing to fetch: a closed network otherwise refuses its background calls.
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--print-to-pdf={}", pdf.display()))
        .arg(format!("file://{}", html.display()))
        .output()
        .map_err(|e| err(format!("{}: {e}", browser.display())));
    let _ = std::fs::remove_dir_all(&profile);
    let out = out?;
    if !out.status.success() || !pdf.is_file() {
        return Err(err(format!(
            "{} failed ({}): {}",
            browser.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    Ok(())
}

fn tempfile_dir() -> std::io::Result<PathBuf> {
    let d = std::env::temp_dir().join(format!("inclino-report-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ch(id: u32, change: f64, level: Option<u32>) -> ChannelReport {
        ChannelReport {
            id,
            group: None,
            position_m: None,
            thresholds_deg: [None; 3],
            totals: ChannelTotals::default(),
            buckets: Vec::new(),
            last_change_deg: change,
            max_change_deg: change,
            max_level: level,
            availability: 1.0,
            plotted: false,
        }
    }

    #[test]
    fn a_large_site_plots_those_over_alert_then_the_largest_changes() {
        // 30 channels: 7 and 9 reached alert (small changes), 20..=29 the largest changes,
        // 3 has none (NaN).
        let mut cs: Vec<ChannelReport> = (0..30)
            .map(|i| {
                ch(
                    i,
                    if i == 3 { f64::NAN } else { -(i as f64) * 0.01 },
                    Some(u32::from(i == 7 || i == 9)),
                )
            })
            .collect();
        let rule = choose_plotted(&mut cs, 5);
        let plotted: Vec<u32> = cs.iter().filter(|c| c.plotted).map(|c| c.id).collect();
        assert_eq!(plotted, vec![7, 9, 27, 28, 29], "{rule}");
        // At most N channels: all of them.
        let mut few: Vec<ChannelReport> = (0..4).map(|i| ch(i, f64::NAN, None)).collect();
        choose_plotted(&mut few, 5);
        assert!(few.iter().all(|c| c.plotted));
        // Without any change, the lowest ids fill the plots.
        let mut none: Vec<ChannelReport> = (0..10).map(|i| ch(i, f64::NAN, None)).collect();
        choose_plotted(&mut none, 3);
        let plotted: Vec<u32> = none.iter().filter(|c| c.plotted).map(|c| c.id).collect();
        assert_eq!(plotted, vec![0, 1, 2]);
    }

    #[test]
    fn tilt_units_convert_to_degrees_and_back() {
        for u in [AlarmUnit::Deg, AlarmUnit::Arcsec, AlarmUnit::MmPerM] {
            for v in [0.0, 0.5, 2.0, 45.0] {
                let back = u.from_deg(to_deg(u, v));
                assert!((back - v).abs() <= 1e-12 * v.max(1.0), "{u:?} {v} {back}");
            }
        }
        assert!((to_deg(AlarmUnit::Arcsec, 3600.0) - 1.0).abs() < 1e-15);
    }
}
