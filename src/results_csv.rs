//! The results CSV (docs/interfaces.md). Numbers are printed in Rust's shortest form that
//! reads back to the same f64, so no digit the computation holds is lost; a quantity that
//! cannot be computed is an empty cell.

use std::fmt::Write as _;
use std::io::Write;

use inclino_sdk::flags::write_flag_words;
use inclino_sdk::model::tilt_mm_per_m;
use inclino_sdk::{AlarmLevel, AlarmUnit, Batch};

/// Which optional columns follow `flags`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ResultColumns {
    /// `true_azimuth_deg`: when the site declination is known.
    pub true_azimuth: bool,
    /// `gyro_azimuth_deg`: when the input has gyro columns.
    pub gyro_azimuth: bool,
    /// `zenith_sd_deg,azimuth_sd_deg,sighting_sd_deg` after `tilt2_mm_per_m`: when the
    /// pipeline has an uncertainty stage.
    pub uncertainty: bool,
    /// The change since baseline and the alarm level (`MOVEMENT_HEADER`) at the end:
    /// when the pipeline has a `movement` stage.
    pub movement: bool,
}

/// The movement columns, in the order they follow the others.
pub(crate) const MOVEMENT_HEADER: &str = ",tilt1_change_deg,tilt2_change_deg,tilt_change_deg,tilt_change_arcsec,tilt_change_mm_per_m,tilt_change_direction_deg,tilt_change_rate_mm_per_m_per_day,displacement_mm,alarm_level";

impl ResultColumns {
    /// The header row, without the newline.
    pub fn header(&self) -> String {
        let mut h = String::from(
            "channel,t_s,zenith_deg,azimuth_deg,sighting_deg,heading_deg,tilt1_deg,tilt2_deg,gravity,field_nt,dip_deg,flags",
        );
        if self.true_azimuth {
            h.push_str(",true_azimuth_deg");
        }
        if self.gyro_azimuth {
            h.push_str(",gyro_azimuth_deg");
        }
        h.push_str(",tilt1_mm_per_m,tilt2_mm_per_m");
        if self.uncertainty {
            h.push_str(",zenith_sd_deg,azimuth_sd_deg,sighting_sd_deg");
        }
        if self.movement {
            h.push_str(MOVEMENT_HEADER);
        }
        h
    }
}

fn number(out: &mut String, v: f64) {
    out.push(',');
    if v.is_finite() {
        write_full_precision(out, v);
    }
}

/// Significant digits every number carries at least (docs/interfaces.md).
pub(crate) const MIN_SIGNIFICANT_DIGITS: usize = 9;

/// Appends `v` so that it reads back as the same f64 and shows at least
/// `MIN_SIGNIFICANT_DIGITS` significant digits: Rust's shortest round-trip form, with
/// trailing zeros added where that form is shorter (`92.5` is written `92.5000000`).
pub(crate) fn write_full_precision(out: &mut String, v: f64) {
    let start = out.len();
    let _ = write!(out, "{v}");
    let text = &out[start..];
    let digits: Vec<u8> = text.bytes().filter(u8::is_ascii_digit).collect();
    let significant = match digits.iter().position(|d| *d != b'0') {
        Some(first) => digits.len() - first,
        // Zero: one significant digit, the zero itself.
        None => 1,
    };
    if significant < MIN_SIGNIFICANT_DIGITS {
        if !text.contains('.') {
            out.push('.');
        }
        for _ in significant..MIN_SIGNIFICANT_DIGITS {
            out.push('0');
        }
    }
}

/// Appends the rows of `batch` to `out`.
pub fn format_batch(batch: &Batch, columns: ResultColumns, out: &mut String) {
    format_batch_carrying(batch, columns, &[], out);
}

/// `format_batch`, each row ending with `carried[i]` (a raw file's `x_` cells, each after
/// a comma) where given.
pub(crate) fn format_batch_carrying(
    batch: &Batch,
    columns: ResultColumns,
    carried: &[String],
    out: &mut String,
) {
    let r = &batch.results;
    for i in 0..batch.len() {
        let _ = write!(out, "{}", batch.channel[i]);
        number(out, batch.t_s[i]);
        for col in [
            &r.zenith_deg,
            &r.azimuth_deg,
            &r.sighting_deg,
            &r.heading_deg,
            &r.tilt1_deg,
            &r.tilt2_deg,
            &r.gravity,
            &r.field_nt,
            &r.dip_deg,
        ] {
            number(out, col[i]);
        }
        out.push(',');
        write_flag_words(batch.flags[i], out);
        if columns.true_azimuth {
            number(out, r.true_azimuth_deg[i]);
        }
        if columns.gyro_azimuth {
            number(out, r.gyro_azimuth_deg[i]);
        }
        number(out, tilt_mm_per_m(r.tilt1_deg[i].to_radians()));
        number(out, tilt_mm_per_m(r.tilt2_deg[i].to_radians()));
        if columns.uncertainty {
            number(out, r.zenith_sd_deg[i]);
            number(out, r.azimuth_sd_deg[i]);
            number(out, r.sighting_sd_deg[i]);
        }
        if columns.movement {
            number(out, r.tilt1_change_deg[i]);
            number(out, r.tilt2_change_deg[i]);
            number(out, r.tilt_change_deg[i]);
            number(out, AlarmUnit::Arcsec.from_deg(r.tilt_change_deg[i]));
            number(out, AlarmUnit::MmPerM.from_deg(r.tilt_change_deg[i]));
            number(out, r.tilt_change_direction_deg[i]);
            number(
                out,
                AlarmUnit::MmPerMPerDay.from_deg(r.tilt_change_rate_deg_per_day[i]),
            );
            number(out, r.displacement_mm[i]);
            out.push(',');
            if let Some(level) = AlarmLevel::from_value(r.alarm_level[i]) {
                out.push_str(level.name());
            }
        }
        if let Some(cells) = carried.get(i) {
            out.push_str(cells);
        }
        out.push('\n');
    }
}

/// Writes batches as CSV rows.
pub struct ResultsWriter<W: Write> {
    out: W,
    columns: ResultColumns,
    text: String,
}

impl<W: Write> ResultsWriter<W> {
    pub fn new(out: W, columns: ResultColumns) -> std::io::Result<Self> {
        Self::carrying(out, columns, &[])
    }

    /// A writer whose header ends with `carried` (a raw file's `x_` columns); rows get their
    /// cells through `write_batch_carrying`.
    pub(crate) fn carrying(
        mut out: W,
        columns: ResultColumns,
        carried: &[&str],
    ) -> std::io::Result<Self> {
        let mut header = columns.header();
        for name in carried {
            header.push(',');
            header.push_str(name);
        }
        writeln!(out, "{header}")?;
        Ok(Self {
            out,
            columns,
            text: String::with_capacity(1 << 20),
        })
    }

    pub fn write_batch(&mut self, batch: &Batch) -> std::io::Result<()> {
        self.write_batch_carrying(batch, &[])
    }

    /// Writes the rows of `batch`, row `i` ending with `carried[i]`.
    pub(crate) fn write_batch_carrying(
        &mut self,
        batch: &Batch,
        carried: &[String],
    ) -> std::io::Result<()> {
        self.text.clear();
        format_batch_carrying(batch, self.columns, carried, &mut self.text);
        self.out.write_all(self.text.as_bytes())
    }

    pub fn into_inner(self) -> W {
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full(v: f64) -> String {
        let mut s = String::new();
        write_full_precision(&mut s, v);
        s
    }

    #[test]
    fn at_least_nine_significant_digits_and_exact() {
        assert_eq!(full(92.5), "92.5000000");
        assert_eq!(full(0.1), "0.100000000");
        assert_eq!(full(1e-7), "0.000000100000000");
        assert_eq!(full(0.0), "0.00000000");
        assert_eq!(full(-0.0), "-0.00000000");
        assert_eq!(full(360.0), "360.000000");
        assert_eq!(full(51059.95703125), "51059.95703125");
        assert_eq!(full(1797193349.7383163), "1797193349.7383163");
        let mut x = 0.123_456_789_012_345_f64;
        for _ in 0..2000 {
            x = (x * 7919.0 + 0.5).fract() * 10f64.powi((x * 12.0) as i32 - 6);
            let s = full(x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
            let sig = s
                .trim_start_matches(['-', '0', '.'])
                .bytes()
                .filter(u8::is_ascii_digit)
                .count();
            assert!(sig >= MIN_SIGNIFICANT_DIGITS || s.contains('e'), "{s}");
        }
    }
}
