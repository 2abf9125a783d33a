use std::path::Path;

use inclino_ipc::RawSample;

use super::*;

fn sample(i: u64) -> RawSample {
    RawSample {
        t_s: 100.0 + i as f64 * 0.1,
        seq: i / 3,
        channel: (i % 3) as u32 + 1,
        flags: if i.is_multiple_of(7) { 32 } else { 0 },
        accel_raw: [i as f64 * 1e-3, f64::NAN, -0.5],
        mag_raw: [0.1, 0.2, f64::from_bits(0x7ff8_0000_0000_1234)],
        gyro_raw: [f64::NAN; 3],
        temp_c: -3.25,
    }
}

fn bits(s: &RawSample) -> Vec<u64> {
    let mut v = vec![s.t_s.to_bits(), s.seq, s.channel as u64, s.flags as u64];
    v.extend(s.accel_raw.iter().map(|x| x.to_bits()));
    v.extend(s.mag_raw.iter().map(|x| x.to_bits()));
    v.extend(s.gyro_raw.iter().map(|x| x.to_bits()));
    v.push(s.temp_c.to_bits());
    v
}

fn same(a: &[RawSample], b: &[RawSample]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(a, b)| bits(a) == bits(b))
}

fn names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// One file of `n` samples in batches of 256 rows; its path.
fn one_file(dir: &Path, n: u64) -> std::path::PathBuf {
    let mut w = ArchiveWriter::create(dir, Rotation::default()).unwrap();
    for i in 0..n {
        w.push(&sample(i)).unwrap();
        if i % 256 == 255 {
            w.flush().unwrap();
        }
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.files.len(), 1);
    summary.files[0].clone()
}

/// Each record batch's end offset and rows, from a complete file.
fn batch_ends(path: &Path) -> Vec<(u64, u64)> {
    let mut r = ArchiveReader::open(path).unwrap();
    let mut ends = Vec::new();
    while let Some(b) = r.next_record_batch().unwrap() {
        ends.push((r.end_of_batches(), b.num_rows() as u64));
    }
    assert_eq!(r.ending(), &Ending::Complete);
    ends
}

#[test]
fn round_trip_is_lossless_and_rotates_by_size_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let rotation = Rotation {
        max_bytes: 64 * 1024,
        max_span_s: None,
    };
    let mut w = ArchiveWriter::create(dir.path(), rotation).unwrap();
    let all: Vec<RawSample> = (0..5000).map(sample).collect();
    for s in &all {
        w.push(s).unwrap();
    }
    let summary = w.finish().unwrap();
    // 5000 rows of 104 bytes is about 520 kB: several files of about 64 kB.
    assert!(summary.files.len() >= 5, "{:?}", summary.files);
    assert_eq!(
        (summary.samples, summary.archived, summary.lost),
        (5000, 5000, 0)
    );
    let mut back = Vec::new();
    for f in &summary.files {
        assert!(f.extension().unwrap() == "arrow");
        back.extend(read_all(f).unwrap());
    }
    assert!(same(&all, &back));

    let dir2 = tempfile::tempdir().unwrap();
    let rotation = Rotation {
        max_bytes: u64::MAX,
        max_span_s: Some(10.0),
    };
    let mut w = ArchiveWriter::create(dir2.path(), rotation).unwrap();
    for s in &all {
        w.push(s).unwrap();
    }
    let summary = w.finish().unwrap();
    // 500 s of samples in files of 10 s each.
    assert_eq!(summary.files.len(), 50);
    let first = read_all(&summary.files[1]).unwrap();
    assert_eq!(first.len(), 100);
    assert!(
        summary.files[1]
            .to_string_lossy()
            .ends_with("raw-000001-110.000.arrow")
    );
}

#[test]
fn a_file_cut_anywhere_gives_back_exactly_its_complete_batches_and_says_where() {
    let dir = tempfile::tempdir().unwrap();
    let path = one_file(dir.path(), 1000);
    let all: Vec<RawSample> = (0..1000).map(sample).collect();
    let bytes = std::fs::read(&path).unwrap();
    let ends = batch_ends(&path);
    assert_eq!(ends.len(), 4, "batches of 256, 256, 256, 232 rows");
    // Every length near a batch boundary, and a stride through the rest.
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(509).collect();
    for (end, _) in &ends {
        let end = *end as usize;
        cuts.extend(end.saturating_sub(12)..(end + 12).min(bytes.len()));
    }
    cuts.extend(0..16);
    cuts.extend(bytes.len() - 40..bytes.len());
    let cut_path = dir.path().join("cut.arrow");
    for cut in cuts {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let want_rows: u64 = ends
            .iter()
            .filter(|(end, _)| *end as usize <= cut)
            .map(|(_, r)| r)
            .sum();
        let got = read_recover(&cut_path).unwrap();
        assert!(same(&got.samples, &all[..want_rows as usize]), "cut {cut}");
        let damage = got.damage.unwrap_or_else(|| panic!("cut {cut}: no damage"));
        assert!(damage.truncated, "cut {cut}: {damage}");
        assert_eq!(damage.rows, want_rows, "cut {cut}");
        assert!(damage.offset <= cut as u64, "cut {cut}: {damage}");
        let e = read_all(&cut_path).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: ends early at byte ", cut_path.display())),
            "{e}"
        );
        assert!(
            e.contains(&format!("({want_rows} samples) are sound")),
            "{e}"
        );
    }
    // The whole file is complete.
    let got = read_recover(&path).unwrap();
    assert!(got.damage.is_none());
    assert!(same(&got.samples, &all));
}

#[test]
fn a_damaged_batch_stops_the_read_there_and_a_foreign_file_is_no_archive() {
    let dir = tempfile::tempdir().unwrap();
    let path = one_file(dir.path(), 1000);
    let ends = batch_ends(&path);
    let mut bytes = std::fs::read(&path).unwrap();
    // The marker of the third batch's message overwritten.
    let third = ends[1].0 as usize;
    bytes[third..third + 4].copy_from_slice(&[0, 0, 0, 0]);
    let bad = dir.path().join("bad.arrow");
    std::fs::write(&bad, &bytes).unwrap();
    let got = read_recover(&bad).unwrap();
    assert_eq!(got.samples.len(), 512);
    let d = got.damage.unwrap();
    assert!(!d.truncated);
    assert_eq!((d.offset, d.batches, d.rows), (third as u64, 2, 512));
    assert_eq!(d.bytes_after, (bytes.len() - third) as u64);
    assert!(d.to_string().contains("expected a message marker"), "{d}");

    std::fs::write(&bad, "channel,t_s\n1,0\n").unwrap();
    let e = read_recover(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.arrow: not an Arrow IPC file"), "{e}");
}

#[test]
fn a_partial_file_is_sealed_in_place_up_to_its_last_complete_batch() {
    let dir = tempfile::tempdir().unwrap();
    let path = one_file(dir.path(), 1000);
    let ends = batch_ends(&path);
    let bytes = std::fs::read(&path).unwrap();
    let all: Vec<RawSample> = (0..1000).map(sample).collect();
    let partial = dir.path().join("raw-000007-5.000.arrow.partial");
    // Cut 100 bytes into the third batch.
    let cut = ends[1].0 as usize + 100;
    std::fs::write(&partial, &bytes[..cut]).unwrap();
    let outcome = seal(&partial).unwrap();
    let sealed = dir.path().join("raw-000007-5.000.arrow");
    assert_eq!(
        outcome,
        SealOutcome::Sealed {
            path: sealed.clone(),
            batches: 2,
            rows: 512,
            cut_bytes: 100
        }
    );
    assert!(!partial.exists());
    assert!(same(&read_all(&sealed).unwrap(), &all[..512]));

    // Nothing but a header: removed.
    std::fs::write(&partial, &bytes[..20]).unwrap();
    assert_eq!(seal(&partial).unwrap(), SealOutcome::Empty { bytes: 20 });
    assert!(!partial.exists());

    // Malformed rather than cut: kept as it is, under `.damaged`.
    let mut broken = bytes[..cut].to_vec();
    let second = ends[0].0 as usize;
    broken[second..second + 4].copy_from_slice(b"junk");
    std::fs::write(&partial, &broken).unwrap();
    let outcome = seal(&partial).unwrap();
    let kept = dir.path().join("raw-000007-5.000.arrow.damaged");
    assert!(
        matches!(&outcome, SealOutcome::Damaged { path, batches: 1, rows: 256, .. } if *path == kept),
        "{outcome:?}"
    );
    assert_eq!(std::fs::read(&kept).unwrap(), broken);
}

#[test]
fn a_writer_that_stopped_without_closing_is_sealed_by_the_next_and_indices_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = ArchiveWriter::create(dir.path(), Rotation::default()).unwrap();
    // A second writer on the same folder is refused while the first holds it.
    let e = ArchiveWriter::create(dir.path(), Rotation::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("another process writes archive files"), "{e}");
    for i in 0..300 {
        w.push(&sample(i)).unwrap();
    }
    w.flush().unwrap();
    for i in 300..310 {
        w.push(&sample(i)).unwrap();
    }
    // Dropped without finish, as a killed recorder: 300 rows are on disk, 10 were not.
    drop(w);
    assert_eq!(names(dir.path()), ["raw-000000-100.000.arrow.partial"]);
    let w = ArchiveWriter::create(dir.path(), Rotation::default()).unwrap();
    let sealed = dir.path().join("raw-000000-100.000.arrow");
    assert!(matches!(
        &w.recovered()[0].1,
        SealOutcome::Sealed { path, batches: 1, rows: 300, cut_bytes: 0 } if *path == sealed
    ));
    let mut w = w;
    for i in 0..10 {
        w.push(&sample(i)).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(
        names(dir.path()),
        ["raw-000000-100.000.arrow", "raw-000001-100.000.arrow"]
    );
    let all: Vec<RawSample> = (0..300).map(sample).collect();
    assert!(same(&read_all(&sealed).unwrap(), &all));
}

#[test]
fn a_huge_declared_length_is_reported_not_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let path = one_file(dir.path(), 1000);
    let ends = batch_ends(&path);
    let bytes = std::fs::read(&path).unwrap();
    let second = ends[0].0 as usize;
    let huge = dir.path().join("huge.arrow");
    for (len, says) in [
        (
            0x7fff_fff0_i32,
            "a message metadata length of 2147483632 bytes",
        ),
        (-8, "a message metadata length of -8 bytes"),
        (
            1 << 20,
            "a message's metadata of 1048576 bytes, but the file has",
        ),
    ] {
        let mut b = bytes.clone();
        b[second + 4..second + 8].copy_from_slice(&len.to_le_bytes());
        std::fs::write(&huge, &b).unwrap();
        let got = read_recover(&huge).unwrap();
        assert_eq!(got.samples.len(), 256);
        let d = got.damage.unwrap();
        assert_eq!((d.offset, d.batches), (second as u64, 1));
        assert!(d.reason.contains(says), "{d}");
    }
}

/// Flips the lowest bit of the first f64 in the file equal to `v`; false when none is.
fn flip_value(path: &Path, v: f64) -> bool {
    let mut bytes = std::fs::read(path).unwrap();
    let needle = v.to_le_bytes();
    let Some(at) = bytes.windows(8).position(|w| w == needle) else {
        return false;
    };
    bytes[at] ^= 1;
    std::fs::write(path, bytes).unwrap();
    true
}

#[test]
fn a_value_changed_inside_a_batch_fails_the_batch_check_and_an_older_file_reads_unchecked() {
    let dir = tempfile::tempdir().unwrap();
    let path = one_file(dir.path(), 2000);
    let mut r = ArchiveReader::open(&path).unwrap();
    let mut out = Vec::new();
    while r.next_batch(&mut out).unwrap() {}
    assert!(r.checked(), "the footer lists the batches' CRC-32s");
    let batches = r.batches();
    assert!(batches >= 2, "{batches}");
    // Sample 1234's a1, in some batch after the first.
    assert!(flip_value(&path, 1234.0 * 1e-3));
    let e = read_all(&path).unwrap_err().to_string();
    assert!(e.contains("fails its check: CRC-32"), "{e}");
    assert!(e.contains(&*path.to_string_lossy()), "{e}");
    let batch: usize = e
        .split("record batch ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{e}"));
    assert!(batch > 0 && batch < batches, "{e}");

    // A file written before the checks (no footer key): read as before, unchecked.
    let old = dir.path().join("old.arrow");
    let schema = std::sync::Arc::new(schema());
    let mut w =
        arrow_ipc::writer::FileWriter::try_new(std::fs::File::create(&old).unwrap(), &schema)
            .unwrap();
    let samples: Vec<RawSample> = (0..10).map(sample).collect();
    let cols: Vec<arrow_array::ArrayRef> = {
        use arrow_array::{Float64Array, UInt32Array, UInt64Array};
        let f = |g: &dyn Fn(&RawSample) -> f64| -> arrow_array::ArrayRef {
            std::sync::Arc::new(Float64Array::from(
                samples.iter().map(g).collect::<Vec<_>>(),
            ))
        };
        vec![
            std::sync::Arc::new(UInt32Array::from(
                samples.iter().map(|s| s.channel).collect::<Vec<_>>(),
            )),
            std::sync::Arc::new(UInt64Array::from(
                samples.iter().map(|s| s.seq).collect::<Vec<_>>(),
            )),
            f(&|s| s.t_s),
            std::sync::Arc::new(UInt32Array::from(
                samples.iter().map(|s| s.flags).collect::<Vec<_>>(),
            )),
            f(&|s| s.accel_raw[0]),
            f(&|s| s.accel_raw[1]),
            f(&|s| s.accel_raw[2]),
            f(&|s| s.mag_raw[0]),
            f(&|s| s.mag_raw[1]),
            f(&|s| s.mag_raw[2]),
            f(&|s| s.gyro_raw[0]),
            f(&|s| s.gyro_raw[1]),
            f(&|s| s.gyro_raw[2]),
            f(&|s| s.temp_c),
        ]
    };
    w.write(&arrow_array::RecordBatch::try_new(schema.clone(), cols).unwrap())
        .unwrap();
    w.finish().unwrap();
    drop(w);
    let mut r = ArchiveReader::open(&old).unwrap();
    let mut got = Vec::new();
    while r.next_batch(&mut got).unwrap() {}
    assert!(!r.checked());
    assert!(same(&got, &samples));
}

#[test]
fn a_sealed_file_carries_the_checks_of_its_batches() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = ArchiveWriter::create(dir.path(), Rotation::default()).unwrap();
    for i in 0..600 {
        w.push(&sample(i)).unwrap();
        if i % 200 == 199 {
            w.flush().unwrap();
        }
    }
    drop(w);
    let partial = dir.path().join(
        names(dir.path())
            .into_iter()
            .find(|n| n.ends_with(".partial"))
            .unwrap(),
    );
    let SealOutcome::Sealed { path, .. } = seal(&partial).unwrap() else {
        panic!("not sealed")
    };
    let mut r = ArchiveReader::open(&path).unwrap();
    let mut got = Vec::new();
    while r.next_batch(&mut got).unwrap() {}
    assert!(r.checked());
    assert_eq!(got.len(), 600);
    assert!(
        flip_value(&path, 250.0 * 1e-3),
        "sample 250's a1, in the second batch"
    );
    assert!(matches!(
        read_all(&path),
        Err(ArchiveError::Checksum { batch: 1, .. })
    ));
}
