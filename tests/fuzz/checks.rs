//! The invariants every reader keeps on any input, shared by the coverage-guided targets
//! (`tests/fuzz/fuzz_targets`, cargo fuzz) and the bounded proptest fuzzing inside the test
//! command (`tests/integration/fuzz.rs`). Each function takes the bytes of one file and
//! panics on a broken invariant: a panic inside a reader, an error that does not name the
//! file and a line or key in one bounded line, or an accepted result that is not
//! self-consistent.

#![allow(dead_code)]

use std::collections::HashMap;
use std::io::Cursor;
use std::path::Path;

use inclino::archive::{ArchiveError, ArchiveReader, Ending};
use inclino::raw_csv::RawCsvReader;
use inclino::sdk::{Batch, Flag, InputColumns};
use inclino::site::Site;
use inclino::table::{TableError, TableReader};
use inclino::toa5::Toa5Reader;
use inclino::{Pipeline, Registry, sensor_file};

/// The name every input is read under; each message must carry it.
pub const NAME: &str = "fuzz-input.dat";

/// Rows read at most per input (a fuzzer's input is small; this bounds the time of one).
const MAX_ROWS: usize = 10_000;

/// One line, bounded, naming the file.
fn one_bounded_line(message: &str) {
    assert!(
        !message.contains('\n'),
        "a message of several lines: {message:?}"
    );
    assert!(
        message.len() <= 1200,
        "a message of {} bytes: {:?}",
        message.len(),
        &message[..message.floor_char_boundary(300)]
    );
    assert!(
        message.contains(NAME),
        "the message does not name the file: {message}"
    );
}

/// `<file>:<line>: ...`, `<file>: header: ...` or `<file>: the file is empty...`.
pub fn table_error_shape(e: &TableError) {
    let m = e.to_string();
    one_bounded_line(&m);
    let rest = m
        .strip_prefix(NAME)
        .unwrap_or_else(|| panic!("does not start with the file name: {m}"));
    let line_no = rest
        .strip_prefix(':')
        .and_then(|r| r.split_once(':'))
        .and_then(|(n, _)| n.parse::<usize>().ok());
    match e {
        TableError::Line { line, .. } => {
            assert!(*line >= 1, "line 0: {m}");
            assert_eq!(line_no, Some(*line), "{m}");
        }
        TableError::Header { .. } => assert!(rest.starts_with(": header: "), "{m}"),
        TableError::Empty { .. } => assert!(rest.starts_with(": the file is empty"), "{m}"),
        TableError::Io { .. } => panic!("an I/O error from memory: {m}"),
    }
}

fn reader(bytes: &[u8]) -> Box<dyn std::io::BufRead + Send> {
    Box::new(Cursor::new(bytes.to_vec()))
}

/// Per-channel `seq` from 0, `t_s` finite, a NaN reading always flagged `invalid_input`.
struct SampleCheck {
    next_seq: HashMap<u32, u64>,
}

impl SampleCheck {
    fn new() -> Self {
        Self {
            next_seq: HashMap::new(),
        }
    }

    fn sample(&mut self, channel: u32, seq: u64, t_s: f64, flags: u32, readings: &[f64]) {
        assert!(t_s.is_finite(), "t_s {t_s} accepted");
        let want = self.next_seq.entry(channel).or_insert(0);
        assert_eq!(seq, *want, "channel {channel}: seq");
        *want += 1;
        let any_nan = readings.iter().any(|v| v.is_nan());
        assert!(
            readings.iter().all(|v| !v.is_infinite()),
            "an infinite reading: {readings:?}"
        );
        assert_eq!(
            Flag::INVALID_INPUT.is_set(flags),
            any_nan,
            "flags {flags:#x} with readings {readings:?}"
        );
    }
}

/// The raw samples CSV, for a site of channels 1..=4 and for `import` (any channel).
pub fn raw_csv(bytes: &[u8]) {
    for any in [false, true] {
        let opened = TableReader::from_reader(Path::new(NAME), reader(bytes)).and_then(|t| {
            if any {
                RawCsvReader::any_from_table(t)
            } else {
                RawCsvReader::from_table(t, &[1, 2, 3, 4])
            }
        });
        let mut r = match opened {
            Ok(r) => r,
            Err(e) => {
                table_error_shape(&e);
                continue;
            }
        };
        let inputs = r.inputs();
        let mut check = SampleCheck::new();
        for _ in 0..MAX_ROWS {
            match r.next_sample() {
                Ok(Some(s)) => {
                    if !any {
                        assert!((1..=4).contains(&s.channel), "channel {}", s.channel);
                        assert_eq!(s.slot, s.channel - 1);
                    }
                    let mut v = s.accel.to_vec();
                    if inputs.magnetometer {
                        v.extend(s.mag);
                    } else {
                        assert!(s.mag.iter().all(|x| x.is_nan()));
                    }
                    if inputs.gyro {
                        v.extend(s.gyro);
                    } else {
                        assert!(s.gyro.iter().all(|x| x.is_nan()));
                    }
                    if inputs.temperature {
                        v.push(s.temp_c);
                    }
                    check.sample(s.channel, s.seq, s.t_s, s.flags, &v);
                }
                Ok(None) => break,
                Err(e) => {
                    table_error_shape(&e);
                    break;
                }
            }
        }
    }
}

/// A calibration table (rotary, thermal, turn or swing run): every cell read as a finite
/// number, as `inclino calibrate` reads them.
pub fn calibration_csv(bytes: &[u8]) {
    let mut t = match TableReader::from_reader(Path::new(NAME), reader(bytes)) {
        Ok(t) => t,
        Err(e) => return table_error_shape(&e),
    };
    let known = [
        "sighting_deg",
        "zenith_deg",
        "azimuth_deg",
        "u1",
        "u2",
        "u3",
        "temp_c",
        "turn_deg",
        "m1",
        "m2",
        "m3",
        "a1",
        "a2",
        "a3",
        "reference_azimuth_deg",
        "measured_azimuth_deg",
    ];
    if let Err(e) = t.refuse_unknown_columns(&known) {
        return table_error_shape(&e);
    }
    for name in known {
        match t.column(name) {
            Ok(Some(i)) => assert_eq!(t.header()[i], name),
            Ok(None) => {
                let e = t.required_column(name).unwrap_err();
                table_error_shape(&e);
            }
            Err(e) => return table_error_shape(&e),
        }
    }
    let columns = t.header().len();
    for _ in 0..MAX_ROWS {
        match t.next_row() {
            Ok(true) => {
                assert_eq!(t.fields().len(), columns);
                for c in 0..columns {
                    match t.number(c) {
                        Ok(v) => assert!(v.is_finite()),
                        Err(e) => {
                            table_error_shape(&e);
                            break;
                        }
                    }
                }
            }
            Ok(false) => break,
            Err(e) => return table_error_shape(&e),
        }
    }
}

/// A Campbell Scientific TOA5 file, with the mapping of `tests/data/sample.toa5.dat` and
/// without one.
pub fn toa5(bytes: &[u8]) {
    let mapping = inclino::toa5::parse_mapping(
        "a1=AccX,a2=AccY,a3=AccZ,m1=MagX,m2=MagY,m3=MagZ,temp_c=PanelT",
    )
    .unwrap();
    for map in [HashMap::new(), mapping] {
        let mut r = match Toa5Reader::from_reader(Path::new(NAME), reader(bytes), &map, 7) {
            Ok(r) => r,
            Err(e) => {
                table_error_shape(&e);
                continue;
            }
        };
        let mut check = SampleCheck::new();
        for _ in 0..MAX_ROWS {
            match r.next_sample() {
                Ok(Some(s)) => {
                    let mut v: Vec<f64> = s.accel_raw.to_vec();
                    // Absent triads are NaN without a flag; present ones are in the check.
                    for x in s.mag_raw.iter().chain(&s.gyro_raw).chain([&s.temp_c]) {
                        if !x.is_nan() {
                            v.push(*x);
                        }
                    }
                    if !Flag::INVALID_INPUT.is_set(s.flags) {
                        check.sample(s.channel, s.seq, s.t_s, s.flags, &v);
                    } else {
                        // A failed reading somewhere (possibly in a present triad now NaN).
                        assert!(s.t_s.is_finite());
                        check.sample(s.channel, s.seq, s.t_s, s.flags, &[f64::NAN]);
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    table_error_shape(&e);
                    break;
                }
            }
        }
    }
}

/// A sensor calibration file: an error names the file and a line or a section; an accepted
/// file writes back to text that reads back to the same document.
pub fn sensor(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    match sensor_file::parse(Path::new(NAME), text) {
        Ok(doc) => {
            let again = sensor_file::to_toml(&doc);
            let back = sensor_file::parse(Path::new(NAME), &again)
                .unwrap_or_else(|e| panic!("written back, it does not read: {e}\n{again}"));
            assert_eq!(back, doc, "the round trip changed the document");
            if let Err(e) = sensor_file::uncertainty(Path::new(NAME), &doc) {
                let m = e.to_string();
                one_bounded_line(&m);
                assert!(m.contains("[fit.rotary."), "{m}");
            }
        }
        Err(e) => {
            let m = e.to_string();
            one_bounded_line(&m);
            assert!(m.starts_with(&format!("sensor file {NAME}: ")), "{m}");
            assert!(
                m.contains("line ") || m.contains(": ["),
                "names neither a line nor a section: {m}"
            );
        }
    }
}

/// The sensor files the example and default sites name, read from memory.
fn example_sensor(path: &Path) -> Result<String, std::io::Error> {
    let texts = [
        (
            "INC-0001.toml",
            include_str!("../../config/example/sensors/INC-0001.toml"),
        ),
        (
            "INC-0002.toml",
            include_str!("../../config/example/sensors/INC-0002.toml"),
        ),
        (
            "INC-0003.toml",
            include_str!("../../config/example/sensors/INC-0003.toml"),
        ),
        (
            "INC-0004.toml",
            include_str!("../../config/example/sensors/INC-0004.toml"),
        ),
        (
            "SIM-A.toml",
            include_str!("../../config/default/sensors/SIM-A.toml"),
        ),
        (
            "SIM-B.toml",
            include_str!("../../config/default/sensors/SIM-B.toml"),
        ),
        (
            "SIM-C.toml",
            include_str!("../../config/default/sensors/SIM-C.toml"),
        ),
        (
            "SIM-D.toml",
            include_str!("../../config/default/sensors/SIM-D.toml"),
        ),
    ];
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    texts
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| t.to_string())
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"))
}

/// Every built-in stage except `external`, which opens shared-memory services.
fn registry() -> Registry {
    let mut r = Registry::empty();
    r.register::<inclino_temperature::TemperatureStage>();
    r.register::<inclino_misalignment::MisalignmentStage>();
    r.register::<inclino_orientation::OrientationStage>();
    r.register::<inclino_deviation::DeviationStage>();
    r.register::<inclino_anomaly::AnomalyStage>();
    r.register::<inclino_uncertainty::UncertaintyStage>();
    r.register::<inclino_tilt_rate::TiltRateStage>();
    r
}

/// A site file, from its text to a built pipeline that then processes a few samples: an
/// error names the site file (and a line, key or channel); a built pipeline runs.
pub fn site(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    let path = Path::new("fuzz").join(NAME);
    let site = match Site::from_text_with(&path, text, &example_sensor) {
        Ok(site) => site,
        Err(e) => {
            let m = e.to_string();
            one_bounded_line(&m);
            assert!(m.starts_with("site file fuzz/"), "{m}");
            return;
        }
    };
    assert!(!site.context.channels.is_empty());
    assert!(site.gap_factor == 0.0 || site.gap_factor > 1.0);
    let registry = registry();
    if site.stages.iter().any(|s| s.type_name == "external") {
        return;
    }
    let inputs = InputColumns {
        magnetometer: true,
        gyro: false,
        temperature: true,
    };
    let mut pipeline = match Pipeline::build(&site, inputs, &registry) {
        Ok(p) => p,
        Err(e) => {
            // Callers put the site file's name before it (`site file <path>: line ...`).
            let m = format!("site file {NAME}: {e}");
            one_bounded_line(&m);
            assert!(e.to_string().starts_with("line "), "{m}");
            assert!(e.line >= 1, "{m}");
            return;
        }
    };
    let mut batch = Batch::with_capacity(64);
    for i in 0..64u32 {
        let slot = i % site.context.channels.len() as u32;
        batch.push(&inclino::sdk::RawInput {
            slot,
            channel: site.context.channels[slot as usize].id,
            seq: u64::from(i),
            t_s: f64::from(i) * 0.1,
            temp_c: 20.0,
            accel: [0.01, -0.02, 2.45],
            mag: [1100.0, -500.0, 4870.0],
            gyro: [f64::NAN; 3],
            flags: 0,
        });
    }
    match pipeline.process(&mut batch) {
        Ok(()) => {
            let r = &batch.results;
            for (z, a) in r.zenith_deg.iter().zip(&r.azimuth_deg) {
                assert!(z.is_nan() || (0.0..=180.0).contains(z), "zenith {z}");
                assert!(a.is_nan() || (0.0..360.0).contains(a), "azimuth {a}");
            }
        }
        Err(e) => {
            let m = format!("{NAME}: {e}");
            one_bounded_line(&m);
        }
    }
}

/// An archive error: one bounded line naming the file; a damage says where (byte and
/// record batch) and what is sound before it.
fn archive_error_shape(e: &ArchiveError, len: u64) {
    let m = e.to_string();
    one_bounded_line(&m);
    assert!(m.starts_with(&format!("{NAME}: ")), "{m}");
    match e {
        ArchiveError::Damaged { damage, .. } => {
            assert!(damage.offset <= len, "{m}");
            assert_eq!(damage.bytes_after, len - damage.offset, "{m}");
            assert!(
                m.contains(&format!(
                    "at byte {} (record batch {})",
                    damage.offset, damage.batches
                )),
                "{m}"
            );
        }
        ArchiveError::NotArrow { .. } | ArchiveError::Column { .. } => {}
        other => panic!("an unexpected kind of error from memory: {other}"),
    }
}

/// The archive reader over any bytes: every record batch before the damage, the damage
/// reported where it is, no sample made out of nothing (a row takes at least 8 bytes of
/// the file), and a complete ending only with its footer.
pub fn archive(bytes: &[u8]) {
    let len = bytes.len() as u64;
    let mut r = match ArchiveReader::from_reader(Path::new(NAME), Cursor::new(bytes), len) {
        Ok(r) => r,
        Err(e) => return archive_error_shape(&e, len),
    };
    let mut samples = Vec::new();
    let mut batches = 0;
    loop {
        match r.next_batch(&mut samples) {
            Ok(true) => {
                batches += 1;
                assert!(
                    samples.len() as u64 * 8 <= len,
                    "{} rows from {len} bytes",
                    samples.len()
                );
            }
            Ok(false) => {
                assert_eq!(r.ending(), &Ending::Complete);
                break;
            }
            Err(e) => {
                archive_error_shape(&e, len);
                if let ArchiveError::Damaged { damage, .. } = &e {
                    assert_eq!(damage.batches, batches);
                    assert_eq!(damage.rows, samples.len() as u64);
                    assert_eq!(r.ending(), &Ending::Damaged(damage.clone()));
                }
                break;
            }
        }
    }
    assert_eq!(r.batches(), batches);
    assert_eq!(r.rows(), samples.len() as u64);
    // After the end, nothing more.
    assert!(!r.next_batch(&mut samples).unwrap());
}

/// A pipeline checkpoint (it decides what a restarted pipeline publishes): an error names
/// the file and a line; an accepted one writes back to text that reads back the same.
pub fn checkpoint(bytes: &[u8]) {
    // Not UTF-8: `Checkpoint::load` refuses it as a read error before parsing.
    let Ok(text) = std::str::from_utf8(bytes) else {
        return;
    };
    match inclino::live::Checkpoint::parse(Path::new(NAME), text) {
        Ok(c) => {
            let again = c.to_text();
            let mut back = inclino::live::Checkpoint::parse(Path::new(NAME), &again)
                .unwrap_or_else(|e| panic!("written back, it does not read: {e}\n{again}"));
            // The line each learned row was read from is where it was, not what it says.
            let mut c = c;
            for l in c.learned.iter_mut().chain(back.learned.iter_mut()) {
                l.line = 0;
            }
            assert_eq!(back, c, "the round trip changed the checkpoint");
        }
        Err(e) => {
            let m = e.to_string();
            one_bounded_line(&m);
            assert!(
                m.starts_with(&format!("{NAME} line ")),
                "names no line: {m}"
            );
        }
    }
}
