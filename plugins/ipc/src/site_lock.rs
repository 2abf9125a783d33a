//! One publisher of a kind a site: a second `inclino run` on a running site would mix
//! two streams on one service (each sample judged against the other stream's: gaps,
//! restarts and events by the thousand). A process that publishes a site's raw samples
//! or its results holds an advisory lock on a file named after the site and the role in
//! `<iceoryx2 root>/inclino-sites/`; the kernel releases it when the process ends,
//! however it ends, so a killed pipeline blocks nothing. The files held are also the list
//! of the sites running, for a command given a site name nobody publishes.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;

/// What a lock is for: one process of each kind a site.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publishes {
    /// `inclino/<site>/raw` (`run --role publisher` or `all`, `replay`).
    Raw,
    /// `inclino/<site>/orientation` and `/events` (`run --role pipeline` or `all`).
    Results,
}

impl Publishes {
    fn suffix(self) -> &'static str {
        match self {
            Publishes::Raw => "raw",
            Publishes::Results => "results",
        }
    }

    fn words(self) -> &'static str {
        match self {
            Publishes::Raw => "raw samples",
            Publishes::Results => "results",
        }
    }
}

/// Why the lock was not taken.
#[derive(Debug, thiserror::Error)]
pub enum SiteLockError {
    #[error(
        "site `{site}` is already running: another process ({holder}) publishes its {what}; \
         two would mix their streams. Stop it first, or give this site another `name` \
         (lock {path})"
    )]
    Held {
        site: String,
        what: &'static str,
        holder: String,
        path: PathBuf,
    },
    #[error("{path}: cannot take the site lock: {reason}")]
    Io { path: PathBuf, reason: String },
}

/// A held site lock; released on drop or when the process ends.
#[derive(Debug)]
pub struct SiteLock {
    _file: File,
}

/// The folder of the lock files.
pub fn lock_dir() -> PathBuf {
    let config = Config::default();
    PathBuf::from(config.global.root_path().to_string()).join("inclino-sites")
}

fn lock_path(dir: &Path, site: &str, what: Publishes) -> PathBuf {
    // A site name is an iceoryx2 service-name part; '/' cannot be in a file name.
    dir.join(format!(
        "{}.{}.lock",
        site.replace('/', "%2F"),
        what.suffix()
    ))
}

/// Takes the lock for publishing `what` on `site`, or says who holds it.
pub fn lock_site(site: &str, what: Publishes) -> Result<SiteLock, SiteLockError> {
    let dir = lock_dir();
    let path = lock_path(&dir, site, what);
    let io = |e: std::io::Error| SiteLockError::Io {
        path: path.clone(),
        reason: match crate::access::foreign_owner(&dir) {
            Some(owner) => format!(
                "{e}: {} belongs to user id {owner}, and inclino's shared memory is owner-only: \
                 run as the user that runs the site",
                dir.display()
            ),
            // The folder cannot even be looked at: another user's, owner-only.
            None if e.kind() == std::io::ErrorKind::PermissionDenied => format!(
                "{e}: {} belongs to another user, and inclino's shared memory is owner-only: \
                 run as the user that runs the site",
                dir.display()
            ),
            None => e.to_string(),
        },
    };
    // Owner-only, as everything inclino keeps in the iceoryx2 root (crate::access).
    {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&dir)
            .map_err(io)?;
        // Made by an older inclino with the default mode: ours, so tightened.
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    }
    let mut file = {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .open(&path)
            .map_err(io)?
    };
    if file.try_lock().is_err() {
        let mut holder = String::new();
        let _ = file.read_to_string(&mut holder);
        let holder = match holder.trim() {
            "" => "pid unknown".to_string(),
            pid => format!("pid {pid}"),
        };
        return Err(SiteLockError::Held {
            site: site.to_string(),
            what: what.words(),
            holder,
            path,
        });
    }
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    Ok(SiteLock { _file: file })
}

/// The sites whose raw samples or results some process publishes now, sorted.
pub fn running_sites() -> Vec<String> {
    let Ok(entries) = std::fs::read_dir(lock_dir()) else {
        return Vec::new();
    };
    let mut sites: Vec<String> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let stem = name
                .strip_suffix(".raw.lock")
                .or_else(|| name.strip_suffix(".results.lock"))?
                .replace("%2F", "/");
            let file = File::open(e.path()).ok()?;
            // Held by someone: our shared try fails against their exclusive lock.
            file.try_lock_shared().is_err().then_some(stem)
        })
        .collect();
    sites.sort();
    sites.dedup();
    sites
}

/// `site` is running (its raw samples or results are published by some process).
pub fn is_running(site: &str) -> bool {
    running_sites().iter().any(|s| s == site)
}

/// Whether some process publishes `what` on `site` now.
pub fn is_published(site: &str, what: Publishes) -> bool {
    File::open(lock_path(&lock_dir(), site, what)).is_ok_and(|f| f.try_lock_shared().is_err())
}

/// For a command that attaches to `site` and needs `what` published there: a warning
/// when nobody publishes it (a mistyped name waits for ever, or ends with nothing),
/// naming the sites that do run.
pub fn not_running_warning(site: &str, what: Publishes) -> Option<String> {
    if is_published(site, what) {
        return None;
    }
    let running = running_sites();
    let list = if running.is_empty() {
        "no site is running now".to_string()
    } else {
        format!(
            "running now: {}",
            running
                .iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Some(format!(
        "no process publishes the {} of site `{site}` ({list}); waiting for it. Is the name right?",
        what.words()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_and_the_first_released_on_drop() {
        let site = format!("unit-lock-{}", std::process::id());
        let first = lock_site(&site, Publishes::Raw).expect("first lock");
        assert!(is_running(&site));
        // flock locks belong to the open file description: a second open in the same
        // process conflicts too.
        let e = lock_site(&site, Publishes::Raw).unwrap_err().to_string();
        assert!(e.contains("already running"), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        // Another kind on the same site is free.
        let results = lock_site(&site, Publishes::Results).expect("results lock");
        drop(first);
        drop(results);
        assert!(!is_running(&site));
        lock_site(&site, Publishes::Raw).expect("lock again after release");
    }
}
