//! `inclino budget`: how accurate a sensor of a given grade is at a site. The paper's
//! analytic bounds and a Monte Carlo over the forward model (crate `inclino-budget`),
//! printed side by side; optionally a JSON summary and an SVG plot of the azimuth error
//! against azimuth and zenith. Output files are written whole or not at all.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::ValueEnum;
use inclino_budget::{Angle, Budget, DipTerm, Draw, Grade, WorkingRange};

use inclino::atomic::write_atomic;
use inclino::wmm::{self, FieldError};

/// The largest Monte Carlo the command runs (the samples are kept for the percentiles).
pub const MAX_SAMPLES: usize = 5_000_000;

/// How each error is drawn within its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DrawArg {
    /// Uniform within +-limit: a population of sensors that meet the grade.
    Uniform,
    /// Every error at +-limit with a random sign: the corners a worst case lives on.
    Extreme,
}

/// What the paper's dip terms b and b* are taken to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DipTermArg {
    /// tan I (= Z / H), what the rotation model gives for a frame tilt.
    Tan,
    /// The dip I in radians.
    Radians,
    /// sec I (= F / H).
    Secant,
}

/// `inclino budget` flags.
#[derive(Debug, Clone, clap::Args)]
pub struct BudgetArgs {
    /// Misalignment of each sensing axis of both triads towards each other axis (the
    /// paper's eps_ij and mu_ij), arc minutes.
    #[arg(
        long = "misalignment-arcmin",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub misalignment_arcmin: f64,
    /// Zero signal of each sensing element, percent of its amplitude (the paper's U_i0/U_im).
    #[arg(long = "zero-ratio", default_value_t = 0.0, allow_hyphen_values = true)]
    pub zero_ratio_pct: f64,
    /// The transfer ratios of the elements of one triad differ by at most this, percent.
    #[arg(
        long = "gain-mismatch",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub gain_mismatch_pct: f64,
    /// Setting error of each gimbal frame, degrees (a pendulum-gimbal design; 0: strapdown).
    #[arg(long = "gimbal-deg", default_value_t = 0.0, allow_hyphen_values = true)]
    pub gimbal_deg: f64,
    /// White noise of each reading, 1-sigma, percent of the amplitude.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub noise: f64,
    /// Zero-signal drift of each element, percent of amplitude per kelvin (either sign).
    #[arg(
        long = "temp-zero-pct-per-k",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub temp_zero_pct_per_k: f64,
    /// Transfer-ratio drift of each element, percent per kelvin (either sign).
    #[arg(
        long = "temp-gain-pct-per-k",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub temp_gain_pct_per_k: f64,
    /// Lowest working temperature, Celsius (with --temp-max-c).
    #[arg(long = "temp-min-c", allow_hyphen_values = true)]
    pub temp_min_c: Option<f64>,
    /// Highest working temperature, Celsius (with --temp-min-c).
    #[arg(long = "temp-max-c", allow_hyphen_values = true)]
    pub temp_max_c: Option<f64>,
    /// Temperature the zero signals and transfer ratios are stated at, Celsius.
    #[arg(
        long = "temp-ref-c",
        default_value_t = 20.0,
        allow_hyphen_values = true
    )]
    pub temp_ref_c: f64,
    /// Site latitude, degrees north (with --lon and --date: the dip from WMM).
    #[arg(long, allow_hyphen_values = true)]
    pub lat: Option<f64>,
    /// Site longitude, degrees east.
    #[arg(long, allow_hyphen_values = true)]
    pub lon: Option<f64>,
    /// Site height above the WGS 84 ellipsoid, metres.
    #[arg(long = "height-m", default_value_t = 0.0, allow_hyphen_values = true)]
    pub height_m: f64,
    /// Date for WMM, YYYY-MM-DD.
    #[arg(long)]
    pub date: Option<String>,
    /// The dip, degrees, positive down (instead of --lat --lon --date).
    #[arg(long = "dip-deg", allow_hyphen_values = true)]
    pub dip_deg: Option<f64>,
    /// Lowest zenith angle of the working range, degrees.
    #[arg(
        long = "zenith-min-deg",
        default_value_t = 5.0,
        allow_hyphen_values = true
    )]
    pub zenith_min_deg: f64,
    /// Highest zenith angle of the working range, degrees.
    #[arg(
        long = "zenith-max-deg",
        default_value_t = 175.0,
        allow_hyphen_values = true
    )]
    pub zenith_max_deg: f64,
    /// Monte Carlo samples (each a sensor, an orientation and a temperature drawn anew).
    #[arg(long, default_value_t = 100_000)]
    pub samples: usize,
    /// Seed of the Monte Carlo (the same seed gives the same figures).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How each error is drawn within its limit.
    #[arg(long, value_enum, default_value_t = DrawArg::Uniform)]
    pub draw: DrawArg,
    /// What the paper's dip terms b and b* are taken to be in its bounds.
    #[arg(long = "dip-term", value_enum, default_value_t = DipTermArg::Tan)]
    pub dip_term: DipTermArg,
    /// Writes zenith, azimuth and sighting figures and the dip to this JSON file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draws the azimuth error against azimuth and zenith into this SVG file.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum BudgetError {
    #[error("{flag}: {message}")]
    Flag { flag: &'static str, message: String },
    #[error(transparent)]
    Field(#[from] FieldError),
    #[error("{path}: cannot write: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn flag(flag: &'static str, message: impl Into<String>) -> BudgetError {
    BudgetError::Flag {
        flag,
        message: message.into(),
    }
}

/// A magnitude: finite and not negative (and below `max` when given).
fn magnitude(name: &'static str, v: f64, max: Option<f64>) -> Result<f64, BudgetError> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(flag(
            name,
            format!("{v} is not a magnitude: give a number >= 0"),
        ));
    }
    if let Some(m) = max
        && v >= m
    {
        return Err(flag(
            name,
            format!("{v} is too large: give a number below {m}"),
        ));
    }
    Ok(v)
}

/// Where the dip came from, for the report.
#[derive(Debug, Clone, PartialEq)]
pub enum DipSource {
    Given,
    Wmm {
        lat: f64,
        lon: f64,
        height_m: f64,
        date: String,
    },
}

/// The resolved inputs of a budget.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub grade: Grade,
    pub range: WorkingRange,
    pub dip_deg: f64,
    pub dip_source: DipSource,
    pub draw: Draw,
    pub dip_term: DipTerm,
    pub samples: usize,
    pub seed: u64,
}

/// The working temperature range: `--temp-min-c` and `--temp-max-c`, or the reference
/// temperature alone where no coefficient needs a range.
fn temperature_range(a: &BudgetArgs, grade: &Grade) -> Result<(f64, f64), BudgetError> {
    if !a.temp_ref_c.is_finite() {
        return Err(flag(
            "--temp-ref-c",
            format!("{} is not a temperature", a.temp_ref_c),
        ));
    }
    Ok(match (a.temp_min_c, a.temp_max_c) {
        (Some(lo), Some(hi)) => {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(flag(
                    "--temp-min-c",
                    format!("{lo} .. {hi} C is not a temperature range: give min <= max"),
                ));
            }
            (lo, hi)
        }
        (None, None) => {
            if grade.temp_zero_per_k > 0.0 || grade.temp_gain_per_k > 0.0 {
                return Err(flag(
                    "--temp-zero-pct-per-k",
                    "temperature coefficients need the range they act over: give --temp-min-c \
                     and --temp-max-c",
                ));
            }
            (a.temp_ref_c, a.temp_ref_c)
        }
        _ => {
            return Err(flag(
                "--temp-min-c",
                "give --temp-min-c and --temp-max-c together",
            ));
        }
    })
}

/// The site's dip: `--dip-deg`, or the World Magnetic Model's at `--lat`, `--lon`,
/// `--date`.
fn dip(a: &BudgetArgs) -> Result<(f64, DipSource), BudgetError> {
    let location = a.lat.is_some() || a.lon.is_some() || a.date.is_some();
    let (dip_deg, dip_source) = match (a.dip_deg, location) {
        (Some(_), true) => {
            return Err(flag(
                "--dip-deg",
                "give either --dip-deg or --lat, --lon and --date, not both",
            ));
        }
        (Some(d), false) => (d, DipSource::Given),
        (None, true) => {
            let (Some(lat), Some(lon), Some(date)) = (a.lat, a.lon, a.date.as_ref()) else {
                return Err(flag(
                    "--lat",
                    "the site needs --lat, --lon and --date together (or --dip-deg)",
                ));
            };
            if !(lat.is_finite() && (-90.0..=90.0).contains(&lat)) {
                return Err(flag("--lat", format!("{lat} is outside [-90, 90]")));
            }
            if !lon.is_finite() {
                return Err(flag("--lon", format!("{lon} is not a longitude")));
            }
            if !a.height_m.is_finite() {
                return Err(flag(
                    "--height-m",
                    format!("{} is not a height", a.height_m),
                ));
            }
            let f = wmm::earth_field(lat, lon, a.height_m, wmm::parse_date(date)?)?;
            (
                f.inclination_deg,
                DipSource::Wmm {
                    lat,
                    lon,
                    height_m: a.height_m,
                    date: date.trim().to_string(),
                },
            )
        }
        (None, false) => {
            return Err(flag(
                "--dip-deg",
                "the budget needs the site's dip: give --dip-deg, or --lat, --lon and --date",
            ));
        }
    };
    if !(dip_deg.is_finite() && dip_deg.abs() < 90.0) {
        return Err(flag(
            "--dip-deg",
            format!(
                "{dip_deg} deg: give a dip strictly between -90 and 90 (at +-90 the field has \
                 no horizontal part and no magnetic azimuth exists)"
            ),
        ));
    }
    Ok((dip_deg, dip_source))
}

/// Checks the flags and resolves the site's dip.
pub fn resolve(a: &BudgetArgs) -> Result<Inputs, BudgetError> {
    let pct = 0.01;
    let grade = Grade {
        misalignment_rad: (magnitude("--misalignment-arcmin", a.misalignment_arcmin, None)? / 60.0)
            .to_radians(),
        zero_ratio: magnitude("--zero-ratio", a.zero_ratio_pct, Some(100.0))? * pct,
        gain_mismatch: magnitude("--gain-mismatch", a.gain_mismatch_pct, Some(200.0))? * pct,
        gimbal_rad: magnitude("--gimbal-deg", a.gimbal_deg, Some(90.0))?.to_radians(),
        noise: magnitude("--noise", a.noise, Some(100.0))? * pct,
        temp_zero_per_k: magnitude("--temp-zero-pct-per-k", a.temp_zero_pct_per_k, None)? * pct,
        temp_gain_per_k: magnitude("--temp-gain-pct-per-k", a.temp_gain_pct_per_k, None)? * pct,
    };

    let (temp_min_c, temp_max_c) = temperature_range(a, &grade)?;

    let (zmin, zmax) = (a.zenith_min_deg, a.zenith_max_deg);
    if !(zmin.is_finite() && zmax.is_finite() && 0.0 <= zmin && zmin <= zmax && zmax <= 180.0) {
        return Err(flag(
            "--zenith-min-deg",
            format!("{zmin} .. {zmax} deg is not a zenith range: give 0 <= min <= max <= 180"),
        ));
    }

    if a.samples == 0 || a.samples > MAX_SAMPLES {
        return Err(flag(
            "--samples",
            format!("{}: give 1 to {MAX_SAMPLES}", a.samples),
        ));
    }
    if let Some(p) = &a.plot
        && p.extension().is_none_or(|e| !e.eq_ignore_ascii_case("svg"))
    {
        return Err(flag(
            "--plot",
            format!(
                "{}: the plot is SVG; give a file name ending in .svg",
                p.display()
            ),
        ));
    }

    let (dip_deg, dip_source) = dip(a)?;

    Ok(Inputs {
        grade,
        range: WorkingRange {
            zenith_min_rad: zmin.to_radians(),
            zenith_max_rad: zmax.to_radians(),
            temp_min_c,
            temp_max_c,
            reference_c: a.temp_ref_c,
        },
        dip_deg,
        dip_source,
        draw: match a.draw {
            DrawArg::Uniform => Draw::Uniform,
            DrawArg::Extreme => Draw::Extreme,
        },
        dip_term: match a.dip_term {
            DipTermArg::Tan => DipTerm::Tan,
            DipTermArg::Radians => DipTerm::Radians,
            DipTermArg::Secant => DipTerm::Secant,
        },
        samples: a.samples,
        seed: a.seed,
    })
}

/// Degrees, or `None` when the bound is unbounded (infinite).
fn finite_deg(rad: f64) -> Option<f64> {
    let d = rad.to_degrees();
    d.is_finite().then_some(d)
}

/// The JSON summary: `zenith`, `azimuth`, `sighting` (each `analytic_bound_deg`,
/// `monte_carlo_max_deg`, `monte_carlo_p95_deg`; an unbounded bound is `null`) and
/// `dip_deg`.
pub fn json_summary(inputs: &Inputs, b: &Budget) -> serde_json::Value {
    let mut root = serde_json::Map::new();
    for angle in Angle::ALL {
        let s = b.spread[angle.index()];
        root.insert(
            angle.name().into(),
            serde_json::json!({
                "analytic_bound_deg": finite_deg(b.paper.angle(angle).total_rad()),
                "monte_carlo_max_deg": finite_deg(s.max_rad),
                "monte_carlo_p95_deg": finite_deg(s.p95_rad),
            }),
        );
    }
    root.insert("dip_deg".into(), serde_json::json!(inputs.dip_deg));
    serde_json::Value::Object(root)
}

fn deg_cell(rad: f64) -> String {
    match finite_deg(rad) {
        Some(d) => format!("{d:.6}"),
        None => "unbounded".into(),
    }
}

/// The printed report.
pub fn report(inputs: &Inputs, b: &Budget) -> String {
    let g = &inputs.grade;
    let r = &inputs.range;
    let mut s = String::new();
    let site = match &inputs.dip_source {
        DipSource::Given => "given".to_string(),
        DipSource::Wmm {
            lat,
            lon,
            height_m,
            date,
        } => format!("World Magnetic Model at {lat} N, {lon} E, {height_m} m, {date}"),
    };
    let _ = writeln!(
        s,
        "accuracy budget at dip {:.4} deg ({site})",
        inputs.dip_deg
    );
    let _ = writeln!(
        s,
        "sensor grade (both triads): misalignment {} arcmin; zero signal {} % of amplitude; \
         transfer ratios within {} %; gimbal frames {} deg; noise {} % (1-sigma)",
        (g.misalignment_rad.to_degrees() * 60.0),
        g.zero_ratio * 100.0,
        g.gain_mismatch * 100.0,
        g.gimbal_rad.to_degrees(),
        g.noise * 100.0,
    );
    if g.temp_zero_per_k > 0.0 || g.temp_gain_per_k > 0.0 {
        let _ = writeln!(
            s,
            "temperature drift (either sign per element): zero {} %/K, transfer ratio {} %/K, \
             over {} .. {} C (stated at {} C)",
            g.temp_zero_per_k * 100.0,
            g.temp_gain_per_k * 100.0,
            r.temp_min_c,
            r.temp_max_c,
            r.reference_c
        );
    }
    let _ = writeln!(
        s,
        "working range: zenith {} .. {} deg, every azimuth and sighting angle; Monte Carlo: {} \
         samples, seed {}, errors drawn {}",
        r.zenith_min_rad.to_degrees(),
        r.zenith_max_rad.to_degrees(),
        inputs.samples,
        inputs.seed,
        match inputs.draw {
            Draw::Uniform => "uniformly within their limits",
            Draw::Extreme => "at their limits with random signs",
        }
    );
    let _ = writeln!(
        s,
        "the paper's dip terms b = b* = {} = {:.6}",
        inputs.dip_term.name(),
        b.paper.b
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "{:<10} {:>16} {:>18} {:>18}",
        "angle (deg)", "paper's bound", "Monte Carlo max", "Monte Carlo p95"
    );
    for angle in Angle::ALL {
        let sp = b.spread[angle.index()];
        let _ = writeln!(
            s,
            "{:<11} {:>16} {:>18} {:>18}",
            angle.name(),
            deg_cell(b.paper.angle(angle).total_rad()),
            deg_cell(sp.max_rad),
            deg_cell(sp.p95_rad)
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "the paper's bound by cause (deg): misalignment + gimbal frames + zero signals and \
         transfer ratios"
    );
    for angle in Angle::ALL {
        let t = b.paper.angle(angle);
        let _ = writeln!(
            s,
            "  {:<9} {} + {} + {}",
            angle.name(),
            deg_cell(t.misalignment_rad),
            deg_cell(t.gimbal_rad),
            deg_cell(t.zero_and_gain_rad)
        );
    }
    if g.noise > 0.0 {
        let _ = writeln!(
            s,
            "noise has no term in the paper's bounds: only the Monte Carlo includes it"
        );
    }
    s
}

/// Runs the command: prints the report, writes the JSON and the plot when asked.
pub fn run(args: &BudgetArgs) -> Result<String, BudgetError> {
    let inputs = resolve(args)?;
    let b = inclino_budget::budget(
        &inputs.grade,
        inputs.dip_deg.to_radians(),
        &inputs.range,
        inputs.dip_term,
        inputs.draw,
        inputs.samples,
        inputs.seed,
    );
    let mut out = report(&inputs, &b);
    let write = |path: &Path, text: &str| {
        write_atomic(path, text.as_bytes()).map_err(|source| BudgetError::Output {
            path: path.to_owned(),
            source,
        })
    };
    if let Some(p) = &args.json {
        let mut text = serde_json::to_string_pretty(&json_summary(&inputs, &b))
            .expect("a JSON value always serializes");
        text.push('\n');
        write(p, &text)?;
        let _ = writeln!(out, "wrote {}", p.display());
    }
    if let Some(p) = &args.plot {
        write(p, &plot_svg(&inputs, &b))?;
        let _ = writeln!(out, "wrote {}", p.display());
    }
    Ok(out)
}

/// A "nice" axis top at or above `v` (1, 2 or 5 times a power of ten) and its tick step.
fn nice_axis(v: f64) -> (f64, f64) {
    if !(v.is_finite() && v > 0.0) {
        return (1.0, 0.2);
    }
    let p = 10f64.powf(v.log10().floor());
    let m = [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .find(|m| m * p >= v)
        .unwrap_or(10.0);
    (m * p, m * p / 5.0)
}

/// The azimuth error against azimuth (left) and zenith (right), one dot a sample (at most
/// 4000 drawn), with the Monte Carlo p95 and max and the paper's bound as lines.
pub fn plot_svg(inputs: &Inputs, b: &Budget) -> String {
    const W: f64 = 1000.0;
    const H: f64 = 440.0;
    const PW: f64 = 400.0;
    const PH: f64 = 300.0;
    const TOP: f64 = 70.0;
    let lefts = [80.0, 570.0];
    let az = Angle::Azimuth.index();
    let spread = b.spread[az];
    let paper = b.paper.azimuth.total_rad().to_degrees();
    let mc_max = spread.max_rad.to_degrees();
    let p95 = spread.p95_rad.to_degrees();
    // The paper's bound is drawn when it fits on a scale that still shows the samples.
    let paper_on_scale = paper.is_finite() && paper <= 4.0 * mc_max.max(1e-12);
    let want = if paper_on_scale {
        mc_max.max(paper)
    } else {
        mc_max
    };
    let (ytop, ystep) = nice_axis(want * 1.05);
    let (zlo, zhi) = (
        inputs.range.zenith_min_rad.to_degrees(),
        inputs.range.zenith_max_rad.to_degrees(),
    );
    let (zlo, zhi) = if zhi - zlo < 1e-9 {
        (zlo - 1.0, zhi + 1.0)
    } else {
        (zlo, zhi)
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="15">Azimuth error of an uncompensated sensor: dip {:.2} deg, {} samples</text>"#,
        W / 2.0,
        inputs.dip_deg,
        inputs.samples
    );
    let _ = writeln!(
        s,
        r##"<text x="{}" y="44" text-anchor="middle" fill="#444">misalignment {:.3} arcmin, zero signal {} %, transfer ratios {} %, gimbal {} deg, noise {} %</text>"##,
        W / 2.0,
        inputs.grade.misalignment_rad.to_degrees() * 60.0,
        inputs.grade.zero_ratio * 100.0,
        inputs.grade.gain_mismatch * 100.0,
        inputs.grade.gimbal_rad.to_degrees(),
        inputs.grade.noise * 100.0
    );
    let panels = [
        ("true azimuth (deg)", 0.0, 360.0, 60.0),
        ("true zenith (deg)", zlo, zhi, nice_axis(zhi - zlo).1),
    ];
    let stride = b.samples.len().div_ceil(4000).max(1);
    for (p, (label, x0, x1, xstep)) in panels.iter().enumerate() {
        let left = lefts[p];
        let xs = |x: f64| left + (x - x0) / (x1 - x0) * PW;
        let ys = |y: f64| TOP + PH - (y / ytop).min(1.0) * PH;
        let _ = writeln!(
            s,
            r##"<rect x="{left}" y="{TOP}" width="{PW}" height="{PH}" fill="none" stroke="#000"/>"##
        );
        // Ticks.
        let mut y = 0.0;
        while y <= ytop * (1.0 + 1e-9) {
            let yy = ys(y);
            let _ = writeln!(
                s,
                r##"<line x1="{left}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                left + PW,
                left - 6.0,
                yy + 4.0,
                tick(y, ystep)
            );
            y += ystep;
        }
        let first = (x0 / xstep).ceil() * xstep;
        let mut x = first;
        while x <= *x1 + 1e-9 {
            let xx = xs(x);
            let _ = writeln!(
                s,
                r##"<line x1="{xx:.1}" y1="{}" x2="{xx:.1}" y2="{}" stroke="#000"/><text x="{xx:.1}" y="{}" text-anchor="middle">{}</text>"##,
                TOP + PH,
                TOP + PH + 5.0,
                TOP + PH + 19.0,
                tick(x, *xstep)
            );
            x += xstep;
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{label}</text>"#,
            left + PW / 2.0,
            TOP + PH + 38.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle" transform="rotate(-90 {} {})">|azimuth error| (deg)</text>"#,
            left - 50.0,
            TOP + PH / 2.0,
            left - 50.0,
            TOP + PH / 2.0
        );
        let _ = write!(s, r##"<g fill="#1f5fbf" fill-opacity="0.35">"##);
        for sample in b.samples.iter().step_by(stride) {
            let x = if p == 0 {
                sample.azimuth_rad.to_degrees()
            } else {
                sample.zenith_rad.to_degrees()
            };
            let e = sample.error_rad[az].to_degrees();
            if e.is_finite() {
                let _ = write!(
                    s,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="1.3"/>"#,
                    xs(x),
                    ys(e)
                );
            }
        }
        let _ = writeln!(s, "</g>");
        let mut hline = |v: f64, colour: &str, dash: &str, text: &str| {
            if v.is_finite() && v <= ytop {
                let yy = ys(v);
                let _ = writeln!(
                    s,
                    r#"<line x1="{left}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="{colour}" stroke-width="1.5" stroke-dasharray="{dash}"/><text x="{:.1}" y="{:.1}" text-anchor="end" fill="{colour}">{text}</text>"#,
                    left + PW,
                    left + PW - 4.0,
                    yy - 4.0
                );
            }
        };
        hline(p95, "#2a7d2a", "6 4", &format!("Monte Carlo p95 {p95:.4}"));
        hline(
            mc_max,
            "#000000",
            "2 3",
            &format!("Monte Carlo max {mc_max:.4}"),
        );
        if paper_on_scale {
            hline(paper, "#c0392b", "", &format!("paper's bound {paper:.4}"));
        }
    }
    if !paper_on_scale {
        let text = if paper.is_finite() {
            format!("paper's bound {paper:.4} deg: off the scale")
        } else {
            "paper's bound: unbounded over this range".to_string()
        };
        let _ = writeln!(
            s,
            r##"<text x="{}" y="{}" text-anchor="middle" fill="#c0392b">{text}</text>"##,
            W / 2.0,
            H - 12.0
        );
    }
    let _ = writeln!(s, "</svg>");
    s
}

/// A tick label with as many decimals as the step needs.
fn tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize + 1
    };
    format!("{v:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: BudgetArgs,
    }

    fn args(list: &[&str]) -> BudgetArgs {
        Wrap::try_parse_from(std::iter::once("budget").chain(list.iter().copied()))
            .unwrap()
            .args
    }

    fn refused(list: &[&str], needle: &str) {
        match resolve(&args(list)) {
            Ok(_) => panic!("{list:?} was accepted"),
            Err(e) => assert!(e.to_string().contains(needle), "{e}"),
        }
    }

    #[test]
    fn bad_flags_are_refused_with_their_name() {
        refused(&["--misalignment-arcmin", "3"], "needs the site's dip");
        refused(&["--dip-deg", "60", "--lat", "1"], "not both");
        refused(&["--lat", "48", "--lon", "35"], "together");
        refused(&["--dip-deg", "90"], "strictly between");
        refused(&["--dip-deg", "60", "--zero-ratio", "-1"], "--zero-ratio");
        refused(&["--dip-deg", "60", "--noise", "nan"], "--noise");
        refused(&["--dip-deg", "60", "--samples", "0"], "--samples");
        refused(
            &[
                "--dip-deg",
                "60",
                "--zenith-min-deg",
                "50",
                "--zenith-max-deg",
                "40",
            ],
            "zenith range",
        );
        refused(
            &["--dip-deg", "60", "--temp-gain-pct-per-k", "0.01"],
            "--temp-min-c",
        );
        refused(&["--dip-deg", "60", "--temp-min-c", "0"], "together");
        refused(&["--dip-deg", "60", "--plot", "a.png"], ".svg");
        refused(
            &["--lat", "95", "--lon", "35", "--date", "2020-11-15"],
            "--lat",
        );
        refused(
            &["--lat", "45", "--lon", "35", "--date", "2020-13-45"],
            "date",
        );
    }

    #[test]
    fn flags_become_fractions_and_radians() {
        let i = resolve(&args(&[
            "--dip-deg",
            "60",
            "--misalignment-arcmin",
            "3",
            "--zero-ratio",
            "0.012",
            "--gain-mismatch",
            "0.6",
            "--gimbal-deg",
            "1",
        ]))
        .unwrap();
        assert!((i.grade.misalignment_rad - (0.05f64).to_radians()).abs() < 1e-15);
        assert!((i.grade.zero_ratio - 1.2e-4).abs() < 1e-18);
        assert!((i.grade.gain_mismatch - 6e-3).abs() < 1e-18);
        assert!((i.grade.gimbal_rad - 1f64.to_radians()).abs() < 1e-15);
        assert_eq!(i.dip_source, DipSource::Given);
        assert_eq!(i.range.temp_min_c, 20.0);
    }

    #[test]
    fn nice_axes() {
        assert_eq!(nice_axis(0.73).0, 1.0);
        assert_eq!(nice_axis(3.2).0, 5.0);
        assert_eq!(nice_axis(0.0), (1.0, 0.2));
        let (top, step) = nice_axis(170.0);
        assert_eq!(top, 200.0);
        assert!((top / step).round() >= 4.0);
    }
}
