//! A serial line for Modbus RTU: the device opened at the site's baud rate, data bits,
//! parity and stop bits (tokio-serial), read and written through tokio's reactor.

use std::path::Path;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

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

/// The serial line with a tap on what it receives: tokio-modbus resynchronises silently
/// past a frame whose CRC is wrong (the request then times out), so the poller looks at
/// the bytes that came after its request to tell a corrupted answer from no answer.
pub(crate) struct Tapped {
    port: SerialStream,
    seen: Arc<Mutex<Vec<u8>>>,
}

/// What the line received since the last request went out.
pub(crate) type Seen = Arc<Mutex<Vec<u8>>>;

impl Tapped {
    pub(crate) fn new(port: SerialStream) -> (Tapped, Seen) {
        let seen: Seen = Arc::default();
        (
            Tapped {
                port,
                seen: seen.clone(),
            },
            seen,
        )
    }
}

impl AsyncRead for Tapped {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.port).poll_read(cx, buf);
        if let Poll::Ready(Ok(())) = &r {
            let new = &buf.filled()[before..];
            self.seen
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .extend_from_slice(new);
        }
        r
    }
}

impl AsyncWrite for Tapped {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        // A new request: what came before is not its answer.
        self.seen.lock().unwrap_or_else(|e| e.into_inner()).clear();
        Pin::new(&mut self.port).poll_write(cx, data)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.port).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.port).poll_shutdown(cx)
    }
}

/// CRC-16/MODBUS (reflected polynomial 0xA001, initial value 0xFFFF).
pub(crate) fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= u16::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xA001
            } else {
                crc >> 1
            };
        }
    }
    crc
}

/// Whether `seen` holds a complete read response (or exception) from `unit` whose CRC is
/// wrong.
pub(crate) fn corrupted_answer(seen: &[u8], unit: u8) -> bool {
    let Some(start) = seen.iter().position(|b| *b == unit) else {
        return false;
    };
    let f = &seen[start..];
    if f.len() < 5 {
        return false;
    }
    let len = if f[1] & 0x80 != 0 {
        5
    } else {
        3 + usize::from(f[2]) + 2
    };
    if f.len() < len {
        return false;
    }
    let crc = u16::from_le_bytes([f[len - 2], f[len - 1]]);
    crc16(&f[..len - 2]) != crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_of_the_standard_example_and_a_damaged_answer() {
        // Read one holding register of unit 1: 01 03 00 00 00 01, CRC 84 0A (the
        // specification's example).
        assert_eq!(
            crc16(&[0x01, 0x03, 0x00, 0x00, 0x00, 0x01]).to_le_bytes(),
            [0x84, 0x0A]
        );
        let mut answer = vec![0x01, 0x03, 0x02, 0x12, 0x34];
        let crc = crc16(&answer).to_le_bytes();
        answer.extend_from_slice(&crc);
        assert!(!corrupted_answer(&answer, 1));
        let last = answer.len() - 1;
        answer[last] ^= 0xFF;
        assert!(corrupted_answer(&answer, 1));
        // Incomplete: not (yet) corrupted.
        assert!(!corrupted_answer(&answer[..4], 1));
    }
}
