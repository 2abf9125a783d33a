//! The raw samples CSV (docs/interfaces.md): `channel,t_s,a1,a2,a3[,m1,m2,m3][,w1,w2,w3][,temp_c]`,
//! any column order, `x_` columns carried along unread. Tilt-only sensors (sensor file
//! `kind = "tilt"`) give `tilt1_deg,tilt2_deg` instead of `a1..a3`: a row whose tilt cells
//! are given and whose `a1..a3` are empty (or absent) enters as the ideal gravity vector
//! the tilts imply (`model::gravity_of_tilts`, docs/math.md, "Tilt-only sensors").

use std::collections::HashMap;
use std::path::Path;

use inclino_sdk::{Flag, InputColumns, RawInput};

use crate::table::{TableError, TableReader};

/// The columns a raw samples CSV may have (`x_` ones aside): the time, then the columns a
/// logger file's mapping may give (`SAMPLE_COLUMNS`).
const KNOWN: &[&str] = &[
    "t_s",
    "channel",
    "a1",
    "a2",
    "a3",
    "m1",
    "m2",
    "m3",
    "w1",
    "w2",
    "w3",
    "temp_c",
    "tilt1_deg",
    "tilt2_deg",
];

/// The columns of a sample besides its time: what a logger file's fields map to.
pub(crate) const SAMPLE_COLUMNS: &[&str] = KNOWN.split_at(1).1;

/// Column indices of one optional triad (all three or none).
fn triad_columns(
    table: &TableReader,
    names: [&str; 3],
    what: &str,
) -> Result<Option<[usize; 3]>, TableError> {
    let found = [
        table.column(names[0])?,
        table.column(names[1])?,
        table.column(names[2])?,
    ];
    match found {
        [Some(a), Some(b), Some(c)] => Ok(Some([a, b, c])),
        [None, None, None] => Ok(None),
        _ => Err(table.header_error(format!(
            "{what} columns {}: give all three or none",
            names.join(", ")
        ))),
    }
}

/// Reads raw samples with every check the contract asks for.
pub struct RawCsvReader {
    table: TableReader,
    channel: usize,
    t_s: usize,
    accel: Option<[usize; 3]>,
    /// `tilt1_deg, tilt2_deg` (tilt-only sensors).
    tilt: Option<[usize; 2]>,
    mag: Option<[usize; 3]>,
    gyro: Option<[usize; 3]>,
    temp_c: Option<usize>,
    slots: HashMap<u32, u32>,
    /// Rows seen per slot: the sequence number of a file's samples.
    rows_per_slot: Vec<u64>,
    /// Channels not in the table are given the next slot (`open_any`), not refused.
    any_channel: bool,
    /// The `x_` columns, in file order: carried into `process`'s results unread.
    carried: Vec<usize>,
}

impl RawCsvReader {
    /// Opens `path` and checks its header; `channel_ids` is the site's channel table in
    /// slot order.
    pub fn open(path: &Path, channel_ids: &[u32]) -> Result<Self, TableError> {
        Self::from_table(TableReader::open(path)?, channel_ids)
    }

    /// Checks the header of a table already opened (`TableReader::from_reader` for text
    /// that is not a file).
    pub fn from_table(table: TableReader, channel_ids: &[u32]) -> Result<Self, TableError> {
        table.refuse_unknown_columns(KNOWN)?;
        let tilt = match (table.column("tilt1_deg")?, table.column("tilt2_deg")?) {
            (Some(a), Some(b)) => Some([a, b]),
            (None, None) => None,
            _ => {
                return Err(table
                    .header_error("tilt columns tilt1_deg, tilt2_deg: give both or none".into()));
            }
        };
        let accel = match tilt {
            None => Some([
                table.required_column("a1")?,
                table.required_column("a2")?,
                table.required_column("a3")?,
            ]),
            Some(_) => triad_columns(&table, ["a1", "a2", "a3"], "accelerometer")?,
        };
        let reader = RawCsvReader {
            channel: table.required_column("channel")?,
            t_s: table.required_column("t_s")?,
            accel,
            tilt,
            mag: triad_columns(&table, ["m1", "m2", "m3"], "magnetometer")?,
            gyro: triad_columns(&table, ["w1", "w2", "w3"], "gyro")?,
            temp_c: table.column("temp_c")?,
            slots: channel_ids
                .iter()
                .enumerate()
                .map(|(slot, id)| (*id, slot as u32))
                .collect(),
            rows_per_slot: vec![0; channel_ids.len()],
            any_channel: false,
            carried: table
                .header()
                .iter()
                .enumerate()
                .filter(|(_, name)| name.starts_with("x_"))
                .map(|(i, _)| i)
                .collect(),
            table,
        };
        Ok(reader)
    }

    /// Opens `path` without a site: every channel id is taken, each given the next slot in
    /// order of first appearance (for `inclino import`).
    pub fn open_any(path: &Path) -> Result<Self, TableError> {
        Self::any_from_table(TableReader::open(path)?)
    }

    /// `open_any` over a table already opened.
    pub fn any_from_table(table: TableReader) -> Result<Self, TableError> {
        let mut reader = Self::from_table(table, &[])?;
        reader.any_channel = true;
        Ok(reader)
    }

    /// The optional columns this file carries.
    pub fn inputs(&self) -> InputColumns {
        InputColumns {
            magnetometer: self.mag.is_some(),
            gyro: self.gyro.is_some(),
            temperature: self.temp_c.is_some(),
        }
    }

    /// The `x_` columns' names, in file order.
    pub(crate) fn carried_names(&self) -> Vec<&str> {
        self.carried
            .iter()
            .map(|&i| self.table.header()[i].as_str())
            .collect()
    }

    /// Appends the current row's `x_` cells to `out`, each after a comma, quoted as CSV
    /// where it needs it (so a cell reads back as it was read).
    pub(crate) fn push_carried_cells(&self, out: &mut String) {
        for &i in &self.carried {
            out.push(',');
            let cell = &self.table.fields()[i];
            if cell.contains([',', '"', '\n', '\r']) {
                out.push('"');
                out.push_str(&cell.replace('"', "\"\""));
                out.push('"');
            } else {
                out.push_str(cell);
            }
        }
    }

    /// Line number of the last row read.
    pub fn line(&self) -> usize {
        self.table.line()
    }

    pub fn table(&self) -> &TableReader {
        &self.table
    }

    /// The next sample, or `None` at the end. A failed reading (empty, NaN, inf) is a
    /// sample flagged `invalid_input`, not an error.
    pub fn next_sample(&mut self) -> Result<Option<RawInput>, TableError> {
        if !self.table.next_row()? {
            return Ok(None);
        }
        let t = &self.table;
        let text = &t.fields()[self.channel];
        let channel: u32 = text.parse().map_err(|_| {
            t.cell_error(
                self.channel,
                "is not a channel id (an integer from 0 to 4294967295)",
            )
        })?;
        let slot = match self.slots.get(&channel) {
            Some(slot) => *slot,
            None if self.any_channel => {
                let slot = self.rows_per_slot.len() as u32;
                self.slots.insert(channel, slot);
                self.rows_per_slot.push(0);
                slot
            }
            None => {
                return Err(
                    t.cell_error(self.channel, "is not a channel configured in the site file")
                );
            }
        };
        let t = &self.table;
        let t_s = t.number(self.t_s)?;
        let mut flags = 0;
        let mut reading = |col: usize| -> Result<f64, TableError> {
            Ok(t.reading(col)?.unwrap_or_else(|| {
                flags |= Flag::INVALID_INPUT.0;
                f64::NAN
            }))
        };
        let triad = |cols: Option<[usize; 3]>,
                     reading: &mut dyn FnMut(usize) -> Result<f64, TableError>|
         -> Result<[f64; 3], TableError> {
            match cols {
                Some([a, b, c]) => Ok([reading(a)?, reading(b)?, reading(c)?]),
                None => Ok([f64::NAN; 3]),
            }
        };
        let empty = |col: usize| t.fields()[col].trim().is_empty();
        let tilt_row = self.tilt.filter(|[a, b]| {
            !(empty(*a) && empty(*b)) && self.accel.is_none_or(|c| c.iter().all(|k| empty(*k)))
        });
        let accel = match tilt_row {
            Some([a, b]) => {
                let (t1, t2) = (reading(a)?, reading(b)?);
                match inclino_sdk::model::gravity_of_tilts(t1.to_radians(), t2.to_radians()) {
                    Some(g) => g,
                    None => {
                        if t1.is_finite() && t2.is_finite() {
                            return Err(t.cell_error(
                                a,
                                "and tilt2_deg imply no gravity vector (sin^2 tilt1 + sin^2 tilt2 > 1)",
                            ));
                        }
                        // A failed reading: `reading` flagged it.
                        [f64::NAN; 3]
                    }
                }
            }
            // A tilt-only file's row with neither tilt given: a failed reading.
            None if self.accel.is_none() => {
                let (a, b) = (self.tilt.unwrap()[0], self.tilt.unwrap()[1]);
                reading(a)?;
                reading(b)?;
                [f64::NAN; 3]
            }
            None => triad(self.accel, &mut reading)?,
        };
        // A tilt row has no triads: their empty cells are not failed readings.
        let (mag, gyro) = match tilt_row {
            Some(_) => ([f64::NAN; 3], [f64::NAN; 3]),
            None => (
                triad(self.mag, &mut reading)?,
                triad(self.gyro, &mut reading)?,
            ),
        };
        let temp_c = match self.temp_c {
            Some(c) => reading(c)?,
            None => f64::NAN,
        };
        let seq = self.rows_per_slot[slot as usize];
        self.rows_per_slot[slot as usize] += 1;
        Ok(Some(RawInput {
            slot,
            channel,
            seq,
            t_s,
            temp_c,
            accel,
            mag,
            gyro,
            flags,
        }))
    }
}
