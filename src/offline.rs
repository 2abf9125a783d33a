//! `inclino process`: the configured stages over a raw samples CSV, writing the results
//! CSV (and the events CSV) whole or not at all.

use std::io::Write;
use std::path::{Path, PathBuf};

use inclino_sdk::{Batch, Columns, EventKind, EventLevel, FLAG_WORDS};

use crate::atomic::AtomicFile;
use crate::pipeline::{Admission, BATCH_SAMPLES, HEALTH_FLAGS, Intake, Pipeline};
use crate::raw_csv::RawCsvReader;
use crate::registry::{Registry, StageBuildError};
use crate::results_csv::{ResultColumns, ResultsWriter};
use crate::site::{Site, SiteError};
use crate::table::TableError;

#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error(transparent)]
    Site(#[from] SiteError),
    #[error(transparent)]
    Input(#[from] TableError),
    #[error("site file {path}: {source}")]
    Stage {
        path: PathBuf,
        source: StageBuildError,
    },
    #[error(
        "{path}:{line}: channel {channel}: t_s {t_s} is not after the channel's previous sample (t_s {previous}); time must increase within a channel"
    )]
    TimeOrder {
        path: PathBuf,
        line: usize,
        channel: u32,
        t_s: f64,
        previous: f64,
    },
    #[error("{0}")]
    Stage2(#[from] inclino_sdk::StageError),
    #[error("{path}: no rows after the header: nothing to process (an export that failed?)")]
    Empty { path: PathBuf },
    #[error("{path}: cannot write: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// What a run saw.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProcessSummary {
    pub samples: u64,
    pub channels_seen: usize,
    /// Count per flag word, in `FLAG_WORDS` order.
    pub flag_counts: Vec<(&'static str, u64)>,
    pub stages: Vec<&'static str>,
    /// Per sensor-health flag (`HEALTH_FLAGS` order): the ids of the channels that had it.
    pub unhealthy: Vec<(&'static str, Vec<u32>)>,
    /// Events raised, per kind (those that occurred), and events that did not fit a batch.
    pub events: Vec<(&'static str, u64)>,
    pub events_dropped: u64,
}

impl std::fmt::Display for ProcessSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "processed {} samples of {} channels through stages: {}",
            self.samples,
            self.channels_seen,
            if self.stages.is_empty() {
                "(none)".to_string()
            } else {
                self.stages.join(" -> ")
            }
        )?;
        for (word, n) in &self.flag_counts {
            writeln!(f, "  {word:<18} {n}")?;
        }
        for (word, ids) in self.unhealthy.iter().filter(|(_, ids)| !ids.is_empty()) {
            let first: Vec<String> = ids.iter().take(10).map(u32::to_string).collect();
            let more = if ids.len() > 10 { ", ..." } else { "" };
            writeln!(
                f,
                "  {word} on {} channel(s): {}{more}",
                ids.len(),
                first.join(", ")
            )?;
        }
        if !self.events.is_empty() || self.events_dropped > 0 {
            let kinds: Vec<String> = self
                .events
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            writeln!(
                f,
                "  events: {} (dropped {})",
                kinds.join(", "),
                self.events_dropped
            )?;
        }
        Ok(())
    }
}

/// Runs `process` for a site file, an input and an output path.
pub fn process_file(
    config: &Path,
    input: &Path,
    output: &Path,
) -> Result<ProcessSummary, ProcessError> {
    process_file_with_events(config, input, output, None)
}

/// `process`, also writing the events to `events` (the events CSV) when given.
pub fn process_file_with_events(
    config: &Path,
    input: &Path,
    output: &Path,
    events: Option<&Path>,
) -> Result<ProcessSummary, ProcessError> {
    let site = Site::load(config)?;
    let registry = Registry::builtin();
    for w in site.warnings(&registry.declarations()) {
        eprintln!("inclino: warning: {w}");
    }
    process_site(&site, &registry, input, output, events)
}

/// Runs `process` for a resolved site with a given registry.
pub(crate) fn process_site(
    site: &Site,
    registry: &Registry,
    input: &Path,
    output: &Path,
    events_path: Option<&Path>,
) -> Result<ProcessSummary, ProcessError> {
    let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
    let mut reader = RawCsvReader::open(input, &ids)?;
    let inputs = reader.inputs();
    let mut pipeline =
        Pipeline::build(site, inputs, registry).map_err(|source| ProcessError::Stage {
            path: site.path.clone(),
            source,
        })?;
    let columns = ResultColumns {
        true_azimuth: site.context.reference.declination_deg.is_some(),
        gyro_azimuth: inputs.gyro,
        uncertainty: pipeline.writes(Columns::Uncertainty),
        movement: pipeline.writes(Columns::Movement),
    };
    let out_error = |source| ProcessError::Output {
        path: output.to_owned(),
        source,
    };
    let file = AtomicFile::create(output).map_err(out_error)?;
    // A raw file's `x_` columns go through unread, at the end of each result row.
    let mut writer =
        ResultsWriter::carrying(file, columns, &reader.carried_names()).map_err(out_error)?;
    let events_error = |source| ProcessError::Output {
        path: events_path.map(Path::to_owned).unwrap_or_default(),
        source,
    };
    let mut events_file = match events_path {
        Some(p) => {
            let mut f = AtomicFile::create(p).map_err(events_error)?;
            f.write_all(crate::events_csv::HEADER.as_bytes())
                .map_err(events_error)?;
            Some(f)
        }
        None => None,
    };
    let mut intake = Intake::new(&site.context, site.gap_factor, inputs);
    let mut batch = Batch::with_capacity(BATCH_SAMPLES);
    let mut summary = ProcessSummary {
        stages: pipeline.stage_names(),
        flag_counts: FLAG_WORDS.iter().map(|(_, w, _)| (*w, 0)).collect(),
        ..Default::default()
    };
    // Per slot: the health flags it had, and whether it had samples.
    let mut had = vec![0u32; ids.len()];
    let mut had_samples = vec![false; ids.len()];
    let mut event_counts = [0u64; EventKind::ALL.len()];
    let mut rows = String::new();
    let mut flush = |batch: &mut Batch,
                     carried: &[String],
                     writer: &mut ResultsWriter<AtomicFile>,
                     events_file: &mut Option<AtomicFile>,
                     summary: &mut ProcessSummary|
     -> Result<(), ProcessError> {
        pipeline.process(batch)?;
        writer
            .write_batch_carrying(batch, carried)
            .map_err(out_error)?;
        for (&bits, &slot) in batch.flags.iter().zip(&batch.slot) {
            for ((flag, _, _), (_, n)) in FLAG_WORDS.iter().zip(summary.flag_counts.iter_mut()) {
                if flag.is_set(bits) {
                    *n += 1;
                }
            }
            had[slot as usize] |= bits;
            had_samples[slot as usize] = true;
        }
        event_rows(batch, &mut rows, &mut event_counts, summary);
        if let Some(f) = events_file {
            f.write_all(rows.as_bytes()).map_err(events_error)?;
        }
        summary.samples += batch.len() as u64;
        batch.clear();
        Ok(())
    };
    let carry = !reader.carried_names().is_empty();
    drive_csv(
        &mut reader,
        input,
        &mut intake,
        &mut batch,
        carry,
        |batch, carried| flush(batch, carried, &mut writer, &mut events_file, &mut summary),
    )?;
    if summary.samples == 0 {
        return Err(ProcessError::Empty {
            path: input.to_owned(),
        });
    }
    let mut file = writer.into_inner();
    file.flush().map_err(out_error)?;
    file.commit().map_err(out_error)?;
    if let Some(mut f) = events_file {
        f.flush().map_err(events_error)?;
        f.commit().map_err(events_error)?;
    }
    summary.channels_seen = had_samples.iter().filter(|s| **s).count();
    summary.unhealthy = unhealthy(&had, &ids);
    summary.events = EventKind::ALL
        .iter()
        .zip(event_counts)
        .filter(|(_, n)| *n > 0)
        .map(|(k, n)| (k.name(), n))
        .collect();
    Ok(summary)
}

/// The batch's events as rows of the events CSV (in `rows`, emptied first), counted by
/// kind; a loss of events said as an event of its own.
fn event_rows(
    batch: &Batch,
    rows: &mut String,
    event_counts: &mut [u64; EventKind::ALL.len()],
    summary: &mut ProcessSummary,
) {
    rows.clear();
    for e in &batch.events {
        if let Some(k) = EventKind::ALL.iter().position(|k| *k == e.kind) {
            event_counts[k] += 1;
        }
        crate::events_csv::push_row(
            rows,
            e.t_s,
            e.seq,
            e.channel,
            e.kind as u32,
            e.level as u32,
            &e.values,
        );
    }
    if batch.events_dropped > 0 {
        // Said in the events too, at the batch where the loss happened.
        let mut values = [f64::NAN; 6];
        values[0] = batch.events_dropped as f64;
        crate::events_csv::push_row(
            rows,
            batch.t_s[0],
            batch.seq[0],
            batch.channel[0],
            EventKind::EventsDropped as u32,
            EventLevel::Warning as u32,
            &values,
        );
        summary.events_dropped += batch.events_dropped;
    }
}

/// Per health flag, the channels that raised it at least once.
fn unhealthy(had: &[u32], ids: &[u32]) -> Vec<(&'static str, Vec<u32>)> {
    HEALTH_FLAGS
        .iter()
        .map(|(flag, word)| {
            let ids_with: Vec<u32> = had
                .iter()
                .zip(ids)
                .filter(|(bits, _)| flag.is_set(**bits))
                .map(|(_, id)| *id)
                .collect();
            (*word, ids_with)
        })
        .collect()
}

/// Takes every sample of a raw CSV through the intake checks into `batch` and hands each
/// full batch (and the last) to `flush`, which processes and empties it. One loop for
/// `process` and `baseline`.
pub fn drive_csv(
    reader: &mut RawCsvReader,
    input: &Path,
    intake: &mut Intake,
    batch: &mut Batch,
    carry: bool,
    mut flush: impl FnMut(&mut Batch, &[String]) -> Result<(), ProcessError>,
) -> Result<(), ProcessError> {
    // With `carry`, each sample's `x_` cells, row-aligned with the batch.
    let mut carried: Vec<String> = Vec::new();
    while let Some(mut sample) = reader.next_sample()? {
        // Rows are numbered per channel, so none is a duplicate; time must advance.
        if let Admission::Take {
            backwards: Some(previous),
            ..
        } = intake.admit(&mut sample, batch)
        {
            return Err(ProcessError::TimeOrder {
                path: input.to_owned(),
                line: reader.line(),
                channel: sample.channel,
                t_s: sample.t_s,
                previous,
            });
        }
        batch.push(&sample);
        if carry {
            let mut cells = String::new();
            reader.push_carried_cells(&mut cells);
            carried.push(cells);
        }
        if batch.len() == BATCH_SAMPLES || batch.events_half_full() {
            flush(batch, &carried)?;
            carried.clear();
        }
    }
    if !batch.is_empty() {
        flush(batch, &carried)?;
    }
    Ok(())
}
