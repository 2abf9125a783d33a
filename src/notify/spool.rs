//! The notifier's persistent spool (docs/notifications.md, "The spool"): every
//! notification is a file written whole (synced, renamed into place, the folder synced)
//! before the notifier counts it taken; each target's cursor says how far it has
//! delivered, in order; `state.json` is the alarm state folded from the entries, so a
//! restart repeats the right action alarms and drops what it already took.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use inclino_sdk::{AlarmLevel, EventKind};
use serde::{Deserialize, Serialize};

use super::body::Notification;

/// Where a notification came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Origin {
    /// An event on the site's events service.
    Event,
    /// The acknowledgement journal (an ack whose event this notifier did not see).
    Journal,
    /// A repeat of an unacknowledged action alarm.
    Repeat,
}

/// One spooled notification.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    pub id: u64,
    /// What identifies its event if it comes again (`body::dedupe_key`).
    pub dedupe: String,
    pub origin: Origin,
    pub body: Notification,
}

/// An action alarm not yet acknowledged: repeated until acknowledged or lowered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionAlarm {
    /// The notification that raised it (repeat 0).
    pub body: Notification,
    pub repeats: u32,
    pub last_sent_unix_s: f64,
}

/// The state of the notifications taken up to entry `last_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    pub last_id: u64,
    /// The highest acknowledgement number taken.
    pub max_ack: u64,
    /// By `channel/quantity`.
    pub action: BTreeMap<String, ActionAlarm>,
}

fn rule(b: &Notification) -> String {
    format!("{}/{}", b.channel, b.quantity.as_deref().unwrap_or("-"))
}

impl State {
    /// Takes one entry into the state.
    pub fn apply(&mut self, e: &Entry) {
        self.last_id = self.last_id.max(e.id);
        let b = &e.body;
        let level = b.level.as_deref().and_then(AlarmLevel::from_name);
        match EventKind::from_u32(b.kind_code) {
            Some(EventKind::AlarmRaised | EventKind::AlarmLevelChanged) => {
                if e.origin == Origin::Repeat {
                    if let Some(a) = self.action.get_mut(&rule(b)) {
                        a.repeats = a.repeats.max(b.repeat);
                        a.last_sent_unix_s = b.taken_unix_s;
                    }
                } else if level == Some(AlarmLevel::Action) {
                    self.action.insert(
                        rule(b),
                        ActionAlarm {
                            body: b.clone(),
                            repeats: 0,
                            last_sent_unix_s: b.taken_unix_s,
                        },
                    );
                } else {
                    self.action.remove(&rule(b));
                }
            }
            Some(EventKind::AlarmCleared) => {
                self.action.remove(&rule(b));
            }
            Some(EventKind::AlarmAcknowledged) => {
                if let Some(a) = &b.ack {
                    self.max_ack = self.max_ack.max(a.number);
                }
                if level == Some(AlarmLevel::Action) {
                    self.action.retain(|_, a| a.body.channel != b.channel);
                }
            }
            _ => {}
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SpoolError {
    #[error("spool {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("spool {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(
        "spool {path} is in use by another notifier (one notifier a spool; give this one its own `spool`)"
    )]
    Locked { path: PathBuf },
}

/// What a spool held when opened.
#[derive(Debug)]
pub struct Recovered {
    pub state: State,
    /// Entries kept, by id.
    pub entries: Vec<Entry>,
    /// Per target: every entry up to this id is finished.
    pub cursors: Vec<u64>,
}

/// An open spool; held by one notifier at a time (a lock on `LOCK`).
#[derive(Debug)]
pub(crate) struct Spool {
    dir: PathBuf,
    entries: PathBuf,
    failed: PathBuf,
    targets: Vec<&'static str>,
    _lock: File,
}

fn io_at(path: &Path) -> impl Fn(std::io::Error) -> SpoolError + '_ {
    move |source| SpoolError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Syncs a folder, so a rename in it survives a power cut, not only a kill.
fn sync_dir(dir: &Path) -> std::io::Result<()> {
    File::open(dir)?.sync_all()
}

fn entry_name(id: u64) -> String {
    format!("{id:020}.json")
}

impl Spool {
    /// Opens (or creates) the spool for these targets and reads what it holds.
    pub fn open(dir: &Path, targets: &[&'static str]) -> Result<(Spool, Recovered), SpoolError> {
        let entries = dir.join("entries");
        let failed = dir.join("failed");
        for d in [dir, &entries, &failed] {
            std::fs::create_dir_all(d).map_err(io_at(d))?;
        }
        let lock_path = dir.join("LOCK");
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(io_at(&lock_path))?;
        if lock.try_lock().is_err() {
            return Err(SpoolError::Locked {
                path: dir.to_owned(),
            });
        }
        let spool = Spool {
            dir: dir.to_owned(),
            entries,
            failed,
            targets: targets.to_vec(),
            _lock: lock,
        };
        let recovered = spool.recover()?;
        Ok((spool, recovered))
    }

    fn recover(&self) -> Result<Recovered, SpoolError> {
        let invalid = |path: &Path, message: String| SpoolError::Invalid {
            path: path.to_owned(),
            message,
        };
        let state_path = self.dir.join("state.json");
        let mut state = match std::fs::read_to_string(&state_path) {
            Ok(t) => serde_json::from_str(&t).map_err(|e| invalid(&state_path, e.to_string()))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => State::default(),
            Err(e) => return Err(io_at(&state_path)(e)),
        };
        let mut entries = Vec::new();
        let list = std::fs::read_dir(&self.entries).map_err(io_at(&self.entries))?;
        for item in list {
            let item = item.map_err(io_at(&self.entries))?;
            let path = item.path();
            let name = item.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.contains(".partial-") {
                // Written by a notifier killed before the rename: never taken.
                let _ = std::fs::remove_file(&path);
                continue;
            }
            if !name.ends_with(".json") {
                continue;
            }
            let text = std::fs::read_to_string(&path).map_err(io_at(&path))?;
            let e: Entry =
                serde_json::from_str(&text).map_err(|e| invalid(&path, e.to_string()))?;
            entries.push(e);
        }
        entries.sort_by_key(|e| e.id);
        let checkpointed = state.last_id;
        for e in entries.iter().filter(|e| e.id > checkpointed) {
            state.apply(e);
        }
        let mut cursors = Vec::new();
        for t in &self.targets {
            let path = self.cursor_path(t);
            let c = match std::fs::read_to_string(&path) {
                Ok(t) => t
                    .trim()
                    .parse::<u64>()
                    .map_err(|e| invalid(&path, format!("not a number: {e}")))?,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => 0,
                Err(e) => return Err(io_at(&path)(e)),
            };
            cursors.push(c);
        }
        Ok(Recovered {
            state,
            entries,
            cursors,
        })
    }

    fn cursor_path(&self, target: &str) -> PathBuf {
        self.dir.join(format!("{target}.cursor"))
    }

    /// Writes an entry whole and durably.
    pub fn put(&self, entry: &Entry) -> Result<(), SpoolError> {
        let path = self.entries.join(entry_name(entry.id));
        let text =
            serde_json::to_vec_pretty(entry).map_err(|e| io_at(&path)(std::io::Error::other(e)))?;
        crate::atomic::write_atomic(&path, &text).map_err(io_at(&path))?;
        sync_dir(&self.entries).map_err(io_at(&self.entries))
    }

    pub fn read(&self, id: u64) -> Result<Entry, SpoolError> {
        let path = self.entries.join(entry_name(id));
        let text = std::fs::read_to_string(&path).map_err(io_at(&path))?;
        serde_json::from_str(&text).map_err(|e| SpoolError::Invalid {
            path: path.clone(),
            message: e.to_string(),
        })
    }

    /// Target `t` has finished every entry up to `id`.
    pub(crate) fn set_cursor(&self, t: usize, id: u64) -> Result<(), SpoolError> {
        let path = self.cursor_path(self.targets[t]);
        crate::atomic::write_atomic(&path, format!("{id}\n").as_bytes()).map_err(io_at(&path))?;
        sync_dir(&self.dir).map_err(io_at(&self.dir))
    }

    /// Keeps a copy of a notification target `t` gave up on, with why.
    pub fn fail(&self, t: usize, entry: &Entry, why: &str) -> Result<(), SpoolError> {
        let path = self
            .failed
            .join(format!("{}-{}", self.targets[t], entry_name(entry.id)));
        let record = serde_json::json!({ "reason": why, "entry": entry });
        crate::atomic::write_atomic(&path, record.to_string().as_bytes()).map_err(io_at(&path))
    }

    /// Saves the state and removes entries every target has finished that the state
    /// holds, but the newest `keep` (they say which events were taken already).
    pub fn checkpoint(&self, state: &State, finished: u64, keep: usize) -> Result<(), SpoolError> {
        let path = self.dir.join("state.json");
        let text = serde_json::to_vec(state).map_err(|e| io_at(&path)(std::io::Error::other(e)))?;
        crate::atomic::write_atomic(&path, &text).map_err(io_at(&path))?;
        sync_dir(&self.dir).map_err(io_at(&self.dir))?;
        let limit = finished.min(state.last_id).saturating_sub(keep as u64);
        let list = std::fs::read_dir(&self.entries).map_err(io_at(&self.entries))?;
        for item in list.flatten() {
            let name = item.file_name().to_string_lossy().into_owned();
            if let Some(id) = name
                .strip_suffix(".json")
                .and_then(|n| n.parse::<u64>().ok())
                && id <= limit
            {
                let _ = std::fs::remove_file(item.path());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::notify::body::Notification;
    use inclino_ipc::EventSample;

    fn entry(id: u64, kind: EventKind, channel: u32, level: f64, origin: Origin) -> Entry {
        let e = EventSample {
            t_s: id as f64,
            seq: id,
            channel,
            kind: kind as u32,
            level: 2,
            reserved: 0,
            values: [level, id as f64, 1.0, 1.0, 1.0, 3.0],
        };
        let body = Notification::from_event("s", &e, None, 100.0 + id as f64);
        Entry {
            id,
            dedupe: crate::notify::body::dedupe_key(&e),
            origin,
            body,
        }
    }

    #[test]
    fn the_spool_survives_reopening_and_a_partial_file_is_not_taken() {
        let dir = tempfile::tempdir().unwrap();
        let (spool, rec) = Spool::open(dir.path(), &["webhook"]).unwrap();
        assert!(rec.entries.is_empty());
        assert!(matches!(
            Spool::open(dir.path(), &["webhook"]),
            Err(SpoolError::Locked { .. })
        ));
        for id in 1..=3 {
            spool
                .put(&entry(
                    id,
                    EventKind::AlarmRaised,
                    id as u32,
                    3.0,
                    Origin::Event,
                ))
                .unwrap();
        }
        spool.set_cursor(0, 2).unwrap();
        std::fs::write(dir.path().join("entries/.x.json.partial-1"), "{").unwrap();
        drop(spool);
        let (spool, rec) = Spool::open(dir.path(), &["webhook"]).unwrap();
        assert_eq!(
            rec.entries.iter().map(|e| e.id).collect::<Vec<_>>(),
            [1, 2, 3]
        );
        assert_eq!(rec.cursors, [2]);
        assert_eq!(rec.state.action.len(), 3, "three action alarms");
        // Checkpoint, prune all but the newest one: the state is the same after reopening.
        spool.checkpoint(&rec.state, 3, 1).unwrap();
        drop(spool);
        let (_s, again) = Spool::open(dir.path(), &["webhook"]).unwrap();
        assert_eq!(again.entries.iter().map(|e| e.id).collect::<Vec<_>>(), [3]);
        assert_eq!(again.state, rec.state);
    }

    #[test]
    fn an_action_alarm_is_repeated_until_acknowledged_or_lowered() {
        let mut s = State::default();
        s.apply(&entry(1, EventKind::AlarmRaised, 1, 3.0, Origin::Event));
        s.apply(&entry(2, EventKind::AlarmRaised, 2, 3.0, Origin::Event));
        s.apply(&entry(3, EventKind::AlarmRaised, 3, 3.0, Origin::Event));
        assert_eq!(s.action.len(), 3);
        let mut rep = entry(4, EventKind::AlarmRaised, 1, 3.0, Origin::Repeat);
        rep.body.repeat = 1;
        s.apply(&rep);
        assert_eq!(s.action["1/tilt"].repeats, 1);
        assert_eq!(s.action["1/tilt"].last_sent_unix_s, 104.0);
        // An ack of a lower level does not stop it; of action it does.
        s.apply(&entry(
            5,
            EventKind::AlarmAcknowledged,
            1,
            2.0,
            Origin::Event,
        ));
        assert!(s.action.contains_key("1/tilt"));
        s.apply(&entry(
            6,
            EventKind::AlarmAcknowledged,
            1,
            3.0,
            Origin::Event,
        ));
        assert!(!s.action.contains_key("1/tilt"));
        s.apply(&entry(
            7,
            EventKind::AlarmLevelChanged,
            2,
            2.0,
            Origin::Event,
        ));
        s.apply(&entry(8, EventKind::AlarmCleared, 3, 0.0, Origin::Event));
        assert!(s.action.is_empty());
        assert_eq!(s.max_ack, 6, "the ack's number (its event's values[1])");
    }
}
