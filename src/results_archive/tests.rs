use super::*;

fn result(channel: u32, seq: u64, t_s: f64) -> OrientationSample {
    let mut o = ZERO_RESULT;
    o.channel = channel;
    o.seq = seq;
    o.t_s = t_s;
    o.flags = (seq % 7) as u32;
    let mut v = [0.0; 21];
    for (k, x) in v.iter_mut().enumerate() {
        *x = (seq as f64) * 0.001 + k as f64 + t_s.fract();
    }
    // NaN with a payload, and an infinity: kept to the bit.
    v[10] = f64::from_bits(0x7ff8_0000_dead_beef);
    v[11] = f64::NEG_INFINITY;
    set_f64_values(&mut o, &v);
    o.alarm_level = if seq.is_multiple_of(3) {
        inclino_ipc::ALARM_LEVEL_NONE
    } else {
        (seq % 4) as u32
    };
    o
}

fn bits(o: &OrientationSample) -> Vec<u64> {
    let mut b = vec![
        u64::from(o.channel),
        o.seq,
        o.t_s.to_bits(),
        u64::from(o.flags),
        u64::from(o.alarm_level),
    ];
    b.extend(f64_values(o).iter().map(|x| x.to_bits()));
    b
}

/// Midnight of 2026-12-16 UTC.
const DAY: f64 = 1_797_379_200.0;

#[test]
fn days_are_utc_dates() {
    assert_eq!(day_of(0.0), "1970-01-01");
    assert_eq!(day_of(-0.5), "1969-12-31");
    assert_eq!(day_of(DAY), "2026-12-16");
    assert_eq!(day_of(DAY - 0.001), "2026-12-15");
    assert_eq!(day_of(951_782_400.0), "2000-02-29");
    assert_eq!(day_of(f64::NAN), "undated");
    assert_eq!(
        day_range(Some(86_400.0), Some(2.0 * 86_400.0)),
        (Some(1), Some(1))
    );
    assert_eq!(
        day_range(Some(86_399.5), Some(86_400.5)),
        (Some(0), Some(1))
    );
    assert_eq!(day_range(None, None), (None, None));
    for d in [-800_000i64, -1, 0, 1, 11_016, 20_804, 3_000_000] {
        let (y, m, dd) = civil_from_days(d);
        assert_eq!(days_from_civil(y, m, dd), d);
    }
}

#[test]
fn rows_across_midnight_go_to_their_days_and_read_back_to_the_bit() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = ResultsArchiveWriter::create(dir.path(), 1 << 30).unwrap();
    let mut want = Vec::new();
    for i in 0..3000u64 {
        let r = result((i % 3) as u32 + 1, i / 3, DAY - 10.0 + i as f64 * 0.01);
        w.push_result(&r);
        want.push(r);
        if i % 500 == 499 {
            w.flush().unwrap();
        }
    }
    let e = EventSample {
        t_s: DAY + 1.0,
        seq: 4,
        channel: 2,
        kind: 3,
        level: 2,
        reserved: 0,
        values: [1.0, f64::NAN, 2.0, 3.0, 4.0, 5.0],
    };
    w.push_event(&e);
    let (summary, err) = w.finish();
    assert!(err.is_none(), "{err:?}");
    assert_eq!(summary.archived, 3001);
    let files = list_files(dir.path(), None, None).unwrap();
    assert!(files.unfinished.is_empty(), "{:?}", files.unfinished);
    assert_eq!(files.results.len(), 2, "{:?}", files.results);
    assert!(
        files.results[0]
            .to_string_lossy()
            .contains("2026-12-15/results-")
    );
    assert!(
        files.results[1]
            .to_string_lossy()
            .contains("2026-12-16/results-")
    );
    let mut got = Vec::new();
    for f in &files.results {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(f).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "owner-only");
        let rows = read_results(f).unwrap();
        let day = f
            .parent()
            .unwrap()
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        assert!(rows.iter().all(|r| day_of(r.t_s) == day));
        got.extend(rows);
    }
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(bits(g), bits(w));
    }
    let events = read_events(&files.events[0]).unwrap();
    assert_eq!(events.len(), 1);
    assert_eq!(events[0].values[2], 2.0);
    assert!(events[0].values[1].is_nan());
    // Only the day asked for is listed.
    let one = list_files(dir.path(), Some(20_802), Some(20_802)).unwrap();
    assert_eq!(one.results, files.results[..1]);
}

#[test]
fn a_value_changed_in_a_file_fails_its_row_group_check() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = ResultsArchiveWriter::create(dir.path(), 1 << 30).unwrap();
    for i in 0..100u64 {
        w.push_result(&result(1, i, DAY + i as f64));
    }
    let (_, err) = w.finish();
    assert!(err.is_none());
    let path = list_files(dir.path(), None, None).unwrap().results[0].clone();
    assert_eq!(verify_file(&path).unwrap(), 100);
    // The same file written again with one value changed, its metadata (and so its
    // written CRC) kept: what a flipped bit on disk or an edit does.
    let file = std::fs::File::open(&path).unwrap();
    let builder =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let kv = builder
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .cloned();
    let schema = builder.schema().clone();
    let batches: Vec<RecordBatch> = builder.build().unwrap().map(|b| b.unwrap()).collect();
    let mut cols: Vec<ArrayRef> = batches[0].columns().to_vec();
    let mut t: Vec<f64> = cols[4]
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
        .values()
        .to_vec();
    t[57] += 1e-9;
    cols[4] = Arc::new(Float64Array::from(t));
    let changed = RecordBatch::try_new(schema.clone(), cols).unwrap();
    let out = std::fs::File::create(&path).unwrap();
    let props = parquet::file::properties::WriterProperties::builder()
        .set_key_value_metadata(kv)
        .build();
    let mut pw = parquet::arrow::ArrowWriter::try_new(out, schema, Some(props)).unwrap();
    pw.write(&changed).unwrap();
    pw.close().unwrap();
    let e = verify_file(&path).unwrap_err().to_string();
    assert!(
        e.contains("row group 0 (rows 0 to 99) fails its check"),
        "{e}"
    );
    assert!(e.contains(&*path.to_string_lossy()), "{e}");
}

#[test]
fn a_writer_killed_leaves_journals_the_next_one_turns_into_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = ResultsArchiveWriter::create(dir.path(), 1 << 30).unwrap();
    for i in 0..250u64 {
        w.push_result(&result(1, i, DAY + i as f64));
        if i % 100 == 99 {
            w.flush().unwrap();
        }
    }
    // Killed: the 50 rows after the last flush are lost, nothing is closed.
    drop(w);
    let files = list_files(dir.path(), None, None).unwrap();
    assert!(files.results.is_empty());
    assert_eq!(files.unfinished.len(), 1);
    let journal = files.unfinished[0].clone();
    assert!(
        journal
            .to_string_lossy()
            .ends_with("results-000000.arrows.partial")
    );
    // And a batch whose writing was interrupted: half its bytes.
    let len = std::fs::metadata(&journal).unwrap().len();
    let whole = std::fs::read(&journal).unwrap();
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&journal)
        .unwrap();
    std::io::Write::write_all(&mut f, &whole[len as usize / 2..]).unwrap();
    drop(f);
    let w = ResultsArchiveWriter::create(dir.path(), 1 << 30).unwrap();
    assert_eq!(w.recovered().len(), 1);
    assert!(
        w.recovered()[0].contains("with 200 rows"),
        "{:?}",
        w.recovered()
    );
    drop(w);
    let files = list_files(dir.path(), None, None).unwrap();
    assert!(files.unfinished.is_empty(), "{:?}", files.unfinished);
    let rows = read_results(&files.results[0]).unwrap();
    assert_eq!(rows.len(), 200);
    assert_eq!(rows[199].seq, 199);
    // The next file continues the indices.
    let mut w = ResultsArchiveWriter::create(dir.path(), 1 << 30).unwrap();
    w.push_result(&result(1, 300, DAY + 300.0));
    let (s, _) = w.finish();
    assert!(
        s.files[0]
            .to_string_lossy()
            .ends_with("results-000001.parquet")
    );
}
