//! The rig of the Modbus tests (tests/integration/modbus.rs): the bus of test devices and
//! its site file, pymodbus's server driven through its standard input
//! (tests/integration/modbus_server.py), a socat pseudo-terminal pair, and the checks
//! shared by the tests.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use crate::common::{inclino, read_results, repo};
use crate::live::{Proc, SIGTERM, bin, column, wait_for};

/// One device of the test bus: unit, channel, and its register map as TOML entries
/// (`column = { ... }`), each also given to the server as JSON.
pub(crate) struct Unit {
    pub(crate) unit: u8,
    pub(crate) channel: u32,
    pub(crate) registers: Vec<(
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
pub(crate) fn bus() -> Vec<Unit> {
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

pub(crate) fn map_json(units: &[Unit]) -> String {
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

pub(crate) fn source_toml(units: &[Unit], port: u16, poll_hz: f64) -> String {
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
pub(crate) fn site(dir: &Path, name: &str, source: &str) -> PathBuf {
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

/// `site` with tilt-only channels `tilt_ids` besides the four triads (sensor file
/// `kind = "tilt"`, written to `dir`).
pub(crate) fn site_with_tilts(dir: &Path, name: &str, source: &str, tilt_ids: &[u32]) -> PathBuf {
    let path = site(dir, name, source);
    let mut channels = String::new();
    for id in tilt_ids {
        let sensor = dir.join(format!("TILT-{id:04}.toml"));
        std::fs::write(
            &sensor,
            format!("kind = \"tilt\"\nserial = \"TILT-{id:04}\"\n"),
        )
        .unwrap();
        channels.push_str(&format!(
            "\n[[channels]]\nid = {id}\nsensor = \"{}\"\n",
            sensor.display()
        ));
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replacen("\n[[stages]]", &format!("{channels}\n[[stages]]"), 1);
    std::fs::write(&path, text).unwrap();
    path
}

/// The pymodbus server, driven through its standard input.
pub(crate) struct Server {
    child: Child,
    stdin: ChildStdin,
    lines: Receiver<String>,
}

pub(crate) fn server_script() -> PathBuf {
    repo().join("tests/integration/modbus_server.py")
}

/// The example site's raw signals, which the test devices serve by default.
pub(crate) fn example_raw() -> PathBuf {
    repo().join("config/example/raw.csv")
}

impl Server {
    pub(crate) fn start(map: &Path, extra: &[&str]) -> Server {
        Server::start_raw(map, &example_raw(), extra)
    }

    /// The server serving the rows of the raw samples CSV `raw`.
    pub(crate) fn start_raw(map: &Path, raw: &Path, extra: &[&str]) -> Server {
        let mut child = Command::new("python3")
            .arg(server_script())
            .arg("--map")
            .arg(map)
            .arg("--raw")
            .arg(raw)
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

    pub(crate) fn next_line(&mut self, limit: Duration) -> String {
        self.lines
            .recv_timeout(limit)
            .unwrap_or_else(|e| panic!("pymodbus server said nothing within {limit:?}: {e}"))
    }

    pub(crate) fn command(&mut self, line: &str) -> String {
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
        self.next_line(Duration::from_secs(30))
    }

    /// Per unit: (polls answered, exception responses sent, responses corrupted), since
    /// this server started.
    pub(crate) fn stats(&mut self) -> HashMap<u8, (u64, u64, u64)> {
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
    pub(crate) fn wait_answered(&mut self, units: &[u8], n: u64, limit: Duration) {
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

    pub(crate) fn kill(mut self) {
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

pub(crate) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The summary's line for a unit: (polls, answered, failed, not attempted) and the line.
pub(crate) fn unit_line(summary: &str, unit: u8) -> ((u64, u64, u64, u64), String) {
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

pub(crate) fn count_in(line: &str, key: &str) -> u64 {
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
pub(crate) fn expected_results(d: &Path, map: &Path, site: &Path) {
    expected_results_raw(d, map, site, &example_raw());
}

/// `expected_results` of devices serving the rows of `raw`.
pub(crate) fn expected_results_raw(d: &Path, map: &Path, site: &Path, raw: &Path) {
    let status = Command::new("python3")
        .arg(server_script())
        .arg("--map")
        .arg(map)
        .arg("--raw")
        .arg(raw)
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
pub(crate) fn start_run(d: &Path, name: &str, site: &Path) -> (Proc, Proc) {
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
pub(crate) fn stop_run(sub: Proc, pipeline: Proc) -> String {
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
pub(crate) fn check_accounting(d: &Path, units: &[Unit], out: &str) -> HashMap<u8, String> {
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
pub(crate) fn has_event(events: &str, kind: &str, channel: u32) -> bool {
    events.lines().any(|l| {
        let c: Vec<&str> = l.split(',').collect();
        c.len() > 3 && c[2] == channel.to_string() && c[3] == kind
    })
}

/// Bit for bit: each live result is `process`'s result for the row its registers held
/// (found by its zenith, a 64-bit number no other row shares by chance).
pub(crate) fn check_bit_for_bit(d: &Path) {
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

/// A pseudo-terminal pair (socat): inclino opens the first, the server the second.
pub(crate) struct PtyPair {
    child: Child,
    pub(crate) a: PathBuf,
    pub(crate) b: PathBuf,
}

impl PtyPair {
    pub(crate) fn new(d: &Path) -> PtyPair {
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
pub(crate) fn rtu_source(units: &[Unit], device: &Path, poll_hz: f64) -> String {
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
