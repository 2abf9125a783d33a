//! `inclino verify --archive DIR`: every file of a results archive read whole and checked
//! (its schema and each row group's CRC-32), or every file of a raw archive read message
//! by message (its structure: lengths, markers, schema, footer; and each record batch's
//! CRC-32, in files written since the batch checks). Exit status 1 when any file fails,
//! naming it and why.

use std::path::{Path, PathBuf};

/// Why an archive did not verify.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    #[error(transparent)]
    Results(#[from] inclino::results_archive::ReadError),
    #[error("{dir}: cannot list: {source}")]
    Listing {
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("{dir}: no archive files (raw-*.arrow, or <day>/results-*.parquet)")]
    Empty { dir: PathBuf },
    /// Each failing file's reason, in the order read.
    #[error("{} of {} file(s) fail: {}", .failed.len(), .failed.len() + .good, .failed.join("; "))]
    Failed { failed: Vec<String>, good: usize },
}

pub fn verify(dir: &Path) -> Result<String, VerifyError> {
    let results = inclino::results_archive::list_files(dir, None, None)?;
    // Closed and partial raw files alike, in index order.
    let raw = inclino::archive::list_files(dir).map_err(|source| VerifyError::Listing {
        dir: dir.to_owned(),
        source,
    })?;
    let mut text = String::new();
    let (mut good, mut bad, mut rows) = (0usize, Vec::new(), 0u64);
    for f in results.results.iter().chain(&results.events) {
        match inclino::results_archive::verify_file(f) {
            Ok(n) => {
                good += 1;
                rows += n;
                text.push_str(&format!(
                    "  ok {} ({n} rows, every row group's CRC-32 checked)\n",
                    f.display()
                ));
            }
            Err(e) => bad.push(e.to_string()),
        }
    }
    for f in &results.unfinished {
        text.push_str(&format!(
            "  not closed {} (a recorder writes it, or the next one converts it)\n",
            f.display()
        ));
    }
    for (name, f) in &raw {
        if name.partial {
            text.push_str(&format!(
                "  not closed {} (a recorder writes it, or the next one seals it)\n",
                f.display()
            ));
            continue;
        }
        let read = || -> Result<(u64, bool), inclino::archive::ArchiveError> {
            let mut r = inclino::archive::ArchiveReader::open(f)?;
            let mut samples = Vec::new();
            while r.next_batch(&mut samples)? {}
            Ok((samples.len() as u64, r.checked()))
        };
        match read() {
            Ok((n, checked)) => {
                good += 1;
                rows += n;
                text.push_str(&format!(
                    "  ok {} ({n} samples, {})\n",
                    f.display(),
                    if checked {
                        "every record batch's CRC-32 checked"
                    } else {
                        "structure checked: written before the batch checks, it has none"
                    }
                ));
            }
            Err(e) => bad.push(e.to_string()),
        }
    }
    if good == 0 && bad.is_empty() {
        return Err(VerifyError::Empty {
            dir: dir.to_owned(),
        });
    }
    if !bad.is_empty() {
        print!("{text}");
        return Err(VerifyError::Failed { failed: bad, good });
    }
    Ok(format!(
        "verified {good} file(s), {rows} rows, in {}\n{text}",
        dir.display()
    ))
}
