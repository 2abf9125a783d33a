//! `inclino import`: a raw samples CSV or a Campbell Scientific TOA5 file into the Arrow
//! archive that `record` writes, so that `replay` takes either.

use std::path::PathBuf;

use inclino_ipc::RawSample;

use crate::archive::{ArchiveError, ArchiveWriter, Rotation};
use crate::live::convert::raw_sample;
use crate::raw_csv::RawCsvReader;
use crate::table::TableError;
use crate::toa5::{Toa5Reader, parse_mapping};

/// Which kind of file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImportFormat {
    /// The raw samples CSV of `inclino process`.
    Csv,
    /// Campbell Scientific TOA5.
    Toa5,
}

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Input(#[from] TableError),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error("{0}")]
    Option(String),
}

#[derive(Debug, Clone)]
pub struct ImportOptions {
    pub input: PathBuf,
    pub output: PathBuf,
    pub format: ImportFormat,
    pub map: Option<String>,
    pub channel: u32,
    pub rotation: Rotation,
}

pub fn import(o: &ImportOptions) -> Result<String, ImportError> {
    let mut next: Box<dyn FnMut() -> Result<Option<RawSample>, TableError>> = match o.format {
        ImportFormat::Csv => {
            if o.map.is_some() {
                return Err(ImportError::Option(
                    "--map is for TOA5 files; a raw samples CSV has our column names".into(),
                ));
            }
            let mut reader = RawCsvReader::open_any(&o.input)?;
            Box::new(move || Ok(reader.next_sample()?.map(|s| raw_sample(&s))))
        }
        ImportFormat::Toa5 => {
            let mapping =
                parse_mapping(o.map.as_deref().unwrap_or("")).map_err(ImportError::Option)?;
            let mut reader = Toa5Reader::open(&o.input, &mapping, o.channel)?;
            Box::new(move || reader.next_sample())
        }
    };
    let mut archive = ArchiveWriter::create(&o.output, o.rotation)?;
    // A bad row stops the import, and what it wrote is removed: nothing is left behind.
    let written = (|| -> Result<(), ImportError> {
        while let Some(s) = next()? {
            archive.push(&s)?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        archive.abandon();
        return Err(e);
    }
    let summary = archive.finish()?;
    let mut text = format!(
        "imported {} samples from {} into {} file(s)\n",
        summary.samples,
        o.input.display(),
        summary.files.len()
    );
    for f in &summary.files {
        text.push_str(&format!("  {}\n", f.display()));
    }
    Ok(text)
}
