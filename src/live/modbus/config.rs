//! `[source] type = "modbus"` (docs/modbus.md): read from the site file's text into typed
//! `deny_unknown_fields` structs with their spans, so that every error names the file, the
//! line and the key; then checked against the site's channels and resolved into the
//! request plan (`plan`).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use super::ModbusError;
use super::codec::{DataType, WordOrder};
use super::plan::{self, Column, DevicePlan, SerialFrame};

/// The `[source]` table of a Modbus source, as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModbusSection {
    #[serde(rename = "type")]
    _kind: String,
    transport: TransportKind,
    /// TCP: `host:port`.
    address: Option<Spanned<String>>,
    /// RTU: the serial device's path.
    device: Option<Spanned<PathBuf>>,
    baud: Option<Spanned<u32>>,
    #[serde(default)]
    parity: Parity,
    #[serde(default = "default_stop_bits")]
    stop_bits: Spanned<u8>,
    #[serde(default = "default_data_bits")]
    data_bits: Spanned<u8>,
    /// How long one request waits for its response, ms.
    #[serde(default = "default_timeout_ms")]
    timeout_ms: Spanned<f64>,
    /// A device that stopped answering is tried once every this many seconds (its other
    /// polls are counted as not attempted), so one dead device does not stall the bus.
    #[serde(default = "default_retry_s")]
    retry_s: Spanned<f64>,
    /// The longest wait between attempts to reopen a lost connection, s (the wait starts
    /// at 0.1 s and doubles).
    #[serde(default = "default_reconnect_max_s")]
    reconnect_max_s: Spanned<f64>,
    /// RTU bus budget: how long a device takes to start its response, ms.
    #[serde(default = "zero_ms")]
    device_latency_ms: Spanned<f64>,
    devices: Vec<Spanned<DeviceSection>>,
}

fn zero_ms() -> Spanned<f64> {
    Spanned::new(0..0, 0.0)
}
fn default_stop_bits() -> Spanned<u8> {
    Spanned::new(0..0, 1)
}
fn default_data_bits() -> Spanned<u8> {
    Spanned::new(0..0, 8)
}
fn default_timeout_ms() -> Spanned<f64> {
    Spanned::new(0..0, 500.0)
}
fn default_retry_s() -> Spanned<f64> {
    Spanned::new(0..0, 1.0)
}
fn default_reconnect_max_s() -> Spanned<f64> {
    Spanned::new(0..0, 5.0)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum TransportKind {
    Tcp,
    Rtu,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Parity {
    /// The Modbus standard's default.
    #[default]
    Even,
    Odd,
    None,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DeviceSection {
    unit: Spanned<u8>,
    channel: Spanned<u32>,
    poll_hz: Spanned<f64>,
    registers: Spanned<Registers>,
}

/// One register per raw column; a column not mapped is empty (NaN) in the samples.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Registers {
    a1: Option<Spanned<RegisterSpec>>,
    a2: Option<Spanned<RegisterSpec>>,
    a3: Option<Spanned<RegisterSpec>>,
    m1: Option<Spanned<RegisterSpec>>,
    m2: Option<Spanned<RegisterSpec>>,
    m3: Option<Spanned<RegisterSpec>>,
    w1: Option<Spanned<RegisterSpec>>,
    w2: Option<Spanned<RegisterSpec>>,
    w3: Option<Spanned<RegisterSpec>>,
    temp_c: Option<Spanned<RegisterSpec>>,
    /// A tilt-only sensor's angles, degrees (its sensor file is `kind = "tilt"`).
    tilt1_deg: Option<Spanned<RegisterSpec>>,
    tilt2_deg: Option<Spanned<RegisterSpec>>,
}

impl Registers {
    fn by_column(&self) -> [(Column, &Option<Spanned<RegisterSpec>>); 12] {
        [
            (Column::A1, &self.a1),
            (Column::A2, &self.a2),
            (Column::A3, &self.a3),
            (Column::M1, &self.m1),
            (Column::M2, &self.m2),
            (Column::M3, &self.m3),
            (Column::W1, &self.w1),
            (Column::W2, &self.w2),
            (Column::W3, &self.w3),
            (Column::TempC, &self.temp_c),
            (Column::Tilt1, &self.tilt1_deg),
            (Column::Tilt2, &self.tilt2_deg),
        ]
    }
}

/// Which of a device's register tables a value is in (function code 3 or 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Table {
    Holding,
    Input,
}

impl Table {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Table::Holding => "holding",
            Table::Input => "input",
        }
    }
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RegisterSpec {
    /// The first register, 0-based (the address on the wire).
    pub address: u16,
    pub table: Table,
    #[serde(rename = "type")]
    pub ty: DataType,
    #[serde(default)]
    pub word_order: WordOrder,
    /// raw = value * scale + offset, in the sensor file's raw units.
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default)]
    pub offset: f64,
}

fn one() -> f64 {
    1.0
}

/// Where the source reaches its devices.
#[derive(Debug, Clone)]
pub(crate) enum Link {
    Tcp { address: String },
    Rtu { device: PathBuf, frame: SerialFrame },
}

/// A checked Modbus source: its link, timing and the devices' request plans.
#[derive(Debug, Clone)]
pub(crate) struct ModbusConfig {
    pub link: Link,
    pub timeout_s: f64,
    pub retry_s: f64,
    pub reconnect_max_s: f64,
    pub device_latency_s: f64,
    pub devices: Vec<DevicePlan>,
}

/// Wraps the site file so that only `[source]` is read (the rest was checked by `site`).
#[derive(Deserialize)]
struct Whole {
    source: ModbusSection,
}

/// A site channel as the register maps are checked against it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ChannelSpec {
    pub id: u32,
    /// Its sensor file is `kind = "tilt"`: it is fed `tilt1_deg, tilt2_deg`, no triad.
    pub tilt: bool,
    /// Its sensor file calibrates a magnetometer / a gyro (they must be mapped).
    pub has_mag: bool,
    pub has_gyro: bool,
}

/// Reads and checks the `[source]` table of `text` (the site file at `path`); `channels`
/// are the site's channels in slot order.
pub(crate) fn parse(
    path: &Path,
    text: &str,
    channels: &[ChannelSpec],
) -> Result<ModbusConfig, ModbusError> {
    let error = |offset: usize, key: &str, what: String| ModbusError::Config {
        path: path.to_owned(),
        line: crate::toml_text::line_of(text, offset),
        key: key.to_string(),
        what,
    };
    let whole: Whole = toml::from_str(text).map_err(|e| {
        let offset = e.span().map_or(0, |s| s.start);
        let key = crate::toml_text::key_at(text, offset).unwrap_or_else(|| "[source]".into());
        error(offset, &key, crate::table::clipped(e.message().trim(), 300))
    })?;
    let s = whole.source;
    let positive = |v: &Spanned<f64>, key: &str| {
        if v.get_ref().is_finite() && *v.get_ref() > 0.0 {
            Ok(*v.get_ref())
        } else {
            Err(error(
                v.span().start,
                key,
                format!("{} is not a positive number", v.get_ref()),
            ))
        }
    };
    let timeout_s = positive(&s.timeout_ms, "timeout_ms")? / 1000.0;
    let retry_s = positive(&s.retry_s, "retry_s")?;
    let reconnect_max_s = positive(&s.reconnect_max_s, "reconnect_max_s")?;
    let latency = *s.device_latency_ms.get_ref();
    if !(latency.is_finite() && latency >= 0.0) {
        return Err(error(
            s.device_latency_ms.span().start,
            "device_latency_ms",
            format!("{latency} is not a number of milliseconds, 0 or more"),
        ));
    }
    let link = match s.transport {
        TransportKind::Tcp => {
            let Some(address) = &s.address else {
                return Err(error(
                    0,
                    "address",
                    "transport = \"tcp\" needs address = \"host:port\"".into(),
                ));
            };
            if std::net::ToSocketAddrs::to_socket_addrs(address.get_ref().as_str()).is_err() {
                return Err(error(
                    address.span().start,
                    "address",
                    format!(
                        "\"{}\" is not a host:port this machine can resolve",
                        address.get_ref()
                    ),
                ));
            }
            Link::Tcp {
                address: address.get_ref().clone(),
            }
        }
        TransportKind::Rtu => rtu_link(&s, &error)?,
    };
    let devices = devices(text, &s, channels, &error)?;
    Ok(ModbusConfig {
        link,
        timeout_s,
        retry_s,
        reconnect_max_s,
        device_latency_s: latency / 1000.0,
        devices,
    })
}

type ErrorAt<'a> = dyn Fn(usize, &str, String) -> ModbusError + 'a;

fn rtu_link(s: &ModbusSection, error: &ErrorAt<'_>) -> Result<Link, ModbusError> {
    let Some(device) = &s.device else {
        return Err(error(
            0,
            "device",
            "transport = \"rtu\" needs device = \"/dev/tty...\"".into(),
        ));
    };
    let Some(baud) = &s.baud else {
        return Err(error(
            0,
            "baud",
            "transport = \"rtu\" needs baud (e.g. 19200)".into(),
        ));
    };
    if !(300..=4_000_000).contains(baud.get_ref()) {
        return Err(error(
            baud.span().start,
            "baud",
            format!("{} is not a baud rate in [300, 4000000]", baud.get_ref()),
        ));
    }
    if !(5..=8).contains(s.data_bits.get_ref()) {
        return Err(error(
            s.data_bits.span().start,
            "data_bits",
            format!("{} is not 5, 6, 7 or 8", s.data_bits.get_ref()),
        ));
    }
    if !(1..=2).contains(s.stop_bits.get_ref()) {
        return Err(error(
            s.stop_bits.span().start,
            "stop_bits",
            format!("{} is not 1 or 2", s.stop_bits.get_ref()),
        ));
    }
    // The device must be there and ours to open at the start; one that disappears later
    // (an adapter unplugged) is reopened with back-off.
    if let Err(e) = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(device.get_ref())
    {
        return Err(error(
            device.span().start,
            "device",
            format!("cannot open {}: {e}", device.get_ref().display()),
        ));
    }
    Ok(Link::Rtu {
        device: device.get_ref().clone(),
        frame: SerialFrame {
            baud: *baud.get_ref(),
            data_bits: *s.data_bits.get_ref(),
            parity: s.parity,
            stop_bits: *s.stop_bits.get_ref(),
        },
    })
}

/// A device's `registers`, each checked (a finite non-zero scale, inside the register
/// space): (column, register, offset in the text).
fn register_fields(
    d: &DeviceSection,
    key: &dyn Fn(&str) -> String,
    error: &ErrorAt<'_>,
) -> Result<Vec<(Column, RegisterSpec, usize)>, ModbusError> {
    let mut fields = Vec::new();
    for (column, spec) in d.registers.get_ref().by_column() {
        let Some(spec) = spec else { continue };
        let r = spec.get_ref();
        let k = key(&format!("registers.{}", column.name()));
        if !(r.scale.is_finite() && r.scale != 0.0 && r.offset.is_finite()) {
            return Err(error(
                spec.span().start,
                &k,
                format!(
                    "scale = {} and offset = {}: give a finite, non-zero scale and a finite offset",
                    r.scale, r.offset
                ),
            ));
        }
        if u32::from(r.address) + u32::from(r.ty.words()) > 65_536 {
            return Err(error(
                spec.span().start,
                &k,
                format!(
                    "a {} at address {} runs past the last register (65535)",
                    r.ty.name(),
                    r.address
                ),
            ));
        }
        fields.push((column, *r, spec.span().start));
    }
    Ok(fields)
}

/// The mapped columns against the channel's sensor file: the two tilts of a tilt-only
/// sensor and nothing else; otherwise whole triads, and every triad the file calibrates.
fn check_columns(
    spec: &ChannelSpec,
    fields: &[(Column, RegisterSpec, usize)],
    registers_error: &dyn Fn(String) -> ModbusError,
) -> Result<(), ModbusError> {
    let ChannelSpec {
        id: channel,
        tilt,
        has_mag,
        has_gyro,
    } = *spec;
    let mapped = |c: &[Column]| {
        c.iter()
            .filter(|c| fields.iter().any(|f| f.0 == **c))
            .count()
    };
    let refuse = |what: String| Err(registers_error(what));
    let triads = [
        ("a1, a2, a3", [Column::A1, Column::A2, Column::A3], !tilt),
        ("m1, m2, m3", [Column::M1, Column::M2, Column::M3], has_mag),
        ("w1, w2, w3", [Column::W1, Column::W2, Column::W3], has_gyro),
    ];
    let tilts = mapped(&[Column::Tilt1, Column::Tilt2]);
    if tilt {
        // A tilt-only sensor (docs/math.md, "Tilt-only sensors"): its two angles
        // become the gravity vector; it has no triads to map.
        if tilts != 2 {
            return refuse(format!(
                "channel {channel}'s sensor file is kind = \"tilt\": map tilt1_deg and tilt2_deg"
            ));
        }
        if let Some((names, _, _)) = triads.iter().find(|(_, cols, _)| mapped(cols) != 0) {
            return refuse(format!(
                "channel {channel}'s sensor file is kind = \"tilt\" (no triads): map tilt1_deg, tilt2_deg and temp_c only, not {names}"
            ));
        }
    } else if tilts != 0 {
        return refuse(format!(
            "tilt1_deg, tilt2_deg are for a tilt-only sensor: channel {channel}'s sensor file is not kind = \"tilt\" (map a1, a2, a3)"
        ));
    }
    for (names, cols, needed) in triads {
        let n = mapped(&cols);
        if (n != 0 || needed) && n != 3 {
            return refuse(format!(
                "map all of {names} or none{}",
                if needed {
                    format!(" (channel {channel}'s sensor file calibrates them: map them)")
                } else {
                    String::new()
                }
            ));
        }
    }
    Ok(())
}

fn devices(
    text: &str,
    s: &ModbusSection,
    channels: &[ChannelSpec],
    error: &ErrorAt<'_>,
) -> Result<Vec<DevicePlan>, ModbusError> {
    if s.devices.is_empty() {
        return Err(error(
            0,
            "devices",
            "no [[source.devices]]: give each device its unit, channel, poll_hz and registers"
                .into(),
        ));
    }
    let mut plans: Vec<DevicePlan> = Vec::with_capacity(s.devices.len());
    for (i, d) in s.devices.iter().enumerate() {
        let at = d.span().start;
        let d = d.get_ref();
        let key = |k: &str| format!("devices[{i}].{k}");
        let unit = *d.unit.get_ref();
        if !(1..=247).contains(&unit) {
            return Err(error(
                d.unit.span().start,
                &key("unit"),
                format!("{unit} is not a unit id in [1, 247]"),
            ));
        }
        if let Some(other) = plans.iter().find(|p| p.unit == unit) {
            return Err(error(
                d.unit.span().start,
                &key("unit"),
                format!(
                    "unit {unit} is configured twice (also at line {})",
                    other.line
                ),
            ));
        }
        let channel = *d.channel.get_ref();
        let Some(slot) = channels.iter().position(|c| c.id == channel) else {
            return Err(error(
                d.channel.span().start,
                &key("channel"),
                format!("channel {channel} is not one of the site's [[channels]]"),
            ));
        };
        if let Some(other) = plans.iter().find(|p| p.channel == channel) {
            return Err(error(
                d.channel.span().start,
                &key("channel"),
                format!(
                    "channel {channel} is fed by two devices (units {} and {unit})",
                    other.unit
                ),
            ));
        }
        let poll_hz = *d.poll_hz.get_ref();
        if !(poll_hz.is_finite() && poll_hz > 0.0 && poll_hz <= 1000.0) {
            return Err(error(
                d.poll_hz.span().start,
                &key("poll_hz"),
                format!("{poll_hz} is not a poll rate in (0, 1000] Hz"),
            ));
        }
        let fields = register_fields(d, &key, error)?;
        let tilt = channels[slot].tilt;
        check_columns(&channels[slot], &fields, &|what| {
            error(d.registers.span().start, &key("registers"), what)
        })?;
        let requests = plan::group(&fields).map_err(|o| {
            error(
                o.offset,
                &key(&format!("registers.{}", o.column.name())),
                o.what,
            )
        })?;
        plans.push(DevicePlan {
            unit,
            channel,
            slot: slot as u32,
            poll_hz,
            tilt,
            line: crate::toml_text::line_of(text, at),
            requests,
        });
    }
    Ok(plans)
}
