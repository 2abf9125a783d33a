//! The acknowledgement journal (docs/notifications.md, "Acknowledgements"): one JSON
//! object a line, numbered from 1, appended under an exclusive lock by `inclino ack`, which
//! then publishes an `alarm_acknowledged` event on the site's events service.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use inclino_ipc::{
    Delivery, EventSample, EventTopic, Limits, OpenError, PublishError, SiteServices,
};
use inclino_sdk::{AlarmLevel, EventKind, EventLevel};
use serde::{Deserialize, Serialize};

/// One line of the journal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AckRecord {
    pub number: u64,
    pub site: String,
    pub channel: u32,
    pub level: String,
    pub by: String,
    pub note: Option<String>,
    /// ISO 8601 UTC, and the same as Unix seconds.
    pub at: String,
    pub at_unix_s: f64,
}

impl AckRecord {
    /// The `alarm_acknowledged` event: `t_s` the Unix time of the acknowledgement, `seq`
    /// its number; values: the level acknowledged, the number.
    pub fn event(&self) -> EventSample {
        let level = AlarmLevel::from_name(&self.level).map_or(f64::NAN, |l| l as u32 as f64);
        let mut values = [f64::NAN; 6];
        values[0] = level;
        values[1] = self.number as f64;
        EventSample {
            t_s: self.at_unix_s,
            seq: self.number,
            channel: self.channel,
            kind: EventKind::AlarmAcknowledged as u32,
            level: EventLevel::Info as u32,
            reserved: 0,
            values,
        }
    }

    pub fn info(&self) -> super::body::AckInfo {
        super::body::AckInfo {
            number: self.number,
            by: Some(self.by.clone()),
            note: self.note.clone(),
            at: Some(self.at.clone()),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum AckError {
    #[error("ack journal {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("ack journal {path}: line {line}: {message} (the journal is not changed)")]
    Corrupt {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("--level {0}: give alert, alarm or action")]
    Level(String),
    #[error("--by: give who acknowledges (a name, no control characters)")]
    By,
    #[error("give --config NOTIFY.toml (its ack_journal) or --journal FILE")]
    NoJournal,
    #[error(transparent)]
    Config(#[from] super::config::NotifyConfigError),
    #[error(
        "acknowledgement {number} is recorded in {journal}, but could not be published: {source}"
    )]
    Open {
        number: u64,
        journal: PathBuf,
        source: OpenError,
    },
    #[error(
        "acknowledgement {number} is recorded in {journal}, but could not be published: {source}"
    )]
    Publish {
        number: u64,
        journal: PathBuf,
        source: PublishError,
    },
}

/// The records of a journal's text; a last line without its newline (an `inclino ack`
/// killed while writing it, which published nothing) is left out.
pub(crate) fn parse_journal(path: &Path, text: &str) -> Result<Vec<AckRecord>, AckError> {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut out: Vec<AckRecord> = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let corrupt = |message: String| AckError::Corrupt {
            path: path.to_owned(),
            line: i + 1,
            message,
        };
        let r: AckRecord = serde_json::from_str(line).map_err(|e| corrupt(e.to_string()))?;
        let expected = out.last().map_or(1, |l| l.number + 1);
        if r.number != expected {
            return Err(corrupt(format!(
                "number {} where {expected} was expected",
                r.number
            )));
        }
        out.push(r);
    }
    Ok(out)
}

/// Reads the journal (a missing one holds nothing).
pub(crate) fn read_journal(path: &Path) -> Result<Vec<AckRecord>, AckError> {
    match std::fs::read_to_string(path) {
        Ok(text) => parse_journal(path, &text),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(source) => Err(AckError::Io {
            path: path.to_owned(),
            source,
        }),
    }
}

/// What an acknowledgement says.
#[derive(Debug, Clone)]
pub struct AckRequest {
    pub site: String,
    pub channel: u32,
    pub level: String,
    pub by: String,
    pub note: Option<String>,
}

/// Appends an acknowledgement under the journal's lock and syncs it; returns its record.
pub fn append(path: &Path, req: &AckRequest, at_unix_s: f64) -> Result<AckRecord, AckError> {
    match AlarmLevel::from_name(&req.level) {
        Some(AlarmLevel::Normal) | None => return Err(AckError::Level(req.level.clone())),
        Some(_) => {}
    }
    if req.by.trim().is_empty() || req.by.chars().any(char::is_control) {
        return Err(AckError::By);
    }
    let io = |source| AckError::Io {
        path: path.to_owned(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(io)?;
    // Two acknowledgements at once get two numbers, one after the other.
    file.lock().map_err(io)?;
    let mut text = String::new();
    file.read_to_string(&mut text).map_err(io)?;
    let records = parse_journal(path, &text)?;
    // A torn last line (no newline) is cut off before this one is written after it.
    let keep = text.rfind('\n').map_or(0, |i| i + 1);
    if keep < text.len() {
        file.set_len(keep as u64).map_err(io)?;
    }
    let record = AckRecord {
        number: records.last().map_or(1, |r| r.number + 1),
        site: req.site.clone(),
        channel: req.channel,
        level: req.level.clone(),
        by: req.by.clone(),
        note: req.note.clone(),
        at: iso_utc(at_unix_s),
        at_unix_s,
    };
    let mut line = serde_json::to_string(&record).map_err(|e| io(std::io::Error::other(e)))?;
    line.push('\n');
    file.seek(SeekFrom::Start(keep as u64)).map_err(io)?;
    file.write_all(line.as_bytes()).map_err(io)?;
    file.sync_all().map_err(io)?;
    Ok(record)
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ`.
pub(crate) fn iso_utc(unix_s: f64) -> String {
    let whole = unix_s.floor();
    let ms = ((unix_s - whole) * 1000.0).floor().min(999.0) as u32;
    match time::OffsetDateTime::from_unix_timestamp(whole as i64) {
        Ok(t) => format!(
            "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{ms:03}Z",
            t.year(),
            t.month() as u8,
            t.day(),
            t.hour(),
            t.minute(),
            t.second()
        ),
        Err(_) => format!("{unix_s}"),
    }
}

pub(crate) fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// `inclino ack`'s arguments.
#[derive(Debug, Clone)]
pub struct AckOptions {
    pub request: AckRequest,
    pub config: Option<PathBuf>,
    pub journal: Option<PathBuf>,
}

/// `inclino ack`: records the acknowledgement, then publishes it.
pub fn ack(o: &AckOptions) -> Result<String, AckError> {
    let journal = match (&o.journal, &o.config) {
        (Some(j), _) => j.clone(),
        (None, Some(c)) => super::config::load(c)?.ack_journal,
        (None, None) => return Err(AckError::NoJournal),
    };
    let record = append(&journal, &o.request, now_unix_s())?;
    let number = record.number;
    let open = |source| AckError::Open {
        number,
        journal: journal.clone(),
        source,
    };
    let (node, _) =
        inclino_ipc::node(&format!("inclino-ack-{}", std::process::id())).map_err(open)?;
    let names = SiteServices::for_site(&o.request.site);
    let topic = EventTopic::open(&node, &names.events, Limits::EVENTS).map_err(open)?;
    let source = (u64::from(std::process::id()) << 8) | 0x40;
    let mut publisher = topic
        .publisher(source, 1, Delivery::DropForSlowSubscriber)
        .map_err(open)?;
    let subscribers = topic.subscribers();
    publisher
        .publish(&[record.event()])
        .map_err(|source| AckError::Publish {
            number,
            journal: journal.clone(),
            source,
        })?;
    // A publisher's samples go with it: stay until the subscribers have taken it.
    inclino_ipc::linger(&node);
    Ok(format!(
        "acknowledgement {number}: channel {} {} by {} at {}; recorded in {}; published on {} ({subscribers} subscribers)\n",
        record.channel,
        record.level,
        record.by,
        record.at,
        journal.display(),
        names.events
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(channel: u32, level: &str) -> AckRequest {
        AckRequest {
            site: "s".into(),
            channel,
            level: level.into(),
            by: "j. doe".into(),
            note: Some("on site, \"checked\"".into()),
        }
    }

    #[test]
    fn acknowledgements_are_numbered_and_a_torn_line_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("acks.jsonl");
        let a = append(&p, &req(3, "action"), 1_800_000_000.25).unwrap();
        assert_eq!(a.number, 1);
        assert_eq!(a.at, "2027-01-15T08:00:00.250Z");
        // A killed writer's half line.
        let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"{\"number\":2,\"si").unwrap();
        drop(f);
        assert_eq!(read_journal(&p).unwrap().len(), 1);
        let b = append(&p, &req(4, "alert"), 1_800_000_001.0).unwrap();
        assert_eq!(b.number, 2);
        let all = read_journal(&p).unwrap();
        assert_eq!(all, vec![a.clone(), b]);
        let e = a.event();
        assert_eq!((e.kind, e.seq, e.channel), (45, 1, 3));
        assert_eq!(e.values[..2], [3.0, 1.0]);
    }

    #[test]
    fn a_bad_level_or_a_damaged_journal_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("acks.jsonl");
        assert!(matches!(
            append(&p, &req(1, "normal"), 0.0),
            Err(AckError::Level(_))
        ));
        assert!(matches!(
            append(&p, &req(1, "loud"), 0.0),
            Err(AckError::Level(_))
        ));
        std::fs::write(&p, "{\"number\":1}\n").unwrap();
        let e = append(&p, &req(1, "alarm"), 0.0).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }
}
