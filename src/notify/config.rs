//! The notifier's file (docs/notifications.md, "Configuration"): read into
//! `deny_unknown_fields` structs, then checked into a `NotifyConfig`. Every error names the
//! file, the line and the key.

use std::path::{Path, PathBuf};
use std::time::Duration;

use inclino_sdk::EventKind;
use serde::Deserialize;
use toml::Spanned;

/// The alarm kinds the notifier delivers (all by default).
pub(crate) const ALARM_KINDS: [EventKind; 6] = [
    EventKind::AlarmRaised,
    EventKind::AlarmLevelChanged,
    EventKind::AlarmCleared,
    EventKind::NoData,
    EventKind::DataResumed,
    EventKind::AlarmAcknowledged,
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct NotifyFile {
    spool: Spanned<String>,
    ack_journal: Option<Spanned<String>>,
    repeat_action_s: Option<Spanned<f64>>,
    status_interval_s: Option<Spanned<f64>>,
    kinds: Option<Spanned<Vec<String>>>,
    webhook: Option<Spanned<WebhookSection>>,
    command: Option<Spanned<CommandSection>>,
    #[serde(default)]
    retry: RetrySection,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WebhookSection {
    url: Spanned<String>,
    timeout_s: Option<Spanned<f64>>,
    #[serde(default)]
    headers: std::collections::BTreeMap<String, Spanned<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CommandSection {
    argv: Spanned<Vec<String>>,
    timeout_s: Option<Spanned<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RetrySection {
    initial_s: Option<Spanned<f64>>,
    max_s: Option<Spanned<f64>>,
    factor: Option<Spanned<f64>>,
    jitter: Option<Spanned<f64>>,
    max_attempts: Option<Spanned<u32>>,
}

/// Where and how to deliver.
#[derive(Debug, Clone)]
pub struct NotifyConfig {
    pub path: PathBuf,
    pub spool: PathBuf,
    pub ack_journal: PathBuf,
    /// An unacknowledged action alarm is delivered again this often (None: never).
    pub repeat_action: Option<Duration>,
    pub status_interval: Duration,
    pub kinds: Vec<EventKind>,
    pub webhook: Option<WebhookConfig>,
    pub command: Option<CommandConfig>,
    pub retry: RetryPolicy,
}

#[derive(Debug, Clone)]
pub struct WebhookConfig {
    pub url: String,
    pub timeout: Duration,
    pub headers: Vec<(String, String)>,
}

#[derive(Debug, Clone)]
pub struct CommandConfig {
    pub argv: Vec<String>,
    pub timeout: Duration,
}

/// Exponential back-off with jitter: attempt n (from 0) waits
/// `min(max, initial x factor^n) x (1 - jitter x u)`, u uniform in [0, 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    pub initial_s: f64,
    pub max_s: f64,
    pub factor: f64,
    pub jitter: f64,
    /// Attempts before a notification is given up as failed (0: never).
    pub max_attempts: u32,
}

impl RetryPolicy {
    /// The wait before attempt `attempt + 1`, `u` uniform in [0, 1).
    pub fn delay(&self, attempt: u32, u: f64) -> Duration {
        let base = (self.initial_s * self.factor.powi(attempt.min(1000) as i32)).min(self.max_s);
        Duration::from_secs_f64((base * (1.0 - self.jitter * u)).max(0.0))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum NotifyConfigError {
    #[error("notify file {path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("notify file {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// Reads and checks the notifier's file.
pub fn load(path: &Path) -> Result<NotifyConfig, NotifyConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| NotifyConfigError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(path, &text)
}

/// Checks the file's text; `path` names it and anchors relative paths.
pub fn parse(path: &Path, text: &str) -> Result<NotifyConfig, NotifyConfigError> {
    let k = Keys { path, text };
    let file: NotifyFile = toml::from_str(text)
        .map_err(|e| k.invalid(crate::toml_text::describe_toml_error(text, &e)))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let spool = file.spool.get_ref();
    if spool.trim().is_empty() {
        return Err(k.at(file.spool.span(), "spool", "is empty: name a folder".into()));
    }
    let repeat_s = k.seconds(&file.repeat_action_s, "repeat_action_s", 0.0, true)?;
    let status_s = k.seconds(&file.status_interval_s, "status_interval_s", 10.0, false)?;
    let kinds = k.kinds(&file.kinds)?;
    let webhook = match &file.webhook {
        None => None,
        Some(w) => Some(k.webhook(w.get_ref())?),
    };
    let command = match &file.command {
        None => None,
        Some(c) => Some(k.command(c.get_ref())?),
    };
    if webhook.is_none() && command.is_none() {
        return Err(k.invalid(
            "nothing to deliver to: give a [webhook] table, a [command] table or both".into(),
        ));
    }
    Ok(NotifyConfig {
        path: path.to_owned(),
        spool: base.join(spool),
        ack_journal: base.join(
            file.ack_journal
                .as_ref()
                .map_or("acks.jsonl", |j| j.get_ref().as_str()),
        ),
        repeat_action: (repeat_s > 0.0).then(|| Duration::from_secs_f64(repeat_s)),
        status_interval: Duration::from_secs_f64(status_s),
        kinds,
        webhook,
        command,
        retry: k.retry(&file.retry)?,
    })
}

/// The checks of the file's keys, each error naming the file, the line and the key.
struct Keys<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Keys<'_> {
    fn invalid(&self, message: String) -> NotifyConfigError {
        NotifyConfigError::Invalid {
            path: self.path.to_owned(),
            message,
        }
    }

    /// "line L: `key` = value: what is wrong" for a value that parsed but is not allowed.
    fn at(&self, span: std::ops::Range<usize>, key: &str, what: String) -> NotifyConfigError {
        self.invalid(format!(
            "line {}: `{key}` {what}",
            crate::toml_text::line_of(self.text, span.start)
        ))
    }

    /// A number of seconds, `default` when absent.
    fn seconds(
        &self,
        v: &Option<Spanned<f64>>,
        key: &str,
        default: f64,
        zero_ok: bool,
    ) -> Result<f64, NotifyConfigError> {
        let Some(v) = v else { return Ok(default) };
        let x = *v.get_ref();
        let ok = x.is_finite() && (x > 0.0 || (zero_ok && x == 0.0)) && x < 1e9;
        if !ok {
            let need = if zero_ok { "0 or more" } else { "more than 0" };
            return Err(self.at(v.span(), key, format!("= {x}: give seconds, {need}")));
        }
        Ok(x)
    }

    /// The event kinds to notify, every alarm kind when absent.
    fn kinds(
        &self,
        kinds: &Option<Spanned<Vec<String>>>,
    ) -> Result<Vec<EventKind>, NotifyConfigError> {
        let Some(k) = kinds else {
            return Ok(ALARM_KINDS.to_vec());
        };
        let mut out = Vec::new();
        for name in k.get_ref() {
            match ALARM_KINDS.iter().find(|a| a.name() == name) {
                Some(kind) => out.push(*kind),
                None => {
                    let names: Vec<&str> = ALARM_KINDS.iter().map(|a| a.name()).collect();
                    return Err(self.at(
                        k.span(),
                        "kinds",
                        format!(
                            "names `{name}`, not an alarm event kind (one of {})",
                            names.join(", ")
                        ),
                    ));
                }
            }
        }
        Ok(out)
    }

    fn webhook(&self, w: &WebhookSection) -> Result<WebhookConfig, NotifyConfigError> {
        let url = w.url.get_ref();
        check_url(url).map_err(|why| self.at(w.url.span(), "webhook.url", why))?;
        let mut headers = Vec::new();
        for (name, value) in &w.headers {
            let bad_name = name.is_empty()
                || !name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"-_".contains(&b));
            let bad_value = value.get_ref().bytes().any(|b| b.is_ascii_control());
            if bad_name || bad_value {
                return Err(self.at(
                    value.span(),
                    &format!("webhook.headers.{name}"),
                    "is not a valid HTTP header (name: letters, digits, - and _; value: no control characters)".into(),
                ));
            }
            headers.push((name.clone(), value.get_ref().clone()));
        }
        Ok(WebhookConfig {
            url: url.clone(),
            timeout: Duration::from_secs_f64(self.seconds(
                &w.timeout_s,
                "webhook.timeout_s",
                10.0,
                false,
            )?),
            headers,
        })
    }

    fn command(&self, c: &CommandSection) -> Result<CommandConfig, NotifyConfigError> {
        if c.argv.get_ref().first().is_none_or(|p| p.is_empty()) {
            return Err(self.at(
                c.argv.span(),
                "command.argv",
                "is empty: give the program and its arguments".into(),
            ));
        }
        Ok(CommandConfig {
            argv: c.argv.get_ref().clone(),
            timeout: Duration::from_secs_f64(self.seconds(
                &c.timeout_s,
                "command.timeout_s",
                30.0,
                false,
            )?),
        })
    }

    fn retry(&self, r: &RetrySection) -> Result<RetryPolicy, NotifyConfigError> {
        let initial_s = self.seconds(&r.initial_s, "retry.initial_s", 1.0, false)?;
        let max_s = self.seconds(&r.max_s, "retry.max_s", 300.0, false)?;
        if max_s < initial_s {
            let span = r.max_s.as_ref().map_or(0..0, |s| s.span());
            return Err(self.at(
                span,
                "retry.max_s",
                format!("= {max_s} is less than retry.initial_s = {initial_s}"),
            ));
        }
        let factor = match &r.factor {
            None => 2.0,
            Some(f) if f.get_ref().is_finite() && *f.get_ref() >= 1.0 && *f.get_ref() <= 100.0 => {
                *f.get_ref()
            }
            Some(f) => {
                return Err(self.at(
                    f.span(),
                    "retry.factor",
                    format!("= {}: give a number from 1 to 100", f.get_ref()),
                ));
            }
        };
        let jitter = match &r.jitter {
            None => 0.5,
            Some(j) if (0.0..=1.0).contains(j.get_ref()) => *j.get_ref(),
            Some(j) => {
                return Err(self.at(
                    j.span(),
                    "retry.jitter",
                    format!("= {}: give a fraction from 0 to 1", j.get_ref()),
                ));
            }
        };
        Ok(RetryPolicy {
            initial_s,
            max_s,
            factor,
            jitter,
            max_attempts: r.max_attempts.as_ref().map_or(0, |m| *m.get_ref()),
        })
    }
}

/// An http:// or https:// URL with a host.
fn check_url(url: &str) -> Result<(), String> {
    let uri: ureq::http::Uri = url
        .parse()
        .map_err(|e| format!("= \"{url}\" is not a URL: {e}"))?;
    match uri.scheme_str() {
        Some("http" | "https") => {}
        Some(other) => {
            return Err(format!(
                "= \"{url}\": scheme `{other}` is not http or https"
            ));
        }
        None => return Err(format!("= \"{url}\": give http://HOST[:PORT]/PATH")),
    }
    if uri.host().is_none_or(str::is_empty) {
        return Err(format!("= \"{url}\" has no host"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        parse(Path::new("/x/notify.toml"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_full_file_is_read_with_paths_beside_it() {
        let c = parse(
            Path::new("/x/notify.toml"),
            "spool = \"spool\"\nrepeat_action_s = 60\n[webhook]\nurl = \"http://127.0.0.1:9/h\"\n\
             headers = { Authorization = \"Bearer t\" }\n[command]\nargv = [\"/bin/true\"]\n\
             [retry]\ninitial_s = 0.5\nmax_s = 4\n",
        )
        .unwrap();
        assert_eq!(c.spool, Path::new("/x/spool"));
        assert_eq!(c.ack_journal, Path::new("/x/acks.jsonl"));
        assert_eq!(c.repeat_action, Some(Duration::from_secs(60)));
        assert_eq!(c.kinds.len(), 6);
        assert_eq!(c.webhook.unwrap().headers.len(), 1);
        assert_eq!(c.retry.max_s, 4.0);
    }

    #[test]
    fn bad_values_name_line_and_key() {
        let e = err("spool = \"s\"\n[webhook]\nurl = \"ftp://h/x\"\n");
        assert!(e.contains("line 3") && e.contains("webhook.url"), "{e}");
        let e = err("spool = \"s\"\n[webhook]\nurl = \"not a url\"\n");
        assert!(e.contains("line 3") && e.contains("webhook.url"), "{e}");
        let e = err("spool = \"s\"\nrepeat_action_s = -5\n[command]\nargv = [\"x\"]\n");
        assert!(e.contains("line 2") && e.contains("repeat_action_s"), "{e}");
        let e = err("spool = \"s\"\n[command]\nargv = [\"x\"]\n[retry]\ninitial_s = -1\n");
        assert!(e.contains("line 5") && e.contains("retry.initial_s"), "{e}");
        let e = err("spool = \"s\"\nspeling = 1\n[command]\nargv = [\"x\"]\n");
        assert!(e.contains("line 2") && e.contains("speling"), "{e}");
        let e = err("spool = \"s\"\n");
        assert!(e.contains("nothing to deliver"), "{e}");
    }

    #[test]
    fn the_back_off_grows_to_its_cap_and_jitter_only_shortens() {
        let p = RetryPolicy {
            initial_s: 1.0,
            max_s: 10.0,
            factor: 2.0,
            jitter: 0.5,
            max_attempts: 0,
        };
        assert_eq!(p.delay(0, 0.0), Duration::from_secs(1));
        assert_eq!(p.delay(3, 0.0), Duration::from_secs(8));
        assert_eq!(p.delay(4, 0.0), Duration::from_secs(10));
        assert_eq!(p.delay(50_000, 0.0), Duration::from_secs(10));
        assert_eq!(p.delay(3, 0.5), Duration::from_secs(6));
    }
}
