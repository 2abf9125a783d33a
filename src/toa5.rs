//! Campbell Scientific TOA5 files (the ASCII table export of CR1000/CR6/CR3000 loggers and
//! LoggerNet): four header lines (environment, field names, units, processing), then one
//! comma-separated row per record, text in double quotes.
//!
//! ```text
//! "TOA5","Station","CR1000X","1234","CR1000X.Std.04","CPU:incl.CR1X","5678","Incl"
//! "TIMESTAMP","RECORD","a1","a2","a3","temp_c"
//! "TS","RN","V","V","V","Deg C"
//! "","","Smp","Smp","Smp","Smp"
//! "2026-12-13 00:00:00",0,0.0123,-0.0040,0.9998,14.2
//! ```
//!
//! How columns are taken (documented in docs/record-replay-resume.md, "Import"):
//! - `TIMESTAMP` (`YYYY-MM-DD HH:MM:SS` with optional fraction) is `t_s`, Unix seconds,
//!   taking the logger's clock as UTC (TOA5 carries no zone);
//! - `RECORD` must be an integer and is not otherwise used: the archive's `seq` counts rows
//!   per channel from 0, as for a raw CSV (a logger's record number restarts with its
//!   program, which would read as duplicates);
//! - our columns (`a1..a3`, optional `m1..m3`, `w1..w3` all three or none, `temp_c`,
//!   `channel`) are found by our names, or by the logger's names given in a mapping
//!   `ours=theirs,...` (`--map a1=AccX,a2=AccY,...`); other logger columns are ignored;
//! - a tilt-only sensor's `tilt1_deg, tilt2_deg` (both or none; with them `a1..a3` are
//!   optional): a row with its tilts and without accelerometer readings enters as the
//!   ideal gravity vector the tilts imply, as in a raw CSV (`raw_csv`);
//! - without a `channel` column, every row is channel `default_channel`;
//! - `NAN`, `INF`, an empty cell: a failed reading, kept as NaN and flagged `invalid_input`.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use inclino_ipc::RawSample;
use inclino_sdk::Flag;

pub use crate::table::parse_timestamp;
use crate::table::{TableError, listed, shown, split_fields};

/// Our column names a mapping may give.
pub(crate) const OURS: &[&str] = crate::raw_csv::SAMPLE_COLUMNS;

/// Parses a mapping `ours=theirs,ours=theirs`.
pub fn parse_mapping(text: &str) -> Result<HashMap<String, String>, String> {
    let mut map = HashMap::new();
    for pair in text.split(',').filter(|p| !p.trim().is_empty()) {
        let (ours, theirs) = pair
            .split_once('=')
            .ok_or_else(|| format!("--map: `{pair}` is not `ours=theirs`"))?;
        let (ours, theirs) = (ours.trim(), theirs.trim());
        if !OURS.contains(&ours) {
            return Err(format!(
                "--map: `{ours}` is not one of our columns ({})",
                OURS.join(", ")
            ));
        }
        if map.insert(ours.to_string(), theirs.to_string()).is_some() {
            return Err(format!("--map: `{ours}` is mapped twice"));
        }
    }
    Ok(map)
}

/// Reads a TOA5 file row by row.
pub struct Toa5Reader {
    path: PathBuf,
    lines: std::io::Lines<Box<dyn BufRead + Send>>,
    line: usize,
    names: Vec<String>,
    fields: Vec<String>,
    timestamp: usize,
    record: usize,
    channel: Option<usize>,
    default_channel: u32,
    accel: Option<[usize; 3]>,
    tilt: Option<[usize; 2]>,
    mag: Option<[usize; 3]>,
    gyro: Option<[usize; 3]>,
    temp_c: Option<usize>,
    rows: HashMap<u32, u64>,
}

impl Toa5Reader {
    pub fn open(
        path: &Path,
        mapping: &HashMap<String, String>,
        default_channel: u32,
    ) -> Result<Self, TableError> {
        let file = File::open(path).map_err(|source| TableError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_reader(
            path,
            Box::new(BufReader::new(file)),
            mapping,
            default_channel,
        )
    }

    /// Reads a TOA5 file from `input`; `path` names it in messages.
    pub fn from_reader(
        path: &Path,
        input: Box<dyn BufRead + Send>,
        mapping: &HashMap<String, String>,
        default_channel: u32,
    ) -> Result<Self, TableError> {
        let mut r = Toa5Reader {
            path: path.to_owned(),
            lines: input.lines(),
            line: 0,
            names: Vec::new(),
            fields: Vec::new(),
            timestamp: 0,
            record: 0,
            channel: None,
            default_channel,
            accel: None,
            tilt: None,
            mag: None,
            gyro: None,
            temp_c: None,
            rows: HashMap::new(),
        };
        r.read_header()?;
        let header_error = |message: String| TableError::Line {
            path: path.to_owned(),
            line: 2,
            message,
        };
        let find = |name: &str| -> Result<Option<usize>, TableError> {
            let mut hits = r.names.iter().enumerate().filter(|(_, n)| *n == name);
            let first = hits.next().map(|(i, _)| i);
            if hits.next().is_some() {
                return Err(header_error(format!(
                    "field `{}` appears more than once",
                    shown(name)
                )));
            }
            Ok(first)
        };
        let required = |name: &str| -> Result<usize, TableError> {
            find(name)?.ok_or_else(|| {
                header_error(format!(
                    "required field `{name}` is missing (fields: {})",
                    listed(&r.names)
                ))
            })
        };
        // Ours -> the logger's field, through the mapping; a mapped field must exist.
        let ours = |name: &str| -> Result<Option<usize>, TableError> {
            match mapping.get(name) {
                Some(theirs) => find(theirs)?.map(Some).ok_or_else(|| {
                    header_error(format!(
                        "--map {name}={}: the file has no field `{}` (fields: {})",
                        shown(theirs),
                        shown(theirs),
                        listed(&r.names)
                    ))
                }),
                None => find(name),
            }
        };
        let timestamp = required("TIMESTAMP")?;
        let record = required("RECORD")?;
        let triad = |names: [&str; 3], what: &str| -> Result<Option<[usize; 3]>, TableError> {
            match [ours(names[0])?, ours(names[1])?, ours(names[2])?] {
                [Some(a), Some(b), Some(c)] => Ok(Some([a, b, c])),
                [None, None, None] => Ok(None),
                _ => Err(header_error(format!(
                    "{what} fields {}: give all three or none (map them with --map)",
                    names.join(", ")
                ))),
            }
        };
        let tilt = match (ours("tilt1_deg")?, ours("tilt2_deg")?) {
            (Some(a), Some(b)) => Some([a, b]),
            (None, None) => None,
            _ => {
                return Err(header_error(
                    "tilt fields tilt1_deg, tilt2_deg: give both or none (map them with --map)"
                        .into(),
                ));
            }
        };
        let accel = triad(["a1", "a2", "a3"], "accelerometer")?;
        if accel.is_none() && tilt.is_none() {
            return Err(header_error(format!(
                "no accelerometer fields a1, a2, a3 (fields: {}); map the logger's names with --map a1=NAME,a2=NAME,a3=NAME (or tilt1_deg, tilt2_deg for a tilt-only sensor)",
                listed(&r.names)
            )));
        }
        let mag = triad(["m1", "m2", "m3"], "magnetometer")?;
        let gyro = triad(["w1", "w2", "w3"], "gyro")?;
        let temp_c = ours("temp_c")?;
        let channel = ours("channel")?;
        r.timestamp = timestamp;
        r.record = record;
        r.accel = accel;
        r.tilt = tilt;
        r.mag = mag;
        r.gyro = gyro;
        r.temp_c = temp_c;
        r.channel = channel;
        Ok(r)
    }

    /// The four header lines: the environment line (a TOA5 file's), the field names (kept),
    /// the units and the processing, each with a field per name.
    fn read_header(&mut self) -> Result<(), TableError> {
        let mut header = Vec::new();
        for what in ["environment", "field names", "units", "processing"] {
            if !self.read_line()? {
                if self.line == 0 {
                    return Err(TableError::Empty {
                        path: self.path.clone(),
                    });
                }
                return Err(self.error(format!(
                    "ends before the {what} line: a TOA5 file has four header lines"
                )));
            }
            header.push(std::mem::take(&mut self.fields));
        }
        match header[0].first() {
            Some(tag) if tag.trim_start_matches('\u{feff}') == "TOA5" => {}
            _ => {
                self.line = 1;
                return Err(self.error(format!(
                    "the environment line starts with `{}`, not `TOA5` (TOB1 and other formats are not read)",
                    shown(header[0].first().map(String::as_str).unwrap_or(""))
                )));
            }
        }
        self.names = std::mem::take(&mut header[1]);
        for (k, other) in [(2, "units"), (3, "processing")] {
            if header[k].len() != self.names.len() {
                return Err(TableError::Line {
                    path: self.path.clone(),
                    line: k + 1,
                    message: format!(
                        "the {other} line has {} fields, the field names {}",
                        header[k].len(),
                        self.names.len()
                    ),
                });
            }
        }
        Ok(())
    }

    fn error(&self, message: String) -> TableError {
        TableError::Line {
            path: self.path.clone(),
            line: self.line,
            message,
        }
    }

    fn cell_error(&self, col: usize, what: &str) -> TableError {
        self.error(format!(
            "field `{}`: `{}` {what}",
            shown(&self.names[col]),
            shown(&self.fields[col])
        ))
    }

    /// The next non-blank line, split; `false` at the end.
    fn read_line(&mut self) -> Result<bool, TableError> {
        loop {
            let Some(text) = self.lines.next() else {
                return Ok(false);
            };
            self.line += 1;
            let text = text.map_err(|e| self.error(format!("cannot read: {e}")))?;
            if text.trim().is_empty() {
                continue;
            }
            if split_fields(&text, &mut self.fields).is_none() {
                return Err(self.error("a quoted field is not closed".into()));
            }
            return Ok(true);
        }
    }

    fn reading(&self, col: usize, flags: &mut u32) -> Result<f64, TableError> {
        let text = &self.fields[col];
        if text.is_empty() {
            *flags |= Flag::INVALID_INPUT.0;
            return Ok(f64::NAN);
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => {
                *flags |= Flag::INVALID_INPUT.0;
                Ok(f64::NAN)
            }
            Err(_) => Err(self.cell_error(
                col,
                "is not a number (a failed reading is NAN or an empty cell)",
            )),
        }
    }

    /// The line of the file last read (1-based).
    pub fn line(&self) -> usize {
        self.line
    }

    /// Rows read so far per channel (the next `seq` of each).
    pub fn rows(&self) -> &HashMap<u32, u64> {
        &self.rows
    }

    /// Continues the per-channel row counts of an earlier reader (a tailed file's
    /// successor, a resumed run): the next row of channel `c` gets `seq = rows[c]`.
    pub(crate) fn set_rows(&mut self, rows: HashMap<u32, u64>) {
        self.rows = rows;
    }

    /// The sample of one data line (`text` without its line end), line `line` of the file;
    /// `None` for a blank line. For a file read piece by piece (`live::toa5_tail`).
    pub(crate) fn parse_line(
        &mut self,
        text: &str,
        line: usize,
    ) -> Result<Option<RawSample>, TableError> {
        self.line = line;
        if text.trim().is_empty() {
            return Ok(None);
        }
        if split_fields(text, &mut self.fields).is_none() {
            return Err(self.error("a quoted field is not closed".into()));
        }
        self.sample().map(Some)
    }

    /// The record number of the last row read.
    pub fn record(&self) -> Option<u64> {
        self.fields.get(self.record)?.parse().ok()
    }

    /// The next sample, or `None` at the end.
    pub fn next_sample(&mut self) -> Result<Option<RawSample>, TableError> {
        if !self.read_line()? {
            return Ok(None);
        }
        self.sample().map(Some)
    }

    /// The sample of the row in `fields`.
    fn sample(&mut self) -> Result<RawSample, TableError> {
        if self.fields.len() != self.names.len() {
            return Err(self.error(format!(
                "{} fields, but the field names line has {}",
                self.fields.len(),
                self.names.len()
            )));
        }
        let t_s = parse_timestamp(&self.fields[self.timestamp]).ok_or_else(|| {
            self.cell_error(
                self.timestamp,
                "is not a timestamp YYYY-MM-DD HH:MM:SS[.fff]",
            )
        })?;
        if self.fields[self.record].parse::<u64>().is_err() {
            return Err(self.cell_error(self.record, "is not a record number"));
        }
        let channel = match self.channel {
            Some(c) => self.fields[c].parse::<u32>().map_err(|_| {
                self.cell_error(c, "is not a channel id (an integer from 0 to 4294967295)")
            })?,
            None => self.default_channel,
        };
        let mut flags = 0;
        let mut triad = |cols: Option<[usize; 3]>| -> Result<[f64; 3], TableError> {
            match cols {
                Some([a, b, c]) => Ok([
                    self.reading(a, &mut flags)?,
                    self.reading(b, &mut flags)?,
                    self.reading(c, &mut flags)?,
                ]),
                None => Ok([f64::NAN; 3]),
            }
        };
        let empty = |col: usize| self.fields[col].trim().is_empty();
        let tilt_row = self.tilt.filter(|[a, b]| {
            !(empty(*a) && empty(*b)) && self.accel.is_none_or(|c| c.iter().all(|k| empty(*k)))
        });
        let (accel_raw, mag_raw, gyro_raw) = match tilt_row {
            Some([a, b]) => {
                let (t1, t2) = (self.reading(a, &mut flags)?, self.reading(b, &mut flags)?);
                let g = match inclino_sdk::model::gravity_of_tilts(t1.to_radians(), t2.to_radians())
                {
                    Some(g) => g,
                    None if t1.is_finite() && t2.is_finite() => {
                        return Err(self.cell_error(
                            a,
                            "and tilt2_deg imply no gravity vector (sin^2 tilt1 + sin^2 tilt2 > 1)",
                        ));
                    }
                    // A failed reading: `reading` flagged it.
                    None => [f64::NAN; 3],
                };
                (g, [f64::NAN; 3], [f64::NAN; 3])
            }
            None => (triad(self.accel)?, triad(self.mag)?, triad(self.gyro)?),
        };
        if tilt_row.is_none() && self.accel.is_none() {
            // A tilt-only file's row with neither tilt given: a failed reading.
            flags |= Flag::INVALID_INPUT.0;
        }
        let temp_c = match self.temp_c {
            Some(c) => self.reading(c, &mut flags)?,
            None => f64::NAN,
        };
        let rows = self.rows.entry(channel).or_insert(0);
        let seq = *rows;
        *rows += 1;
        Ok(RawSample {
            t_s,
            seq,
            channel,
            flags,
            accel_raw,
            mag_raw,
            gyro_raw,
            temp_c,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_unix_seconds_utc() {
        assert_eq!(parse_timestamp("1970-01-01 00:00:00"), Some(0.0));
        assert_eq!(
            parse_timestamp("2026-12-13 00:00:01"),
            Some(1_797_120_001.0)
        );
        let t = parse_timestamp("1970-01-01 00:00:10.25").unwrap();
        assert_eq!(t, 10.25);
        assert_eq!(parse_timestamp("2026-12-13T00:00:00"), None);
        assert_eq!(parse_timestamp("2026-13-13 00:00:00"), None);
    }

    #[test]
    fn tilt_only_rows_enter_as_their_gravity_vector() {
        let text = "\"TOA5\",\"S\",\"CR6\",\"1\",\"OS\",\"P\",\"1\",\"Tilt\"\r\n\"TIMESTAMP\",\"RECORD\",\"TiltX\",\"TiltY\",\"T\"\r\n\"TS\",\"RN\",\"deg\",\"deg\",\"C\"\r\n\"\",\"\",\"Smp\",\"Smp\",\"Smp\"\r\n\"2026-12-13 00:00:00\",0,1.25,-3.5,12\r\n\"2026-12-13 00:00:01\",1,NAN,NAN,12\r\n";
        let map = parse_mapping("tilt1_deg=TiltX,tilt2_deg=TiltY,temp_c=T").unwrap();
        let mut r = Toa5Reader::from_reader(
            Path::new("t.dat"),
            Box::new(std::io::Cursor::new(text.as_bytes().to_vec())),
            &map,
            5,
        )
        .unwrap();
        let s = r.next_sample().unwrap().unwrap();
        let g = inclino_sdk::model::gravity_of_tilts(1.25f64.to_radians(), (-3.5f64).to_radians())
            .unwrap();
        assert_eq!(s.accel_raw, g);
        assert!(s.mag_raw[0].is_nan());
        assert_eq!(s.flags, 0);
        let (t1, t2) = inclino_sdk::model::tilt_rad(&inclino_sdk::Vec3::from(s.accel_raw));
        assert!((t1.to_degrees() - 1.25).abs() < 1e-12 && (t2.to_degrees() + 3.5).abs() < 1e-12);
        let s = r.next_sample().unwrap().unwrap();
        assert!(s.accel_raw[0].is_nan());
        assert_eq!(s.flags, Flag::INVALID_INPUT.0);
    }

    #[test]
    fn mapping_is_checked() {
        let m = parse_mapping("a1=AccX, a2=AccY").unwrap();
        assert_eq!(m["a2"], "AccY");
        assert!(parse_mapping("zz=AccX").unwrap_err().contains("`zz`"));
        assert!(parse_mapping("a1").is_err());
        assert!(parse_mapping("a1=X,a1=Y").unwrap_err().contains("twice"));
    }
}
