//! The worked example of a stage in its own crate (`plugins/tilt_rate`), configured in a
//! site file and run through the real binary: registered by `Registry::builtin`, its table
//! deserialized into its own `deny_unknown_fields` config, its flag in the results CSV.

use crate::common::{assert_refused, inclino, put, read_results, scratch};

/// An ideal accelerometer: raw signals are g in the body frame.
const IDEAL_SENSOR: &str = "serial = \"IDEAL\"\n[accelerometer]\n";

/// 10 Hz.
const RATE_HZ: f64 = 10.0;
/// Accelerometer noise per axis, g (2 arc-seconds of tilt).
const NOISE_G: f64 = 1e-5;

fn site(tilt_rate_options: &str) -> String {
    format!(
        "[site]\nname = \"tilt-rate\"\n\n\
         [[channels]]\nid = 1\nsensor = \"ideal.toml\"\n\n\
         [[channels]]\nid = 2\nsensor = \"ideal.toml\"\n\n\
         [[stages]]\ntype = \"misalignment\"\n\n\
         [[stages]]\ntype = \"orientation\"\n\n\
         [[stages]]\ntype = \"tilt_rate\"\n{tilt_rate_options}"
    )
}

/// Deterministic white noise (splitmix64, Box-Muller).
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The raw accelerometer row of a sensor with true tilts `tilt_deg`: `g_i = sin(tilt_i)`
/// for axes 1 and 2 (`tilt = asin(g_i / |g|)`), axis 3 the rest of 1 g, plus noise.
fn accel_row(tilt_deg: [f64; 2], noise: &mut Noise) -> [f64; 3] {
    let [s1, s2] = tilt_deg.map(|t| t.to_radians().sin());
    [s1, s2, (1.0 - s1 * s1 - s2 * s2).sqrt()].map(|g| g + NOISE_G * noise.normal())
}

/// Channel 1 tilts at 5 deg/h about one axis and -2 deg/h about the other; channel 2
/// stands still. `samples` a channel at 10 Hz.
fn raw_csv(samples: usize) -> String {
    let mut noise = Noise(42);
    let mut text = String::from("channel,t_s,a1,a2,a3\n");
    for k in 0..samples {
        let t = k as f64 / RATE_HZ;
        let moving = [1.0 + 5.0 * t / 3600.0, 0.5 - 2.0 * t / 3600.0];
        for (channel, tilt) in [(1, moving), (2, [1.0, 0.5])] {
            let [a1, a2, a3] = accel_row(tilt, &mut noise);
            text += &format!("{channel},{t:?},{a1:?},{a2:?},{a3:?}\n");
        }
    }
    text
}

fn process(dir: &std::path::Path) -> crate::common::Run {
    inclino(
        dir,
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
}

/// Window 100 samples, alarm at 0.5 deg/h, hold 100. The rate's noise is 10 micro-g =
/// 5.7e-4 deg of tilt times sqrt(12 / (100 (100^2 - 1))) / 0.1 s = 0.072 deg/h, so the
/// still channel is 7 sigma under the threshold and the tilting one (5 deg/h) far over it.
/// Channel 1's window is full at its 100th sample (index 99) and over the threshold from
/// then on, so the alarm is raised at index 99 + 100 - 1 = 198 and holds to the end.
#[test]
fn tilt_rate_flags_the_tilting_channel_only() {
    let dir = scratch();
    put(dir.path(), "ideal.toml", IDEAL_SENSOR);
    put(
        dir.path(),
        "site.toml",
        &site(
            "window_samples = 100\nalarm_deg_per_h = 0.5\nhold_samples = 100\nclear_samples = 100\n",
        ),
    );
    let samples = 1500;
    put(dir.path(), "raw.csv", &raw_csv(samples));
    let run = process(dir.path());
    assert!(run.ok(), "{}", run.stderr);

    let (header, rows) = read_results(&dir.path().join("out.csv"));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (channel, t_s, flags, tilt1) = (col("channel"), col("t_s"), col("flags"), col("tilt1_deg"));
    assert_eq!(rows.len(), 2 * samples);
    let mut flagged = [Vec::new(), Vec::new()];
    let mut seen = [0usize; 2];
    for row in &rows {
        let c: usize = row[channel].parse().unwrap();
        let k = seen[c - 1];
        seen[c - 1] += 1;
        assert_eq!(row[t_s].parse::<f64>().unwrap(), k as f64 / RATE_HZ);
        assert!(!row[tilt1].is_empty(), "tilt computed");
        let words: Vec<&str> = row[flags].split('|').collect();
        if words.contains(&"tilt_rate") {
            flagged[c - 1].push(k);
        }
    }
    let want: Vec<usize> = (198..samples).collect();
    assert_eq!(flagged[0], want, "channel 1 flagged from sample 198 on");
    assert!(flagged[1].is_empty(), "channel 2 flagged: {:?}", flagged[1]);
}

/// An unknown key in the stage's table is refused, naming the key (and the stage).
#[test]
fn tilt_rate_unknown_key_is_refused() {
    let dir = scratch();
    put(dir.path(), "ideal.toml", IDEAL_SENSOR);
    put(dir.path(), "site.toml", &site("alarm_deg_per_hour = 0.5\n"));
    put(dir.path(), "raw.csv", &raw_csv(3));
    let out = dir.path().join("out.csv");
    assert_refused(
        &process(dir.path()),
        &["site.toml", "tilt_rate", "alarm_deg_per_hour"],
        Some(&out),
    );
}

/// A bad value is refused by the stage's build, naming the key.
#[test]
fn tilt_rate_bad_value_is_refused() {
    let dir = scratch();
    put(dir.path(), "ideal.toml", IDEAL_SENSOR);
    put(dir.path(), "site.toml", &site("alarm_deg_per_h = -1.0\n"));
    put(dir.path(), "raw.csv", &raw_csv(3));
    let out = dir.path().join("out.csv");
    assert_refused(
        &process(dir.path()),
        &["site.toml", "tilt_rate", "alarm_deg_per_h", "-1"],
        Some(&out),
    );
}
