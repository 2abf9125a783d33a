//! `inclino process`: the configured stages over a raw samples CSV, writing the results
//! CSV whole or not at all.

use std::io::Write;
use std::path::{Path, PathBuf};

use inclino_sdk::{Batch, FLAG_WORDS};

use crate::atomic::AtomicFile;
use crate::pipeline::{GapDetector, Pipeline};
use crate::raw_csv::RawCsvReader;
use crate::registry::{Registry, StageBuildError};
use crate::results_csv::{ResultColumns, ResultsWriter};
use crate::site::{Site, SiteError};
use crate::table::TableError;

/// Samples per batch: large enough to amortise the per-batch work, small enough to stay in
/// cache.
pub const BATCH_SAMPLES: usize = 4096;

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
        Ok(())
    }
}

/// Runs `process` for a site file, an input and an output path.
pub fn process_file(
    config: &Path,
    input: &Path,
    output: &Path,
) -> Result<ProcessSummary, ProcessError> {
    let site = Site::load(config)?;
    process_site(&site, &Registry::builtin(), input, output)
}

/// Runs `process` for a resolved site with a given registry.
pub fn process_site(
    site: &Site,
    registry: &Registry,
    input: &Path,
    output: &Path,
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
        uncertainty: pipeline
            .stage_names()
            .contains(&<inclino_uncertainty::UncertaintyStage as inclino_sdk::StagePlugin>::TYPE),
    };
    let out_error = |source| ProcessError::Output {
        path: output.to_owned(),
        source,
    };
    let file = AtomicFile::create(output).map_err(out_error)?;
    let mut writer = ResultsWriter::new(file, columns).map_err(out_error)?;
    let mut gaps = GapDetector::new(ids.len(), site.gap_factor);
    let mut batch = Batch::with_capacity(BATCH_SAMPLES);
    let mut summary = ProcessSummary {
        stages: pipeline.stage_names(),
        flag_counts: FLAG_WORDS.iter().map(|(_, w, _)| (*w, 0)).collect(),
        ..Default::default()
    };
    let mut seen = vec![false; ids.len()];
    let mut flush = |batch: &mut Batch,
                     writer: &mut ResultsWriter<AtomicFile>,
                     summary: &mut ProcessSummary|
     -> Result<(), ProcessError> {
        pipeline.process(batch)?;
        writer.write_batch(batch).map_err(out_error)?;
        for &bits in &batch.flags {
            for ((flag, _, _), (_, n)) in FLAG_WORDS.iter().zip(summary.flag_counts.iter_mut()) {
                if flag.is_set(bits) {
                    *n += 1;
                }
            }
        }
        summary.samples += batch.len() as u64;
        batch.clear();
        Ok(())
    };
    while let Some(mut sample) = reader.next_sample()? {
        let slot = sample.slot as usize;
        seen[slot] = true;
        sample.flags |= gaps
            .observe(slot, sample.t_s)
            .map_err(|e| ProcessError::TimeOrder {
                path: input.to_owned(),
                line: reader.line(),
                channel: sample.channel,
                t_s: sample.t_s,
                previous: e.previous_t_s,
            })?;
        batch.push(&sample);
        if batch.len() == BATCH_SAMPLES {
            flush(&mut batch, &mut writer, &mut summary)?;
        }
    }
    if !batch.is_empty() {
        flush(&mut batch, &mut writer, &mut summary)?;
    }
    let mut file = writer.into_inner();
    file.flush().map_err(out_error)?;
    file.commit().map_err(out_error)?;
    summary.channels_seen = seen.iter().filter(|s| **s).count();
    Ok(summary)
}
