//! `inclino modbus probe` (docs/modbus.md): reads a range of registers from one unit and
//! prints each register raw, with the value every data type and word order would decode
//! from the registers starting there, so an engineer can find a sensor's map on site.

use std::path::PathBuf;
use std::time::Duration;

use tokio_modbus::client::Reader;
use tokio_modbus::slave::{Slave, SlaveContext};

use super::codec::{DataType, WordOrder, decode};
use super::config::{Link, Parity, Table};
use super::plan::{MAX_REGISTERS, SerialFrame};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportArg {
    Tcp,
    Rtu,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TableArg {
    Holding,
    Input,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ParityArg {
    Even,
    Odd,
    None,
}

/// `inclino modbus probe`.
#[derive(Debug, Clone, clap::Args)]
pub struct ProbeArgs {
    #[arg(long, value_enum)]
    pub transport: TransportArg,
    /// TCP: host:port.
    #[arg(long)]
    pub address: Option<String>,
    /// RTU: the serial device.
    #[arg(long)]
    pub device: Option<PathBuf>,
    #[arg(long, default_value_t = 19_200)]
    pub baud: u32,
    #[arg(long, value_enum, default_value_t = ParityArg::Even)]
    pub parity: ParityArg,
    #[arg(long = "stop-bits", default_value_t = 1)]
    pub stop_bits: u8,
    #[arg(long = "data-bits", default_value_t = 8)]
    pub data_bits: u8,
    /// The unit id.
    #[arg(long)]
    pub unit: u8,
    /// First..last register, 0-based, inclusive (e.g. 0..13).
    #[arg(long)]
    pub registers: String,
    #[arg(long, value_enum, default_value_t = TableArg::Holding)]
    pub table: TableArg,
    /// How long to wait for the answer, ms.
    #[arg(long = "timeout-ms", default_value_t = 1000)]
    pub timeout_ms: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error("modbus probe: {0}")]
    Args(String),
    #[error("modbus probe: cannot reach the device: {0}")]
    Io(#[from] std::io::Error),
    #[error("modbus probe: unit {unit} gave no answer within {ms} ms")]
    Timeout { unit: u8, ms: u64 },
    #[error("modbus probe: unit {unit} answered with exception {code} ({name})")]
    Exception { unit: u8, code: u8, name: String },
    #[error("modbus probe: {0}")]
    Protocol(String),
}

fn parse_range(text: &str) -> Result<(u16, u16), ProbeError> {
    let bad = || {
        ProbeError::Args(format!(
            "--registers {text}: give first..last, 0-based and inclusive (e.g. 0..13)"
        ))
    };
    let (a, b) = text.split_once("..").ok_or_else(bad)?;
    let first: u16 = a.trim().parse().map_err(|_| bad())?;
    let last: u16 = b.trim().parse().map_err(|_| bad())?;
    if last < first {
        return Err(bad());
    }
    let count = u32::from(last) - u32::from(first) + 1;
    if count > u32::from(MAX_REGISTERS) {
        return Err(ProbeError::Args(format!(
            "--registers {text}: {count} registers; one request reads at most {MAX_REGISTERS}"
        )));
    }
    Ok((first, count as u16))
}

/// Reads the registers and returns the printed table.
pub fn run(args: &ProbeArgs) -> Result<String, ProbeError> {
    let (first, count) = parse_range(&args.registers)?;
    let link = match args.transport {
        TransportArg::Tcp => Link::Tcp {
            address: args.address.clone().ok_or_else(|| {
                ProbeError::Args("--transport tcp needs --address host:port".into())
            })?,
        },
        TransportArg::Rtu => Link::Rtu {
            device: args
                .device
                .clone()
                .ok_or_else(|| ProbeError::Args("--transport rtu needs --device PATH".into()))?,
            frame: SerialFrame {
                baud: args.baud,
                data_bits: args.data_bits,
                parity: match args.parity {
                    ParityArg::Even => Parity::Even,
                    ParityArg::Odd => Parity::Odd,
                    ParityArg::None => Parity::None,
                },
                stop_bits: args.stop_bits,
            },
        },
    };
    let table = match args.table {
        TableArg::Holding => Table::Holding,
        TableArg::Input => Table::Input,
    };
    let timeout = Duration::from_millis(args.timeout_ms);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()?;
    let words = rt.block_on(async {
        let (mut ctx, _) = super::poll::open(&link, timeout).await?;
        ctx.set_slave(Slave(args.unit));
        let read = async {
            match table {
                Table::Holding => ctx.read_holding_registers(first, count).await,
                Table::Input => ctx.read_input_registers(first, count).await,
            }
        };
        match tokio::time::timeout(timeout, read).await {
            Err(_) => Err(ProbeError::Timeout {
                unit: args.unit,
                ms: args.timeout_ms,
            }),
            Ok(Ok(Ok(words))) => Ok(words),
            Ok(Ok(Err(code))) => Err(ProbeError::Exception {
                unit: args.unit,
                code: u8::from(code),
                name: format!("{code}"),
            }),
            Ok(Err(e)) => Err(ProbeError::Protocol(e.to_string())),
        }
    })?;
    Ok(format_table(args.unit, table, first, &words))
}

/// One line a register: its address, hex and decimal, then what each data type and word
/// order decodes from the registers starting at it (empty past the end of the range).
pub(crate) fn format_table(unit: u8, table: Table, first: u16, words: &[u16]) -> String {
    let mut out = format!(
        "unit {unit}, {} registers {}..{}\n",
        table.name(),
        first,
        u32::from(first) + words.len() as u32 - 1
    );
    let mut header = format!("{:>7} {:>6} {:>6}", "address", "hex", "int16");
    for ty in DataType::ALL {
        for order in [WordOrder::Big, WordOrder::Little] {
            if ty.words() == 1 && order == WordOrder::Little {
                continue;
            }
            let name = if ty.words() == 1 {
                ty.name().to_string()
            } else {
                format!("{}/{}", ty.name(), order.name())
            };
            if ty != DataType::Int16 {
                header.push_str(&format!(" {name:>24}"));
            }
        }
    }
    out.push_str(&header);
    out.push('\n');
    for i in 0..words.len() {
        let mut line = format!(
            "{:>7} {:>6} {:>6}",
            u32::from(first) + i as u32,
            format!("0x{:04X}", words[i]),
            decode(&words[i..=i], DataType::Int16, WordOrder::Big)
        );
        for ty in DataType::ALL {
            for order in [WordOrder::Big, WordOrder::Little] {
                if (ty.words() == 1 && order == WordOrder::Little) || ty == DataType::Int16 {
                    continue;
                }
                let n = usize::from(ty.words());
                let cell = if i + n <= words.len() {
                    number(decode(&words[i..i + n], ty, order))
                } else {
                    String::new()
                };
                line.push_str(&format!(" {cell:>24}"));
            }
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

/// Short enough for a column: plain where it reads well, in exponent form otherwise
/// (a float read from the wrong registers is often tiny or huge).
fn number(v: f64) -> String {
    if v == 0.0 || (1e-4..1e15).contains(&v.abs()) || !v.is_finite() {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse_and_are_bounded() {
        assert_eq!(parse_range("0..13").ok(), Some((0, 14)));
        assert_eq!(parse_range("100..100").ok(), Some((100, 1)));
        assert!(parse_range("5..4").is_err());
        assert!(parse_range("0..125").is_err());
        assert!(parse_range("0-4").is_err());
    }

    #[test]
    fn the_table_decodes_each_type_from_each_address() {
        // 1.0f32 big-endian at 0, then 0xFFFF.
        let t = format_table(1, Table::Input, 10, &[0x3F80, 0x0000, 0xFFFF]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 5, "{t}");
        assert!(lines[2].starts_with("     10 0x3F80  16256"), "{t}");
        let cells: Vec<&str> = lines[2].split_whitespace().collect();
        // address hex int16 uint16 int32/b int32/l uint32/b uint32/l float32/b float32/l
        assert_eq!(cells[4], "1065353216");
        assert_eq!(cells[5], "16256");
        assert_eq!(cells[8], "1");
        // Too few registers left for a float64: empty.
        assert_eq!(cells.len(), 10, "{t}");
        let last: Vec<&str> = lines[4].split_whitespace().collect();
        assert_eq!(&last[..4], ["12", "0xFFFF", "-1", "65535"]);
    }
}
