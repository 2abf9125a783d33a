//! Notifications with real processes: `inclino notify` delivering to a real HTTP receiver
//! (tests/integration/webhook_receiver.py, Python's http.server, honouring the
//! Idempotency-Key), alarm events published on the site's real events service; the
//! receiver killed for a while, the notifier SIGKILLed mid-delivery; `inclino ack` and the
//! repeats of an unacknowledged action alarm; bad notifier files.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{assert_refused, inclino, put, repo, scratch};
use crate::live::{Proc, bin, unique_site};

/// A process whose output goes to `<dir>/<name>.log`, killed on drop.
fn bg(name: &str, dir: &Path, cmd: &mut Command) -> Proc {
    Proc::spawn_logged(name, cmd, dir.join(format!("{name}.log")))
}

/// Waits for `what` (bounded, generous: a loaded 2-core machine).
fn wait_until(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The receiver, on `port` (0: any free one); returns it and its port.
fn receiver(d: &Path, port: u16, extra: &[&str]) -> (Proc, u16) {
    let ready = d.join("receiver.port");
    let _ = std::fs::remove_file(&ready);
    let bg = bg(
        "receiver",
        d,
        Command::new("python3")
            .arg(repo().join("tests/integration/webhook_receiver.py"))
            .args(["--port", &port.to_string(), "--record"])
            .arg(d.join("received.jsonl"))
            .arg("--ready")
            .arg(&ready)
            .args(extra),
    );
    wait_until("the receiver listens", Duration::from_secs(30), || {
        ready.exists()
    });
    let port = std::fs::read_to_string(&ready)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    (bg, port)
}

/// What the receiver recorded: (accepted (key, body) in arrival order, duplicate keys).
fn received(d: &Path) -> (Vec<(String, serde_json::Value)>, Vec<String>) {
    let text = std::fs::read_to_string(d.join("received.jsonl")).unwrap_or_default();
    let mut accepted = Vec::new();
    let mut duplicates = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let key = v["key"].as_str().unwrap().to_string();
        match v["event"].as_str().unwrap() {
            "accepted" => accepted.push((key, v["body"].clone())),
            _ => duplicates.push(key),
        }
    }
    (accepted, duplicates)
}

fn notify_file(d: &Path, port: u16, repeat_action_s: f64, timeout_s: f64) -> PathBuf {
    put(
        d,
        "notify.toml",
        &format!(
            "spool = \"spool\"\nrepeat_action_s = {repeat_action_s}\nstatus_interval_s = 0.2\n\
             [webhook]\nurl = \"http://127.0.0.1:{port}/inclino\"\ntimeout_s = {timeout_s}\n\
             [retry]\ninitial_s = 0.2\nmax_s = 2\n"
        ),
    )
}

fn notifier(d: &Path, site: &str, config: &Path, tag: &str) -> Proc {
    let ready = d.join(format!("{tag}.ready"));
    let bg = bg(
        tag,
        d,
        bin()
            .args(["notify", "--site", site, "--config"])
            .arg(config)
            .arg("--status-json")
            .arg(d.join(format!("{tag}.status.json")))
            .arg("--ready-file")
            .arg(&ready),
    );
    wait_until("the notifier subscribes", Duration::from_secs(30), || {
        ready.exists()
    });
    bg
}

fn status(d: &Path, tag: &str) -> serde_json::Value {
    std::fs::read_to_string(d.join(format!("{tag}.status.json")))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// One alarm event row of the events CSV: (channel, seq, kind, new level, previous
/// level, value, threshold); quantity tilt (1), unit mm_per_m (3).
type Alarm = (u32, u64, &'static str, u32, u32, f64, f64);

fn events_csv(d: &Path, name: &str, alarms: &[Alarm]) -> PathBuf {
    let mut text = String::from("t_s,seq,channel,kind,level,v1,v2,v3,v4,v5,v6\n");
    for (channel, seq, kind, level, previous, value, threshold) in alarms {
        text.push_str(&format!(
            "{},{seq},{channel},{kind},2,{level},{previous},{value},{threshold},1,3\n",
            *seq as f64 * 0.5
        ));
    }
    put(d, name, &text)
}

fn publish(d: &Path, site: &str, csv: &Path, interval_ms: u64) {
    let run = inclino(
        d,
        &[
            "publish-events",
            "--site",
            site,
            "--input",
            csv.to_str().unwrap(),
            "--interval-ms",
            &interval_ms.to_string(),
        ],
    );
    assert!(run.ok(), "publish-events: {}", run.stderr);
}

/// A settlement on `channels`: alert, alarm, then back to normal, seqs from `first`.
fn episode(channels: &[u32], first: u64) -> Vec<Alarm> {
    let mut out = Vec::new();
    for (i, c) in channels.iter().enumerate() {
        let s = first + i as u64;
        out.push((*c, s, "alarm_raised", 1, 0, 0.55, 0.5));
        out.push((*c, s + 10, "alarm_level_changed", 2, 1, 1.1, 1.0));
        out.push((*c, s + 20, "alarm_cleared", 0, 2, 0.4, 0.45));
    }
    out
}

/// Every published alarm accepted exactly once, per channel in the order published, each
/// body saying what its event said.
fn assert_each_once_in_order(accepted: &[(String, serde_json::Value)], alarms: &[Alarm]) {
    let mut keys = HashMap::new();
    for (k, _) in accepted {
        *keys.entry(k.clone()).or_insert(0) += 1;
    }
    assert!(keys.values().all(|n| *n == 1), "a key accepted twice");
    assert_eq!(accepted.len(), alarms.len(), "every alarm accepted");
    let level = |code: u32| ["normal", "alert", "alarm", "action"][code as usize];
    let mut expected: BTreeMap<u32, Vec<&Alarm>> = BTreeMap::new();
    for a in alarms {
        expected.entry(a.0).or_default().push(a);
    }
    let mut got: BTreeMap<u32, Vec<&serde_json::Value>> = BTreeMap::new();
    for (_, body) in accepted {
        got.entry(body["channel"].as_u64().unwrap() as u32)
            .or_default()
            .push(body);
    }
    assert_eq!(got.len(), expected.len());
    for (channel, want) in expected {
        let have = &got[&channel];
        assert_eq!(have.len(), want.len(), "channel {channel}");
        for (b, a) in have.iter().zip(&want) {
            assert_eq!(b["seq"].as_u64().unwrap(), a.1, "channel {channel}: order");
            assert_eq!(b["kind"], a.2);
            assert_eq!(b["level"], level(a.3));
            assert_eq!(b["previous_level"], level(a.4));
            assert_eq!(b["value"].as_f64().unwrap(), a.5);
            assert_eq!(b["threshold"].as_f64().unwrap(), a.6);
            assert_eq!(b["quantity"], "tilt");
            assert_eq!(b["unit"], "mm_per_m");
            assert_eq!(b["t_s"].as_f64().unwrap(), a.1 as f64 * 0.5);
            assert_eq!(b["repeat"], 0);
        }
    }
}

/// How long the receiver stays down (the 60 s; `INCLINO_TEST_OUTAGE_S` changes it).
fn outage() -> Duration {
    let s = std::env::var("INCLINO_TEST_OUTAGE_S")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(60.0);
    Duration::from_secs_f64(s)
}

#[test]
fn alarms_raised_while_the_receiver_is_down_are_delivered_once_each_in_order() {
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("notify-outage");
    let (rx, port) = receiver(d, 0, &[]);
    let config = notify_file(d, port, 0.0, 5.0);
    let first = notifier(d, &site, &config, "notify1");

    // Before the outage: delivered as they come.
    let before = episode(&[1, 2, 3], 100);
    publish(d, &site, &events_csv(d, "before.csv", &before), 0);
    wait_until(
        "the first alarms delivered",
        Duration::from_secs(60),
        || received(d).0.len() == before.len(),
    );

    // The receiver dies; alarms go on being raised.
    rx.kill();
    let down_at = Instant::now();
    let during = episode(&[1, 2, 3, 4], 200);
    publish(d, &site, &events_csv(d, "during.csv", &during), 100);
    let all = before.len() + during.len();
    wait_until(
        "the notifier took them into its spool",
        Duration::from_secs(60),
        || status(d, "notify1")["taken"].as_u64() == Some(all as u64),
    );
    // The notifier dies too, without a word, and comes back while the receiver is down.
    first.kill();
    let second = notifier(d, &site, &config, "notify2");
    wait_until(
        "the restarted notifier retries",
        Duration::from_secs(60),
        || status(d, "notify2")["targets"][0]["retried"].as_u64() > Some(0),
    );
    assert_eq!(
        received(d).0.len(),
        before.len(),
        "nothing reached a dead receiver"
    );
    let rest = outage().saturating_sub(down_at.elapsed());
    std::thread::sleep(rest);

    // The receiver is back on its port: everything spooled arrives.
    let (_rx, again) = receiver(d, port, &[]);
    assert_eq!(again, port);
    wait_until("every alarm delivered", Duration::from_secs(120), || {
        received(d).0.len() >= all
    });
    let (code, log) = second.stop();
    assert_eq!(code, Some(0), "{log}");
    let (accepted, duplicates) = received(d);
    let mut alarms = before.clone();
    alarms.extend(&during);
    assert_each_once_in_order(&accepted, &alarms);
    let s = status(d, "notify2");
    let t = &s["targets"][0];
    eprintln!(
        "outage {:.0} s: {} alarms accepted once each; duplicates answered {}; restarted notifier: delivered {}, retried {}, failed {}, pending {}",
        outage().as_secs_f64(),
        accepted.len(),
        duplicates.len(),
        t["delivered"],
        t["retried"],
        t["failed"],
        t["pending"]
    );
    assert_eq!(t["delivered"].as_u64(), Some(during.len() as u64), "{s}");
    assert_eq!(t["failed"].as_u64(), Some(0));
    assert_eq!(t["pending"].as_u64(), Some(0));
    assert!(log.contains("pending 0"), "a summary at exit: {log}");
}

#[test]
fn a_notifier_killed_mid_delivery_delivers_nothing_twice() {
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("notify-kill");
    // The third alarm is taken by the receiver but never answered.
    let (_rx, port) = receiver(d, 0, &["--hang-after", "2"]);
    let config = notify_file(d, port, 0.0, 600.0);
    let first = notifier(d, &site, &config, "notify1");
    let alarms = episode(&[5, 6], 10);
    publish(d, &site, &events_csv(d, "alarms.csv", &alarms), 0);
    wait_until(
        "the third alarm reached the receiver",
        Duration::from_secs(60),
        || received(d).0.len() == 3,
    );
    // Killed while waiting for the answer: it cannot know the third was delivered.
    first.kill();
    let cursor = std::fs::read_to_string(d.join("spool/webhook.cursor")).unwrap();
    assert_eq!(cursor.trim(), "2", "two delivered and marked done");

    let second = notifier(d, &site, &config, "notify2");
    wait_until("every alarm delivered", Duration::from_secs(60), || {
        received(d).0.len() == alarms.len()
    });
    wait_until(
        "the restarted notifier finished",
        Duration::from_secs(60),
        || status(d, "notify2")["targets"][0]["pending"].as_u64() == Some(0),
    );
    let (code, log) = second.stop();
    assert_eq!(code, Some(0), "{log}");
    let (accepted, duplicates) = received(d);
    assert_each_once_in_order(&accepted, &alarms);
    // The one whose outcome was unknown was sent again with its key, and the receiver
    // answered it without acting on it again; nothing else came twice.
    assert_eq!(duplicates, vec![accepted[2].0.clone()]);
    let s = status(d, "notify2");
    assert_eq!(s["targets"][0]["delivered"].as_u64(), Some(4), "{s}");
    assert_eq!(
        s["taken"].as_u64(),
        Some(0),
        "the restarted notifier took nothing new"
    );
}

#[test]
fn the_notifier_runs_as_a_thread_of_the_pipeline() {
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("notify-run");
    let (_rx, port) = receiver(d, 0, &[]);
    let config = notify_file(d, port, 0.0, 5.0);
    let site_file = crate::live::example_site(d, &site, "1.0");
    let run = bg(
        "run",
        d,
        bin()
            .args(["run", "--quiet", "--config"])
            .arg(&site_file)
            .arg("--notify")
            .arg(&config)
            .arg("--ready-file")
            .arg(d.join("run.ready")),
    );
    wait_until("the pipeline runs", Duration::from_secs(60), || {
        d.join("run.ready").exists()
    });
    // The pipeline's own events service carries the acknowledgement to its notifier.
    let ack = inclino(
        d,
        &[
            "ack",
            "--site",
            &site,
            "--config",
            config.to_str().unwrap(),
            "--channel",
            "1",
            "--level",
            "alarm",
            "--by",
            "shift lead",
        ],
    );
    assert!(ack.ok(), "{}", ack.stderr);
    wait_until(
        "the acknowledgement delivered",
        Duration::from_secs(60),
        || received(d).0.len() == 1,
    );
    let (code, log) = run.stop();
    assert_eq!(code, Some(0), "{log}");
    let (accepted, _) = received(d);
    assert_eq!(accepted[0].1["kind"], "alarm_acknowledged");
    assert_eq!(accepted[0].1["ack"]["by"], "shift lead");
    assert!(
        log.contains(&format!("notify {site}: taken 1")) && log.contains("webhook: delivered 1"),
        "the run's summary has the notifier's: {log}"
    );
}

// Long: one scenario with real processes and files, run once, each check beside the step it
// checks (split, the steps would pass their state through arguments).
#[test]
fn an_acknowledgement_is_journaled_published_and_stops_the_repeats_of_its_action_alarm() {
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("notify-ack");
    let (_rx, port) = receiver(d, 0, &[]);
    let config = notify_file(d, port, 1.0, 5.0);
    let subscriber = bg(
        "subscriber",
        d,
        bin()
            .args(["subscribe", "--site", &site, "--output"])
            .arg(d.join("results.csv"))
            .arg("--events")
            .arg(d.join("events.csv"))
            .arg("--ready-file")
            .arg(d.join("subscriber.ready")),
    );
    wait_until("the subscriber subscribes", Duration::from_secs(30), || {
        d.join("subscriber.ready").exists()
    });
    let n = notifier(d, &site, &config, "notify");
    // Two action alarms; channel 8's is acknowledged, channel 9's is not.
    let alarms = [
        (8, 40, "alarm_raised", 3, 0, 2.4, 2.0),
        (9, 41, "alarm_raised", 3, 0, 2.2, 2.0),
    ];
    let csv = events_csv(d, "action.csv", &alarms);
    let run = inclino(
        d,
        &[
            "publish-events",
            "--site",
            &site,
            "--input",
            csv.to_str().unwrap(),
            "--wait-for-subscribers",
            "2",
        ],
    );
    assert!(run.ok(), "{}", run.stderr);
    let repeats_of = |accepted: &[(String, serde_json::Value)], channel: u64| {
        accepted
            .iter()
            .filter(|(_, b)| b["channel"] == channel && b["repeat"].as_u64() > Some(0))
            .count()
    };
    wait_until(
        "channel 8's action alarm repeated twice",
        Duration::from_secs(60),
        || repeats_of(&received(d).0, 8) >= 2,
    );

    let ack = inclino(
        d,
        &[
            "ack",
            "--site",
            &site,
            "--config",
            config.to_str().unwrap(),
            "--channel",
            "8",
            "--level",
            "action",
            "--by",
            "A. Engineer",
            "--note",
            "inspected the footing",
        ],
    );
    assert!(ack.ok(), "{}", ack.stderr);
    assert!(
        ack.stdout
            .starts_with("acknowledgement 1: channel 8 action"),
        "{}",
        ack.stdout
    );
    let journal = std::fs::read_to_string(d.join("acks.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = journal
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 1);
    assert_eq!(lines[0]["number"], 1);
    assert_eq!(lines[0]["channel"], 8);
    assert_eq!(lines[0]["level"], "action");
    assert_eq!(lines[0]["by"], "A. Engineer");
    assert_eq!(lines[0]["note"], "inspected the footing");

    let ack_index = |accepted: &[(String, serde_json::Value)]| {
        accepted
            .iter()
            .position(|(_, b)| b["kind"] == "alarm_acknowledged")
    };
    wait_until(
        "the acknowledgement delivered",
        Duration::from_secs(60),
        || ack_index(&received(d).0).is_some(),
    );
    // Channel 9's alarm goes on being repeated: three more of its repeats give channel
    // 8's the time to show it has stopped.
    let at_ack = repeats_of(&received(d).0, 9);
    wait_until(
        "channel 9 repeated three more times",
        Duration::from_secs(60),
        || repeats_of(&received(d).0, 9) >= at_ack + 3,
    );
    let (code, log) = n.stop();
    assert_eq!(code, Some(0), "{log}");
    let (accepted, duplicates) = received(d);
    assert!(duplicates.is_empty());
    let i = ack_index(&accepted).unwrap();
    let body = &accepted[i].1;
    assert_eq!(body["channel"], 8);
    assert_eq!(body["level"], "action");
    assert_eq!(body["ack"]["number"], 1);
    assert_eq!(body["ack"]["by"], "A. Engineer");
    assert_eq!(body["ack"]["note"], "inspected the footing");
    assert_eq!(
        repeats_of(&accepted[i..], 8),
        0,
        "no repeat of the acknowledged alarm after its acknowledgement"
    );
    let repeats: Vec<u64> = accepted
        .iter()
        .filter(|(_, b)| b["channel"] == 9)
        .map(|(_, b)| b["repeat"].as_u64().unwrap())
        .collect();
    assert_eq!(
        repeats,
        (0..repeats.len() as u64).collect::<Vec<_>>(),
        "channel 9: the alarm, then repeats 1, 2, 3, ..."
    );
    assert!(
        accepted
            .iter()
            .all(|(k, b)| b["idempotency_key"] == k.as_str())
    );
    let s = status(d, "notify");
    assert_eq!(
        s["unacknowledged_action"].as_u64(),
        Some(1),
        "channel 9's: {s}"
    );

    // The acknowledgement is in the event stream too.
    let (code, log) = subscriber.stop();
    assert_eq!(code, Some(0), "{log}");
    let events = std::fs::read_to_string(d.join("events.csv")).unwrap();
    let ack_rows: Vec<&str> = events
        .lines()
        .filter(|l| l.contains(",alarm_acknowledged,"))
        .collect();
    assert_eq!(ack_rows.len(), 1, "{events}");
    let cells: Vec<&str> = ack_rows[0].split(',').collect();
    assert_eq!(&cells[1..6], ["1", "8", "alarm_acknowledged", "1", "3"]);
    assert_eq!(cells[6], "1", "its number in the journal");
}

#[test]
fn bad_notifier_files_are_refused_in_one_line_naming_file_line_and_key() {
    let dir = scratch();
    let d = dir.path();
    let cases: [(&str, &str, &[&str]); 5] = [
        (
            "spool = \"s\"\n[webhook]\nurl = \"http://127.0.0.1:9/x\"\nretries = 3\n",
            "unknown key",
            &["line 4", "retries"],
        ),
        (
            "spool = \"s\"\n[webhook]\nurl = \"htp//127.0.0.1/x\"\n",
            "a bad URL",
            &["line 3", "webhook.url"],
        ),
        (
            "spool = \"s\"\nrepeat_action_s = -60\n[webhook]\nurl = \"http://127.0.0.1:9/x\"\n",
            "a negative interval",
            &["line 2", "repeat_action_s", "-60"],
        ),
        (
            "spool = \"s\"\n[webhook]\nurl = \"http://127.0.0.1:9/x\"\n[retry]\nmax_s = -1\n",
            "a negative back-off",
            &["line 5", "retry.max_s"],
        ),
        (
            "spool = \"s\"\n[command]\nargv = [\"/bin/true\"]\ntimeout_s = 0\n",
            "a zero timeout",
            &["line 4", "command.timeout_s"],
        ),
    ];
    for (i, (text, what, needles)) in cases.iter().enumerate() {
        let name = format!("bad{i}.toml");
        let path = put(d, &name, text);
        let run = inclino(
            d,
            &["notify", "--site", "x", "--config", path.to_str().unwrap()],
        );
        let mut all = vec![name.as_str()];
        all.extend(needles.iter());
        eprintln!("{what}: {}", run.stderr.trim());
        assert_refused(&run, &all, None);
        assert!(!d.join("s").exists(), "{what}: no spool made");
    }
    // A level that cannot be acknowledged; nothing journaled.
    let journal = d.join("acks.jsonl");
    let run = inclino(
        d,
        &[
            "ack",
            "--site",
            "x",
            "--journal",
            journal.to_str().unwrap(),
            "--channel",
            "1",
            "--level",
            "normal",
            "--by",
            "me",
        ],
    );
    assert_refused(&run, &["--level normal"], Some(&journal));
}

#[test]
fn a_command_gets_the_body_on_stdin_and_in_its_environment_and_is_retried_until_it_succeeds() {
    let dir = scratch();
    let d = dir.path();
    let site = unique_site("notify-command");
    // First attempt: hangs past the timeout (killed); second: exits 3; third: delivered.
    let script = put(
        d,
        "page.sh",
        "cd \"$1\"\nn=$(cat count 2>/dev/null || echo 0); n=$((n+1)); echo $n > count\n\
         if [ $n -eq 1 ]; then exec sleep 60; fi\nif [ $n -eq 2 ]; then exit 3; fi\n\
         cat > stdin.json\n\
         echo \"$INCLINO_IDEMPOTENCY_KEY $INCLINO_KIND $INCLINO_LEVEL $INCLINO_VALUE $INCLINO_UNIT $INCLINO_ATTEMPT\" >> delivered.txt\n",
    );
    let config = put(
        d,
        "notify.toml",
        &format!(
            "spool = \"spool\"\nstatus_interval_s = 0.2\n[command]\nargv = [\"sh\", \"{}\", \"{}\"]\n\
             timeout_s = 1\n[retry]\ninitial_s = 0.1\nmax_s = 0.5\n",
            script.display(),
            d.display()
        ),
    );
    let n = notifier(d, &site, &config, "notify");
    let alarms = [(3, 77, "alarm_raised", 2, 0, 1.2, 1.0)];
    publish(d, &site, &events_csv(d, "a.csv", &alarms), 0);
    wait_until("the command succeeded", Duration::from_secs(60), || {
        status(d, "notify")["targets"][0]["delivered"].as_u64() == Some(1)
    });
    let (code, log) = n.stop();
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("did not finish within 1.0 s"), "{log}");
    assert!(log.contains("exit status: 3"), "{log}");
    let lines = std::fs::read_to_string(d.join("delivered.txt")).unwrap();
    let body: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("stdin.json")).unwrap()).unwrap();
    let key = body["idempotency_key"].as_str().unwrap();
    assert_eq!(lines, format!("{key} alarm_raised alarm 1.2 mm_per_m 3\n"));
    assert_eq!(body["channel"], 3);
    assert_eq!(body["seq"], 77);
    let s = status(d, "notify");
    let t = &s["targets"][0];
    assert_eq!(t["name"], "command");
    assert_eq!(
        (
            t["delivered"].as_u64(),
            t["retried"].as_u64(),
            t["failed"].as_u64()
        ),
        (Some(1), Some(2), Some(0)),
        "{s}"
    );
}
