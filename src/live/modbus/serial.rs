//! A serial line for Modbus RTU: the device opened at the site's baud rate, data bits,
//! parity and stop bits (tokio-serial), read and written through tokio's reactor.

use std::path::Path;

use tokio_serial::{DataBits, SerialPortBuilderExt, SerialStream, StopBits};

use super::config::Parity;
use super::plan::SerialFrame;

/// Opens `path`; must run inside the tokio runtime.
pub(crate) fn open(path: &Path, frame: &SerialFrame) -> std::io::Result<SerialStream> {
    let data_bits = match frame.data_bits {
        5 => DataBits::Five,
        6 => DataBits::Six,
        7 => DataBits::Seven,
        _ => DataBits::Eight,
    };
    let parity = match frame.parity {
        Parity::None => tokio_serial::Parity::None,
        Parity::Even => tokio_serial::Parity::Even,
        Parity::Odd => tokio_serial::Parity::Odd,
    };
    let stop_bits = if frame.stop_bits == 2 {
        StopBits::Two
    } else {
        StopBits::One
    };
    let mut port = tokio_serial::new(path.to_string_lossy(), frame.baud)
        .data_bits(data_bits)
        .parity(parity)
        .stop_bits(stop_bits)
        .open_native_async()
        .map_err(std::io::Error::from)?;
    // One master on the bus: no other process opens the line under us.
    let _ = port.set_exclusive(true);
    Ok(port)
}
