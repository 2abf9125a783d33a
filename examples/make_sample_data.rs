//! Writes the shipped example data under `config/example/` from the forward model: the
//! lab runs of one sensor (rotary, thermal), its on-site turn and swing, a site file with
//! four channels, and a raw samples file for `inclino process`.
//!
//! `cargo build && cargo run --example make_sample_data` regenerates them (deterministic;
//! the calibration steps run the `inclino` binary built beside the example). The sensor
//! files are NOT written here: they are what the calibration walk-through of
//! docs/calibration.md makes from these runs (`tests/integration/examples.rs` checks it still does).

use std::fmt::Write as _;
use std::path::Path;

use inclino::sim::{self, ErrorRanges, Rng, TablePosition};
use inclino::site::Site;
use inclino::{Pipeline, Registry};
use inclino_sdk::model::{self, Orientation, Vec3};
use inclino_sdk::{
    Batch, InputColumns, RawInput, SensorCalibration, SiteReference, TriadCalibration,
};

/// The site: Dnipro (the paper's city), WMM2025 for the date below.
const LAT: f64 = 48.46;
const LON: f64 = 35.04;
const DATE: &str = "2026-12-13";

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
    println!("wrote {}", path.display());
}

fn f(x: f64) -> String {
    format!("{x}")
}

fn rotary_csv(
    triad: &TriadCalibration,
    reference: Vec3,
    positions: &[TablePosition],
    temps: &[f64],
    noise: f64,
    rng: &mut Rng,
    azimuth: bool,
) -> String {
    let mut s = String::from(if azimuth {
        "sighting_deg,zenith_deg,azimuth_deg,u1,u2,u3,temp_c\n"
    } else {
        "sighting_deg,zenith_deg,u1,u2,u3,temp_c\n"
    });
    for &temp in temps {
        for p in positions {
            let v = p.orientation().to_body(&reference);
            let u = sim::raw_signal(triad, &v, temp, noise, rng);
            if azimuth {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{}",
                    f(p.sighting_deg),
                    f(p.zenith_deg),
                    f(p.azimuth_deg),
                    f(u[0]),
                    f(u[1]),
                    f(u[2]),
                    f(temp)
                );
            } else {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{}",
                    f(p.sighting_deg),
                    f(p.zenith_deg),
                    f(u[0]),
                    f(u[1]),
                    f(u[2]),
                    f(temp)
                );
            }
        }
    }
    s
}

/// Runs the calibration steps 1-4 of docs/calibration.md (rotary, thermal, hard-iron) into
/// a scratch sensor file and returns the calibration.
fn calibrate_steps_1_to_4(root: &Path) -> SensorCalibration {
    let cal = root.join("calibration/INC-0001");
    let scratch = std::env::temp_dir().join(format!("inclino-sample-{}.toml", std::process::id()));
    let (c, sc) = (cal.to_str().unwrap(), scratch.to_str().unwrap());
    let steps: [Vec<String>; 5] = [
        format!("calibrate rotary --sensor accelerometer --serial INC-0001 --input {c}/rotary-accelerometer.csv --output {sc}"),
        format!("calibrate rotary --sensor magnetometer --field {FIELD} --dip {DIP} --base {sc} --input {c}/rotary-magnetometer.csv --output {sc}"),
        format!("calibrate thermal --sensor accelerometer --base {sc} --input {c}/thermal-accelerometer.csv --output {sc}"),
        format!("calibrate thermal --sensor magnetometer --field {FIELD} --dip {DIP} --base {sc} --input {c}/thermal-magnetometer.csv --output {sc}"),
        format!("calibrate hard-iron --field {FIELD} --dip {DIP} --base {sc} --input {c}/turn.csv --output {sc}"),
    ]
    .map(|line| line.split_whitespace().map(String::from).collect());
    // target/<profile>/examples/make_sample_data -> target/<profile>/inclino
    let exe = std::env::current_exe().unwrap();
    let binary = exe.parent().and_then(Path::parent).unwrap().join("inclino");
    assert!(
        binary.exists(),
        "{} is missing: `cargo build` first",
        binary.display()
    );
    for args in steps {
        let out = std::process::Command::new(&binary)
            .args(&args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "inclino {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let doc = inclino::sensor_file::load(&scratch).unwrap();
    let _ = std::fs::remove_file(&scratch);
    doc.calibration
}

/// The azimuths the given stages report for one channel's samples.
fn run_stages(sensor: SensorCalibration, stages: &[&str], samples: &[RawInput]) -> Vec<f64> {
    let site = Site::in_memory("swing", SiteReference::default(), vec![sensor], stages);
    let inputs = InputColumns {
        magnetometer: true,
        gyro: false,
        temperature: true,
    };
    let mut pipeline = Pipeline::build(&site, inputs, &Registry::builtin()).unwrap();
    let mut batch = Batch::with_capacity(samples.len());
    for s in samples {
        batch.push(s);
    }
    pipeline.process(&mut batch).unwrap();
    batch.results.azimuth_deg.clone()
}

/// The lab's and the turn's field as docs/calibration.md passes it.
const FIELD: f64 = 51060.0;
const DIP: f64 = 66.36;

/// The `[rerun]` table of the default site, with every option at its default.
const DEFAULT_RERUN: &str = r#"
# How `inclino run` and `inclino view` draw this site in Rerun (plugins/rerun_sink;
# docs/rerun.md). Without --config, `inclino run` writes inclino-default-<UTC time>.rrd in
# ~/.local/state/inclino/recordings; --rrd FILE, --viewer or --connect URL choose, --no-rerun
# turns it off.
[rerun]
display_rate_hz = 10.0        # points per channel per second of sample time, each the last sample of its interval with the interval's min and max; 0 = every sample
send_interval_s = 1.0         # wall seconds between sends: the live view's lag (longer: fewer, larger chunks)
structure_rate_hz = 1.0       # updates of the 3D structure, tilt bar chart and flag counts per second of sample time
tilt_color_full_deg = 0.01    # tilt change since the start drawn fully red (0 is green)
detail_channels = []          # channels with a detail tab of their own; [] = the first channel
queue_batches = 64            # result batches the sink holds unread before the pipeline drops them for it (1..64)
timeline = "auto"             # "timestamp" (t_s is Unix time), "seconds" (any origin), or "auto"
"#;

/// The embedded default site of `inclino run`: a 40 m x 40 m foundation with 64
/// inclinometers on an 8 x 8 grid, four sensor types with real errors, a temperature cycle
/// and a crane that parks by the north-west corner for a while.
fn default_site(config: &Path) {
    let mut rng = Rng::new(64);
    let errors = ErrorRanges {
        offset_ratio: 0.02,
        gain_mismatch: 0.02,
        misalignment_deg: 0.5,
        temp_offset: [1e-4, 2e-6],
        temp_scale: [2e-4, 3e-6],
        hard_iron_ratio: 0.02,
    };
    for name in ["SIM-A", "SIM-B", "SIM-C", "SIM-D"] {
        let mut sensor = sim::random_sensor(&mut rng, FIELD, &errors);
        sensor.serial = Some(name.into());
        let doc = inclino::sensor_file::SensorDocument {
            calibration: sensor,
            fit: Default::default(),
        };
        let text = format!(
            "# A simulated sensor of the default site: the simulator makes its raw signals with\n\
             # exactly these errors, and the pipeline removes them with this same file.\n{}",
            inclino::sensor_file::to_toml(&doc)
        );
        write(&config.join(format!("default/sensors/{name}.toml")), &text);
    }
    let mut s = String::from(
        "# The embedded default site of `inclino run` (built into the binary).\n\
         # Generated by `cargo run --example make_sample_data`.\n\n\
         [site]\nname = \"default\"\nlatitude_deg = 48.46\nlongitude_deg = 35.04\nheight_m = 100.0\ndate = \"2026-12-13\"\n\n\
         [source]\ntype = \"simulator\"\nrate_hz = 10.0\nspeed = 1.0\nseed = 1\n\
         # start_t_s = 1800000000.0        # the first tick's t_s (default: the wall clock at start)\n\
         noise_g = 1e-5\nnoise_nt = 1.0\n\
         settlement_deg_per_h = 0.5        # sped up: a demo shows the trend in minutes\n\
         temperature_mean_c = 15.0\ntemperature_amplitude_c = 8.0\ntemperature_period_s = 600.0\n\n\
         # A crane drives up to the north-west corner, parks for 40 s, and leaves.\n\
         [[source.anomalies]]\nstart_s = 30.0\nramp_s = 5.0\nhold_s = 40.0\nfield_nt = [600.0, -450.0, 300.0]\n\
         position_m = [-5.0, -5.0, 0.0]\nhalf_distance_m = 12.0\n\n",
    );
    let sensors = ["SIM-A", "SIM-B", "SIM-C", "SIM-D"];
    for k in 0..64u32 {
        let (row, col) = (k / 8, k % 8);
        let azimuth = [0.0, 90.0, 180.0, 270.0][(k % 4) as usize] + (k as f64 * 7.3) % 20.0;
        let _ = writeln!(
            s,
            "[[channels]]\nid = {}\nsensor = \"default/sensors/{}.toml\"\ninstallation_azimuth_deg = {azimuth}\nposition_m = [{:.1}, {:.1}, 0.0]\n",
            k + 1,
            sensors[(k % 4) as usize],
            row as f64 * 5.0,
            col as f64 * 5.0
        );
    }
    s.push_str(
        "# Sensor faults (flags and rate-limited events; docs/live.md, \"Sensor health\"). To see them,\n\
         # inject some with a [source.faults] table, e.g. (uncommented):\n\
         #   [source.faults]\n\
         #   seed = 7\n\
         #   invalid_per_h = 2.0           # NaN or inf readings, per channel-hour\n\
         #   spike_per_h = 2.0\n\
         #   saturation_per_h = 1.0        # an accelerometer axis pinned at saturation_g = 2.5\n\
         #   stuck_per_h = 1.0             # an axis repeating its reading for stuck_s = 5.0\n\
         #   dropout_per_h = 2.0           # nothing published for dropout_s = 0.5\n\
         #   vanish_per_h = 0.5            # nothing published for vanish_s = 30.0\n\
         #   time_backwards_per_h = 1.0    # one sample stamped time_backwards_s = 1.0 early\n\
         [[stages]]\ntype = \"health\"                     # first: it reads the raw signals\n\
         accelerometer_full_scale_g = 2.0    # an element at or beyond its full scale is saturated (0: off)\n\
         magnetometer_full_scale_nt = 100000.0\n\
         gyro_full_scale_deg_per_h = 360000.0\n\
         stuck_samples = 10                  # identical raw readings in a row on one axis (0: off)\n\
         spike_sigmas = 20.0                 # a jump of this many noise sigmas (0: off)\n\
         spike_window = 9                    # readings in the spike detector's median\n\
         vanish_periods = 20.0               # no sample for this many of its steps: vanished (0: off)\n\
         clear_samples = 100                 # samples without a fault that end its episode\n\n\
         [[stages]]\ntype = \"temperature\"\n\n[[stages]]\ntype = \"misalignment\"\n\n\
         [[stages]]\ntype = \"orientation\"\n\n[[stages]]\ntype = \"deviation\"\n\n[[stages]]\ntype = \"anomaly\"\n\
         reference_samples = 200             # each channel's reference from its first 20 s (at 10 Hz), before the crane comes at 30 s\n",
    );
    s.push_str(DEFAULT_RERUN);
    write(&config.join("default.toml"), &s);
}

// Long: the example's whole program, read top to bottom as a worked example.
fn main() {
    default_site(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/example");
    let field = inclino::wmm::earth_field(LAT, LON, 100.0, inclino::wmm::parse_date(DATE).unwrap())
        .unwrap();
    // The lab's and the turn's field, as docs/calibration.md passes it (WMM to 0.1 nT, 0.01 deg).
    let (f_nt, dip) = (FIELD, DIP);
    assert!(
        (field.f_nt - FIELD).abs() < 0.5 && (field.inclination_deg - DIP).abs() < 0.005,
        "WMM moved: {field:?}"
    );
    let mut rng = Rng::new(20_201_124);
    let errors = ErrorRanges {
        offset_ratio: 0.02,
        gain_mismatch: 0.02,
        misalignment_deg: 0.5,
        temp_offset: [1e-4, 2e-6],
        temp_scale: [2e-4, 3e-6],
        hard_iron_ratio: 0.05,
    };
    let truth: SensorCalibration = sim::random_sensor(&mut rng, f_nt, &errors);
    let accel = truth.accelerometer.clone().unwrap();
    let mag = truth.magnetometer.clone().unwrap();
    let lab_mag = sim::in_the_lab(&mag);
    let cal = root.join("calibration/INC-0001");

    // Lab: rotary table at 20 C (accelerometer; magnetometer in the lab's field, here the
    // site's field for simplicity), then a thermal chamber at five temperatures.
    let noise_a = 2.5e-5; // V, about 10 micro-g
    let noise_m = 0.05; // counts, about 0.5 nT
    let pos_a = sim::table_positions(&mut rng, false, 3.0);
    let pos_m = sim::table_positions(&mut rng, true, 3.0);
    let g = model::gravity_fixed(1.0);
    let t = model::field_fixed(f_nt, dip.to_radians());
    write(
        &cal.join("rotary-accelerometer.csv"),
        &rotary_csv(&accel, g, &pos_a, &[20.0], noise_a, &mut rng, false),
    );
    write(
        &cal.join("rotary-magnetometer.csv"),
        &rotary_csv(&lab_mag, t, &pos_m, &[20.0], noise_m, &mut rng, true),
    );
    let thermal_positions: Vec<TablePosition> = pos_a.iter().step_by(5).copied().collect();
    let thermal_positions_m: Vec<TablePosition> = pos_m.iter().step_by(7).copied().collect();
    let temps = [-10.0, 5.0, 20.0, 35.0, 50.0];
    write(
        &cal.join("thermal-accelerometer.csv"),
        &rotary_csv(
            &accel,
            g,
            &thermal_positions,
            &temps,
            noise_a,
            &mut rng,
            false,
        ),
    );
    write(
        &cal.join("thermal-magnetometer.csv"),
        &rotary_csv(
            &lab_mag,
            t,
            &thermal_positions_m,
            &temps,
            noise_m,
            &mut rng,
            true,
        ),
    );

    // The mounting distorts the field a little (soft iron), which no lab run can see and
    // the deviation curve takes up.
    let soft = sim::random_soft_iron(&mut rng, 0.002);

    // Site: a turn about axis 3 at 20 C through unequal steps, mounted (hard iron present).
    let mut s = String::from("turn_deg,m1,m2,m3,a1,a2,a3\n");
    let mut turn = 0.0;
    while turn < 360.0 {
        let o = Orientation::from_deg(72.0, 35.0, 10.0 + turn);
        let (gb, tb) = sim::body_vectors(&o, 1.0, f_nt, dip);
        let m = sim::raw_signal(&mag, &(soft * tb), 20.0, noise_m, &mut rng);
        let a = sim::raw_signal(&accel, &gb, 20.0, noise_a, &mut rng);
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            f(turn),
            f(m[0]),
            f(m[1]),
            f(m[2]),
            f(a[0]),
            f(a[1]),
            f(a[2])
        );
        turn += rng.uniform(12.0, 30.0);
    }
    write(&cal.join("turn.csv"), &s);

    // Site: a swing at the installed attitude of channel 1 (zenith 92, sighting 15). The
    // reference azimuths come from a survey; the measured ones are what inclino reports
    // with the sensor file of walk-through steps 1-4, so they are computed here by running
    // exactly those steps (the same library code as the CLI) and the pipeline.
    let steps = calibrate_steps_1_to_4(&root);
    let stages = ["temperature", "misalignment", "orientation"];
    let mut reference = Vec::new();
    let mut samples = Vec::new();
    let mut az: f64 = 3.0;
    while az < 360.0 {
        let o = Orientation::from_deg(az, 92.0, 15.0);
        let (gb, tb) = sim::body_vectors(&o, 1.0, f_nt, dip);
        samples.push(RawInput {
            slot: 0,
            channel: 1,
            seq: samples.len() as u64,
            t_s: samples.len() as f64,
            temp_c: 20.0,
            accel: sim::raw_signal(&accel, &gb, 20.0, noise_a, &mut rng),
            mag: sim::raw_signal(&mag, &(soft * tb), 20.0, noise_m, &mut rng),
            gyro: [f64::NAN; 3],
            flags: 0,
        });
        reference.push(az);
        az += rng.uniform(20.0, 45.0);
    }
    let measured = run_stages(steps, &stages, &samples);
    let mut s = String::from("reference_azimuth_deg,measured_azimuth_deg\n");
    for (r, m) in reference.iter().zip(&measured) {
        let _ = writeln!(s, "{},{}", f(*r), f(*m));
    }
    write(&cal.join("swing.csv"), &s);

    // Raw samples of four channels on a foundation, 1 Hz for 10 minutes, a temperature
    // ramp, slow tilt, and one failed magnetometer reading. Channel 1 is INC-0001
    // (calibrated by the walk-through); channels 2-4 use ideal sensor files.
    let mut s = String::from("channel,t_s,a1,a2,a3,m1,m2,m3,temp_c\n");
    let ideal = TriadCalibration::default();
    let bases = [
        (1u32, 92.0, 40.0, 15.0),
        (2, 91.0, 130.0, 200.0),
        (3, 89.5, 220.0, 75.0),
        (4, 0.2, 310.0, 0.0),
    ];
    for k in 0..600 {
        let t_s = k as f64;
        let temp = 12.0 + 8.0 * (t_s / 600.0);
        for &(ch, zen, az, sig) in &bases {
            let o = Orientation::from_deg(az, zen + 1e-4 * t_s / 600.0, sig);
            let (gb, tb) = sim::body_vectors(&o, 1.0, f_nt, dip);
            let (a, m) = if ch == 1 {
                (
                    sim::raw_signal(&accel, &gb, temp, noise_a, &mut rng),
                    sim::raw_signal(&mag, &(soft * tb), temp, noise_m, &mut rng),
                )
            } else {
                (
                    sim::raw_signal(&ideal, &gb, temp, 1e-5, &mut rng),
                    sim::raw_signal(&ideal, &tb, temp, 0.5, &mut rng),
                )
            };
            let m1 = if ch == 2 && k == 300 {
                String::from("NaN")
            } else {
                f(m[0])
            };
            let _ = writeln!(
                s,
                "{ch},{},{},{},{},{m1},{},{},{}",
                f(t_s),
                f(a[0]),
                f(a[1]),
                f(a[2]),
                f(m[1]),
                f(m[2]),
                f(temp)
            );
        }
    }
    write(&root.join("raw.csv"), &s);
    println!(
        "WMM at the site: F {} nT, I {} deg; docs/calibration.md passes --field {FIELD} --dip {DIP}",
        field.f_nt, field.inclination_deg
    );
}
