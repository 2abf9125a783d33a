//! `[source] type = "modbus"` against a Modbus server that is not ours: pymodbus's
//! (tests/integration/modbus_server.py), holding the register images of the example
//! site's raw signals. The live results equal `inclino process` on the values the
//! registers encode, bit for bit; faults (exception responses, a unit that stops
//! answering, the server killed and restarted) are counted, evented and accounted for in
//! the summary; a bad register map is one clear error naming file, line and key.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, read_results, repo, scratch};
use crate::live::{Proc, SIGTERM, bin, column, serial, unique_site, wait_for};

/// One device of the test bus: unit, channel, and its register map as TOML entries
/// (`column = { ... }`), each also given to the server as JSON.
struct Unit {
    unit: u8,
    channel: u32,
    registers: Vec<(
        &'static str,
        u16,
        &'static str,
        &'static str,
        &'static str,
        f64,
        f64,
    )>,
}

/// Four devices that between them use every data type and both word orders of every
/// multi-register type, input and holding tables, scales and offsets.
fn bus() -> Vec<Unit> {
    let f = |col, addr, table, ty, order| (col, addr, table, ty, order, 1.0, 0.0);
    vec![
        Unit {
            unit: 1,
            channel: 1,
            registers: vec![
                f("a1", 0, "input", "float32", "big"),
                f("a2", 2, "input", "float32", "big"),
                f("a3", 4, "input", "float32", "big"),
                f("m1", 0, "holding", "float64", "little"),
                f("m2", 4, "holding", "float64", "little"),
                f("m3", 8, "holding", "float64", "little"),
                ("temp_c", 12, "holding", "int16", "big", 0.01, 0.0),
            ],
        },
        Unit {
            unit: 2,
            channel: 2,
            registers: vec![
                f("a1", 10, "holding", "float32", "little"),
                f("a2", 12, "holding", "float32", "little"),
                f("a3", 14, "holding", "float32", "little"),
                f("m1", 0, "input", "float64", "big"),
                f("m2", 4, "input", "float64", "big"),
                f("m3", 8, "input", "float64", "big"),
                ("temp_c", 12, "input", "uint16", "big", 0.01, -100.0),
            ],
        },
        Unit {
            unit: 7,
            channel: 3,
            registers: vec![
                ("a1", 0, "holding", "int32", "big", 1e-7, 0.0),
                ("a2", 2, "holding", "int32", "big", 1e-7, 0.0),
                ("a3", 4, "holding", "int32", "big", 1e-7, 0.0),
                ("m1", 6, "holding", "int32", "little", 1e-3, 0.0),
                ("m2", 8, "holding", "int32", "little", 1e-3, 0.0),
                ("m3", 10, "holding", "int32", "little", 1e-3, 0.0),
                ("temp_c", 12, "holding", "uint32", "big", 0.001, -50.0),
            ],
        },
        Unit {
            unit: 9,
            channel: 4,
            registers: vec![
                ("a1", 0, "input", "uint32", "little", 1e-7, -100.0),
                ("a2", 2, "input", "uint32", "little", 1e-7, -100.0),
                ("a3", 4, "input", "uint32", "little", 1e-7, -100.0),
                ("m1", 6, "input", "int16", "big", 2.0, 0.0),
                ("m2", 7, "input", "int16", "big", 2.0, 0.0),
                ("m3", 8, "input", "int16", "big", 2.0, 0.0),
                f("temp_c", 9, "input", "float32", "big"),
            ],
        },
    ]
}

fn map_json(units: &[Unit]) -> String {
    let units: Vec<String> = units
        .iter()
        .map(|u| {
            let regs: Vec<String> = u
                .registers
                .iter()
                .map(|(c, a, t, ty, o, s, off)| {
                    format!(
                        "\"{c}\": {{\"address\": {a}, \"table\": \"{t}\", \"type\": \"{ty}\", \"word_order\": \"{o}\", \"scale\": {s:?}, \"offset\": {off:?}}}"
                    )
                })
                .collect();
            format!(
                "{{\"unit\": {}, \"channel\": {}, \"registers\": {{{}}}}}",
                u.unit,
                u.channel,
                regs.join(", ")
            )
        })
        .collect();
    format!("{{\"units\": [{}]}}", units.join(", "))
}

fn source_toml(units: &[Unit], port: u16, poll_hz: f64) -> String {
    let mut s = format!(
        "[source]\ntype = \"modbus\"\ntransport = \"tcp\"\naddress = \"127.0.0.1:{port}\"\ntimeout_ms = 800\nretry_s = 1.0\nreconnect_max_s = 0.5\n"
    );
    for u in units {
        s.push_str(&format!(
            "\n[[source.devices]]\nunit = {}\nchannel = {}\npoll_hz = {poll_hz}\n",
            u.unit, u.channel
        ));
        for (c, a, t, ty, o, sc, off) in &u.registers {
            s.push_str(&format!(
                "registers.{c} = {{ address = {a}, table = \"{t}\", type = \"{ty}\", word_order = \"{o}\", scale = {sc:?}, offset = {off:?} }}\n"
            ));
        }
    }
    s
}

/// The example site's sensors with the stateless stages only (so each result depends on
/// its own sample alone), a health stage that watches presence only, and `source`.
fn site(dir: &Path, name: &str, source: &str) -> PathBuf {
    let example = repo().join("config/example");
    let mut s = format!(
        "[site]\nname = \"{name}\"\nlatitude_deg = 48.46\nlongitude_deg = 35.04\nheight_m = 100.0\ndate = \"2026-12-13\"\n"
    );
    for id in 1..=4 {
        s.push_str(&format!(
            "\n[[channels]]\nid = {id}\nsensor = \"{}/sensors/INC-000{id}.toml\"\n",
            example.display()
        ));
    }
    s.push_str(
        "\n[[stages]]\ntype = \"health\"\naccelerometer_full_scale_g = 0.0\nmagnetometer_full_scale_nt = 0.0\ngyro_full_scale_deg_per_h = 0.0\nstuck_samples = 0\nspike_sigmas = 0.0\nvanish_periods = 20.0\n\n[[stages]]\ntype = \"temperature\"\n\n[[stages]]\ntype = \"misalignment\"\n\n[[stages]]\ntype = \"orientation\"\n\n[[stages]]\ntype = \"deviation\"\n\n",
    );
    s.push_str(source);
    let path = dir.join("site.toml");
    std::fs::write(&path, s).unwrap();
    path
}

/// The pymodbus server, driven through its standard input.
struct Server {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

fn server_script() -> PathBuf {
    repo().join("tests/integration/modbus_server.py")
}

impl Server {
    fn start(map: &Path, extra: &[&str]) -> Server {
        let mut child = Command::new("python3")
            .arg(server_script())
            .arg("--map")
            .arg(map)
            .arg("--raw")
            .arg(repo().join("config/example/raw.csv"))
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("python3 runs the pymodbus server");
        let stdin = child.stdin.take().unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut s = Server {
            child,
            stdin,
            lines,
        };
        let first = s.next_line(Duration::from_secs(60));
        assert_eq!(first, "ready", "the pymodbus server did not start");
        s
    }

    fn next_line(&mut self, limit: Duration) -> String {
        self.lines
            .recv_timeout(limit)
            .unwrap_or_else(|e| panic!("pymodbus server said nothing within {limit:?}: {e}"))
    }

    fn command(&mut self, line: &str) -> String {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
        self.next_line(Duration::from_secs(30))
    }

    /// Per unit: (polls answered, exception responses sent, responses corrupted), since
    /// this server started.
    fn stats(&mut self) -> HashMap<u8, (u64, u64, u64)> {
        let json = self.command("stats");
        let mut out = HashMap::new();
        // {"1": {"answered": 12, "exceptions": 0, ...}, ...}
        for part in json.trim_matches(|c| c == '{' || c == '}').split("}, ") {
            let (unit, rest) = part.split_once(": {").unwrap();
            let num = |key: &str| -> u64 {
                let at = rest.find(&format!("\"{key}\": ")).unwrap() + key.len() + 4;
                rest[at..]
                    .chars()
                    .take_while(|c| c.is_ascii_digit())
                    .collect::<String>()
                    .parse()
                    .unwrap()
            };
            out.insert(
                unit.trim_matches('"').parse().unwrap(),
                (num("answered"), num("exceptions"), num("corrupted")),
            );
        }
        out
    }

    /// Waits until every unit in `units` has answered at least `n` polls of this server.
    fn wait_answered(&mut self, units: &[u8], n: u64, limit: Duration) {
        let start = Instant::now();
        loop {
            let s = self.stats();
            if units.iter().all(|u| s[u].0 >= n) {
                return;
            }
            assert!(
                start.elapsed() < limit,
                "units {units:?} did not answer {n} polls within {limit:?}: {s:?}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The summary's line for a unit: (polls, answered, failed, not attempted) and the line.
fn unit_line(summary: &str, unit: u8) -> ((u64, u64, u64, u64), String) {
    let line = summary
        .lines()
        .find(|l| l.contains(&format!("modbus unit {unit} ")))
        .unwrap_or_else(|| panic!("no line for unit {unit}: {summary}"))
        .to_string();
    let after = |key: &str| -> u64 {
        let at = line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len();
        line[at..]
            .trim_start()
            .chars()
            .take_while(|c| c.is_ascii_digit())
            .collect::<String>()
            .parse()
            .unwrap()
    };
    (
        (
            after("polls "),
            after("answered "),
            after("+ failed "),
            after("+ not attempted "),
        ),
        line,
    )
}

fn count_in(line: &str, key: &str) -> u64 {
    let at = line.find(key).unwrap_or_else(|| panic!("{key} in {line}")) + key.len();
    line[at..]
        .chars()
        .take_while(|c| c.is_ascii_digit())
        .collect::<String>()
        .parse()
        .unwrap()
}

/// What the registers encode (every float32 rounded, every integer quantised), through
/// `inclino process`: `expected_results.csv` in `d`.
fn expected_results(d: &Path, map: &Path, site: &Path) {
    let status = Command::new("python3")
        .arg(server_script())
        .arg("--map")
        .arg(map)
        .arg("--raw")
        .arg(repo().join("config/example/raw.csv"))
        .arg("--expected")
        .arg(d.join("expected.csv"))
        .args(["--rows", "600"])
        .status()
        .unwrap();
    assert!(status.success());
    let run = inclino(
        d,
        &[
            "process",
            "--config",
            site.to_str().unwrap(),
            "--input",
            "expected.csv",
            "--output",
            "expected_results.csv",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
}

/// A subscriber (results and events CSVs in `d`), then `inclino run` on the site.
fn start_run(d: &Path, name: &str, site: &Path) -> (Proc, Proc) {
    let sub = Proc::spawn(
        "subscriber",
        bin()
            .args(["subscribe", "--site", name, "--output"])
            .arg(d.join("live.csv"))
            .arg("--events")
            .arg(d.join("events.csv"))
            .args(["--duration", "300", "--ready-file"])
            .arg(d.join("sub.ready")),
    );
    wait_for(&d.join("sub.ready"), Duration::from_secs(30));
    let pipeline = Proc::spawn(
        "inclino run",
        bin()
            .args(["run", "--quiet", "--no-rerun", "--config"])
            .arg(site)
            .arg("--ready-file")
            .arg(d.join("run.ready")),
    );
    wait_for(&d.join("run.ready"), Duration::from_secs(30));
    (sub, pipeline)
}

/// Stops the run and the subscriber (the server already stopped, so that nothing is in
/// flight: a departing publisher's unread results are lost to its subscribers); returns
/// the run's summary.
fn stop_run(sub: Proc, pipeline: Proc) -> String {
    std::thread::sleep(Duration::from_secs(3));
    pipeline.signal(SIGTERM);
    let (code, out, err) = pipeline.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "inclino run: {err}");
    assert!(!err.contains("panicked"), "{err}");
    sub.signal(SIGTERM);
    let (code, _, err) = sub.finish(Duration::from_secs(60));
    assert_eq!(code, Some(0), "subscriber: {err}");
    out
}

/// Every poll of every unit accounted for, each answered one published and received;
/// returns each unit's summary line.
fn check_accounting(d: &Path, units: &[Unit], out: &str) -> HashMap<u8, String> {
    let mut answered_total = 0;
    let mut lines = HashMap::new();
    let (lh, live) = read_results(&d.join("live.csv"));
    let ch = column(&lh, "channel");
    for u in units {
        let ((polls, answered, failed, skipped), line) = unit_line(out, u.unit);
        assert_eq!(polls, answered + failed + skipped, "{line}");
        assert!(answered >= 20, "{line}");
        let received = live
            .iter()
            .filter(|r| r[ch] == u.channel.to_string())
            .count() as u64;
        assert_eq!(received, answered, "channel {}: {line}", u.channel);
        answered_total += answered;
        lines.insert(u.unit, line);
    }
    assert!(
        out.contains(&format!("raw samples published      {answered_total}")),
        "{out}"
    );
    assert!(
        out.contains(&format!("results published          {answered_total}")),
        "{out}"
    );
    lines
}

/// Whether the events CSV has an event of `kind` on `channel`.
fn has_event(events: &str, kind: &str, channel: u32) -> bool {
    events.lines().any(|l| {
        let c: Vec<&str> = l.split(',').collect();
        c.len() > 3 && c[2] == channel.to_string() && c[3] == kind
    })
}

/// Bit for bit: each live result is `process`'s result for the row its registers held
/// (found by its zenith, a 64-bit number no other row shares by chance).
fn check_bit_for_bit(d: &Path) {
    let (lh, live) = read_results(&d.join("live.csv"));
    let (eh, expected) = read_results(&d.join("expected_results.csv"));
    let (ch, zen) = (column(&lh, "channel"), column(&lh, "zenith_deg"));
    let (ech, ezen) = (column(&eh, "channel"), column(&eh, "zenith_deg"));
    let by_key: HashMap<(String, String), &Vec<String>> = expected
        .iter()
        .map(|r| ((r[ech].clone(), r[ezen].clone()), r))
        .collect();
    let compared: Vec<&str> = [
        "zenith_deg",
        "azimuth_deg",
        "sighting_deg",
        "heading_deg",
        "tilt1_deg",
        "tilt2_deg",
        "gravity",
        "field_nt",
        "dip_deg",
        "true_azimuth_deg",
        "tilt1_mm_per_m",
        "tilt2_mm_per_m",
    ]
    .into_iter()
    .filter(|c| lh.iter().any(|h| h == c) && eh.iter().any(|h| h == c))
    .collect();
    assert_eq!(compared.len(), 12, "{lh:?} {eh:?}");
    assert!(!live.is_empty());
    for row in &live {
        let want = by_key
            .get(&(row[ch].clone(), row[zen].clone()))
            .unwrap_or_else(|| panic!("a live result no row of process gave: {row:?}"));
        for c in &compared {
            let (i, j) = (column(&lh, c), column(&eh, c));
            assert_eq!(row[i], want[j], "{c} of {row:?}");
        }
    }
}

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

/// A pseudo-terminal pair (socat): inclino opens the first, the server the second.
struct PtyPair {
    child: Child,
    a: PathBuf,
    b: PathBuf,
}

impl PtyPair {
    fn new(d: &Path) -> PtyPair {
        let (a, b) = (d.join("ttyA"), d.join("ttyB"));
        let child = Command::new("socat")
            .arg(format!("pty,raw,echo=0,link={}", a.display()))
            .arg(format!("pty,raw,echo=0,link={}", b.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("socat runs (scripts/test installs it)");
        wait_for(&a, Duration::from_secs(30));
        wait_for(&b, Duration::from_secs(30));
        PtyPair { child, a, b }
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The RTU form of the bus's `[source]`: 8N1 (a pseudo-terminal takes no parity).
fn rtu_source(units: &[Unit], device: &Path, poll_hz: f64) -> String {
    source_toml(units, 0, poll_hz)
        .replace("timeout_ms = 800", "timeout_ms = 1000")
        .replace(
            "transport = \"tcp\"\naddress = \"127.0.0.1:0\"\n",
            &format!(
                "transport = \"rtu\"\ndevice = \"{}\"\nbaud = 19200\nparity = \"none\"\n",
                device.display()
            ),
        )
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
    s.push_str("[[stages]]\ntype = \"orientation\"\n[source]\ntype = \"modbus\"\ntransport = \"rtu\"\ndevice = \"/dev/null\"\nbaud = 19200\n");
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
}
