//! Bounded fuzzing of every reader inside the test command: seeds from the committed
//! seeds and corpus (`tests/fuzz/{seeds,corpus}/<reader>`, the corpus grown and minimised
//! by `scripts/fuzz`), mutated at
//! the byte level (bit flips, inserted, deleted, spliced and duplicated bytes and lines,
//! truncation, and tokens that break readers: huge and non-finite numbers, odd unicode,
//! quotes, separators, NUL), plus generated tables. The invariants are those of the
//! coverage-guided targets (`tests/fuzz/checks.rs`, shared): no panic, every error one
//! bounded line naming the file and a line or key, every accepted result consistent.

#[path = "../fuzz/checks.rs"]
mod checks;

use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

use crate::common::repo;

/// The seeds (`tests/fuzz/seeds/<reader>`: the shipped examples and every input that
/// once crashed) and the corpus fuzzing grew (`tests/fuzz/corpus/<reader>`), each sorted.
fn corpus(reader: &str) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let read = |part: &str| -> Vec<Vec<u8>> {
        let dir = repo().join("tests/fuzz").join(part).join(reader);
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return Vec::new();
        };
        let mut files: Vec<PathBuf> = entries.map(|e| e.unwrap().path()).collect();
        files.sort();
        // A file that `scripts/fuzz` renames meanwhile is skipped.
        files.iter().filter_map(|f| std::fs::read(f).ok()).collect()
    };
    let seeds = read("seeds");
    assert!(!seeds.is_empty(), "{reader}: no seeds");
    (seeds, read("corpus"))
}

/// Text that breaks readers.
const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "-inf",
    "inf",
    "INF",
    "1e999",
    "-1e999",
    "1e-400",
    "-0",
    "0x10",
    "99999999999999999999999",
    "4294967296",
    "-1",
    "",
    "\"",
    "\"\"",
    ",",
    ",,",
    "\r",
    "\r\n",
    "\n",
    "\0",
    "\u{feff}",
    "é",
    "𝄞",
    "\u{202e}",
    "\u{fffd}",
    " ",
    "=",
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "#",
    "'",
    "'''",
    "\"\"\"",
    "\\u0000",
    "x_",
    "type",
    "=[1,2]",
    "= 1e308",
    "= nan",
    "= inf",
    "= -inf",
    "= 18446744073709551615",
    "= 9223372036854775807",
    "= \"\"",
    "9999-12-31",
    "2026-02-30 00:00:00",
    "2026-12-13 23:59:60",
    "\u{7f}",
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    /// Bytes of another seed: (seed, from, len) at a position.
    Splice(usize, usize, usize, usize),
    Truncate(usize),
    DuplicateLine(usize),
    DeleteLine(usize),
    Token(usize, usize),
    /// A number in the text replaced by a token.
    NumberToken(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(p, b)| Mutation::Flip(p, b)),
        (any::<usize>(), proptest::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(p, b)| Mutation::Insert(p, b)),
        (any::<usize>(), 1usize..64).prop_map(|(p, n)| Mutation::Delete(p, n)),
        (any::<usize>(), any::<usize>(), 1usize..512, any::<usize>())
            .prop_map(|(s, f, n, p)| Mutation::Splice(s, f, n, p)),
        any::<usize>().prop_map(Mutation::Truncate),
        any::<usize>().prop_map(Mutation::DuplicateLine),
        any::<usize>().prop_map(Mutation::DeleteLine),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(p, t)| Mutation::Token(p, t)),
        (any::<usize>(), 0..TOKENS.len()).prop_map(|(p, t)| Mutation::NumberToken(p, t)),
    ]
}

/// Byte ranges of lines (with their newline).
fn lines(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, c) in b.iter().enumerate() {
        if *c == b'\n' {
            out.push((start, i + 1));
            start = i + 1;
        }
    }
    if start < b.len() {
        out.push((start, b.len()));
    }
    out
}

fn apply(seeds: &[Vec<u8>], mut b: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let at = |p: usize, len: usize| if len == 0 { 0 } else { p % (len + 1) };
    match m {
        Mutation::Flip(p, bit) => {
            if !b.is_empty() {
                let i = p % b.len();
                b[i] ^= 1 << bit;
            }
        }
        Mutation::Insert(p, bytes) => {
            let i = at(*p, b.len());
            b.splice(i..i, bytes.iter().copied());
        }
        Mutation::Delete(p, n) => {
            let i = at(*p, b.len());
            let j = (i + n).min(b.len());
            b.drain(i..j);
        }
        Mutation::Splice(s, f, n, p) => {
            let other = &seeds[s % seeds.len()];
            let from = at(*f, other.len());
            let to = (from + n).min(other.len());
            let i = at(*p, b.len());
            b.splice(i..i, other[from..to].iter().copied());
        }
        Mutation::Truncate(p) => b.truncate(at(*p, b.len())),
        Mutation::DuplicateLine(l) | Mutation::DeleteLine(l) => {
            let ls = lines(&b);
            if !ls.is_empty() {
                let (s, e) = ls[l % ls.len()];
                if matches!(m, Mutation::DuplicateLine(_)) {
                    let line = b[s..e].to_vec();
                    b.splice(e..e, line);
                } else {
                    b.drain(s..e);
                }
            }
        }
        Mutation::Token(p, t) => {
            let i = at(*p, b.len());
            b.splice(i..i, TOKENS[*t].bytes());
        }
        Mutation::NumberToken(p, t) => {
            let starts: Vec<usize> = (0..b.len())
                .filter(|&i| b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_digit()))
                .collect();
            if !starts.is_empty() {
                let s = starts[p % starts.len()];
                let mut e = s;
                while e < b.len() && (b[e].is_ascii_digit() || b".eE+-".contains(&b[e])) {
                    e += 1;
                }
                b.splice(s..e, TOKENS[*t].bytes());
            }
        }
    }
    b
}

/// Mutants of the corpus of `reader`, each given to `check`.
fn fuzz(reader: &str, cases: u32, check: fn(&[u8])) {
    let (seeds, grown) = corpus(reader);
    // The seeds themselves, as they are (the crash inputs among them are regressions).
    for s in &seeds {
        check(s);
    }
    let seeds: Vec<Vec<u8>> = seeds.into_iter().chain(grown).collect();
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (0..seeds.len(), proptest::collection::vec(mutation(), 1..8));
    runner
        .run(&strategy, |(seed, mutations)| {
            let mut b = seeds[seed].clone();
            for m in &mutations {
                b = apply(&seeds, b, m);
            }
            check(&b);
            Ok(())
        })
        .unwrap();
}

#[test]
fn the_raw_samples_csv_reader_survives_mutated_files() {
    fuzz("raw_csv", 1500, checks::raw_csv);
}

#[test]
fn the_calibration_csv_reader_survives_mutated_files() {
    fuzz("calibration_csv", 800, checks::calibration_csv);
}

#[test]
fn the_toa5_reader_survives_mutated_files() {
    fuzz("toa5", 1500, checks::toa5);
}

#[test]
fn the_sensor_file_reader_survives_mutated_files() {
    fuzz("sensor", 800, checks::sensor);
}

#[test]
fn the_site_file_survives_mutation_up_to_a_built_pipeline() {
    fuzz("site", 300, checks::site);
}

#[test]
fn the_checkpoint_parser_survives_mutated_files() {
    fuzz("checkpoint", 1500, checks::checkpoint);
}

#[test]
fn the_archive_reader_survives_mutated_files() {
    fuzz("archive", 1500, checks::archive);
}

/// A raw samples table from parts: a header of known, unknown, repeated and `x_` columns
/// in any order, rows of cells from numbers and tokens, ragged or not.
fn generated_table() -> impl Strategy<Value = Vec<u8>> {
    let names = [
        "channel", "t_s", "a1", "a2", "a3", "m1", "m2", "m3", "w1", "w2", "w3", "temp_c", "x_note",
        "zz", "t_s",
    ];
    let cell = prop_oneof![
        4 => (-1e6f64..1e6).prop_map(|v| v.to_string()),
        2 => (0u32..6).prop_map(|v| v.to_string()),
        1 => (0..TOKENS.len()).prop_map(|t| TOKENS[t].to_string()),
        1 => "[a-z\"é ]{0,6}",
    ];
    (
        proptest::sample::subsequence(names.to_vec(), 3..names.len()).prop_shuffle(),
        proptest::collection::vec(proptest::collection::vec(cell, 1..16), 0..30),
    )
        .prop_map(|(header, rows)| {
            let mut text = header.join(",");
            text.push('\n');
            for r in rows {
                text.push_str(&r.join(","));
                text.push('\n');
            }
            text.into_bytes()
        })
}

#[test]
fn generated_raw_tables_are_read_or_refused_properly() {
    let mut runner = TestRunner::new(Config {
        cases: 1500,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&generated_table(), |bytes| {
            checks::raw_csv(&bytes);
            checks::calibration_csv(&bytes);
            Ok(())
        })
        .unwrap();
}

/// What an accepted archive holds survives being written again and read back, bit for
/// bit (NaN payloads included).
#[test]
fn what_the_archive_reader_recovers_writes_back_bit_for_bit() {
    use inclino::archive::{ArchiveWriter, Rotation, read_all, read_recover};
    let (seeds, grown) = corpus("archive");
    let seeds: Vec<Vec<u8>> = seeds.into_iter().chain(grown).collect();
    let dir = crate::common::scratch();
    let mut runner = TestRunner::new(Config {
        cases: 200,
        failure_persistence: None,
        ..Config::default()
    });
    let strategy = (0..seeds.len(), proptest::collection::vec(mutation(), 0..3));
    let n = std::cell::Cell::new(0u32);
    runner
        .run(&strategy, |(seed, mutations)| {
            let mut b = seeds[seed].clone();
            for m in &mutations {
                b = apply(&seeds, b, m);
            }
            n.set(n.get() + 1);
            let n = n.get();
            let input = dir.path().join(format!("in-{n}.arrow"));
            std::fs::write(&input, &b).unwrap();
            let Ok(recovered) = read_recover(&input) else {
                return Ok(());
            };
            if recovered.samples.is_empty() {
                return Ok(());
            }
            let out = dir.path().join(format!("out-{n}"));
            let mut w = ArchiveWriter::create(&out, Rotation::default()).unwrap();
            for s in &recovered.samples {
                w.push(s).unwrap();
            }
            let summary = w.finish().unwrap();
            let back = read_all(&summary.files[0]).unwrap();
            let bits = |s: &inclino_ipc::RawSample| {
                let mut v = vec![
                    s.t_s.to_bits(),
                    s.seq,
                    u64::from(s.channel),
                    u64::from(s.flags),
                ];
                v.extend(
                    s.accel_raw
                        .iter()
                        .chain(&s.mag_raw)
                        .chain(&s.gyro_raw)
                        .map(|x| x.to_bits()),
                );
                v.push(s.temp_c.to_bits());
                v
            };
            prop_assert_eq!(back.len(), recovered.samples.len());
            for (a, b) in back.iter().zip(&recovered.samples) {
                prop_assert_eq!(bits(a), bits(b));
            }
            Ok(())
        })
        .unwrap();
}

/// What fuzzing found, each with its input kept in the seeds.
mod found {
    use std::path::Path;

    use inclino::archive::ArchiveReader;
    use inclino::table::TableReader;

    use super::checks;
    use crate::common::repo;

    fn input(reader: &str, name: &str) -> Vec<u8> {
        std::fs::read(repo().join("tests/fuzz/seeds").join(reader).join(name)).unwrap()
    }

    /// libFuzzer (raw_csv): a 1.3 kB cell of form feeds was quoted whole in the message,
    /// control characters and all. Cells are now shown escaped, at most 60 characters.
    #[test]
    fn a_huge_bad_cell_gives_a_short_escaped_message() {
        let bytes = input("raw_csv", "crash-long-cell-message");
        checks::raw_csv(&bytes);
        let text = format!(
            "channel,t_s,a1,a2,a3\n1,0,0.1{}z,0,0\n",
            "\u{c}".repeat(2000)
        );
        let mut r = inclino::raw_csv::RawCsvReader::from_table(
            TableReader::from_reader(Path::new("f.csv"), Box::new(std::io::Cursor::new(text)))
                .unwrap(),
            &[1],
        )
        .unwrap();
        let e = r.next_sample().unwrap_err().to_string();
        assert!(
            e.starts_with("f.csv:2: column `a1`: `0.1\\u{c}\\u{c}"),
            "{e}"
        );
        assert!(e.contains("...` is not a number"), "{e}");
        assert!(e.len() < 500, "{e}");
    }

    /// libFuzzer (calibration_csv): a header of many names full of control characters
    /// gave a 1.2 kB message: each escape grew a name past its 60 characters, and the
    /// list had no bound. Now the escapes count, and the list stops at about 300.
    #[test]
    fn a_header_of_many_odd_names_gives_a_short_message() {
        let bytes = input("calibration_csv", "crash-long-header-list");
        checks::calibration_csv(&bytes);
        let t =
            TableReader::from_reader(Path::new("run.csv"), Box::new(std::io::Cursor::new(bytes)))
                .unwrap();
        let e = t.required_column("sighting_deg").unwrap_err().to_string();
        assert!(
            e.starts_with("run.csv: header: required column `sighting_deg` is missing (found: "),
            "{e}"
        );
        assert!(e.len() < 500, "{} bytes: {e}", e.len());
    }

    /// proptest (toa5): an empty file was reported at line 0.
    #[test]
    fn an_empty_toa5_file_is_reported_as_empty() {
        checks::toa5(&input("toa5", "crash-empty-file"));
        let e = inclino::toa5::Toa5Reader::from_reader(
            Path::new("logger.dat"),
            Box::new(std::io::Cursor::new(Vec::new())),
            &Default::default(),
            1,
        )
        .err()
        .unwrap()
        .to_string();
        assert_eq!(e, "logger.dat: the file is empty; a header row is required");
    }

    /// proptest (archive): the flatbuffer verifier's error, several lines long, went into
    /// the message as it was. It is now one line.
    #[test]
    fn a_malformed_flatbuffer_gives_a_one_line_message() {
        let bytes = input("archive", "crash-multiline-verifier-message.arrow");
        checks::archive(&bytes);
        let e = ArchiveReader::from_reader(
            Path::new("a.arrow"),
            std::io::Cursor::new(&bytes),
            bytes.len() as u64,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.starts_with(
                "a.arrow: damaged at byte 64 (record batch 0): a message's metadata is malformed: "
            ),
            "{e}"
        );
        assert!(!e.contains('\n'), "{e}");
    }
}
