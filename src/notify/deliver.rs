//! The two ways a notification reaches a person: an HTTP POST to a webhook and a
//! configured command. One attempt each; the retry policy is the caller's.

use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::body::Notification;
use super::config::{CommandConfig, WebhookConfig};

/// Where notifications go.
pub enum Target {
    Webhook {
        config: WebhookConfig,
        agent: ureq::Agent,
    },
    Command(CommandConfig),
}

impl Target {
    pub fn webhook(config: WebhookConfig) -> Target {
        let agent = ureq::Agent::config_builder()
            .timeout_global(Some(config.timeout))
            // A receiver's answer is judged here: 2xx delivered, anything else retried.
            .http_status_as_error(false)
            // A webhook is reached directly: no proxy from the environment, no redirect
            // (a POST body is not sent on to another place).
            .proxy(None)
            .max_redirects(0)
            .user_agent(format!("inclino/{}", env!("CARGO_PKG_VERSION")))
            .build()
            .new_agent();
        Target::Webhook { config, agent }
    }

    /// The spool's and the counters' name of the target.
    pub fn name(&self) -> &'static str {
        match self {
            Target::Webhook { .. } => "webhook",
            Target::Command(_) => "command",
        }
    }

    /// One attempt (`attempt` from 1); `Err` says why it did not count as delivered.
    pub fn send(&self, body: &Notification, attempt: u32) -> Result<(), String> {
        let json = serde_json::to_vec(body).map_err(|e| e.to_string())?;
        match self {
            Target::Webhook { config, agent } => post(config, agent, body, &json, attempt),
            Target::Command(c) => run_command(c, body, &json, attempt),
        }
    }
}

fn post(
    config: &WebhookConfig,
    agent: &ureq::Agent,
    body: &Notification,
    json: &[u8],
    attempt: u32,
) -> Result<(), String> {
    let mut request = agent
        .post(&config.url)
        .header("Content-Type", "application/json")
        .header("Idempotency-Key", &body.idempotency_key)
        .header("X-Inclino-Event", &body.kind)
        .header("X-Inclino-Attempt", attempt.to_string());
    for (name, value) in &config.headers {
        request = request.header(name, value);
    }
    let response = request.send(json).map_err(|e| e.to_string())?;
    let status = response.status().as_u16();
    if (200..300).contains(&status) {
        Ok(())
    } else {
        Err(format!("HTTP status {status}"))
    }
}

fn run_command(
    c: &CommandConfig,
    body: &Notification,
    json: &[u8],
    attempt: u32,
) -> Result<(), String> {
    let mut cmd = Command::new(&c.argv[0]);
    cmd.args(&c.argv[1..])
        .envs(body.env())
        .env("INCLINO_ATTEMPT", attempt.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("cannot run {}: {e}", c.argv[0]))?;
    if let Some(mut stdin) = child.stdin.take() {
        // A command that does not read its input is not a failure.
        let _ = stdin.write_all(json);
    }
    let started = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return Ok(()),
            Ok(Some(status)) => return Err(format!("{} exited with {status}", c.argv[0])),
            Ok(None) if started.elapsed() >= c.timeout => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!(
                    "{} did not finish within {:.1} s: killed",
                    c.argv[0],
                    c.timeout.as_secs_f64()
                ));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(e) => return Err(format!("waiting for {}: {e}", c.argv[0])),
        }
    }
}
