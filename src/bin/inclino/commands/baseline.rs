//! `inclino baseline`: a site's reference tilts from a window of raw data, run through the
//! site's stages (the `movement` stage left out: it needs the baseline being made).
//! Flagged, invalid and anomalous samples are left out, the rest averaged robustly.
//! `--rebase C` makes channel C's baseline after a sensor swap so that its change goes on
//! from where the old sensor left it; `--thermal-*` fits the structure's thermal tilt.
//! docs/monitoring.md, "Baselines".

use std::path::{Path, PathBuf};

use inclino_sdk::{Batch, StagePlugin};

use inclino::monitoring::baseline::{
    self, BaselineChannel, BaselineError, BaselineFile, BaselineHeader, Rebase, Thermal,
};
use inclino::monitoring::robust::{RobustMean, robust_mean};
use inclino::offline::{ProcessError, drive_csv};
use inclino::pipeline::BATCH_SAMPLES;
use inclino::pipeline::{Intake, Pipeline};
use inclino::raw_csv::RawCsvReader;
use inclino::registry::Registry;
use inclino::site::Site;

/// What `inclino baseline` is asked.
#[derive(Debug, Clone)]
pub struct BaselineOptions {
    pub config: PathBuf,
    pub input: Input,
    /// Window start: the data's t_s, or an ISO 8601 / RFC 3339 time (Unix seconds).
    pub start: String,
    pub duration_s: f64,
    pub output: PathBuf,
    /// The period the structure's thermal tilt is fitted over (start, duration s).
    pub thermal: Option<(String, f64)>,
    pub rebase: Option<RebaseOptions>,
}

/// Where the raw samples come from.
#[derive(Debug, Clone)]
pub enum Input {
    /// A raw samples CSV.
    Csv(PathBuf),
    /// An archive folder of `inclino record` (its t_s are Unix seconds).
    Archive(PathBuf),
}

impl Input {
    fn path(&self) -> &Path {
        match self {
            Input::Csv(p) | Input::Archive(p) => p,
        }
    }
}

/// `--rebase CHANNEL --previous-config OLD_SITE --previous-input OLD_RAW`.
#[derive(Debug, Clone)]
pub struct RebaseOptions {
    pub channel: u32,
    /// The site as it was with the old sensor (its baseline file is the old baseline).
    pub previous_config: PathBuf,
    pub previous_input: Input,
    /// The old sensor's change is averaged over its last this many seconds.
    pub previous_window_s: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum BaselineCommandError {
    #[error(transparent)]
    Process(#[from] ProcessError),
    #[error(transparent)]
    File(#[from] BaselineError),
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Data(String),
}

/// A window start as t_s: a number, or an ISO 8601 time with offset (Unix seconds).
pub fn parse_start(text: &str) -> Result<f64, String> {
    if let Ok(v) = text.trim().parse::<f64>()
        && v.is_finite()
    {
        return Ok(v);
    }
    let t =
        time::OffsetDateTime::parse(text.trim(), &time::format_description::well_known::Rfc3339)
            .map_err(|e| {
                format!(
                    "`{text}` is neither a t_s number nor an ISO 8601 time such as \
                 2026-12-16T08:00:00Z ({e})"
                )
            })?;
    Ok(t.unix_timestamp() as f64 + f64::from(t.nanosecond()) * 1e-9)
}

/// Per channel slot, what the window gave.
#[derive(Debug, Default, Clone)]
struct Collected {
    t_s: Vec<f64>,
    tilt: [Vec<f64>; 2],
    heading_deg: Vec<f64>,
    temp_c: Vec<f64>,
    /// Samples of the window left out (flagged or without a tilt).
    left_out: u64,
}

/// Runs `site`'s stages (with or without `movement`) over `input` and keeps, per slot, the
/// valid samples whose t_s is in `[start, end)`; `change` keeps the movement stage's
/// change instead of the tilt.
fn collect(
    site: &Site,
    input: &Input,
    window: (f64, f64),
    change: bool,
) -> Result<Vec<Collected>, BaselineCommandError> {
    let registry = Registry::builtin();
    let mut site = site.clone();
    if !change {
        site.stages
            .retain(|s| s.type_name != inclino_movement::MovementStage::TYPE);
    }
    let ids: Vec<u32> = site.context.channels.iter().map(|c| c.id).collect();
    let mut out = vec![Collected::default(); ids.len()];
    let mut keep = |b: &Batch| {
        let r = &b.results;
        for i in 0..b.len() {
            let t = b.t_s[i];
            if !(t >= window.0 && t < window.1) {
                continue;
            }
            let c = &mut out[b.slot[i] as usize];
            let tilt = if change {
                [r.tilt1_change_deg[i], r.tilt2_change_deg[i]]
            } else {
                [r.tilt1_deg[i], r.tilt2_deg[i]]
            };
            let flagged = b.flags[i] & inclino_movement::EXCLUDED_FLAGS != 0;
            if flagged || !tilt.iter().all(|v| v.is_finite()) {
                c.left_out += 1;
                continue;
            }
            c.t_s.push(t);
            c.tilt[0].push(tilt[0]);
            c.tilt[1].push(tilt[1]);
            c.heading_deg.push(r.heading_deg[i]);
            c.temp_c.push(b.temp_c[i]);
        }
    };
    let stage_error = |source| ProcessError::Stage {
        path: site.path.clone(),
        source,
    };
    let mut batch = Batch::with_capacity(BATCH_SAMPLES);
    match input {
        Input::Csv(path) => {
            let mut reader = RawCsvReader::open(path, &ids).map_err(ProcessError::from)?;
            let inputs = reader.inputs();
            let mut pipeline = Pipeline::build(&site, inputs, &registry).map_err(stage_error)?;
            let mut intake = Intake::new(&site.context, site.gap_factor, inputs);
            drive_csv(&mut reader, path, &mut intake, &mut batch, false, |b, _| {
                pipeline.process(b)?;
                keep(b);
                b.clear();
                Ok(())
            })?;
        }
        Input::Archive(dir) => {
            // The archive holds every column; NaN where a sensor gives none.
            let inputs = inclino_sdk::InputColumns {
                magnetometer: true,
                gyro: true,
                temperature: true,
            };
            let mut pipeline = Pipeline::build(&site, inputs, &registry).map_err(stage_error)?;
            let mut intake = Intake::new(&site.context, site.gap_factor, inputs);
            let slot_of: std::collections::HashMap<u32, u32> = ids
                .iter()
                .enumerate()
                .map(|(s, id)| (*id, s as u32))
                .collect();
            let mut failed: Option<inclino_sdk::StageError> = None;
            let mut cursor = inclino::live::resume::ArchiveCursor::new(dir, window.0);
            cursor
                .read_new(|samples| {
                    for s in samples {
                        let Some(&slot) = slot_of.get(&s.channel) else {
                            continue;
                        };
                        let mut input = inclino::convert::raw_input(s, slot);
                        if let inclino::pipeline::Admission::Duplicate =
                            intake.admit(&mut input, &mut batch)
                        {
                            continue;
                        }
                        batch.push(&input);
                        if batch.len() == BATCH_SAMPLES || batch.events_half_full() {
                            if let Err(e) = pipeline.process(&mut batch) {
                                failed.get_or_insert(e);
                            }
                            keep(&batch);
                            batch.clear();
                        }
                    }
                    Ok(())
                })
                .map_err(|e| BaselineCommandError::Data(format!("{}: {e}", dir.display())))?;
            if !batch.is_empty() {
                pipeline.process(&mut batch).map_err(ProcessError::from)?;
                keep(&batch);
            }
            if let Some(e) = failed {
                return Err(ProcessError::from(e).into());
            }
        }
    }
    Ok(out)
}

fn mean_of_finite(v: &[f64]) -> Option<f64> {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    (!f.is_empty()).then(|| f.iter().sum::<f64>() / f.len() as f64)
}

/// The circular mean of headings, degrees.
fn mean_heading(v: &[f64]) -> Option<f64> {
    let (mut s, mut c, mut n) = (0.0, 0.0, 0);
    for h in v.iter().filter(|h| h.is_finite()) {
        s += h.to_radians().sin();
        c += h.to_radians().cos();
        n += 1;
    }
    (n > 0).then(|| inclino_sdk::model::wrap_360(s.atan2(c).to_degrees()))
}

/// `tilt = a + b (t - t0) + k temp`: the structure's thermal coefficient `k` with a
/// linear trend beside it, so a settlement during the fit period is not taken for heat.
fn thermal_coefficient(t_s: &[f64], temp_c: &[f64], tilt: &[f64]) -> Option<f64> {
    let rows: Vec<usize> = (0..t_s.len())
        .filter(|&i| temp_c[i].is_finite() && tilt[i].is_finite())
        .collect();
    if rows.len() < 10 {
        return None;
    }
    let t0 = t_s[rows[0]];
    let a = nalgebra::DMatrix::from_fn(rows.len(), 3, |r, c| match c {
        0 => 1.0,
        1 => t_s[rows[r]] - t0,
        _ => temp_c[rows[r]],
    });
    let y = nalgebra::DVector::from_iterator(rows.len(), rows.iter().map(|&i| tilt[i]));
    inclino_sdk::lsq::solve(&a, &y).ok().map(|f| f.params[2])
}

/// `--thermal-start` and `--thermal-duration` as a window of t_s, when given.
fn thermal_window(o: &BaselineOptions) -> Result<Option<(f64, f64)>, BaselineCommandError> {
    let Some((s, d)) = &o.thermal else {
        return Ok(None);
    };
    let ts =
        parse_start(s).map_err(|e| BaselineCommandError::Usage(format!("--thermal-start: {e}")))?;
    if !(d.is_finite() && *d > 0.0) {
        return Err(BaselineCommandError::Usage(format!(
            "--thermal-duration {d}: give a positive number of seconds"
        )));
    }
    Ok(Some((ts, ts + d)))
}

/// Channel `id`'s thermal tilt over the thermal window, referred to `temp_c` (the
/// baseline window's mean temperature).
fn thermal_of(
    id: u32,
    t: &Collected,
    temp_c: Option<f64>,
    window: (f64, f64),
) -> Result<Thermal, BaselineCommandError> {
    let k1 = thermal_coefficient(&t.t_s, &t.temp_c, &t.tilt[0]);
    let k2 = thermal_coefficient(&t.t_s, &t.temp_c, &t.tilt[1]);
    match (k1, k2, temp_c) {
        (Some(k1), Some(k2), Some(reference)) => Ok(Thermal {
            tilt1_deg_per_c: k1,
            tilt2_deg_per_c: k2,
            reference_temp_c: reference,
            fit_start_t_s: window.0,
            fit_duration_s: window.1 - window.0,
            samples: t.t_s.len() as u64,
        }),
        _ => Err(BaselineCommandError::Data(format!(
            "channel {id}: the thermal period has too few samples with a \
             temperature, or the temperature does not vary, to fit the \
             structure's thermal tilt"
        ))),
    }
}

/// For the rebased channel: the old sensor's change it carries on, and the record of the
/// rebase (with the old sensor's serial).
fn rebased(id: u32, old: &[BaselineChannel], info: &Rebase) -> ([f64; 2], Option<Rebase>) {
    let previous_serial = old
        .iter()
        .find(|b| b.id == id)
        .and_then(|b| b.sensor_serial.clone());
    (
        [
            info.previous_tilt1_change_deg,
            info.previous_tilt2_change_deg,
        ],
        Some(Rebase {
            previous_serial,
            ..info.clone()
        }),
    )
}

/// Runs `inclino baseline`; returns a summary for the terminal.
pub fn run(o: &BaselineOptions) -> Result<String, BaselineCommandError> {
    if !(o.duration_s.is_finite() && o.duration_s > 0.0) {
        return Err(BaselineCommandError::Usage(format!(
            "--duration {}: give a positive number of seconds",
            o.duration_s
        )));
    }
    let start =
        parse_start(&o.start).map_err(|e| BaselineCommandError::Usage(format!("--start: {e}")))?;
    let site = Site::load_without_baseline(&o.config).map_err(ProcessError::from)?;
    let window = (start, start + o.duration_s);
    let got = collect(&site, &o.input, window, false)?;
    let thermal_window = thermal_window(o)?;
    let thermal_got = match thermal_window {
        Some(w) if w != window => Some(collect(&site, &o.input, w, false)?),
        Some(_) => Some(got.clone()),
        None => None,
    };
    // The old baseline and the old sensor's last change, for a rebase.
    let rebase = match &o.rebase {
        Some(r) => Some(previous_change(&site, r)?),
        None => None,
    };

    let mut channels = Vec::with_capacity(got.len());
    let mut report = String::new();
    for (slot, c) in got.iter().enumerate() {
        let ctx = &site.context.channels[slot];
        let id = ctx.id;
        if let Some((channel, old, _)) = &rebase
            && *channel != id
        {
            // Other channels keep their old baseline as it is.
            let kept = old.iter().find(|b| b.id == id).cloned().ok_or_else(|| {
                BaselineCommandError::Data(format!(
                    "--rebase: the previous site's baseline has no channel {id} to keep"
                ))
            })?;
            channels.push(kept);
            continue;
        }
        let means: [Option<RobustMean>; 2] = [robust_mean(&c.tilt[0]), robust_mean(&c.tilt[1])];
        let [Some(m1), Some(m2)] = means else {
            return Err(BaselineCommandError::Data(format!(
                "{}: channel {id} has {} valid samples in t_s [{}, {}) ({} left out as flagged \
                 or without a tilt): a baseline needs at least 2",
                o.input.path().display(),
                c.t_s.len(),
                window.0,
                window.1,
                c.left_out
            )));
        };
        let temp_c = mean_of_finite(&c.temp_c);
        let thermal = match (&thermal_got, thermal_window) {
            (Some(tg), Some(w)) => Some(thermal_of(id, &tg[slot], temp_c, w)?),
            _ => None,
        };
        let (carried, rebase_info) = match &rebase {
            Some((_, old, info)) => rebased(id, old, info),
            None => ([0.0, 0.0], None),
        };
        let _ = std::fmt::Write::write_fmt(
            &mut report,
            format_args!(
                "  channel {id}: tilt1 {:.6} deg (se {:.2e}), tilt2 {:.6} deg (se {:.2e}), {} samples, {} left out{}\n",
                m1.mean,
                m1.standard_error,
                m2.mean,
                m2.standard_error,
                m1.used.min(m2.used),
                c.left_out + (m1.trimmed.max(m2.trimmed)) as u64,
                if rebase_info.is_some() {
                    format!(
                        "; rebased: carries the old sensor's change {:.6}, {:.6} deg",
                        carried[0], carried[1]
                    )
                } else {
                    String::new()
                }
            ),
        );
        channels.push(BaselineChannel {
            id,
            sensor_serial: ctx.sensor.serial.clone(),
            first_t_s: c.t_s.first().copied().unwrap_or(f64::NAN),
            last_t_s: c.t_s.last().copied().unwrap_or(f64::NAN),
            samples: m1.used.min(m2.used) as u64,
            left_out: c.left_out + m1.trimmed.max(m2.trimmed) as u64,
            tilt1_deg: m1.mean,
            tilt2_deg: m2.mean,
            tilt1_se_deg: m1.standard_error,
            tilt2_se_deg: m2.standard_error,
            heading_deg: mean_heading(&c.heading_deg),
            temp_c,
            carried_tilt1_deg: carried[0],
            carried_tilt2_deg: carried[1],
            rebase: rebase_info,
            thermal,
        });
    }
    let file = BaselineFile {
        baseline: BaselineHeader {
            format: baseline::FORMAT,
            site: site.context.name.clone(),
            input: o.input.path().display().to_string(),
            start_t_s: window.0,
            duration_s: o.duration_s,
            made_by: format!(
                "inclino {} baseline{}",
                env!("CARGO_PKG_VERSION"),
                o.rebase
                    .as_ref()
                    .map_or(String::new(), |r| format!(" --rebase {}", r.channel))
            ),
        },
        channels,
    };
    baseline::write(&o.output, &file)?;
    Ok(format!(
        "baseline of site {} over t_s [{}, {}) written to {}\n{report}",
        site.context.name,
        window.0,
        window.1,
        o.output.display()
    ))
}

/// For a rebase: the channel, the previous site's baseline, and the old sensor's change
/// over its last `previous_window_s` (the movement stage's change, robustly averaged).
fn previous_change(
    site: &Site,
    r: &RebaseOptions,
) -> Result<(u32, Vec<BaselineChannel>, Rebase), BaselineCommandError> {
    if !site.context.channels.iter().any(|c| c.id == r.channel) {
        return Err(BaselineCommandError::Usage(format!(
            "--rebase {}: the site has no channel {}",
            r.channel, r.channel
        )));
    }
    if !(r.previous_window_s.is_finite() && r.previous_window_s > 0.0) {
        return Err(BaselineCommandError::Usage(format!(
            "--previous-window {}: give a positive number of seconds",
            r.previous_window_s
        )));
    }
    let previous = Site::load(&r.previous_config).map_err(ProcessError::from)?;
    if previous.context.name != site.context.name {
        return Err(BaselineCommandError::Usage(format!(
            "--previous-config names site \"{}\", --config \"{}\": a rebase continues one site",
            previous.context.name, site.context.name
        )));
    }
    let Some(slot) = previous
        .context
        .channels
        .iter()
        .position(|c| c.id == r.channel)
    else {
        return Err(BaselineCommandError::Usage(format!(
            "--previous-config has no channel {}",
            r.channel
        )));
    };
    if !previous
        .stages
        .iter()
        .any(|s| s.type_name == inclino_movement::MovementStage::TYPE)
    {
        return Err(BaselineCommandError::Usage(
            "--previous-config has no `movement` stage: its change since baseline is what a \
             rebase carries on"
                .into(),
        ));
    }
    let old_path = previous.baseline_path().ok_or_else(|| {
        BaselineCommandError::Usage("--previous-config names no baseline file".into())
    })?;
    let (_, old) = baseline::load(&old_path)?;
    let all = collect(
        &previous,
        &r.previous_input,
        (f64::NEG_INFINITY, f64::INFINITY),
        true,
    )?;
    let c = &all[slot];
    let Some(&last) = c.t_s.last() else {
        return Err(BaselineCommandError::Data(format!(
            "{}: channel {} has no valid sample to take the old sensor's change from",
            r.previous_input.path().display(),
            r.channel
        )));
    };
    let from = last - r.previous_window_s;
    let keep: Vec<usize> = (0..c.t_s.len()).filter(|&i| c.t_s[i] > from).collect();
    let pick = |k: usize| keep.iter().map(|&i| c.tilt[k][i]).collect::<Vec<f64>>();
    let (Some(d1), Some(d2)) = (robust_mean(&pick(0)), robust_mean(&pick(1))) else {
        return Err(BaselineCommandError::Data(format!(
            "{}: channel {} has fewer than 2 valid samples in its last {} s",
            r.previous_input.path().display(),
            r.channel,
            r.previous_window_s
        )));
    };
    Ok((
        r.channel,
        old.into_iter().map(|l| l.channel).collect(),
        Rebase {
            previous_serial: None,
            previous_tilt1_change_deg: d1.mean,
            previous_tilt2_change_deg: d2.mean,
            previous_last_t_s: last,
            previous_window_s: r.previous_window_s,
        },
    ))
}
