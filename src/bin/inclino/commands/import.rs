//! `inclino import`: a raw samples CSV or a Campbell Scientific TOA5 file into the Arrow
//! archive that `record` writes, so that `replay` takes either.

use std::path::PathBuf;

use inclino_ipc::RawSample;

use inclino::archive::{ArchiveError, ArchiveWriter, Rotation};
use inclino::convert::raw_sample;
use inclino::raw_csv::RawCsvReader;
use inclino::table::TableError;
use inclino::toa5::{Toa5Reader, parse_mapping};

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
    #[error(
        "{path}:{line}: channel {channel}: t_s {t_s} is not after the channel's previous sample (t_s {previous}); time must increase within a channel (as `inclino process` requires); nothing was imported"
    )]
    TimeOrder {
        path: PathBuf,
        line: usize,
        channel: u32,
        t_s: f64,
        previous: f64,
    },
    #[error(
        "{input}: this file was already imported into {archive} ({when}); importing it again would duplicate its samples. Import into another folder, or remove the archive's files to start again"
    )]
    AlreadyImported {
        input: PathBuf,
        archive: PathBuf,
        when: String,
    },
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
}

/// FNV-1a, 64 bits, of a file's content: the same file under another name is the same.
fn fingerprint(path: &std::path::Path) -> Result<(u64, u64), ImportError> {
    use std::io::Read;
    let io = |e: std::io::Error| ImportError::Io {
        path: path.to_owned(),
        reason: e.to_string(),
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut len = 0u64;
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(io)?;
        if n == 0 {
            break;
        }
        len += n as u64;
        for b in &buf[..n] {
            hash = (hash ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    Ok((hash, len))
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
    let (hash, len) = fingerprint(&o.input)?;
    let key = format!("{hash:016x}\t{len}\t");
    let list = o.output.join(inclino::archive::IMPORTED_LIST);
    if let Ok(text) = std::fs::read_to_string(&list)
        && let Some(entry) = text.lines().find(|l| l.starts_with(&key))
    {
        return Err(ImportError::AlreadyImported {
            input: o.input.clone(),
            archive: o.output.clone(),
            when: format!("as {}", &entry[key.len()..]),
        });
    }
    type Next = Box<dyn FnMut() -> Result<Option<(RawSample, usize)>, TableError>>;
    let mut next: Next = match o.format {
        ImportFormat::Csv => {
            if o.map.is_some() {
                return Err(ImportError::Option(
                    "--map is for TOA5 files; a raw samples CSV has our column names".into(),
                ));
            }
            let mut reader = RawCsvReader::open_any(&o.input)?;
            Box::new(move || {
                Ok(reader
                    .next_sample()?
                    .map(|s| (raw_sample(&s), reader.line())))
            })
        }
        ImportFormat::Toa5 => {
            let mapping =
                parse_mapping(o.map.as_deref().unwrap_or("")).map_err(ImportError::Option)?;
            let mut reader = Toa5Reader::open(&o.input, &mapping, o.channel)?;
            Box::new(move || Ok(reader.next_sample()?.map(|s| (s, reader.line()))))
        }
    };
    let existed = o.output.exists();
    let mut archive = ArchiveWriter::create(&o.output, o.rotation)?;
    // A bad row stops the import, and what it wrote is removed: nothing is left behind,
    // not even the folder when it made it.
    let mut previous: std::collections::HashMap<u32, f64> = Default::default();
    let written = (|| -> Result<(), ImportError> {
        while let Some((s, line)) = next()? {
            if let Some(&before) = previous.get(&s.channel)
                && s.t_s.partial_cmp(&before) != Some(std::cmp::Ordering::Greater)
            {
                return Err(ImportError::TimeOrder {
                    path: o.input.clone(),
                    line,
                    channel: s.channel,
                    t_s: s.t_s,
                    previous: before,
                });
            }
            previous.insert(s.channel, s.t_s);
            archive.push(&s)?;
        }
        Ok(())
    })();
    if let Err(e) = written {
        archive.abandon();
        if !existed {
            let _ = std::fs::remove_dir(&o.output);
        }
        return Err(e);
    }
    let summary = archive.finish()?;
    {
        use std::io::Write;
        let io = |e: std::io::Error| ImportError::Io {
            path: list.clone(),
            reason: format!("cannot note the import: {e}"),
        };
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&list)
            .map_err(io)?;
        writeln!(f, "{key}{}", o.input.display()).map_err(io)?;
    }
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
