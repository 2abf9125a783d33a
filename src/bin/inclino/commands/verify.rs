//! `inclino verify --archive DIR`: every file of a results archive read whole and checked
//! (its schema and each row group's CRC-32), or every file of a raw archive read message
//! by message (its structure: lengths, markers, schema, footer; and each record batch's
//! CRC-32, in files written since the batch checks). Exit status 1 when any file fails,
//! naming it and why.

use std::path::Path;

pub fn verify(dir: &Path) -> Result<String, String> {
    let results =
        inclino::results_archive::list_files(dir, None, None).map_err(|e| e.to_string())?;
    let raw = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: cannot list: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("raw-"))
        });
    let mut raw: Vec<_> = raw.collect();
    raw.sort();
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
    for f in &raw {
        let name = f
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        if name.ends_with(".partial") {
            text.push_str(&format!(
                "  not closed {} (a recorder writes it, or the next one seals it)\n",
                f.display()
            ));
            continue;
        }
        if !name.ends_with(".arrow") {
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
        return Err(format!(
            "{}: no archive files (raw-*.arrow, or <day>/results-*.parquet)",
            dir.display()
        ));
    }
    if !bad.is_empty() {
        print!("{text}");
        return Err(format!(
            "{} of {} file(s) fail: {}",
            bad.len(),
            bad.len() + good,
            bad.join("; ")
        ));
    }
    Ok(format!(
        "verified {good} file(s), {rows} rows, in {}\n{text}",
        dir.display()
    ))
}
