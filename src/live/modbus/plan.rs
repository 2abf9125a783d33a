//! What a Modbus source asks for: each device's register map grouped into as few read
//! requests as it allows (contiguous registers of one table, at most 125 a request, the
//! protocol's limit), and the time those requests take on a serial bus (docs/modbus.md,
//! "Bus budget").

use inclino_sdk::RawInput;

use super::codec::{self, DataType, WordOrder};
use super::config::{Parity, RegisterSpec, Table};

/// The protocol's limit on registers in one read request (function codes 3 and 4).
pub(crate) const MAX_REGISTERS: u16 = 125;

/// A raw column a register feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Column {
    A1,
    A2,
    A3,
    M1,
    M2,
    M3,
    W1,
    W2,
    W3,
    TempC,
    /// A tilt-only sensor's angles, degrees: held in `accel[0]`, `accel[1]` until the poll
    /// has all of them, then turned into the gravity vector (`DevicePlan::finish`).
    Tilt1,
    Tilt2,
}

impl Column {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Column::A1 => "a1",
            Column::A2 => "a2",
            Column::A3 => "a3",
            Column::M1 => "m1",
            Column::M2 => "m2",
            Column::M3 => "m3",
            Column::W1 => "w1",
            Column::W2 => "w2",
            Column::W3 => "w3",
            Column::TempC => "temp_c",
            Column::Tilt1 => "tilt1_deg",
            Column::Tilt2 => "tilt2_deg",
        }
    }

    /// Sets this column of a sample.
    pub(crate) fn set(self, s: &mut RawInput, v: f64) {
        match self {
            Column::A1 => s.accel[0] = v,
            Column::A2 => s.accel[1] = v,
            Column::A3 => s.accel[2] = v,
            Column::M1 => s.mag[0] = v,
            Column::M2 => s.mag[1] = v,
            Column::M3 => s.mag[2] = v,
            Column::W1 => s.gyro[0] = v,
            Column::W2 => s.gyro[1] = v,
            Column::W3 => s.gyro[2] = v,
            Column::TempC => s.temp_c = v,
            Column::Tilt1 => s.accel[0] = v,
            Column::Tilt2 => s.accel[1] = v,
        }
    }
}

/// One value in a request's response.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Field {
    pub column: Column,
    /// Its first register's index in the response.
    pub word: usize,
    pub ty: DataType,
    pub order: WordOrder,
    pub scale: f64,
    pub offset: f64,
}

impl Field {
    /// The raw value from a response's registers.
    pub(crate) fn value(&self, words: &[u16]) -> f64 {
        let w = &words[self.word..self.word + usize::from(self.ty.words())];
        codec::decode(w, self.ty, self.order) * self.scale + self.offset
    }
}

/// One read request.
#[derive(Debug, Clone)]
pub(crate) struct Request {
    pub table: Table,
    pub address: u16,
    pub count: u16,
    pub fields: Vec<Field>,
}

/// One device: its unit id, the channel it feeds, its rate and its requests.
#[derive(Debug, Clone)]
pub(crate) struct DevicePlan {
    pub unit: u8,
    pub channel: u32,
    pub slot: u32,
    pub poll_hz: f64,
    /// A tilt-only sensor: its answers are `tilt1_deg, tilt2_deg` (and `temp_c`).
    pub tilt: bool,
    /// The line of its `[[source.devices]]` table.
    pub line: usize,
    pub requests: Vec<Request>,
}

impl DevicePlan {
    /// Completes a sample every request of a poll answered: a tilt-only sensor's angles
    /// (in `accel[0]`, `accel[1]`, degrees) become the gravity vector
    /// `g = (sin t1, sin t2, sqrt(1 - sin^2 t1 - sin^2 t2))` as a raw CSV's tilt row does
    /// (`inclino_sdk::model::gravity_of_tilts`); angles that are not finite or imply no
    /// such vector (`sin^2 t1 + sin^2 t2 > 1`) are a failed reading, flagged
    /// `invalid_input`, with no gravity vector.
    pub(crate) fn finish(&self, s: &mut RawInput) {
        if !self.tilt {
            return;
        }
        let (t1, t2) = (s.accel[0], s.accel[1]);
        match inclino_sdk::model::gravity_of_tilts(t1.to_radians(), t2.to_radians()) {
            Some(g) => s.accel = g,
            None => {
                s.accel = [f64::NAN; 3];
                s.flags |= inclino_sdk::Flag::INVALID_INPUT.0;
            }
        }
    }
}

/// Why a register map cannot be read.
pub(crate) struct MapError {
    pub column: Column,
    /// Where the offending entry starts in the site file.
    pub offset: usize,
    pub what: String,
}

/// Groups a device's fields (column, register, the entry's offset in the site file) into
/// requests: per table, by address, a run of registers with no hole between them and at
/// most `MAX_REGISTERS` long is one request. Registers shared by two columns are refused.
pub(crate) fn group(fields: &[(Column, RegisterSpec, usize)]) -> Result<Vec<Request>, MapError> {
    let mut sorted: Vec<&(Column, RegisterSpec, usize)> = fields.iter().collect();
    sorted.sort_by_key(|(_, r, _)| (r.table, r.address));
    let mut requests: Vec<Request> = Vec::new();
    let mut prev: Option<&(Column, RegisterSpec, usize)> = None;
    for f in sorted {
        let (column, r, offset) = *f;
        let words = r.ty.words();
        if let Some((pc, pr, _)) = prev
            && pr.table == r.table
            && u32::from(r.address) < u32::from(pr.address) + u32::from(pr.ty.words())
        {
            return Err(MapError {
                column,
                offset,
                what: format!(
                    "{} registers {}..{} overlap {}'s {}..{} ({} table)",
                    column.name(),
                    r.address,
                    u32::from(r.address) + u32::from(words) - 1,
                    pc.name(),
                    pr.address,
                    u32::from(pr.address) + u32::from(pr.ty.words()) - 1,
                    r.table.name()
                ),
            });
        }
        prev = Some(f);
        let field = |word: usize| Field {
            column,
            word,
            ty: r.ty,
            order: r.word_order,
            scale: r.scale,
            offset: r.offset,
        };
        if let Some(q) = requests.last_mut()
            && q.table == r.table
            && u32::from(q.address) + u32::from(q.count) == u32::from(r.address)
            && q.count + words <= MAX_REGISTERS
        {
            q.fields.push(field(usize::from(q.count)));
            q.count += words;
            continue;
        }
        requests.push(Request {
            table: r.table,
            address: r.address,
            count: words,
            fields: vec![field(0)],
        });
    }
    Ok(requests)
}

/// A serial line's character frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SerialFrame {
    pub baud: u32,
    pub data_bits: u8,
    pub parity: Parity,
    pub stop_bits: u8,
}

impl SerialFrame {
    /// Bits on the wire per byte: start, data, parity, stop.
    pub(crate) fn bits_per_char(&self) -> u32 {
        1 + u32::from(self.data_bits)
            + u32::from(self.parity != Parity::None)
            + u32::from(self.stop_bits)
    }

    /// Seconds one byte takes.
    pub(crate) fn char_s(&self) -> f64 {
        f64::from(self.bits_per_char()) / f64::from(self.baud)
    }
}

/// Bytes of an RTU read request: unit, function, address (2), count (2), CRC (2).
pub(crate) const REQUEST_BYTES: u32 = 8;

/// Bytes of an RTU read response of `count` registers: unit, function, byte count, data,
/// CRC (2).
pub(crate) fn response_bytes(count: u16) -> u32 {
    5 + 2 * u32::from(count)
}

/// The silence that ends an RTU frame, in character times (the standard's 3.5; at over
/// 19 200 baud it fixes 1.75 ms instead).
pub(crate) fn frame_gap_s(frame: &SerialFrame) -> f64 {
    if frame.baud > 19_200 {
        1.75e-3
    } else {
        3.5 * frame.char_s()
    }
}

/// How long one poll of a device keeps the bus: per request, the request's and the
/// response's bytes, the silence after each, and the device's latency.
pub(crate) fn poll_s(device: &DevicePlan, frame: &SerialFrame, latency_s: f64) -> f64 {
    device
        .requests
        .iter()
        .map(|r| {
            f64::from(REQUEST_BYTES + response_bytes(r.count)) * frame.char_s()
                + 2.0 * frame_gap_s(frame)
                + latency_s
        })
        .sum()
}

/// A serial bus's time budget: what each device's polls take and the share of the bus
/// the configured rates use.
#[derive(Debug, Clone)]
pub(crate) struct BusBudget {
    /// Per device: seconds one poll keeps the bus.
    pub poll_s: Vec<f64>,
    /// Bus seconds used per second at the configured rates (over 1: cannot fit).
    pub load: f64,
    /// The rate every device could be polled at if all were polled equally often, Hz.
    pub max_equal_hz: f64,
}

impl BusBudget {
    pub(crate) fn of(devices: &[DevicePlan], frame: &SerialFrame, latency_s: f64) -> Self {
        let poll_s: Vec<f64> = devices
            .iter()
            .map(|d| poll_s(d, frame, latency_s))
            .collect();
        let load = devices
            .iter()
            .zip(&poll_s)
            .map(|(d, s)| d.poll_hz * s)
            .sum();
        let round: f64 = poll_s.iter().sum();
        Self {
            poll_s,
            load,
            max_equal_hz: 1.0 / round,
        }
    }

    /// The lines `inclino run` prints at the start.
    pub(crate) fn describe(&self, devices: &[DevicePlan], frame: &SerialFrame) -> String {
        let mut s = format!(
            "modbus rtu bus budget: {} baud, {} bits a character ({:.4} ms), {} device(s): \
             load {:.1} % at the configured rates; every device polled equally: at most {:.3} Hz each\n",
            frame.baud,
            frame.bits_per_char(),
            frame.char_s() * 1e3,
            devices.len(),
            self.load * 100.0,
            self.max_equal_hz
        );
        for (d, p) in devices.iter().zip(&self.poll_s) {
            s.push_str(&format!(
                "  unit {} (channel {}): {} request(s), {:.2} ms a poll, {} Hz: {:.1} % of the bus\n",
                d.unit,
                d.channel,
                d.requests.len(),
                p * 1e3,
                d.poll_hz,
                d.poll_hz * p * 100.0
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(address: u16, table: Table, ty: DataType) -> RegisterSpec {
        RegisterSpec {
            address,
            table,
            ty,
            word_order: WordOrder::Big,
            scale: 1.0,
            offset: 0.0,
        }
    }

    #[test]
    fn contiguous_registers_of_one_table_are_one_request() {
        let f = [
            (Column::A2, spec(2, Table::Input, DataType::Float32), 0),
            (Column::A1, spec(0, Table::Input, DataType::Float32), 0),
            (Column::A3, spec(4, Table::Input, DataType::Float32), 0),
            (Column::TempC, spec(12, Table::Holding, DataType::Int16), 0),
            // A hole at 6..9: a second input request.
            (Column::M1, spec(10, Table::Input, DataType::Int16), 0),
        ];
        let r = group(&f).ok().unwrap();
        assert_eq!(r.len(), 3);
        assert_eq!(
            (r[0].table, r[0].address, r[0].count),
            (Table::Holding, 12, 1)
        );
        assert_eq!((r[1].table, r[1].address, r[1].count), (Table::Input, 0, 6));
        let words: Vec<usize> = r[1].fields.iter().map(|f| f.word).collect();
        assert_eq!(words, [0, 2, 4]);
        assert_eq!((r[2].address, r[2].count), (10, 1));
    }

    #[test]
    fn holes_split_requests_and_overlaps_are_refused() {
        // Twelve columns of at most four registers never reach the limit; a hole splits.
        let f = [
            (Column::A1, spec(120, Table::Holding, DataType::Float32), 0),
            (Column::A2, spec(0, Table::Holding, DataType::Uint16), 0),
        ];
        assert_eq!(group(&f).ok().unwrap().len(), 2);
        let f = [
            (Column::A1, spec(0, Table::Holding, DataType::Float64), 0),
            (Column::A2, spec(3, Table::Holding, DataType::Int16), 7),
            (Column::A3, spec(3, Table::Input, DataType::Int16), 9),
        ];
        let e = group(&f).err().unwrap();
        assert_eq!(e.offset, 7);
        assert!(
            e.what.contains("a2 registers 3..3 overlap a1's 0..3"),
            "{}",
            e.what
        );
    }

    #[test]
    fn a_tilt_devices_angles_become_its_gravity_vector_or_a_flagged_failed_reading() {
        let plan = |tilt: bool| DevicePlan {
            unit: 5,
            channel: 5,
            slot: 0,
            poll_hz: 1.0,
            tilt,
            line: 0,
            requests: vec![],
        };
        let sample = |t1: f64, t2: f64| {
            let mut s = RawInput {
                slot: 0,
                channel: 5,
                seq: 0,
                t_s: 0.0,
                temp_c: f64::NAN,
                accel: [f64::NAN; 3],
                mag: [f64::NAN; 3],
                gyro: [f64::NAN; 3],
                flags: 0,
            };
            Column::Tilt1.set(&mut s, t1);
            Column::Tilt2.set(&mut s, t2);
            s
        };
        let mut s = sample(1.25, -3.5);
        plan(true).finish(&mut s);
        let g = inclino_sdk::model::gravity_of_tilts(1.25f64.to_radians(), (-3.5f64).to_radians())
            .unwrap();
        assert_eq!(s.accel.map(f64::to_bits), g.map(f64::to_bits));
        assert_eq!(s.flags, 0);
        let (t1, t2) = inclino_sdk::model::tilt_rad(&nalgebra::Vector3::from(s.accel));
        assert!((t1.to_degrees() - 1.25).abs() < 1e-12 && (t2.to_degrees() + 3.5).abs() < 1e-12);
        // Angles that imply no gravity vector, or a register decoding to NaN.
        for (t1, t2) in [(60.0, 60.0), (f64::NAN, 1.0)] {
            let mut s = sample(t1, t2);
            plan(true).finish(&mut s);
            assert!(s.accel.iter().all(|v| v.is_nan()), "{:?}", s.accel);
            assert_eq!(s.flags, inclino_sdk::Flag::INVALID_INPUT.0);
        }
        // A triad device's sample is left as its registers gave it.
        let mut s = sample(0.5, 0.25);
        plan(false).finish(&mut s);
        assert_eq!((s.accel[0], s.accel[1], s.flags), (0.5, 0.25, 0));
    }

    #[test]
    fn the_bus_budget_counts_every_byte_and_silence() {
        // 32 devices at 19 200 baud, 8E1 (11 bits a character), each one request of 13
        // registers: request 8 + response 31 bytes + 2 x 3.5 characters = 46 characters.
        let frame = SerialFrame {
            baud: 19_200,
            data_bits: 8,
            parity: Parity::Even,
            stop_bits: 1,
        };
        assert_eq!(frame.bits_per_char(), 11);
        let device = |unit: u8| DevicePlan {
            unit,
            channel: u32::from(unit),
            slot: 0,
            poll_hz: 1.0,
            tilt: false,
            line: 0,
            requests: vec![Request {
                table: Table::Input,
                address: 0,
                count: 13,
                fields: vec![],
            }],
        };
        let devices: Vec<_> = (1..=32).map(device).collect();
        let b = BusBudget::of(&devices, &frame, 0.0);
        let one = 46.0 * 11.0 / 19_200.0;
        assert!((b.poll_s[0] - one).abs() < 1e-12);
        assert!((b.load - 32.0 * one).abs() < 1e-12);
        assert!((b.max_equal_hz - 1.0 / (32.0 * one)).abs() < 1e-9);
    }
}
