//! Sensor health through the real binary and the real pipeline: a raw file with one fault
//! a channel (each sample gets its flag, the events file its onset and end, failed
//! readings empty the angles they feed, every input row is in the results once); a live
//! run of the simulator with faults injected at random, checked sample by sample against
//! the simulator's own record of what it injected; quiet simulated data of the default
//! site (64 channels, 10 minutes) with no health flag at all.

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use inclino::live::Source;
use inclino::live::source::{FaultKind, InjectedFault, Simulator, SourceConfig};
use inclino::pipeline::HEALTH_FLAGS;
use inclino::{Pipeline, Registry, Site};
use inclino_sdk::model::{self, Orientation};
use inclino_sdk::{Batch, EventKind, Flag, InputColumns, RawInput};

use crate::common::{assert_refused, inclino, put, read_results, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, serial, unique_site, wait_for};

/// An ideal sensor: raw signals are g and nT in the body frame.
const IDEAL_SENSOR: &str = "serial = \"IDEAL\"\n[accelerometer]\n[magnetometer]\n";
const RATE_HZ: f64 = 10.0;
const NOISE_G: f64 = 1e-5;
const NOISE_NT: f64 = 1.0;

fn site(channels: u32, health_options: &str) -> String {
    let mut s = String::from("[site]\nname = \"health\"\n\n");
    for id in 1..=channels {
        s += &format!("[[channels]]\nid = {id}\nsensor = \"ideal.toml\"\n\n");
    }
    s + &format!(
        "[[stages]]\ntype = \"health\"\n{health_options}\n\
         [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n"
    )
}

/// Deterministic white noise (splitmix64, Box-Muller).
struct Noise(inclino::sim::Rng);

impl Noise {
    fn normal(&mut self) -> f64 {
        self.0.normal()
    }
}

/// One raw row's readings: a still sensor at zenith 60 deg, its own sighting and
/// azimuth, with noise.
fn readings(channel: u32, noise: &mut Noise) -> [f64; 6] {
    let o = Orientation::from_deg(40.0 * channel as f64, 60.0, 25.0 * channel as f64);
    let g = o.to_body(&model::gravity_fixed(1.0));
    let t = o.to_body(&model::field_fixed(50_000.0, 66f64.to_radians()));
    [
        g[0] + NOISE_G * noise.normal(),
        g[1] + NOISE_G * noise.normal(),
        g[2] + NOISE_G * noise.normal(),
        t[0] + NOISE_NT * noise.normal(),
        t[1] + NOISE_NT * noise.normal(),
        t[2] + NOISE_NT * noise.normal(),
    ]
}

fn cell(x: f64) -> String {
    if x.is_nan() {
        // An empty cell, a `NaN` and an `inf` are all failed readings; both spellings used.
        String::new()
    } else {
        format!("{x:?}")
    }
}

/// 600 scans of six channels at 10 Hz with these faults (k: the channel's row):
/// 1: a1 empty, NaN, inf, -inf at k = 100..=103; m2 NaN at 300.
/// 2: a3 = 2.5 g (beyond the 2 g full scale) at 200..=210.
/// 3: m1 frozen at its k = 200 value for 30 rows (stuck from the 10th: 209..=229).
/// 4: a 0.05 g spike on a2 at 250 (5000 sigma).
/// 5: silent for rows 300..350 (5 s; the horizon is 20 steps, 2 s).
/// 6: clean.
fn faulty_raw() -> (String, Vec<(u32, usize)>) {
    let mut noise = Noise(inclino::sim::Rng::new(11));
    let mut text = String::from("channel,t_s,a1,a2,a3,m1,m2,m3\n");
    let mut rows = Vec::new();
    let mut frozen = 0.0;
    for k in 0..600usize {
        let t = k as f64 / RATE_HZ;
        for channel in 1..=6u32 {
            let mut r = readings(channel, &mut noise);
            let mut a1 = cell(r[0]);
            match (channel, k) {
                (1, 100) => a1 = String::new(),
                (1, 101) => a1 = "NaN".into(),
                (1, 102) => a1 = "inf".into(),
                (1, 103) => a1 = "-inf".into(),
                (1, 300) => r[4] = f64::NAN,
                (2, 200..=210) => r[2] = 2.5,
                (3, 200) => frozen = r[3],
                (3, 201..=229) => r[3] = frozen,
                (4, 250) => r[1] += 0.05,
                (5, 300..=349) => continue,
                _ => {}
            }
            text += &format!(
                "{channel},{t:?},{a1},{},{},{},{},{}\n",
                cell(r[1]),
                cell(r[2]),
                cell(r[3]),
                cell(r[4]),
                cell(r[5])
            );
            rows.push((channel, k));
        }
    }
    (text, rows)
}

fn want_flags(channel: u32, k: usize) -> &'static str {
    match (channel, k) {
        (1, 100..=103) | (1, 300) => "invalid_input",
        (2, 200..=210) => "invalid_input|saturated",
        (3, 209..=229) => "stuck",
        (4, 250) => "spike",
        (5, 350) => "gap|channel_appeared",
        _ => "",
    }
}

/// Parses the events CSV into rows of cells.
fn read_events(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,seq,channel,kind,level,v1,v2,v3,v4,v5,v6")
    );
    lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

fn num(s: &str) -> f64 {
    s.parse()
        .unwrap_or_else(|_| panic!("`{s}` is not a number"))
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn process_flags_each_fault_and_reports_each_episode_once() {
    let dir = scratch();
    let d = dir.path();
    put(d, "ideal.toml", IDEAL_SENSOR);
    put(d, "site.toml", &site(6, ""));
    let (raw, input_rows) = faulty_raw();
    put(d, "raw.csv", &raw);
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "out.csv",
            "--events",
            "events.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);

    // Every input row once, in order, with exactly its flags.
    let (header, rows) = read_results(&d.join("out.csv"));
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    assert_eq!(rows.len(), input_rows.len());
    assert_eq!(rows.len(), 6 * 600 - 50);
    let angles = [
        "zenith_deg",
        "azimuth_deg",
        "sighting_deg",
        "heading_deg",
        "tilt1_deg",
        "tilt2_deg",
        "gravity",
        "field_nt",
        "dip_deg",
    ];
    for (row, (channel, k)) in rows.iter().zip(&input_rows) {
        assert_eq!(row[col("channel")], channel.to_string());
        assert_eq!(num(&row[col("t_s")]), *k as f64 / RATE_HZ);
        assert_eq!(
            row[col("flags")],
            want_flags(*channel, *k),
            "channel {channel} row {k}"
        );
        let empty: Vec<&str> = angles
            .iter()
            .copied()
            .filter(|a| row[col(a)].is_empty())
            .collect();
        let want: &[&str] = match (channel, k) {
            // A failed or clipped accelerometer reading empties every angle.
            (1, 100..=103) | (2, 200..=210) => &angles,
            // A failed magnetometer reading empties what the field feeds.
            (1, 300) => &["azimuth_deg", "heading_deg", "field_nt", "dip_deg"],
            // Stuck and spiking readings are kept (flagged).
            _ => &[],
        };
        assert_eq!(empty, want, "channel {channel} row {k}");
    }

    // One onset and one end per episode, with what the user needs.
    let events = read_events(&d.join("events.csv"));
    let of = |channel: u32| -> Vec<&Vec<String>> {
        events
            .iter()
            .filter(|e| e[2] == channel.to_string())
            .collect()
    };
    let kinds = |es: &[&Vec<String>]| -> Vec<(String, u64)> {
        es.iter()
            .map(|e| (e[3].clone(), e[1].parse().unwrap()))
            .collect()
    };
    let owned = |v: &[(&str, u64)]| -> Vec<(String, u64)> {
        v.iter().map(|(k, s)| (k.to_string(), *s)).collect()
    };
    let e1 = of(1);
    assert_eq!(
        kinds(&e1),
        owned(&[
            ("invalid_input", 100),
            ("health_cleared", 203),
            ("invalid_input", 300),
            ("health_cleared", 400)
        ])
    );
    // reading 0 (accelerometer) axis 1; then 1 (magnetometer) axis 2.
    assert_eq!(&e1[0][5..7], ["0", "1"]);
    assert_eq!(&e1[2][5..7], ["1", "2"]);
    // The end: kind 30, 0.3 s, 4 samples flagged, 3 of them without an event.
    assert_eq!(num(&e1[1][5]), 30.0);
    assert!((num(&e1[1][6]) - 0.3).abs() < 1e-9);
    assert_eq!(&e1[1][7..9], ["4", "3"]);

    let e2 = of(2);
    assert_eq!(
        kinds(&e2),
        owned(&[("saturated", 200), ("health_cleared", 310)])
    );
    // Accelerometer axis 3 read 2.5 (raw = g here), the element 2.5 g, full scale 2 g.
    assert_eq!(&e2[0][5..10], ["0", "3", "2.5", "2.5", "2"]);
    assert_eq!(&e2[1][7..9], ["11", "10"]);

    let e3 = of(3);
    assert_eq!(
        kinds(&e3),
        owned(&[("stuck", 209), ("health_cleared", 329)])
    );
    assert_eq!(&e3[0][5..7], ["1", "1"]);
    assert_eq!(e3[0][8], "10");
    assert_eq!(&e3[1][7..9], ["21", "20"]);

    let e4 = of(4);
    assert_eq!(
        kinds(&e4),
        owned(&[("spike", 250), ("health_cleared", 350)])
    );
    assert_eq!(&e4[0][5..7], ["0", "2"]);
    // 0.05 g over 10 micro-g of noise: thousands of sigmas; threshold 20.
    assert!(num(&e4[0][9]) > 1000.0, "{:?}", e4[0]);
    assert_eq!(e4[0][10], "20");

    let e5 = of(5);
    // Rows are numbered per channel: the return is its row 300 (seq), at t = 35.0 s.
    assert_eq!(
        kinds(&e5),
        owned(&[
            ("channel_vanished", 299),
            ("gap", 300),
            ("channel_appeared", 300)
        ])
    );
    // Overdue at 29.9 + 20 x 0.1 s; last seen 29.9 s; step 0.1 s; 20 periods.
    assert!((num(&e5[0][0]) - 31.9).abs() < 1e-9, "{:?}", e5[0]);
    assert!((num(&e5[0][5]) - 29.9).abs() < 1e-9);
    assert!((num(&e5[0][6]) - 0.1).abs() < 1e-9);
    assert_eq!(e5[0][7], "20");
    // The gap: no sequence numbers in a file (empty), a time step of 5.1 s.
    assert_eq!(&e5[1][5..7], ["", ""]);
    assert!((num(&e5[1][7]) - 5.1).abs() < 1e-9 && (num(&e5[1][8]) - 0.1).abs() < 1e-9);
    assert!((num(&e5[2][6]) - 5.1).abs() < 1e-9, "{:?}", e5[2]);
    assert!(of(6).is_empty(), "{:?}", of(6));

    // The summary names the channels of each fault.
    for line in [
        "invalid_input on 2 channel(s): 1, 2",
        "saturated on 1 channel(s): 2",
        "stuck on 1 channel(s): 3",
        "spike on 1 channel(s): 4",
        "gap on 1 channel(s): 5",
        "channel_appeared on 1 channel(s): 5",
    ] {
        assert!(run.stdout.contains(line), "no `{line}` in {}", run.stdout);
    }
}

/// The offline contract stands: time that does not advance within a channel is an input
/// error naming the file, line and channel, and leaves no output.
#[test]
fn process_refuses_time_going_backwards() {
    let dir = scratch();
    let d = dir.path();
    put(d, "ideal.toml", IDEAL_SENSOR);
    put(d, "site.toml", &site(2, ""));
    put(
        d,
        "raw.csv",
        "channel,t_s,a1,a2,a3\n1,0.0,0,0,1\n2,0.0,0,0,1\n1,0.1,0,0,1\n1,0.05,0,0,1\n",
    );
    let out = d.join("out.csv");
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            "site.toml",
            "--input",
            "raw.csv",
            "--output",
            "out.csv",
            "--events",
            "events.csv",
        ],
    );
    assert_refused(&run, &["raw.csv:5", "channel 1", "0.05"], Some(&out));
    assert!(!d.join("events.csv").exists());
}

#[test]
fn health_unknown_key_and_bad_value_are_refused() {
    let dir = scratch();
    let d = dir.path();
    put(d, "ideal.toml", IDEAL_SENSOR);
    put(d, "raw.csv", "channel,t_s,a1,a2,a3\n1,0.0,0,0,1\n");
    let out = d.join("out.csv");
    let process = || {
        inclino(
            d,
            &[
                "process",
                "--config",
                "site.toml",
                "--input",
                "raw.csv",
                "--output",
                "out.csv",
            ],
        )
    };
    put(d, "site.toml", &site(1, "spike_sigma = 5.0\n"));
    assert_refused(
        &process(),
        &["site.toml", "health", "spike_sigma"],
        Some(&out),
    );
    put(d, "site.toml", &site(1, "stuck_samples = 1\n"));
    assert_refused(
        &process(),
        &["site.toml", "health", "stuck_samples"],
        Some(&out),
    );
    // After a correcting stage its full scales and raw checks would be silently wrong.
    let late = "[site]\nname = \"health\"\n\n[[channels]]\nid = 1\nsensor = \"ideal.toml\"\n\n\
                [[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"health\"\n";
    put(d, "site.toml", late);
    assert_refused(
        &process(),
        &["site.toml", "line 11", "health", "before `misalignment`"],
        Some(&out),
    );
}

/// The default site's simulator and stages, built in this process.
fn default_site(dir: &Path, name: &str, speed: f64, faults: &str) -> (std::path::PathBuf, Site) {
    let text = inclino::site::DEFAULT_SITE
        .replace("name = \"default\"", &format!("name = \"{name}\""))
        .replace("speed = 1.0", &format!("speed = {speed}"))
        .replace(
            "sensor = \"default/",
            &format!("sensor = \"{}/config/default/", repo().display()),
        )
        // A fixed start time: a sample's t_s tells which tick it is.
        .replace("\nseed = 1\n", "\nseed = 1\nstart_t_s = 1000000000.0\n");
    let path = dir.join("site.toml");
    std::fs::write(&path, format!("{text}\n{faults}")).unwrap();
    let site = Site::load(&path).unwrap_or_else(|e| panic!("{e}"));
    (path, site)
}

fn simulator(site: &Site) -> Simulator {
    let config: SourceConfig = site.source.clone().unwrap();
    let SourceConfig::Simulator(c) = config else {
        panic!("a simulator source")
    };
    Simulator::new(c, &site.context, &site.positions, 0.0).unwrap()
}

/// Quiet, noise-realistic data: the default site (64 channels of four sensor types with
/// their temperature drift, settlement, a crane parking by a corner) for 10 minutes of
/// simulated time at 10 Hz, 384 000 samples through the intake and every default stage:
/// no sample carries a health flag and no health event is raised.
#[test]
fn quiet_default_site_raises_no_health_flag() {
    // Some 20 s of CPU in a debug build: not beside the live tests, whose processes it
    // would starve on two cores.
    let _serial = serial();
    let dir = scratch();
    let (_, site) = default_site(dir.path(), "quiet", 1.0, "");
    let inputs = InputColumns {
        magnetometer: true,
        gyro: true,
        temperature: true,
    };
    let mut pipeline = Pipeline::build(&site, inputs, &Registry::builtin()).unwrap();
    assert_eq!(pipeline.stage_names()[0], "health");
    let mut intake = inclino::pipeline::Intake::new(&site.context, site.gap_factor, inputs);
    let mut sim = simulator(&site);
    let mut tick: Vec<RawInput> = Vec::new();
    let mut batch = Batch::with_capacity(4096);
    let (mut samples, mut anomalies) = (0u64, 0u64);
    let mut flagged: HashMap<&str, u64> = HashMap::new();
    for _ in 0..6000 {
        sim.next_tick(&mut tick).unwrap();
        batch.clear();
        for s in &mut tick {
            intake.admit(s, &mut batch);
            batch.push(s);
        }
        pipeline.process(&mut batch).unwrap();
        samples += batch.len() as u64;
        for f in &batch.flags {
            for (flag, word) in HEALTH_FLAGS {
                if flag.is_set(*f) {
                    *flagged.entry(word).or_default() += 1;
                }
            }
        }
        for e in &batch.events {
            match e.kind as u32 {
                1 => anomalies += 1,
                2 | 3 => {}
                _ => panic!("a health event on quiet data: {e:?}"),
            }
        }
    }
    assert_eq!(samples, 384_000);
    assert!(
        flagged.is_empty(),
        "health flags on quiet data: {flagged:?}"
    );
    // The crane is seen by the anomaly stage, so the data were not too quiet to matter.
    assert!(anomalies > 0);
}

/// What the pipeline must say about a sample, from what the simulator did to it.
fn expected_word(kind: FaultKind) -> Option<&'static str> {
    Some(match kind {
        FaultKind::Invalid => "invalid_input",
        FaultKind::Spike => "spike",
        FaultKind::Saturation => "saturated",
        FaultKind::Stuck => "stuck",
        FaultKind::TimeBackwards => "time_backwards",
        FaultKind::Dropout | FaultKind::Vanish => return None,
    })
}

/// The default site at 10 times real time for 6 s (60 s of simulated time, 38 400
/// samples) with every kind of fault injected at random, a subscriber writing results
/// and events. The simulator is deterministic for its seeds, so this test builds the same
/// one and knows every sample it published and every fault it injected:
/// - every published sample is in the results once, none that was not published; the
///   missing ones are exactly the dropped ones, and the pipeline counted them;
/// - each injected fault's samples carry its flag (a stuck axis from its 10th identical
///   reading on; a spike when no other fault is on the channel near it), the sample after
///   a dropout `gap`, after a vanishing `channel_appeared`;
/// - no sample carries a health flag without a fault on its channel near it;
/// - the events name each channel's faults.
///
/// Long: one scenario with real processes and files, run once, each check beside the step it
/// checks (split, the steps would pass their state through arguments).
#[test]
fn live_run_with_injected_faults_flags_every_one_and_loses_nothing() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let name = unique_site("health");
    let faults = "[source.faults]\nseed = 3\ninvalid_per_h = 40.0\nspike_per_h = 40.0\n\
                  saturation_per_h = 20.0\nstuck_per_h = 20.0\ndropout_per_h = 40.0\n\
                  vanish_per_h = 15.0\nvanish_s = 5.0\ntime_backwards_per_h = 20.0\n";
    let (path, site) = default_site(d, &name, 10.0, faults);
    let mut sub = bin();
    sub.args(["subscribe", "--site", &name, "--duration", "60", "--output"])
        .arg(d.join("results.csv"))
        .arg("--events")
        .arg(d.join("events.csv"))
        .arg("--ready-file")
        .arg(d.join("sub.ready"));
    let sub = Proc::spawn("subscriber", &mut sub);
    wait_for(&d.join("sub.ready"), Duration::from_secs(20));
    let pipeline = Proc::spawn(
        "pipeline",
        bin()
            .args(["run", "--quiet", "--duration", "6", "--config"])
            .arg(&path),
    );
    let (code, out, err) = pipeline.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "pipeline: {err}");
    let summary_number = |label: &str| -> u64 {
        out.lines()
            .find_map(|l| l.trim().strip_prefix(label))
            .and_then(|v| v.split_whitespace().next())
            .map(|v| v.parse().unwrap())
            .unwrap_or_else(|| panic!("no `{label}` in {out}"))
    };
    let published = summary_number("results published");
    assert!(out.contains("faults injected"), "{out}");
    std::thread::sleep(Duration::from_millis(500));
    sub.signal(SIGTERM);
    let (code, sub_out, err) = sub.finish(Duration::from_secs(20));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        sub_out.contains(&format!("received {published} samples")),
        "{sub_out}"
    );

    let (header, rows) = read_results(&d.join("results.csv"));
    assert_eq!(rows.len() as u64, published);
    let col = |n: &str| header.iter().position(|h| h == n).unwrap();
    let (c_ch, c_t, c_flags) = (col("channel"), col("t_s"), col("flags"));
    let mut per_channel: HashMap<u32, Vec<(f64, String)>> = HashMap::new();
    for r in &rows {
        per_channel
            .entry(r[c_ch].parse().unwrap())
            .or_default()
            .push((num(&r[c_t]), r[c_flags].clone()));
    }

    // The same simulator (its time from 0, the run's from start_t_s), tick by tick beyond
    // what the run can have published.
    let mut sim = simulator(&site);
    let mut tick = Vec::new();
    let mut sent: HashMap<u32, Vec<(u64, f64)>> = HashMap::new();
    let mut injected: Vec<InjectedFault> = Vec::new();
    let ticks = per_channel.values().map(Vec::len).max().unwrap() as u64 + 10;
    for _ in 0..ticks {
        sim.next_tick(&mut tick).unwrap();
        for s in &tick {
            sent.entry(s.channel).or_default().push((s.seq, s.t_s));
        }
        injected.extend_from_slice(sim.injected());
    }
    // Nothing lost unseen, nothing invented, nothing reordered: each channel's results
    // are the samples the simulator published for it, in order, each with the run's time
    // offset (the early stamps included). The ones the simulator dropped are missing; any
    // other missing one (a raw batch dropped for a pipeline starved of CPU for 0.5 s) must
    // be in a `gap` event of its channel, with the pipeline's count.
    // The run's simulator starts at start_t_s, as the test's does: equal times.
    let t0 = 0.0;
    let events = read_events(&d.join("events.csv"));
    let reported_gaps: Vec<(u32, u64, u64)> = events
        .iter()
        .filter(|e| e[3] == "gap" && !e[5].is_empty())
        .map(|e| (e[2].parse().unwrap(), num(&e[5]) as u64, num(&e[6]) as u64))
        .collect();
    let mut got: HashMap<(u32, u64), (f64, String)> = HashMap::new();
    let mut last_seq = 0;
    let mut lost = Vec::new();
    for (id, results) in &per_channel {
        let published = &sent[id];
        let mut j = 0;
        for (t_s, flags) in results {
            while j < published.len() && (t_s - t0 - published[j].1).abs() >= 1e-5 {
                lost.push((*id, published[j].0));
                j += 1;
            }
            assert!(
                j < published.len(),
                "channel {id}: a result at {t_s} was never published"
            );
            got.insert((*id, published[j].0), (*t_s, flags.clone()));
            last_seq = last_seq.max(published[j].0);
            j += 1;
        }
    }
    assert_eq!(per_channel.len(), 64);
    for (id, published) in &sent {
        let n = per_channel.get(id).map_or(0, Vec::len);
        for (seq, _) in &published[n..] {
            if *seq < last_seq && !got.contains_key(&(*id, *seq)) && !lost.contains(&(*id, *seq)) {
                lost.push((*id, *seq));
            }
        }
    }
    for (id, seq) in &lost {
        assert!(
            reported_gaps
                .iter()
                .any(|(c, first, n)| c == id && (*first..first + n).contains(seq)),
            "channel {id} seq {seq}: published, not in the results, and no gap event says so"
        );
    }
    eprintln!(
        "samples lost in transport (each in a gap event): {}",
        lost.len()
    );

    // Per channel, the seqs near an injected fault (the explanation of any flag).
    let mut near: HashMap<u32, Vec<(u64, FaultKind)>> = HashMap::new();
    for f in &injected {
        near.entry(f.channel).or_default().push((f.seq, f.kind));
    }
    // A sample lost in transport is a dropout too (its successor is flagged `gap`).
    for (id, seq) in &lost {
        near.entry(*id)
            .or_default()
            .push((*seq, FaultKind::Dropout));
    }
    let faults_near = |channel: u32, seq: u64, within: u64| -> Vec<FaultKind> {
        near.get(&channel).map_or(Vec::new(), |v| {
            v.iter()
                .filter(|(s, _)| s.abs_diff(seq) <= within)
                .map(|(_, k)| *k)
                .collect()
        })
    };
    let mut checked: HashMap<FaultKind, u64> = HashMap::new();
    for f in &injected {
        if f.seq >= last_seq {
            continue;
        }
        let Some((t_s, flags)) = got.get(&(f.channel, f.seq)) else {
            // Lost in transport (under load; each such loss is in a gap event, checked
            // above) or a fault that removes the sample itself.
            assert!(
                matches!(f.kind, FaultKind::Dropout | FaultKind::Vanish)
                    || lost.contains(&(f.channel, f.seq)),
                "{f:?} not in the results"
            );
            continue;
        };
        let words: Vec<&str> = flags.split('|').collect();
        let alone = faults_near(f.channel, f.seq, 20)
            .iter()
            .all(|k| *k == f.kind);
        let must = match f.kind {
            FaultKind::Invalid | FaultKind::Saturation | FaultKind::TimeBackwards => true,
            FaultKind::Stuck => f.since >= 9 && alone,
            FaultKind::Spike => alone && f.seq > 20,
            _ => false,
        };
        if must {
            let w = expected_word(f.kind).unwrap();
            assert!(words.contains(&w), "{f:?}: flags `{flags}`");
            *checked.entry(f.kind).or_default() += 1;
        }
        if f.kind == FaultKind::TimeBackwards
            && let Some((prev, _)) = got.get(&(f.channel, f.seq - 1))
        {
            assert!(t_s < prev, "{f:?}: t_s {t_s} after {prev}");
        }
    }
    // The sample after a dropout or vanishing: `gap`; after a vanishing: `channel_appeared`.
    let mut spans: HashMap<(u32, FaultKind), Vec<u64>> = HashMap::new();
    for f in injected
        .iter()
        .filter(|f| matches!(f.kind, FaultKind::Dropout | FaultKind::Vanish))
    {
        spans.entry((f.channel, f.kind)).or_default().push(f.seq);
    }
    for ((channel, kind), seqs) in &spans {
        let after: Vec<u64> = seqs
            .iter()
            .filter(|s| !seqs.contains(&(*s + 1)))
            .map(|s| s + 1)
            .collect();
        for seq in after {
            let Some((_, flags)) = got.get(&(*channel, seq)) else {
                continue;
            };
            assert!(
                flags.contains("gap"),
                "{channel} {seq} after a {kind:?}: `{flags}`"
            );
            if *kind == FaultKind::Vanish {
                assert!(
                    flags.contains("channel_appeared"),
                    "{channel} {seq}: `{flags}`"
                );
            }
            *checked.entry(*kind).or_default() += 1;
        }
    }
    eprintln!("faults checked sample by sample: {checked:?}");
    for kind in FaultKind::ALL {
        assert!(
            checked.get(&kind).copied().unwrap_or(0) > 0,
            "no {kind:?} checked: {checked:?}"
        );
    }
    // No health flag without a fault near it on its channel.
    for ((channel, seq), (_, flags)) in &got {
        let bits = inclino_sdk::flags::parse_flag_words(flags).unwrap();
        if bits & Flag::HEALTH_BITS != 0 {
            assert!(
                !faults_near(*channel, *seq, 10).is_empty(),
                "{channel} {seq}: `{flags}` with no fault near"
            );
        }
    }
    // The events: each channel's faults by name.
    let has = |channel: u32, kind: EventKind| {
        events
            .iter()
            .any(|e| e[2] == channel.to_string() && e[3] == kind.name())
    };
    for ((channel, kind), seqs) in &spans {
        // Overdue once the site's time is 20 steps past the channel's last sample.
        let first = seqs.iter().min().unwrap();
        if *kind == FaultKind::Vanish && first + 21 < last_seq {
            assert!(
                has(*channel, EventKind::ChannelVanished),
                "channel {channel}"
            );
        }
    }
    for f in injected
        .iter()
        .filter(|f| f.since == 0 && f.seq + 1 < last_seq)
    {
        let kind = match f.kind {
            FaultKind::Invalid => EventKind::InvalidInput,
            FaultKind::Saturation => EventKind::Saturated,
            FaultKind::TimeBackwards => EventKind::TimeBackwards,
            FaultKind::Dropout => EventKind::Gap,
            _ => continue,
        };
        assert!(has(f.channel, kind), "{f:?}: no {} event", kind.name());
    }
    // The summary's counts add up: every published sample was received, none missing
    // unaccounted.
    assert_eq!(summary_number("raw samples received"), published);
    assert!(out.contains("unhealthy channels now"), "{out}");
}
