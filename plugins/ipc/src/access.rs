//! Who may touch a site's shared memory: only the user that runs it. iceoryx2 creates its
//! data segments and folders owner-only (`rw-------`, `rwxr-x---`); the one exception is
//! its 16-byte global node-management segment, created `rw-rw-rw-`, which another user
//! could write into. This closes that, and says when the folder belongs to someone else.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;

use iceoryx2::config::Config;

/// This process's real user id (from /proc: std has no getuid, and no `unsafe` for it).
pub fn current_uid() -> Option<u32> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find(|l| l.starts_with("Uid:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// The owner of `path` when it exists and is not this user.
pub fn foreign_owner(path: &Path) -> Option<u32> {
    let owner = std::fs::metadata(path).ok()?.uid();
    (Some(owner) != current_uid()).then_some(owner)
}

/// The folder iceoryx2's shared-memory segments live in.
const SHM_DIR: &str = "/dev/shm";

/// Makes this user's iceoryx2 segments owner-only (today: the global management segment
/// iceoryx2 creates world-writable), and returns a warning for every segment of this
/// iceoryx2 prefix that another user could write (one it does not own).
pub fn harden_shared_memory(config: &Config) -> Vec<String> {
    let prefix = config.global.prefix.to_string();
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let me = current_uid();
    let mut warnings = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with(&prefix) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o022 == 0 {
            continue;
        }
        if Some(meta.uid()) == me {
            let _ = std::fs::set_permissions(
                entry.path(),
                std::fs::Permissions::from_mode(mode & !0o077),
            );
        } else {
            warnings.push(format!(
                "{}/{name} belongs to user id {} and others may write it ({mode:o}): another user's iceoryx2 shares this machine's prefix `{prefix}`",
                SHM_DIR,
                meta.uid()
            ));
        }
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uid_is_read() {
        assert!(current_uid().is_some());
    }

    #[test]
    fn own_files_are_not_foreign() {
        let dir = std::env::temp_dir().join(format!("inclino-access-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(foreign_owner(&dir), None);
        assert_eq!(foreign_owner(&dir.join("absent")), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
