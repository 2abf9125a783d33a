//! `[source] type = "modbus"` (docs/modbus.md): Modbus TCP or RTU acquisition. The site
//! file's `[source]` table is read with spans (`config`), grouped into read requests and,
//! on a serial bus, checked against the bus's time budget (`plan`); the poller (`poll`)
//! polls each device on its own schedule and the samples go out on the raw service like
//! any source's. `inclino modbus probe` (`probe`) reads registers by hand.

pub(crate) mod codec;
pub(crate) mod config;
pub(crate) mod plan;
mod poll;
pub mod probe;
mod serial;

use std::path::PathBuf;
use std::time::Duration;

use inclino_sdk::{Event, RawInput};

use crate::site::Site;
use crate::table::TableError;

use super::source::Source;

#[derive(Debug, thiserror::Error)]
pub enum ModbusError {
    #[error("site file {path}: line {line}: [source] {key}: {what}")]
    Config {
        path: PathBuf,
        line: usize,
        key: String,
        what: String,
    },
    #[error("modbus source: cannot start its runtime: {0}")]
    Runtime(std::io::Error),
}

/// A Modbus source: polls its devices, publishes what they answer.
pub struct ModbusSource {
    poller: poll::Poller,
    /// Said at the start and in the summary (the bus budget of a serial line).
    budget: String,
}

/// Opens the `[source] type = "modbus"` of a site (its text is in `site.source_text`).
pub fn open(site: &Site) -> Result<ModbusSource, ModbusError> {
    let text = site.source_text.as_deref().unwrap_or("");
    let channels: Vec<config::ChannelSpec> = site
        .context
        .channels
        .iter()
        .map(|c| config::ChannelSpec {
            id: c.id,
            tilt: c.sensor.kind == inclino_sdk::SensorKind::Tilt,
            has_mag: c.sensor.magnetometer.is_some(),
            has_gyro: c.sensor.gyro.is_some(),
        })
        .collect();
    let config = config::parse(&site.path, text, &channels)?;
    let mut budget = String::new();
    if let config::Link::Rtu { frame, .. } = &config.link {
        let b = plan::BusBudget::of(&config.devices, frame, config.device_latency_s);
        budget = b.describe(&config.devices, frame);
        if b.load > 1.0 {
            let line = config.devices.first().map_or(1, |d| d.line);
            return Err(ModbusError::Config {
                path: site.path.clone(),
                line,
                key: "devices".into(),
                what: format!(
                    "the configured poll rates need {:.1} % of the bus: they cannot fit. {}",
                    b.load * 100.0,
                    budget.trim_end().replace('\n', "; ")
                ),
            });
        }
        eprint!("[inclino] {budget}");
    }
    let poller = poll::Poller::new(config).map_err(ModbusError::Runtime)?;
    Ok(ModbusSource { poller, budget })
}

/// The longest the source waits for a poll before giving the publisher its turn (it
/// checks for signals and the run's duration between ticks).
const MAX_WAIT: Duration = Duration::from_millis(50);

impl Source for ModbusSource {
    fn next_tick(&mut self, out: &mut Vec<RawInput>) -> Result<bool, TableError> {
        out.clear();
        self.poller.poll_due(out, MAX_WAIT);
        Ok(true)
    }

    /// The poller keeps its own schedule: the publisher does not pace it.
    fn pacing(&self) -> (f64, f64) {
        (1.0, 0.0)
    }

    fn report(&self) -> String {
        let mut s = self.poller.report();
        for line in self.budget.lines() {
            s.push_str(&format!("  {line}\n"));
        }
        s
    }

    fn emits_events(&self) -> bool {
        true
    }

    fn take_events(&mut self, out: &mut Vec<Event>) {
        self.poller.take_events(out);
    }
}
