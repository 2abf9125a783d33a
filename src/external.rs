//! The out-of-process stage (`type = "external"`): the batch's results go to another
//! process over shared memory, in any language iceoryx2 serves, and come back changed
//! (results, flag bits). Services `inclino/<site>/stage/<name>/request` and `.../response`
//! carry `[OrientationSample]` slices with a `BatchHeader`; the reply must echo the
//! request's `batch_seq`, and each sample's channel, seq and t_s.
//!
//! The pipeline waits at most `timeout_ms` for the reply. Without a reply (no process
//! attached, too slow, a malformed answer) the batch passes on unchanged, and the stage
//! says so: the samples are flagged `external_missed` and an event counts it. A plant's
//! pipeline never stops because a helper script died.

use std::time::{Duration, Instant};

use inclino_ipc::iceoryx2::node::Node;
use inclino_ipc::iceoryx2::prelude::ipc;
use inclino_ipc::{
    BatchPublisher, BatchSubscriber, Delivery, Limits, OrientationSample, OrientationTopic, Wakeups,
};
use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Event, EventKind, EventLevel, Flag, SiteContext, Stage, StageError,
    StagePlugin,
};
use serde::Deserialize;

use crate::convert::{orientation_sample, set_results};

/// `[[stages]] type = "external"`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ExternalConfig {
    /// The stage's name: services `inclino/<site>/stage/<name>/request|response`.
    pub name: String,
    /// How long to wait for the reply, milliseconds.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
}

fn default_timeout_ms() -> u64 {
    200
}

pub(crate) struct ExternalStage {
    _node: Node<ipc::Service>,
    request: OrientationTopic,
    requests: BatchPublisher<OrientationSample>,
    responses: BatchSubscriber<OrientationSample>,
    wakeups: Wakeups,
    timeout: Duration,
    /// Replies that did not come or did not fit (batches).
    pub missed: u64,
}

/// Service names of an external stage.
pub(crate) fn external_services(site: &str, name: &str) -> (String, String) {
    (
        format!("inclino/{site}/stage/{name}/request"),
        format!("inclino/{site}/stage/{name}/response"),
    )
}

impl StagePlugin for ExternalStage {
    const TYPE: &'static str = "external";
    /// The helper gets the results and may change them. The uncertainty and movement
    /// columns go through it too, but it does not make them: the stages that do come first.
    const ACCESS: Access = Access {
        reads: &[Columns::Angles, Columns::Tilts],
        writes: &[Columns::Angles, Columns::Tilts],
    };
    type Config = ExternalConfig;

    fn build(config: ExternalConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let bad = |key: &'static str, reason: String| BuildError::BadOption {
            stage: Self::TYPE,
            key,
            reason,
        };
        if config.name.is_empty() || config.name.contains(['/', ' ']) {
            return Err(bad(
                "name",
                format!("`{}`: give a name without spaces or slashes", config.name),
            ));
        }
        if config.timeout_ms == 0 || config.timeout_ms > 10_000 {
            return Err(bad(
                "timeout_ms",
                format!("{} is not in 1..=10000", config.timeout_ms),
            ));
        }
        let (request_name, response_name) = external_services(&site.name, &config.name);
        let open = |e: inclino_ipc::OpenError| bad("name", e.to_string());
        let (node, _) = inclino_ipc::node(&format!(
            "inclino-external-{}-{}",
            config.name,
            std::process::id()
        ))
        .map_err(open)?;
        let request =
            OrientationTopic::open(&node, &request_name, Limits::ORIENTATION).map_err(open)?;
        let response =
            OrientationTopic::open(&node, &response_name, Limits::ORIENTATION).map_err(open)?;
        let requests = request
            .publisher(1, 4096, Delivery::DropForSlowSubscriber)
            .map_err(open)?;
        let responses = response
            .subscriber(Limits::ORIENTATION.subscriber_buffer)
            .map_err(open)?;
        let wakeups = response.wakeups().map_err(open)?;
        Ok(Box::new(ExternalStage {
            _node: node,
            request,
            requests,
            responses,
            wakeups,
            timeout: Duration::from_millis(config.timeout_ms),
            missed: 0,
        }))
    }
}

impl ExternalStage {
    fn miss(&mut self, batch: &mut Batch, why: f64) {
        self.missed += 1;
        for f in &mut batch.flags {
            *f |= Flag::EXTERNAL_MISSED.0;
        }
        if let (Some(&channel), Some(&seq), Some(&t_s)) =
            (batch.channel.first(), batch.seq.first(), batch.t_s.first())
        {
            batch.push_event(
                Event::new(
                    EventKind::ExternalStageMissed,
                    EventLevel::Warning,
                    channel,
                    seq,
                    t_s,
                )
                .with_values(&[self.missed as f64, why]),
            );
        }
    }
}

impl Stage for ExternalStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let n = batch.len();
        if n == 0 {
            return Ok(());
        }
        if self.request.subscribers() == 0 {
            self.miss(batch, 0.0);
            return Ok(());
        }
        let b = &*batch;
        let Ok(seq) = self.requests.publish_with(n, |i| orientation_sample(b, i)) else {
            self.miss(batch, 1.0);
            return Ok(());
        };
        let deadline = Instant::now() + self.timeout;
        let mut answered = false;
        let mut malformed = false;
        while !answered && Instant::now() < deadline {
            self.wakeups
                .wait(deadline.saturating_duration_since(Instant::now()));
            self.wakeups.drain();
            let received = self.responses.receive_all(|h, reply| {
                if h.batch_seq != seq {
                    return; // a late reply to an earlier batch
                }
                let fits = reply.len() == n
                    && reply.iter().enumerate().all(|(i, r)| {
                        r.channel == batch.channel[i]
                            && r.seq == batch.seq[i]
                            && r.t_s.to_bits() == batch.t_s[i].to_bits()
                    });
                if !fits {
                    malformed = true;
                    answered = true;
                    return;
                }
                for (i, r) in reply.iter().enumerate() {
                    set_results(&mut batch.results, i, r);
                    batch.flags[i] = r.flags;
                }
                answered = true;
            });
            if received.is_err() {
                break;
            }
        }
        if !answered {
            self.miss(batch, 2.0);
        } else if malformed {
            self.miss(batch, 3.0);
        }
        Ok(())
    }
}
