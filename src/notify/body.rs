//! What a notification says: the JSON body a webhook receives and a command reads on its
//! standard input (docs/notifications.md, "The JSON body"), built from an alarm event, and
//! its idempotency key.

use inclino_ipc::EventSample;
use inclino_sdk::{AlarmLevel, AlarmQuantity, AlarmUnit, EventKind};
use serde::{Deserialize, Serialize};

/// The body's `schema`: changed only when a field changes meaning.
pub(crate) const SCHEMA: &str = "inclino.notification/1";

/// One notification, as delivered. Numbers that are not known are `null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Notification {
    pub schema: String,
    /// The same on every attempt and every repeat of a delivery of this notification; a
    /// receiver that has seen it must not act on it again.
    pub idempotency_key: String,
    pub site: String,
    pub channel: u32,
    pub kind: String,
    pub kind_code: u32,
    /// The level the channel is at now (for an acknowledgement: the level acknowledged).
    pub level: Option<String>,
    pub previous_level: Option<String>,
    /// The smoothed value that decided it, and the threshold crossed, in `unit`.
    pub value: Option<f64>,
    pub threshold: Option<f64>,
    pub quantity: Option<String>,
    pub unit: Option<String>,
    /// The data time of the sample it refers to, s (for an acknowledgement: its Unix time).
    pub t_s: Option<f64>,
    pub seq: u64,
    /// 0: the first notification of this event; n: the n-th repeat of an unacknowledged
    /// action alarm.
    pub repeat: u32,
    /// When the notifier took it into its spool (Unix time, s).
    pub taken_unix_s: f64,
    /// `no_data` and `data_resumed`.
    pub no_data: Option<NoData>,
    /// `alarm_acknowledged`: the journal's record.
    pub ack: Option<AckInfo>,
    /// The event's six values as published (`plugins/sdk/src/event.rs`).
    pub values: [Option<f64>; 6],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoData {
    pub last_valid_t_s: Option<f64>,
    pub seconds_without_data: Option<f64>,
    pub limit_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AckInfo {
    pub number: u64,
    pub by: Option<String>,
    pub note: Option<String>,
    /// ISO 8601 UTC.
    pub at: Option<String>,
}

pub(crate) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn level_name(v: f64) -> Option<String> {
    AlarmLevel::from_value(v).map(|l| l.name().to_string())
}

/// A site name as a key piece: letters, digits, `.`, `_`, `-` as they are, others %XX.
fn key_piece(text: &str) -> String {
    let mut out = String::new();
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"._-".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

/// FNV-1a over the event's values (bits, NaN canonical): two events alike in
/// channel, kind, sample and quantity but not in values get different keys.
fn values_hash(values: &[f64; 6]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        let bits = if v.is_nan() {
            f64::NAN.to_bits()
        } else {
            v.to_bits()
        };
        for b in bits.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The idempotency key of an event: `SITE/CHANNEL/KIND/SEQ/T_S/HASH`, spelled out so a
/// person can read it (docs/notifications.md).
pub(crate) fn event_key(site: &str, e: &EventSample) -> String {
    let kind = EventKind::from_u32(e.kind).map_or("unknown", |k| k.name());
    format!(
        "{}/{}/{kind}/{}/{}/{:016x}",
        key_piece(site),
        e.channel,
        e.seq,
        e.t_s,
        values_hash(&e.values)
    )
}

/// The idempotency key of acknowledgement number `number`.
pub(crate) fn ack_key(site: &str, channel: u32, number: u64) -> String {
    format!(
        "{}/{channel}/alarm_acknowledged/ack-{number}",
        key_piece(site)
    )
}

/// What identifies an event received twice (a restarted pipeline raises the same events
/// again, bit for bit; the service's history hands a new subscriber recent ones again).
pub(crate) fn dedupe_key(e: &EventSample) -> String {
    if e.kind == EventKind::AlarmAcknowledged as u32 && e.values[1].is_finite() {
        return format!("ack:{}", e.values[1] as u64);
    }
    let mut s = format!(
        "ev:{:x}:{}:{}:{}:{}",
        e.t_s.to_bits(),
        e.seq,
        e.channel,
        e.kind,
        e.level
    );
    for v in &e.values {
        let bits = if v.is_nan() {
            f64::NAN.to_bits()
        } else {
            v.to_bits()
        };
        s.push_str(&format!(":{bits:x}"));
    }
    s
}

impl Notification {
    /// The notification of an event (`ack`: the journal's record of an acknowledgement).
    pub(crate) fn from_event(
        site: &str,
        e: &EventSample,
        ack: Option<AckInfo>,
        taken_unix_s: f64,
    ) -> Notification {
        let kind = EventKind::from_u32(e.kind);
        let v = e.values;
        let mut n = Notification {
            schema: SCHEMA.to_string(),
            idempotency_key: event_key(site, e),
            site: site.to_string(),
            channel: e.channel,
            kind: kind.map_or("unknown", |k| k.name()).to_string(),
            kind_code: e.kind,
            level: None,
            previous_level: None,
            value: None,
            threshold: None,
            quantity: None,
            unit: None,
            t_s: finite(e.t_s),
            seq: e.seq,
            repeat: 0,
            taken_unix_s,
            no_data: None,
            ack: None,
            values: v.map(finite),
        };
        match kind {
            Some(
                EventKind::AlarmRaised | EventKind::AlarmLevelChanged | EventKind::AlarmCleared,
            ) => {
                n.level = level_name(v[0]);
                n.previous_level = level_name(v[1]);
                n.value = finite(v[2]);
                n.threshold = finite(v[3]);
                n.quantity = AlarmQuantity::from_value(v[4]).map(|q| q.name().to_string());
                n.unit = AlarmUnit::from_value(v[5]).map(|u| u.name().to_string());
            }
            Some(EventKind::NoData) => {
                n.no_data = Some(NoData {
                    last_valid_t_s: finite(v[0]),
                    seconds_without_data: finite(v[1]),
                    limit_s: finite(v[2]),
                });
            }
            Some(EventKind::DataResumed) => {
                n.no_data = Some(NoData {
                    last_valid_t_s: None,
                    seconds_without_data: finite(v[0]),
                    limit_s: None,
                });
            }
            Some(EventKind::AlarmAcknowledged) => {
                n.level = level_name(v[0]);
                let number = if v[1].is_finite() && v[1] >= 0.0 {
                    v[1] as u64
                } else {
                    e.seq
                };
                n.idempotency_key = ack_key(site, e.channel, number);
                n.ack = Some(ack.unwrap_or(AckInfo {
                    number,
                    by: None,
                    note: None,
                    at: None,
                }));
            }
            _ => {}
        }
        n
    }

    /// The `repeat`-th repeat of this notification (same body, its own key).
    pub fn repeated(&self, repeat: u32, taken_unix_s: f64) -> Notification {
        let base = match self.idempotency_key.rsplit_once("/repeat-") {
            Some((base, _)) if self.repeat > 0 => base.to_string(),
            _ => self.idempotency_key.clone(),
        };
        Notification {
            idempotency_key: format!("{base}/repeat-{repeat}"),
            repeat,
            taken_unix_s,
            ..self.clone()
        }
    }

    /// The body's fields as environment variables for a command (`INCLINO_*`).
    pub fn env(&self) -> Vec<(String, String)> {
        let num = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
        let text = |v: &Option<String>| v.clone().unwrap_or_default();
        let mut env = vec![
            ("INCLINO_IDEMPOTENCY_KEY", self.idempotency_key.clone()),
            ("INCLINO_SITE", self.site.clone()),
            ("INCLINO_CHANNEL", self.channel.to_string()),
            ("INCLINO_KIND", self.kind.clone()),
            ("INCLINO_LEVEL", text(&self.level)),
            ("INCLINO_PREVIOUS_LEVEL", text(&self.previous_level)),
            ("INCLINO_VALUE", num(self.value)),
            ("INCLINO_THRESHOLD", num(self.threshold)),
            ("INCLINO_QUANTITY", text(&self.quantity)),
            ("INCLINO_UNIT", text(&self.unit)),
            ("INCLINO_T_S", num(self.t_s)),
            ("INCLINO_SEQ", self.seq.to_string()),
            ("INCLINO_REPEAT", self.repeat.to_string()),
        ];
        if let Some(a) = &self.ack {
            env.push(("INCLINO_ACK_NUMBER", a.number.to_string()));
            env.push(("INCLINO_ACK_BY", text(&a.by)));
            env.push(("INCLINO_ACK_NOTE", text(&a.note)));
        }
        env.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raised(channel: u32, seq: u64, level: f64) -> EventSample {
        EventSample {
            t_s: 3600.5,
            seq,
            channel,
            kind: EventKind::AlarmRaised as u32,
            level: 2,
            reserved: 0,
            values: [level, 0.0, 1.25, 1.0, 1.0, 3.0],
        }
    }

    #[test]
    fn an_alarm_event_reads_as_names_and_numbers() {
        let n = Notification::from_event("plant a", &raised(7, 42, 2.0), None, 1.0);
        assert_eq!(n.level.as_deref(), Some("alarm"));
        assert_eq!(n.previous_level.as_deref(), Some("normal"));
        assert_eq!(n.quantity.as_deref(), Some("tilt"));
        assert_eq!(n.unit.as_deref(), Some("mm_per_m"));
        assert_eq!(n.value, Some(1.25));
        assert!(
            n.idempotency_key
                .starts_with("plant%20a/7/alarm_raised/42/3600.5/"),
            "{}",
            n.idempotency_key
        );
        let json = serde_json::to_string(&n).unwrap();
        let back: Notification = serde_json::from_str(&json).unwrap();
        assert_eq!(back, n);
        let r = n.repeated(2, 5.0).repeated(3, 6.0);
        assert!(
            r.idempotency_key.ends_with("/repeat-3"),
            "{}",
            r.idempotency_key
        );
        assert_eq!(r.idempotency_key.matches("repeat").count(), 1);
    }

    #[test]
    fn keys_differ_by_sample_channel_and_values_and_not_by_nan_bits() {
        let a = raised(1, 10, 1.0);
        let mut b = a;
        b.values[2] = 1.3;
        assert_ne!(event_key("s", &a), event_key("s", &b));
        assert_ne!(event_key("s", &a), event_key("s", &raised(2, 10, 1.0)));
        assert_ne!(dedupe_key(&a), dedupe_key(&b));
        let mut c = a;
        c.values[5] = f64::from_bits(f64::NAN.to_bits() | 1);
        let mut d = a;
        d.values[5] = f64::NAN;
        assert_eq!(dedupe_key(&c), dedupe_key(&d));
        assert_eq!(event_key("s", &c), event_key("s", &d));
    }
}
