//! The anomaly stage: the per-sample field checks of |g|, |T| and dip against the site
//! reference (the drilling industry's survey QC checks, the baseline), and per channel the
//! noise-aware detector of `detector` with the anomaly-vector estimate and the corrected
//! azimuth. A |T| or dip outside tolerance, or an active detected anomaly, flags
//! `anomaly`; a |g| outside flags `gravity`; an azimuth corrected for a known stationary
//! anomaly flags `anomaly_corrected`.

use inclino_sdk::model::wrap_360;
use inclino_sdk::{Access, Columns};
use inclino_sdk::{
    Batch, BuildError, Event, EventKind, EventLevel, Flag, SiteContext, Stage, StageError,
    StagePlugin,
};
use serde::Deserialize;

use crate::detector::{ChannelDetector, Observation, Params, Reference, VectorObservation};
use crate::vector::Level;

/// `[[stages]] type = "anomaly"`. Every key has a default; see the crate documentation for
/// why each default is what it is.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnomalyConfig {
    /// Allowed | |g| - G |, in g (baseline check; also keeps shaken samples out of the
    /// detector).
    #[serde(default = "default_gravity_tolerance")]
    pub gravity_tolerance: f64,
    /// Allowed | |T| - F |, in nT (baseline check against the site reference).
    #[serde(default = "default_field_tolerance_nt")]
    pub field_tolerance_nt: f64,
    /// Allowed | dip - I |, in degrees (baseline check against the site reference).
    #[serde(default = "default_dip_tolerance_deg")]
    pub dip_tolerance_deg: f64,
    /// `"cusum"`: the noise-aware detector, estimate and correction; `"none"`: only the
    /// baseline checks.
    #[serde(default = "default_detector")]
    pub detector: String,
    /// `"learn"`: each channel's own |T|, dip, field vector and noise from its first
    /// `reference_samples` clean samples; `"site"`: the site reference, with the noise
    /// given by `min_sigma_nt` and `min_sigma_dip_deg`.
    #[serde(default = "default_reference")]
    pub reference: String,
    #[serde(default = "default_reference_samples")]
    pub reference_samples: u64,
    /// The least noise (sigma) of |T| and of each field component a channel may have, nT.
    #[serde(default = "default_min_sigma_nt")]
    pub min_sigma_nt: f64,
    /// The least noise of the dip (and of the field direction), degrees.
    #[serde(default = "default_min_sigma_dip_deg")]
    pub min_sigma_dip_deg: f64,
    /// CUSUM drift k, in sigma: shifts below it are not accumulated.
    #[serde(default = "default_cusum_k")]
    pub cusum_k: f64,
    /// CUSUM threshold h, in sigma.
    #[serde(default = "default_cusum_h")]
    pub cusum_h: f64,
    /// The end: this many consecutive clean samples within `end_z` sigma...
    #[serde(default = "default_end_samples")]
    pub end_samples: u32,
    /// ... with their mean within `cusum_k`.
    #[serde(default = "default_end_z")]
    pub end_z: f64,
    /// Samples of the window the anomaly vector is estimated over (its median).
    #[serde(default = "default_estimate_window")]
    pub estimate_window: usize,
    /// The change of the anomaly vector that matters, nT: a window varying less is one
    /// stationary anomaly; a new estimate differing more is reported again.
    #[serde(default = "default_estimate_change_nt")]
    pub estimate_change_nt: f64,
    /// `"auto"`: a channel's `installation_azimuth_deg` (magnetic), else the gyro azimuth
    /// minus the declination when the input has a gyro and the declination is known;
    /// `"none"`: no azimuth reference (detection only, no estimate, no correction).
    #[serde(default = "default_azimuth_reference")]
    pub azimuth_reference: String,
    /// Time constant, s, with which a quiet channel's reference follows slow changes
    /// (geomagnetic daily variation); 0 keeps the installation reference (the paper's).
    #[serde(default)]
    pub track_tau_s: f64,
}

fn default_gravity_tolerance() -> f64 {
    0.003
}
fn default_field_tolerance_nt() -> f64 {
    300.0
}
fn default_dip_tolerance_deg() -> f64 {
    0.45
}
fn default_detector() -> String {
    "cusum".into()
}
fn default_reference() -> String {
    "learn".into()
}
fn default_reference_samples() -> u64 {
    600
}
fn default_min_sigma_nt() -> f64 {
    0.5
}
fn default_min_sigma_dip_deg() -> f64 {
    0.0005
}
fn default_cusum_k() -> f64 {
    1.0
}
fn default_cusum_h() -> f64 {
    10.0
}
fn default_end_samples() -> u32 {
    50
}
fn default_end_z() -> f64 {
    4.0
}
fn default_estimate_window() -> usize {
    100
}
fn default_estimate_change_nt() -> f64 {
    5.0
}
fn default_azimuth_reference() -> String {
    "auto".into()
}

impl Default for AnomalyConfig {
    fn default() -> Self {
        Self {
            gravity_tolerance: default_gravity_tolerance(),
            field_tolerance_nt: default_field_tolerance_nt(),
            dip_tolerance_deg: default_dip_tolerance_deg(),
            detector: default_detector(),
            reference: default_reference(),
            reference_samples: default_reference_samples(),
            min_sigma_nt: default_min_sigma_nt(),
            min_sigma_dip_deg: default_min_sigma_dip_deg(),
            cusum_k: default_cusum_k(),
            cusum_h: default_cusum_h(),
            end_samples: default_end_samples(),
            end_z: default_end_z(),
            estimate_window: default_estimate_window(),
            estimate_change_nt: default_estimate_change_nt(),
            azimuth_reference: default_azimuth_reference(),
            track_tau_s: 0.0,
        }
    }
}

/// Where a channel's azimuth reference comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AzimuthReference {
    None,
    /// A structure that does not turn: sine and cosine of its (magnetic) azimuth.
    Installation {
        sin: f64,
        cos: f64,
    },
    /// Gyro azimuth (geographic) minus the declination, per sample.
    Gyro {
        declination_deg: f64,
    },
}

/// The detector's part of the stage.
struct Detection {
    params: Params,
    channels: Vec<ChannelDetector>,
    azimuth: Vec<AzimuthReference>,
    /// `window` entries per channel, channel after channel.
    ring: Vec<[f64; 3]>,
    scratch: Vec<f64>,
}

pub struct AnomalyStage {
    gravity: f64,
    field_nt: f64,
    dip_deg: f64,
    config: AnomalyConfig,
    detection: Option<Detection>,
    /// Per slot: a tilt-only sensor (its gravity vector is ideal, it has no field): left
    /// alone.
    tilt_only: Vec<bool>,
}

fn bad(key: &'static str, reason: String) -> BuildError {
    BuildError::BadOption {
        stage: AnomalyStage::TYPE,
        key,
        reason,
    }
}

fn one_of<'a>(key: &'static str, value: &str, allowed: &[&'a str]) -> Result<&'a str, BuildError> {
    allowed
        .iter()
        .copied()
        .find(|a| *a == value)
        .ok_or_else(|| {
            bad(
                key,
                format!(
                    "`{value}` is not one of {}",
                    allowed
                        .iter()
                        .map(|a| format!("`{a}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })
}

impl StagePlugin for AnomalyStage {
    const TYPE: &'static str = "anomaly";
    /// Its checks read |g|, |T| and dip, its detector the field vector; it corrects the azimuth and heading.
    const ACCESS: Access = Access {
        reads: &[Columns::CalibratedTriads, Columns::Angles],
        writes: &[Columns::Angles],
    };
    type Config = AnomalyConfig;

    fn build(config: AnomalyConfig, site: &SiteContext) -> Result<Box<dyn Stage>, BuildError> {
        let (detector, reference, azimuth_reference) = checked_options(&config)?;

        let site_reference = &site.reference;
        let (Some(field_nt), Some(dip_deg)) = (site_reference.field_nt, site_reference.dip_deg)
        else {
            return Err(BuildError::MissingInput {
                stage: Self::TYPE,
                what: "a site reference field: give [site] latitude_deg, longitude_deg and date \
                       (the World Magnetic Model), or a measured [site.reference] with field_nt \
                       and dip_deg"
                    .into(),
            });
        };

        let detection = (detector == "cusum").then(|| {
            detection(
                &config,
                site,
                reference == "learn",
                azimuth_reference,
                field_nt,
                dip_deg,
            )
        });

        Ok(Box::new(AnomalyStage {
            gravity: site_reference.gravity,
            field_nt,
            dip_deg,
            config,
            detection,
            tilt_only: site
                .channels
                .iter()
                .map(|c| c.sensor.kind == inclino_sdk::SensorKind::Tilt)
                .collect(),
        }))
    }
}

/// The options' checks: every number in its range, every word one of its choices. Returns
/// the words `detector`, `reference` and `azimuth_reference`.
fn checked_options(
    config: &AnomalyConfig,
) -> Result<(&'static str, &'static str, &'static str), BuildError> {
    for (key, v) in [
        ("gravity_tolerance", config.gravity_tolerance),
        ("field_tolerance_nt", config.field_tolerance_nt),
        ("dip_tolerance_deg", config.dip_tolerance_deg),
        ("min_sigma_nt", config.min_sigma_nt),
        ("min_sigma_dip_deg", config.min_sigma_dip_deg),
        ("cusum_h", config.cusum_h),
        ("end_z", config.end_z),
        ("estimate_change_nt", config.estimate_change_nt),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(key, format!("{v} is not a positive number")));
        }
    }
    for (key, v) in [
        ("cusum_k", config.cusum_k),
        ("track_tau_s", config.track_tau_s),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(key, format!("{v} is not a number >= 0")));
        }
    }
    if !(10..=100_000_000).contains(&config.reference_samples) {
        return Err(bad(
            "reference_samples",
            format!("{} is not in [10, 1e8]", config.reference_samples),
        ));
    }
    if !(1..=1_000_000).contains(&config.end_samples) {
        return Err(bad(
            "end_samples",
            format!("{} is not in [1, 1e6]", config.end_samples),
        ));
    }
    if !(8..=10_000).contains(&config.estimate_window) {
        return Err(bad(
            "estimate_window",
            format!("{} is not in [8, 10000]", config.estimate_window),
        ));
    }
    let detector = one_of("detector", &config.detector, &["cusum", "none"])?;
    let reference = one_of("reference", &config.reference, &["learn", "site"])?;
    let azimuth_reference = one_of(
        "azimuth_reference",
        &config.azimuth_reference,
        &["auto", "none"],
    )?;
    Ok((detector, reference, azimuth_reference))
}

/// The detector's part of the stage: its parameters from the options, and per channel its
/// azimuth reference and a detector that learns its reference or starts from the site's.
fn detection(
    config: &AnomalyConfig,
    site: &SiteContext,
    learn: bool,
    azimuth_reference: &str,
    field_nt: f64,
    dip_deg: f64,
) -> Detection {
    let site_reference = &site.reference;
    let window = config.estimate_window;
    let params = Params {
        learn,
        reference_samples: config.reference_samples,
        min_sigma_nt: config.min_sigma_nt,
        min_sigma_dip_rad: config.min_sigma_dip_deg.to_radians(),
        k: config.cusum_k,
        h: config.cusum_h,
        end_samples: config.end_samples,
        end_z: config.end_z,
        window,
        check_every: (window / 10).max(1),
        change_nt: config.estimate_change_nt,
        track_tau_s: config.track_tau_s,
    };
    let azimuth: Vec<AzimuthReference> = site
        .channels
        .iter()
        .map(|c| match (azimuth_reference, c.installation_azimuth_deg) {
            ("none", _) => AzimuthReference::None,
            (_, Some(a)) => {
                let (sin, cos) = a.to_radians().sin_cos();
                AzimuthReference::Installation { sin, cos }
            }
            _ => match (site.inputs.gyro, site_reference.declination_deg) {
                (true, Some(d)) => AzimuthReference::Gyro { declination_deg: d },
                _ => AzimuthReference::None,
            },
        })
        .collect();
    let channels = azimuth
        .iter()
        .map(|a| {
            if params.learn {
                ChannelDetector::learning()
            } else {
                ChannelDetector::with_reference(ChannelDetector::site_reference(
                    &params,
                    field_nt,
                    dip_deg.to_radians(),
                    *a != AzimuthReference::None,
                ))
            }
        })
        .collect();
    Detection {
        params,
        ring: vec![[0.0; 3]; window * site.channels.len()],
        scratch: vec![0.0; window],
        channels,
        azimuth,
    }
}

impl Stage for AnomalyStage {
    fn type_name(&self) -> &'static str {
        Self::TYPE
    }

    /// The reference of each channel that learned one (`reference = "learn"`; a site
    /// reference is not learned, it comes from the configuration again).
    fn learned(&self, out: &mut Vec<(u32, String)>) {
        let Some(d) = self.detection.as_ref().filter(|d| d.params.learn) else {
            return;
        };
        for (slot, channel) in d.channels.iter().enumerate() {
            if let Some(r) = channel.reference() {
                out.push((slot as u32, r.to_line()));
            }
        }
    }

    fn restore(&mut self, slot: u32, line: &str) -> Result<(), String> {
        let Some(d) = self.detection.as_mut().filter(|d| d.params.learn) else {
            return Err("this anomaly stage learns no reference (detector = \"none\" or reference = \"site\")".into());
        };
        let channel = d
            .channels
            .get_mut(slot as usize)
            .ok_or_else(|| format!("slot {slot} is outside the site's channel table"))?;
        channel.restore_reference(Reference::from_line(line)?);
        Ok(())
    }

    fn process(&mut self, batch: &mut Batch) -> Result<(), StageError> {
        let c = &self.config;
        for i in 0..batch.flags.len() {
            if self.tilt_only.get(batch.slot[i] as usize) == Some(&true) {
                continue;
            }
            let r = &batch.results;
            // A NaN comparison is false: an absent figure raises no flag.
            let shaken = (r.gravity[i] - self.gravity).abs() > c.gravity_tolerance;
            if shaken {
                batch.flags[i] |= Flag::GRAVITY.0;
            }
            if (r.field_nt[i] - self.field_nt).abs() > c.field_tolerance_nt
                || (r.dip_deg[i] - self.dip_deg).abs() > c.dip_tolerance_deg
            {
                batch.flags[i] |= Flag::ANOMALY.0;
            }
            let Some(d) = self.detection.as_mut() else {
                continue;
            };
            let slot = batch.slot[i];
            let (Some(detector), Some(azimuth)) = (
                d.channels.get_mut(slot as usize),
                d.azimuth.get(slot as usize),
            ) else {
                return Err(StageError::UnknownSlot {
                    stage: Self::TYPE,
                    slot,
                });
            };
            // Failed readings, and readings the health stage found suspect (stuck, a
            // spike, a wrong time), neither teach the reference nor move the CUSUM.
            let clean = !shaken
                && !Flag::INVALID_INPUT.is_set(batch.flags[i])
                && batch.flags[i] & Flag::SUSPECT_BITS == 0;
            // The vector part needs the azimuth to be defined (not near the vertical).
            let reference = match *azimuth {
                AzimuthReference::None => None,
                AzimuthReference::Installation { sin, cos } => Some((sin, cos)),
                AzimuthReference::Gyro { declination_deg } => {
                    let a = r.gyro_azimuth_deg[i] - declination_deg;
                    a.is_finite().then(|| a.to_radians().sin_cos())
                }
            };
            let vector = match reference {
                Some((sin_ref, cos_ref)) if r.azimuth_deg[i].is_finite() => {
                    let t = Batch::triad_at(&batch.mag, i);
                    Level::from_gravity(Batch::triad_at(&batch.accel, i))
                        .filter(|_| t.iter().all(|x| x.is_finite()))
                        .map(|level| VectorObservation {
                            h: level.levelled(t),
                            sin_ref,
                            cos_ref,
                        })
                }
                _ => None,
            };
            let x = Observation {
                t_s: batch.t_s[i],
                field_nt: r.field_nt[i],
                dip_rad: r.dip_deg[i].to_radians(),
                clean,
                vector,
            };
            let w = d.params.window;
            let ring = &mut d.ring[slot as usize * w..(slot as usize + 1) * w];
            let out = detector.step(&d.params, &x, ring, &mut d.scratch);
            if out.active {
                batch.flags[i] |= Flag::ANOMALY.0;
            }
            if let Some(delta) = out.correction_rad {
                let r = &mut batch.results;
                let delta = delta.to_degrees();
                r.azimuth_deg[i] = wrap_360(r.azimuth_deg[i] + delta);
                if r.heading_deg[i].is_finite() {
                    r.heading_deg[i] = wrap_360(r.heading_deg[i] + delta);
                }
                batch.flags[i] |= Flag::ANOMALY_CORRECTED.0;
            }
            let (channel, seq, t_s) = (batch.channel[i], batch.seq[i], batch.t_s[i]);
            let event = |kind, level, values: &[f64]| {
                Event::new(kind, level, channel, seq, t_s).with_values(values)
            };
            if let Some(v) = out.onset {
                batch.push_event(event(EventKind::AnomalyOnset, EventLevel::Warning, &v));
            }
            if let Some(v) = out.estimate {
                batch.push_event(event(EventKind::AnomalyEstimate, EventLevel::Info, &v));
            }
            if let Some(v) = out.cleared {
                batch.push_event(event(EventKind::AnomalyCleared, EventLevel::Info, &v));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use inclino_sdk::{ChannelContext, RawInput, SiteReference};

    fn site(channels: usize) -> SiteContext {
        SiteContext {
            reference: SiteReference {
                field_nt: Some(50_000.0),
                dip_deg: Some(66.0),
                ..Default::default()
            },
            channels: (0..channels)
                .map(|i| ChannelContext {
                    id: i as u32 + 1,
                    sensor_path: "test".into(),
                    sensor: Default::default(),
                    installation_azimuth_deg: None,
                    uncertainty: Default::default(),
                })
                .collect(),
            ..Default::default()
        }
    }

    fn refused(config: AnomalyConfig) -> &'static str {
        match AnomalyStage::build(config, &site(1)) {
            Err(BuildError::BadOption { key, .. }) => key,
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("accepted"),
        }
    }

    #[test]
    fn bad_values_name_their_key() {
        let d = AnomalyConfig::default;
        assert_eq!(
            refused(AnomalyConfig {
                cusum_h: -1.0,
                ..d()
            }),
            "cusum_h"
        );
        assert_eq!(
            refused(AnomalyConfig {
                cusum_k: f64::NAN,
                ..d()
            }),
            "cusum_k"
        );
        assert_eq!(
            refused(AnomalyConfig {
                end_samples: 0,
                ..d()
            }),
            "end_samples"
        );
        assert_eq!(
            refused(AnomalyConfig {
                estimate_window: 7,
                ..d()
            }),
            "estimate_window"
        );
        assert_eq!(
            refused(AnomalyConfig {
                reference_samples: 9,
                ..d()
            }),
            "reference_samples"
        );
        assert_eq!(
            refused(AnomalyConfig {
                reference: "wmm".into(),
                ..d()
            }),
            "reference"
        );
        assert_eq!(
            refused(AnomalyConfig {
                track_tau_s: -0.5,
                ..d()
            }),
            "track_tau_s"
        );
        assert!(AnomalyStage::build(d(), &site(3)).is_ok());
    }

    #[test]
    fn no_site_field_is_a_missing_input() {
        let mut s = site(1);
        s.reference.field_nt = None;
        assert!(matches!(
            AnomalyStage::build(AnomalyConfig::default(), &s),
            Err(BuildError::MissingInput { .. })
        ));
    }

    #[test]
    fn a_slot_outside_the_table_is_an_error() {
        let mut stage = AnomalyStage::build(AnomalyConfig::default(), &site(2)).unwrap();
        let mut batch = Batch::with_capacity(1);
        batch.push(&RawInput {
            slot: 5,
            channel: 6,
            seq: 0,
            t_s: 0.0,
            temp_c: f64::NAN,
            accel: [0.0, 0.0, 1.0],
            mag: [20_000.0, 0.0, 45_000.0],
            gyro: [f64::NAN; 3],
            flags: 0,
        });
        assert_eq!(
            stage.process(&mut batch),
            Err(StageError::UnknownSlot {
                stage: "anomaly",
                slot: 5
            })
        );
    }

    /// Samples of one channel, |T| and dip with noise, and from `anomaly_from` on a
    /// disturbance of 300 nT: (batch of them, with the orientation's results set).
    fn field_batch(from: u64, n: u64, anomaly_from: u64) -> Batch {
        let mut rng = inclino_sdk::rng::Rng::new(from + 1);
        let mut batch = Batch::with_capacity(n as usize);
        for k in from..from + n {
            batch.push(&RawInput {
                slot: 0,
                channel: 1,
                seq: k,
                t_s: k as f64,
                temp_c: f64::NAN,
                accel: [0.0, 0.0, 1.0],
                mag: [20_000.0, 0.0, 45_000.0],
                gyro: [f64::NAN; 3],
                flags: 0,
            });
            let i = batch.len() - 1;
            let disturbed = if k >= anomaly_from { 300.0 } else { 0.0 };
            batch.results.gravity[i] = 1.0;
            batch.results.field_nt[i] = 50_000.0 + disturbed + 2.0 * rng.normal();
            batch.results.dip_deg[i] = 66.0 + 0.001 * rng.normal();
        }
        batch
    }

    /// A stage built again with what the first one learned carries on as the first one
    /// would: the disturbance present when it starts is an anomaly, not its reference; a
    /// stage that learns afresh at that point takes the disturbance for normal.
    #[test]
    fn a_restored_reference_is_not_learned_again() {
        let config = || AnomalyConfig {
            reference_samples: 100,
            ..AnomalyConfig::default()
        };
        let mut first = AnomalyStage::build(config(), &site(1)).unwrap();
        first.process(&mut field_batch(0, 300, 250)).unwrap();
        let mut learned = Vec::new();
        first.learned(&mut learned);
        assert_eq!(learned.len(), 1);
        let line = &learned[0].1;
        let r = Reference::from_line(line).unwrap();
        assert!((r.field_nt - 50_000.0).abs() < 1.0, "{line}");
        assert_eq!(r.to_line(), *line, "the line reads back to the same bits");

        let mut restored = AnomalyStage::build(config(), &site(1)).unwrap();
        restored.restore(0, line).unwrap();
        let mut afresh = AnomalyStage::build(config(), &site(1)).unwrap();
        let anomalous = |stage: &mut Box<dyn Stage>| {
            let mut b = field_batch(300, 300, 250);
            stage.process(&mut b).unwrap();
            b.events
                .iter()
                .filter(|e| e.kind == inclino_sdk::EventKind::AnomalyOnset)
                .count()
        };
        assert_eq!(anomalous(&mut restored), 1, "the disturbance is found");
        assert_eq!(anomalous(&mut afresh), 0, "learned as normal");

        for bad in ["1 2 3", "1 2 3 0", "1 2 x 4", "1 2 3 4 5 6 7 8 9 NaN"] {
            assert!(restored.restore(0, bad).is_err(), "{bad}");
        }
        assert!(restored.restore(3, line).is_err());
    }
}
