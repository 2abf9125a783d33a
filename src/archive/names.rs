//! The archive's file names, made and read in one place:
//! `raw-<index>-<first t_s>.arrow`, and `.arrow.partial` while the file is open.

use std::path::{Path, PathBuf};

/// What a raw archive file's name says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FileName {
    /// Rises by one a file, from 0, across the writers of a folder.
    pub index: u64,
    /// The first row's time, as the name holds it (milliseconds, or 7 significant digits
    /// for an odd clock).
    pub first_t_s: f64,
    /// Still open, or left open by a writer that stopped (`seal` completes it).
    pub partial: bool,
}

impl FileName {
    /// The name of a closed file.
    pub fn format(index: u64, first_t_s: f64) -> String {
        format!("raw-{index:06}-{}.arrow", name_time(first_t_s))
    }

    /// `None` for a name that is not an archive file's (other files may share the folder).
    pub fn parse(name: &str) -> Option<Self> {
        let (stem, partial) = match name.strip_suffix(".arrow.partial") {
            Some(stem) => (stem, true),
            None => (name.strip_suffix(".arrow")?, false),
        };
        let (index, first_t_s) = stem.strip_prefix("raw-")?.split_once('-')?;
        Some(Self {
            index: index.parse().ok()?,
            first_t_s: first_t_s.parse().ok()?,
            partial,
        })
    }
}

/// The archive files in `dir`, in index order, one per index: a file being closed has
/// both names for an instant, and the closed one is kept. A folder that does not exist
/// holds none (a recorder may start after its reader).
pub fn list(dir: &Path) -> std::io::Result<Vec<(FileName, PathBuf)>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e),
    };
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry?;
        if let Some(name) = FileName::parse(&entry.file_name().to_string_lossy()) {
            files.push((name, entry.path()));
        }
    }
    files.sort_by(|a, b| {
        a.0.index
            .cmp(&b.0.index)
            .then(a.0.partial.cmp(&b.0.partial))
    });
    files.dedup_by_key(|f| f.0.index);
    Ok(files)
}

/// The first row's time as a file name part: milliseconds where that is short, else
/// scientific notation (a corrupt or odd clock of 1e200 s must not make a name longer than
/// the file system allows; found by the archive property test). Both read back as f64.
fn name_time(t_s: f64) -> String {
    if t_s.abs() < 1e15 {
        format!("{t_s:.3}")
    } else {
        format!("{t_s:.6e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_name_times_are_short_and_read_back() {
        assert_eq!(name_time(1_797_120_001.25), "1797120001.250");
        assert_eq!(name_time(-0.5), "-0.500");
        for t in [-3.1e213, 1e15, f64::MAX, f64::INFINITY, f64::NAN] {
            let n = name_time(t);
            assert!(n.len() <= 16, "{t}: {n}");
            let back: f64 = n.parse().unwrap();
            assert!(
                back == t || (back - t).abs() <= 1e-6 * t.abs() || t.is_nan() && back.is_nan(),
                "{t}: {n}"
            );
        }
    }

    #[test]
    fn names_round_trip_and_strangers_are_ignored() {
        let name = FileName::format(12, 1_797_120_001.25);
        assert_eq!(name, "raw-000012-1797120001.250.arrow");
        assert_eq!(
            FileName::parse(&name),
            Some(FileName {
                index: 12,
                first_t_s: 1_797_120_001.25,
                partial: false
            })
        );
        let partial = FileName::parse(&format!("{name}.partial")).unwrap();
        assert!(partial.partial);
        assert_eq!(
            FileName::parse("raw-000001--0.500.arrow")
                .unwrap()
                .first_t_s,
            -0.5
        );
        for stranger in [
            "raw-x-1.arrow",
            "raw-000001.arrow",
            "raw-000001-1.0.arrow.bak",
            "results-000001-1.0.arrow",
            ".reserve",
            "raw-000001-abc.arrow",
        ] {
            assert_eq!(FileName::parse(stranger), None, "{stranger}");
        }
    }

    #[test]
    fn a_file_with_both_names_is_listed_once_as_closed() {
        let dir = tempfile::tempdir().unwrap();
        let closed = FileName::format(1, 2.0);
        for n in [
            FileName::format(0, 1.0),
            closed.clone(),
            format!("{closed}.partial"),
            format!("{}.partial", FileName::format(2, 3.0)),
            "notes.txt".to_string(),
        ] {
            std::fs::write(dir.path().join(n), b"").unwrap();
        }
        let files = list(dir.path()).unwrap();
        let got: Vec<(u64, bool)> = files.iter().map(|(n, _)| (n.index, n.partial)).collect();
        assert_eq!(got, vec![(0, false), (1, false), (2, true)]);
        assert!(list(&dir.path().join("none")).unwrap().is_empty());
    }
}
