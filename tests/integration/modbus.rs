//! `[source] type = "modbus"` against a Modbus server that is not ours: pymodbus's
//! (tests/integration/modbus_server.py), holding the register images of the example
//! site's raw signals. The live results equal `inclino process` on the values the
//! registers encode, bit for bit; faults (exception responses, a unit that stops
//! answering, the server killed and restarted) are counted, evented and accounted for in
//! the summary; a bad register map is one clear error naming file, line and key.

use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, read_results, repo, scratch};
use crate::live::{serial, unique_site};
use crate::modbus_rig::*;

#[test]
fn modbus_tcp_results_equal_process_bit_for_bit_through_faults_and_every_poll_is_accounted_for() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let units = bus();
    let map = d.join("map.json");
    std::fs::write(&map, map_json(&units)).unwrap();
    let port = free_port();
    let name = unique_site("modbus");
    let site = site(d, &name, &source_toml(&units, port, 10.0));
    expected_results(d, &map, &site);

    let mut server = Server::start(&map, &["--port", &port.to_string()]);
    let (sub, pipeline) = start_run(d, &name, &site);
    let all = [1u8, 2, 7, 9];
    let long = Duration::from_secs(120);
    server.wait_answered(&all, 30, long);

    // Exception responses: unit 2 busy for 5 polls.
    assert!(server.command("busy 2 5").starts_with("ok"));
    let start = Instant::now();
    while server.stats()[&2].1 < 5 {
        assert!(
            start.elapsed() < long,
            "unit 2's exceptions were not asked for"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // A unit that stops answering for long enough to vanish (20 steps of 0.1 s of the
    // others' data time), then answers again.
    let before = server.stats()[&1].0;
    assert!(server.command("silence 7").starts_with("ok"));
    server.wait_answered(&[1], before + 40, long);
    let back = server.stats()[&7].0;
    assert!(server.command("answer 7").starts_with("ok"));
    server.wait_answered(&[7], back + 20, long);
    let exceptions = server.stats()[&2].1;

    // The server killed mid-run and started again on the same port.
    server.kill();
    std::thread::sleep(Duration::from_secs(1));
    let mut server = Server::start(&map, &["--port", &port.to_string()]);
    server.wait_answered(&all, 30, long);
    server.kill();
    let out = stop_run(sub, pipeline);

    let lines = check_accounting(d, &units, &out);
    let mut connection_failures = 0;
    for line in lines.values() {
        // The server's restart broke the connection: the poll that found it failed, the
        // others waited for the link to be reopened.
        assert!(
            count_in(line, "connection ") + count_in(line, "link down ") >= 1,
            "{line}"
        );
        connection_failures += count_in(line, "connection ");
    }
    assert!(connection_failures >= 1, "{out}");
    // Opened twice (at the start, after the restart), lost twice (the kill, the stop).
    assert!(out.contains("opened 2 time(s), lost 2"), "{out}");
    let line2 = &lines[&2];
    assert_eq!(count_in(line2, "exception "), exceptions, "{line2}");
    assert!(
        line2.contains(&format!("[code 6: {exceptions}]")),
        "{line2}"
    );
    let line7 = &lines[&7];
    assert!(count_in(line7, "timeout ") >= 1, "{line7}");
    assert!(count_in(line7, "not answering ") >= 1, "{line7}");

    // The faults as events: each a poll_failed at its onset and a poll_recovered; the
    // silent unit's channel vanished and came back; the polls that failed are gaps.
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    for u in &units {
        assert!(
            has_event(&events, "poll_failed", u.channel),
            "channel {}: {events}",
            u.channel
        );
        assert!(
            has_event(&events, "poll_recovered", u.channel),
            "channel {}: {events}",
            u.channel
        );
    }
    assert!(has_event(&events, "channel_vanished", 3), "{events}");
    assert!(has_event(&events, "channel_appeared", 3), "{events}");
    assert!(has_event(&events, "gap", 3), "{events}");
    check_bit_for_bit(d);
}

/// Each row's (tilt1, tilt2) of one tilt channel, degrees.
type Tilts = Vec<(f64, f64)>;

/// The example raw samples with tilt-only channels 5 and 6 beside them (columns
/// `tilt1_deg, tilt2_deg`, one row each a time step, odd values over about +-30 deg and
/// both signs); returns the file and each tilt channel's (tilt1, tilt2) rows in order.
fn raw_with_tilts(d: &std::path::Path) -> (std::path::PathBuf, Tilts, Tilts) {
    let raw = std::fs::read_to_string(example_raw()).unwrap();
    let mut lines = raw.lines();
    let header = lines.next().unwrap();
    let mut out = format!("{header},tilt1_deg,tilt2_deg\n");
    let (mut five, mut six) = (Vec::new(), Vec::new());
    let mut last_t: Option<String> = None;
    for line in lines {
        out.push_str(&format!("{line},,\n"));
        let t = line.split(',').nth(1).unwrap().to_string();
        if last_t.as_ref() != Some(&t) {
            let k = five.len() as f64;
            let a = (
                -29.5 + (k * 0.37) % 59.0,
                24.0 - (k * 0.61) % 48.0 + 1e-7 * k,
            );
            let b = (
                17.0 - (k * 0.53) % 34.0 + 3e-6 * k,
                -31.0 + (k * 0.29) % 62.0,
            );
            out.push_str(&format!("5,{t},,,,,,,13.5,{:?},{:?}\n", a.0, a.1));
            out.push_str(&format!(
                "6,{t},,,,,,,{:?},{:?},{:?}\n",
                11.0 + 0.01 * k,
                b.0,
                b.1
            ));
            five.push(a);
            six.push(b);
            last_t = Some(t);
        }
    }
    let path = d.join("raw_tilts.csv");
    std::fs::write(&path, out).unwrap();
    (path, five, six)
}

#[test]
fn modbus_tilt_only_devices_beside_triads_match_process_and_their_quantisation() {
    // A mixed bus: two triad devices and two tilt-only ones (sensor files kind = "tilt"),
    // one with float32/float64 angles, one with int16 angles of 0.001 deg.
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let mut units: Vec<Unit> = bus().into_iter().take(2).collect();
    let f = |col, addr, table, ty, order| (col, addr, table, ty, order, 1.0, 0.0);
    units.push(Unit {
        unit: 5,
        channel: 5,
        registers: vec![
            f("tilt1_deg", 0, "input", "float32", "big"),
            f("tilt2_deg", 2, "input", "float64", "little"),
            ("temp_c", 0, "holding", "int16", "big", 0.01, 0.0),
        ],
    });
    units.push(Unit {
        unit: 6,
        channel: 6,
        registers: vec![
            ("tilt1_deg", 0, "holding", "int16", "big", 0.001, 0.0),
            ("tilt2_deg", 1, "holding", "int16", "big", 0.001, 0.0),
            f("temp_c", 2, "holding", "float32", "big"),
        ],
    });
    let (raw, five, six) = raw_with_tilts(d);
    let map = d.join("map.json");
    std::fs::write(&map, map_json(&units)).unwrap();
    let port = free_port();
    let name = unique_site("modbus-tilt");
    let site = site_with_tilts(d, &name, &source_toml(&units, port, 10.0), &[5, 6]);
    expected_results_raw(d, &map, &site, &raw);

    let mut server = Server::start_raw(&map, &raw, &["--port", &port.to_string()]);
    let (sub, pipeline) = start_run(d, &name, &site);
    server.wait_answered(&[1, 2, 5, 6], 40, Duration::from_secs(120));
    server.kill();
    let out = stop_run(sub, pipeline);
    check_accounting(d, &units, &out);
    check_bit_for_bit(d);

    // Independently of process: each tilt channel's live tilts are the angles the
    // registers were given, within what their type holds (float32: its rounding, half an
    // ulp at 2^-24 relative; float64 and the float64 arithmetic: 1e-12 deg; int16 of
    // 0.001 deg: half a step). Row k of a channel is the row its zenith says process got.
    let (lh, live) = read_results(&d.join("live.csv"));
    let (eh, expected) = read_results(&d.join("expected_results.csv"));
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap();
    let (ch, zen, t1, t2, fl) = (
        col(&lh, "channel"),
        col(&lh, "zenith_deg"),
        col(&lh, "tilt1_deg"),
        col(&lh, "tilt2_deg"),
        col(&lh, "flags"),
    );
    let (ech, ezen) = (col(&eh, "channel"), col(&eh, "zenith_deg"));
    let mut worst = [[0f64; 2]; 2];
    let mut seen = [0usize; 2];
    for (i, (channel, truth)) in [("5", &five), ("6", &six)].into_iter().enumerate() {
        let rows: Vec<&Vec<String>> = expected.iter().filter(|r| r[ech] == channel).collect();
        for r in live.iter().filter(|r| r[ch] == channel) {
            let k = rows.iter().position(|e| e[ezen] == r[zen]).unwrap();
            let (w1, w2) = truth[k % truth.len()];
            let (o1, o2): (f64, f64) = (r[t1].parse().unwrap(), r[t2].parse().unwrap());
            worst[i][0] = worst[i][0].max((o1 - w1).abs());
            worst[i][1] = worst[i][1].max((o2 - w2).abs());
            assert!(!r[fl].contains("invalid_input"), "{r:?}");
            seen[i] += 1;
        }
    }
    assert!(seen[0] >= 40 && seen[1] >= 40, "{seen:?}");
    assert!(
        worst[0][0] <= 30.0 * f64::powi(2.0, -24) + 1e-12,
        "{worst:?}"
    );
    assert!(
        worst[0][0] > 0.0,
        "float32 rounds some of these angles: {worst:?}"
    );
    assert!(worst[0][1] <= 1e-12, "{worst:?}");
    assert!(
        worst[1][0] <= 0.0005 + 1e-12 && worst[1][1] <= 0.0005 + 1e-12,
        "{worst:?}"
    );
    assert!(
        worst[1][0] > 1e-4,
        "int16 quantises these angles: {worst:?}"
    );
    eprintln!(
        "modbus tilt channels: worst |tilt - given| (deg) float32/float64 {:e} {:e}, int16 {:e} {:e}",
        worst[0][0], worst[0][1], worst[1][0], worst[1][1]
    );
}

#[test]
fn modbus_rtu_over_a_pty_at_19200_baud_matches_process_and_counts_crc_errors() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let units: Vec<Unit> = bus().into_iter().take(3).collect();
    let map = d.join("map.json");
    std::fs::write(&map, map_json(&units)).unwrap();
    let pty = PtyPair::new(d);
    let name = unique_site("modbus-rtu");
    let site = site(d, &name, &rtu_source(&units, &pty.a, 5.0));
    expected_results(d, &map, &site);

    let b = pty.b.to_str().unwrap().to_string();
    let mut server = Server::start(&map, &["--serial", &b, "--baud", "19200", "--parity", "N"]);
    let (sub, pipeline) = start_run(d, &name, &site);
    let all = [1u8, 2, 7];
    let long = Duration::from_secs(120);
    server.wait_answered(&all, 20, long);
    // Three answers to unit 2 with a broken CRC, and two exception responses.
    assert!(server.command("corrupt 2 3").starts_with("ok"));
    assert!(server.command("busy 7 2").starts_with("ok"));
    let start = Instant::now();
    while server.stats()[&2].2 < 3 || server.stats()[&7].1 < 2 {
        assert!(start.elapsed() < long, "the faults were not asked for");
        std::thread::sleep(Duration::from_millis(100));
    }
    let before = server.stats()[&2].0;
    server.wait_answered(&all, before + 20, long);
    server.kill();
    let out = stop_run(sub, pipeline);

    let lines = check_accounting(d, &units, &out);
    assert_eq!(count_in(&lines[&2], "crc "), 3, "{}", lines[&2]);
    assert_eq!(count_in(&lines[&7], "exception "), 2, "{}", lines[&7]);
    assert!(
        out.contains("modbus rtu bus budget: 19200 baud, 10 bits a character"),
        "{out}"
    );
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    let crc_event = events.lines().any(|l| {
        let c: Vec<&str> = l.split(',').collect();
        c.len() > 6 && c[3] == "poll_failed" && c[5] == "2" && c[6] == "3"
    });
    assert!(
        crc_event,
        "a poll_failed event of unit 2 saying CRC: {events}"
    );
    check_bit_for_bit(d);
    drop(pty);
}

#[test]
fn an_rtu_serial_device_that_disappears_is_reopened_with_back_off() {
    // The serial line goes away (a USB adapter unplugged: the pseudo-terminal pair and
    // the server stop, the device path vanishes) and comes back under the same path.
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let units: Vec<Unit> = bus().into_iter().take(2).collect();
    let map = d.join("map.json");
    std::fs::write(&map, map_json(&units)).unwrap();
    let pty = PtyPair::new(d);
    let name = unique_site("modbus-unplug");
    let site = site(d, &name, &rtu_source(&units, &pty.a, 5.0));
    let b = pty.b.to_str().unwrap().to_string();
    let server_args = ["--serial", &b, "--baud", "19200", "--parity", "N"];
    let mut server = Server::start(&map, &server_args);
    let (sub, pipeline) = start_run(d, &name, &site);
    let long = Duration::from_secs(120);
    server.wait_answered(&[1, 2], 10, long);
    server.kill();
    drop(pty);
    assert!(!d.join("ttyA").exists(), "the device path is gone");
    std::thread::sleep(Duration::from_secs(2));
    let pty = PtyPair::new(d);
    let mut server = Server::start(&map, &server_args);
    server.wait_answered(&[1, 2], 10, long);
    server.kill();
    let out = stop_run(sub, pipeline);
    let lines = check_accounting(d, &units, &out);
    assert!(out.contains("opened 2 time(s)"), "{out}");
    let failed_opens = count_in(&out, "failed to open ");
    assert!(failed_opens >= 1, "{out}");
    for line in lines.values() {
        assert!(
            count_in(line, "connection ") + count_in(line, "link down ") >= 1,
            "{line}"
        );
    }
    drop(pty);
}

#[test]
fn modbus_probe_prints_the_registers_decoded_as_each_type_and_word_order() {
    let _serial = serial();
    let dir = scratch();
    let d = dir.path();
    let units = bus();
    let map = d.join("map.json");
    std::fs::write(&map, map_json(&units)).unwrap();
    let port = free_port();
    let site = site(d, "probe", &source_toml(&units, port, 10.0));
    expected_results(d, &map, &site);
    // Row 0 of each channel, as the server's script encodes it.
    let text = std::fs::read_to_string(d.join("expected.csv")).unwrap();
    let row0 = |channel: &str| -> Vec<String> {
        text.lines()
            .find(|l| l.starts_with(&format!("{channel},")))
            .unwrap()
            .split(',')
            .map(String::from)
            .collect()
    };
    let (r1, r2) = (row0("1"), row0("2"));
    let server = Server::start(&map, &["--port", &port.to_string()]);
    let address = format!("127.0.0.1:{port}");
    let probe = |unit: &str, registers: &str, table: &str| {
        let run = inclino(
            d,
            &[
                "modbus",
                "probe",
                "--transport",
                "tcp",
                "--address",
                &address,
                "--unit",
                unit,
                "--registers",
                registers,
                "--table",
                table,
            ],
        );
        assert!(run.ok(), "{}", run.stderr);
        run.stdout
    };
    // Unit 1: a1 is a float32, big word order, at input register 0 (its first request:
    // row 0). Header: address hex int16 uint16 int32/big int32/little uint32/big
    // uint32/little float32/big float32/little float64/big float64/little.
    let out = probe("1", "0..5", "input");
    let header: Vec<&str> = out.lines().nth(1).unwrap().split_whitespace().collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let line0: Vec<&str> = out.lines().nth(2).unwrap().split_whitespace().collect();
    assert_eq!(line0[at("float32/big")], r1[2], "{out}");
    assert_eq!(out.lines().count(), 2 + 6, "{out}");
    // Unit 2: a1 float32 with the little word order at holding 10; m1 a float64, big,
    // at input 0.
    let out = probe("2", "10..11", "holding");
    let line: Vec<&str> = out.lines().nth(2).unwrap().split_whitespace().collect();
    assert_eq!(line[at("float32/little")], r2[2], "{out}");
    let out = probe("2", "0..3", "input");
    let line: Vec<&str> = out.lines().nth(2).unwrap().split_whitespace().collect();
    assert_eq!(line[at("float64/big")], r2[5], "{out}");
    // An address the unit does not have: its exception, one line.
    let run = inclino(
        d,
        &[
            "modbus",
            "probe",
            "--transport",
            "tcp",
            "--address",
            &address,
            "--unit",
            "1",
            "--registers",
            "100..101",
            "--table",
            "input",
        ],
    );
    assert_refused(&run, &["unit 1 answered with exception 2"], None);
    drop(server);
}

#[test]
fn an_rtu_bus_that_cannot_fit_its_poll_rates_is_refused_with_the_figures() {
    // 32 devices at 19 200 baud, 8E1: each poll one request of 14 registers, 8 + 33
    // bytes and 2 x 3.5 characters of silence = 48 characters of 11 bits = 27.5 ms;
    // 32 of them 880 ms: at most 1.136 Hz each; 2 Hz asked: 176 % of the bus.
    let dir = scratch();
    let d = dir.path();
    let example = repo().join("config/example");
    let mut s = "[site]\nname = \"bus\"\n".to_string();
    for id in 1..=32 {
        s.push_str(&format!(
            "[[channels]]\nid = {id}\nsensor = \"{}/sensors/INC-0001.toml\"\n",
            example.display()
        ));
    }
    s.push_str("[[stages]]\ntype = \"misalignment\"\n[[stages]]\ntype = \"orientation\"\n[source]\ntype = \"modbus\"\ntransport = \"rtu\"\ndevice = \"/dev/null\"\nbaud = 19200\n");
    for id in 1..=32 {
        s.push_str(&format!(
            "[[source.devices]]\nunit = {id}\nchannel = {id}\npoll_hz = 2.0\n"
        ));
        for (k, c) in ["a1", "a2", "a3", "m1", "m2", "m3", "temp_c"]
            .iter()
            .enumerate()
        {
            s.push_str(&format!(
                "registers.{c} = {{ address = {}, table = \"input\", type = \"float32\" }}\n",
                2 * k
            ));
        }
    }
    let site = d.join("site.toml");
    std::fs::write(&site, &s).unwrap();
    let run = inclino(
        d,
        &[
            "run",
            "--quiet",
            "--no-rerun",
            "--config",
            site.to_str().unwrap(),
        ],
    );
    assert_refused(
        &run,
        &[
            "site.toml",
            "[source] devices",
            "176.0 % of the bus",
            "at most 1.136 Hz each",
            "27.50 ms a poll",
        ],
        None,
    );
}

fn refused_with(source: &str, needles: &[&str]) {
    let dir = scratch();
    let d = dir.path();
    let site = site(d, &unique_site("modbus-bad"), source);
    let run = inclino(
        d,
        &[
            "run",
            "--quiet",
            "--no-rerun",
            "--duration",
            "5",
            "--config",
            site.to_str().unwrap(),
        ],
    );
    let mut all = vec![site.to_str().unwrap()];
    all.extend_from_slice(needles);
    assert_refused(&run, &all, None);
}

const HEAD: &str = "[source]\ntype = \"modbus\"\ntransport = \"tcp\"\naddress = \"127.0.0.1:1\"\n";
const ACCEL: &str = "registers.a1 = { address = 0, table = \"input\", type = \"float32\" }\nregisters.a2 = { address = 2, table = \"input\", type = \"float32\" }\nregisters.a3 = { address = 4, table = \"input\", type = \"float32\" }\nregisters.m1 = { address = 6, table = \"input\", type = \"float32\" }\nregisters.m2 = { address = 8, table = \"input\", type = \"float32\" }\n";

/// The line of the first occurrence of `needle` in the site text `source` is appended to.
fn line_in_site(source: &str, needle: &str) -> String {
    let dir = scratch();
    let text = std::fs::read_to_string(site(dir.path(), "x", source)).unwrap();
    let offset = text.find(needle).unwrap();
    format!("line {}", text[..offset].matches('\n').count() + 1)
}

#[test]
fn bad_register_maps_are_one_clear_error_naming_file_line_and_key() {
    // Overlapping registers.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 9, table = \"input\", type = \"float32\" }}\n"
    );
    let line = line_in_site(&src, "registers.m3");
    refused_with(
        &src,
        &[&line, "devices[0].registers.m3", "overlap m2's 8..9"],
    );
    // A value past the last register.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 65535, table = \"input\", type = \"float32\" }}\n"
    );
    let line = line_in_site(&src, "registers.m3");
    refused_with(
        &src,
        &[&line, "registers.m3", "runs past the last register"],
    );
    // An unknown data type.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 10, table = \"input\", type = \"int8\" }}\n"
    );
    let line = line_in_site(&src, "registers.m3");
    refused_with(&src, &[&line, "type", "unknown variant `int8`"]);
    // A device without a channel.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 10, table = \"input\", type = \"float32\" }}\n"
    );
    let line = line_in_site(&src, "[[source.devices]]");
    refused_with(&src, &[&line, "missing field `channel`"]);
    // A channel the site does not have.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 12\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 10, table = \"input\", type = \"float32\" }}\n"
    );
    let line = line_in_site(&src, "channel = 12");
    refused_with(
        &src,
        &[
            &line,
            "devices[0].channel",
            "channel 12 is not one of the site's",
        ],
    );
    // An unreadable serial device.
    let src = "[source]\ntype = \"modbus\"\ntransport = \"rtu\"\ndevice = \"/dev/no-such-tty\"\nbaud = 19200\n\n[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 1.0\nregisters.a1 = { address = 0, table = \"input\", type = \"float32\" }\n";
    let line = line_in_site(src, "device = ");
    refused_with(src, &[&line, "device", "cannot open /dev/no-such-tty"]);
    // The magnetometer the sensor file calibrates left unmapped.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 10.0\nregisters.a1 = {{ address = 0, table = \"input\", type = \"float32\" }}\nregisters.a2 = {{ address = 2, table = \"input\", type = \"float32\" }}\nregisters.a3 = {{ address = 4, table = \"input\", type = \"float32\" }}\n"
    );
    refused_with(&src, &["devices[0].registers", "map all of m1, m2, m3"]);
    // Tilt registers on a triad channel.
    let src = format!(
        "{HEAD}[[source.devices]]\nunit = 1\nchannel = 1\npoll_hz = 10.0\n{ACCEL}registers.m3 = {{ address = 10, table = \"input\", type = \"float32\" }}\nregisters.tilt1_deg = {{ address = 20, table = \"input\", type = \"float32\" }}\n"
    );
    let line = line_in_site(&src, "registers.a1");
    refused_with(
        &src,
        &[
            &line,
            "devices[0].registers",
            "tilt1_deg, tilt2_deg are for a tilt-only sensor",
        ],
    );
}

/// As `refused_with`, on the site with a tilt-only channel 5.
fn refused_with_tilt(source: &str, needles: &[&str]) {
    let dir = scratch();
    let d = dir.path();
    let site = site_with_tilts(d, &unique_site("modbus-bad-tilt"), source, &[5]);
    let run = inclino(
        d,
        &[
            "run",
            "--quiet",
            "--no-rerun",
            "--duration",
            "5",
            "--config",
            site.to_str().unwrap(),
        ],
    );
    let mut all = vec![site.to_str().unwrap()];
    all.extend_from_slice(needles);
    assert_refused(&run, &all, None);
}

#[test]
fn a_tilt_only_channel_needs_both_angles_and_no_triad_registers() {
    let device = "[[source.devices]]\nunit = 5\nchannel = 5\npoll_hz = 10.0\n";
    let t1 = "registers.tilt1_deg = { address = 0, table = \"input\", type = \"float32\" }\n";
    let t2 = "registers.tilt2_deg = { address = 2, table = \"input\", type = \"float32\" }\n";
    // One angle only.
    let src = format!("{HEAD}{device}{t1}");
    let dir = scratch();
    let text = std::fs::read_to_string(site_with_tilts(dir.path(), "x", &src, &[5])).unwrap();
    let line = format!(
        "line {}",
        text[..text.find("registers.tilt1_deg").unwrap()]
            .matches('\n')
            .count()
            + 1
    );
    refused_with_tilt(
        &src,
        &[
            &line,
            "devices[0].registers",
            "kind = \"tilt\": map tilt1_deg and tilt2_deg",
        ],
    );
    // An accelerometer mapped beside the angles.
    let src = format!(
        "{HEAD}{device}{t1}{t2}registers.a1 = {{ address = 10, table = \"input\", type = \"float32\" }}\n"
    );
    refused_with_tilt(
        &src,
        &["devices[0].registers", "(no triads)", "not a1, a2, a3"],
    );
    // Overlapping angles: the second entry named.
    let src = format!(
        "{HEAD}{device}{t1}registers.tilt2_deg = {{ address = 1, table = \"input\", type = \"float32\" }}\n"
    );
    refused_with_tilt(
        &src,
        &[
            "devices[0].registers.tilt2_deg",
            "tilt2_deg registers 1..2 overlap tilt1_deg's 0..1",
        ],
    );
}
