//! `inclino publish-events`: publishes the rows of an events CSV (as `inclino process
//! --events` and `inclino subscribe --events` write it) on a site's events service. A
//! drill for the notification chain (docs/notifications.md): the notifier, the webhook
//! and the people behind it see alarms as the pipeline would raise them.

use std::path::{Path, PathBuf};
use std::time::Duration;

use inclino_ipc::{
    Delivery, EventSample, EventTopic, Limits, OpenError, PublishError, SiteServices,
};
use inclino_sdk::EventKind;

#[derive(Debug, thiserror::Error)]
pub enum PublishEventsError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: line {line}: {message}")]
    Invalid {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error(transparent)]
    Open(#[from] OpenError),
    #[error(transparent)]
    Publish(#[from] PublishError),
}

#[derive(Debug, Clone)]
pub struct PublishEventsOptions {
    pub site: String,
    pub input: PathBuf,
    /// Wait this long between rows (0: all at once).
    pub interval_ms: u64,
    pub wait_for_subscribers: usize,
}

/// Reads an events CSV (`inclino::events_csv`): `t_s,seq,channel,kind,level,v1..v6`.
pub fn read_events(path: &Path, text: &str) -> Result<Vec<EventSample>, PublishEventsError> {
    let mut lines = text.lines().enumerate();
    let header = inclino::events_csv::HEADER.trim_end();
    match lines.next() {
        Some((_, h)) if h.trim() == header => {}
        _ => {
            return Err(PublishEventsError::Invalid {
                path: path.to_owned(),
                line: 1,
                message: format!("the header must be `{header}`"),
            });
        }
    }
    let mut out = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| PublishEventsError::Invalid {
            path: path.to_owned(),
            line: i + 1,
            message,
        };
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != 11 {
            return Err(bad(format!("{} cells, not 11", cells.len())));
        }
        let number = |j: usize, name: &str| -> Result<f64, PublishEventsError> {
            if cells[j].is_empty() {
                return Ok(f64::NAN);
            }
            cells[j]
                .parse::<f64>()
                .map_err(|_| bad(format!("{name} = `{}` is not a number", cells[j])))
        };
        let t_s = number(0, "t_s")?;
        if !t_s.is_finite() {
            return Err(bad("t_s is empty or not finite".into()));
        }
        let seq = cells[1]
            .parse::<u64>()
            .map_err(|_| bad(format!("seq = `{}` is not a whole number", cells[1])))?;
        let channel = cells[2]
            .parse::<u32>()
            .map_err(|_| bad(format!("channel = `{}` is not a channel id", cells[2])))?;
        let kind = EventKind::ALL
            .into_iter()
            .find(|k| k.name() == cells[3])
            .ok_or_else(|| bad(format!("kind = `{}` is not an event kind", cells[3])))?;
        let level = match cells[4] {
            "1" => 1,
            "2" => 2,
            "3" => 3,
            other => return Err(bad(format!("level = `{other}`: give 1, 2 or 3"))),
        };
        let mut values = [f64::NAN; 6];
        for (k, v) in values.iter_mut().enumerate() {
            *v = number(5 + k, &format!("v{}", k + 1))?;
        }
        out.push(EventSample {
            t_s,
            seq,
            channel,
            kind: kind as u32,
            level,
            reserved: 0,
            values,
        });
    }
    Ok(out)
}

pub fn publish_events(o: &PublishEventsOptions) -> Result<String, PublishEventsError> {
    let text = std::fs::read_to_string(&o.input).map_err(|source| PublishEventsError::Io {
        path: o.input.clone(),
        source,
    })?;
    let events = read_events(&o.input, &text)?;
    let (node, _) = inclino_ipc::node(&format!("inclino-publish-events-{}", std::process::id()))?;
    let names = SiteServices::for_site(&o.site);
    let topic = EventTopic::open(&node, &names.events, Limits::EVENTS)?;
    let source = (u64::from(std::process::id()) << 8) | 0x41;
    let mut publisher = topic.publisher(source, 64, Delivery::DropForSlowSubscriber)?;
    if !topic.wait_for_subscribers(&node, o.wait_for_subscribers, || true) {
        return Ok("stopped before a subscriber came; nothing published\n".into());
    }
    let per_batch = if o.interval_ms == 0 { 64 } else { 1 };
    let mut published = 0;
    for (i, chunk) in events.chunks(per_batch).enumerate() {
        if i > 0 && o.interval_ms > 0 && node.wait(Duration::from_millis(o.interval_ms)).is_err() {
            break;
        }
        publisher.publish(chunk)?;
        published += chunk.len();
    }
    inclino_ipc::linger(&node);
    let drops = publisher.drops();
    Ok(format!(
        "published {published} of {} events in {} batches on {}; batches dropped for full subscribers {}\n",
        events.len(),
        publisher.batches_sent(),
        names.events,
        drops.batches
    ))
}
