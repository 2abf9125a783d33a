//! The report's plots as inline SVG (plotters' SVG backend, no fonts needed: text is SVG
//! text).

use plotters::prelude::*;

use super::{ChannelReport, Report, ReportError};
use crate::results_archive::aggregate::utc;

/// The colours of the levels alert, alarm, action.
pub const LEVEL_COLOURS: [RGBColor; 3] = [
    RGBColor(230, 160, 0),
    RGBColor(215, 40, 30),
    RGBColor(130, 30, 160),
];
pub const LEVEL_CSS: [&str; 4] = ["#2e8b57", "#e6a000", "#d7281e", "#821ea0"];

fn plot_err(what: &str) -> impl Fn(String) -> ReportError + '_ {
    move |reason| ReportError::Plot {
        what: what.to_string(),
        reason,
    }
}

/// A time axis label: the date, with the time of day when the period is short.
fn time_label(r: &Report, t: f64) -> String {
    let s = utc(t);
    if r.to_s - r.from_s <= 3.0 * 86_400.0 {
        format!("{} {}", &s[5..10], &s[11..16])
    } else {
        s[..10].to_string()
    }
}

/// Runs of consecutive intervals (a missing interval breaks the line).
fn runs(points: Vec<(i64, f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut last = None;
    for (k, x, y) in points {
        if !y.is_finite() {
            last = None;
            continue;
        }
        if last != Some(k - 1) || out.is_empty() {
            out.push(Vec::new());
        }
        out.last_mut().unwrap().push((x, y));
        last = Some(k);
    }
    out
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-9 + hi.abs() * 1e-6);
    (lo - pad, hi + pad)
}

/// A channel's three panels: change since baseline (mean, min and max of each interval)
/// with its alarm thresholds, temperature, and availability with the flagged share.
pub fn channel(r: &Report, c: &ChannelReport) -> Result<String, ReportError> {
    let what = format!("channel {}", c.id);
    let e = plot_err(&what);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let panels = root.split_by_breakpoints::<i32, i32, _, _>([], [190, 310]);
        change_panel(&panels[0], r, c, &what)?;
        temperature_panel(&panels[1], r, c, &what)?;
        availability_panel(&panels[2], r, c, &what)?;
        root.present().map_err(|x| e(x.to_string()))?;
    }
    Ok(svg)
}

/// One panel of a channel's plot.
type Panel<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The change since baseline: each interval's mean, min and max, with the alarm
/// thresholds near it.
fn change_panel(
    area: &Panel<'_>,
    r: &Report,
    c: &ChannelReport,
    what: &str,
) -> Result<(), ReportError> {
    let e = plot_err(what);
    let unit = r.unit;
    let mid = |k: i64| (k as f64 + 0.5) * r.every_s;
    let (x0, x1) = (r.from_s, r.to_s);
    let label = |x: &f64| time_label(r, *x);
    let conv = |v: f64| unit.from_deg(v);
    let change = |f: &dyn Fn(&crate::results_archive::aggregate::Cell) -> f64| {
        runs(
            c.buckets
                .iter()
                .filter(|(_, b)| b.cells[0].n > 0)
                .map(|(k, b)| (*k, mid(*k), conv(f(&b.cells[0]))))
                .collect(),
        )
    };
    let thresholds: Vec<(usize, f64)> = c
        .thresholds_deg
        .iter()
        .enumerate()
        .filter_map(|(i, t)| t.map(|t| (i, conv(t))))
        .collect();
    let (mut lo, mut hi) = span(
        c.buckets
            .iter()
            .filter(|(_, b)| b.cells[0].n > 0)
            .flat_map(|(_, b)| [conv(b.cells[0].min), conv(b.cells[0].max)]),
    );
    // The alert line always shows; higher ones when the change comes near them.
    for (i, t) in &thresholds {
        if *i == 0 || *t < hi * 1.5 {
            lo = lo.min(*t - (hi - lo) * 0.05);
            hi = hi.max(*t + (hi - lo) * 0.05);
        }
    }
    let mut ch = ChartBuilder::on(area)
        .margin(6)
        .caption(
            format!("change since baseline, {}", unit.symbol()),
            ("sans-serif", 15),
        )
        .x_label_area_size(18)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, lo..hi)
        .map_err(|x| e(x.to_string()))?;
    ch.configure_mesh()
        .x_labels(6)
        .y_labels(5)
        .x_label_formatter(&label)
        .light_line_style(WHITE)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for (i, t) in &thresholds {
        if *t >= lo && *t <= hi {
            ch.draw_series(std::iter::once(PathElement::new(
                vec![(x0, *t), (x1, *t)],
                LEVEL_COLOURS[*i].stroke_width(2),
            )))
            .map_err(|x| e(x.to_string()))?;
        }
    }
    let grey = RGBColor(150, 170, 200);
    type CellFn = dyn Fn(&crate::results_archive::aggregate::Cell) -> f64;
    let min: &CellFn = &|c| c.min;
    let max: &CellFn = &|c| c.max;
    for f in [min, max] {
        for run in change(f) {
            ch.draw_series(LineSeries::new(run, grey.stroke_width(1)))
                .map_err(|x| e(x.to_string()))?;
        }
    }
    for run in change(&|c| c.sum / c.n as f64) {
        ch.draw_series(LineSeries::new(run, BLUE.stroke_width(2)))
            .map_err(|x| e(x.to_string()))?;
    }
    Ok(())
}

/// Each interval's mean temperature.
fn temperature_panel(
    area: &Panel<'_>,
    r: &Report,
    c: &ChannelReport,
    what: &str,
) -> Result<(), ReportError> {
    let e = plot_err(what);
    let mid = |k: i64| (k as f64 + 0.5) * r.every_s;
    let (x0, x1) = (r.from_s, r.to_s);
    let label = |x: &f64| time_label(r, *x);
    let temps: Vec<(i64, f64, f64)> = c
        .buckets
        .iter()
        .filter(|(_, b)| b.cells[1].n > 0)
        .map(|(k, b)| (*k, mid(*k), b.cells[1].sum / b.cells[1].n as f64))
        .collect();
    let (lo, hi) = span(temps.iter().map(|p| p.2));
    let mut ch = ChartBuilder::on(area)
        .margin(6)
        .caption("temperature, C", ("sans-serif", 13))
        .x_label_area_size(18)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, lo..hi)
        .map_err(|x| e(x.to_string()))?;
    ch.configure_mesh()
        .x_labels(6)
        .y_labels(3)
        .x_label_formatter(&label)
        .light_line_style(WHITE)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    for run in runs(temps) {
        ch.draw_series(LineSeries::new(run, RGBColor(200, 90, 20).stroke_width(2)))
            .map_err(|x| e(x.to_string()))?;
    }
    Ok(())
}

/// Availability (bars: share of expected results, red: none) and the flagged share.
fn availability_panel(
    area: &Panel<'_>,
    r: &Report,
    c: &ChannelReport,
    what: &str,
) -> Result<(), ReportError> {
    let e = plot_err(what);
    let mid = |k: i64| (k as f64 + 0.5) * r.every_s;
    let (x0, x1) = (r.from_s, r.to_s);
    let label = |x: &f64| time_label(r, *x);
    let mut ch = ChartBuilder::on(area)
        .margin(6)
        .caption(
            "availability (bars: share of expected results, red: none) and health (red line: share with a sensor-health flag)",
            ("sans-serif", 13),
        )
        .x_label_area_size(18)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, 0.0..1.05)
        .map_err(|x| e(x.to_string()))?;
    ch.configure_mesh()
        .x_labels(6)
        .y_labels(3)
        .x_label_formatter(&label)
        .light_line_style(WHITE)
        .draw()
        .map_err(|x| e(x.to_string()))?;
    // Intervals of the period without a result are gaps: drawn red at the bottom.
    let first = (r.from_s / r.every_s).floor() as i64;
    let last = ((r.to_s / r.every_s).ceil() as i64 - 1).max(first);
    let mut have = c.buckets.iter().peekable();
    let mut bars = Vec::new();
    for k in first..=last {
        let a = (k as f64 * r.every_s).max(x0);
        let b = ((k + 1) as f64 * r.every_s).min(x1);
        while have.peek().is_some_and(|(kk, _)| *kk < k) {
            have.next();
        }
        match have.peek() {
            Some((kk, bucket)) if *kk == k => {
                let share = c.bucket_availability(r, k, bucket);
                let colour = if share >= 0.99 {
                    RGBColor(120, 170, 120)
                } else {
                    RGBColor(230, 160, 0)
                };
                bars.push(Rectangle::new([(a, 0.0), (b, share)], colour.filled()));
            }
            _ => bars.push(Rectangle::new([(a, 0.0), (b, 0.04)], RED.filled())),
        }
    }
    ch.draw_series(bars).map_err(|x| e(x.to_string()))?;
    let flagged: Vec<(i64, f64, f64)> = c
        .buckets
        .iter()
        .map(|(k, b)| (*k, mid(*k), b.flagged as f64 / b.rows.max(1) as f64))
        .collect();
    for run in runs(flagged) {
        ch.draw_series(LineSeries::new(run, RED.stroke_width(1)))
            .map_err(|x| e(x.to_string()))?;
    }
    Ok(())
}

/// The level colour of a channel on the map: its highest level in the period, else by
/// its change against its alert threshold (green below half of it, amber above).
pub fn map_colour(c: &ChannelReport) -> &'static str {
    match c.max_level {
        Some(l @ 1..=3) => LEVEL_CSS[l as usize],
        _ => match c.thresholds_deg[0] {
            Some(t) if c.max_change_deg.abs() >= 0.5 * t => "#9acd32",
            _ => LEVEL_CSS[0],
        },
    }
}

/// The site map: channels at `position_m` (east to the right, north up), coloured by
/// change; `None` when no channel has a position.
pub fn site_map(r: &Report) -> Result<Option<String>, ReportError> {
    let placed: Vec<&ChannelReport> = r
        .channels
        .iter()
        .filter(|c| c.position_m.is_some())
        .collect();
    if placed.is_empty() {
        return Ok(None);
    }
    let e = plot_err("the site map");
    let east = |c: &ChannelReport| c.position_m.unwrap()[1];
    let north = |c: &ChannelReport| c.position_m.unwrap()[0];
    let (mut x0, mut x1) = span(placed.iter().map(|c| east(c)));
    let (mut y0, mut y1) = span(placed.iter().map(|c| north(c)));
    // Equal scales on both axes, and some room around single points.
    let half = ((x1 - x0).max(y1 - y0) / 2.0).max(1.0) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    (x0, x1, y0, y1) = (cx - half, cx + half, cy - half, cy + half);
    let size = if placed.len() > 100 { 3 } else { 7 };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (520, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
        let mut ch = ChartBuilder::on(&root)
            .margin(10)
            .caption("site map (x north, y east, m)", ("sans-serif", 15))
            .x_label_area_size(26)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(x.to_string()))?;
        ch.configure_mesh()
            .x_desc("east, m")
            .y_desc("north, m")
            .light_line_style(WHITE)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        for c in &placed {
            let col = hex(map_colour(c));
            ch.draw_series(std::iter::once(Circle::new(
                (east(c), north(c)),
                size,
                col.filled(),
            )))
            .map_err(|x| e(x.to_string()))?;
            if placed.len() <= 60 {
                ch.draw_series(std::iter::once(Text::new(
                    format!("{}", c.id),
                    (east(c) + half * 0.03, north(c) + half * 0.03),
                    ("sans-serif", 13).into_font().color(&BLACK),
                )))
                .map_err(|x| e(x.to_string()))?;
            }
        }
        root.present().map_err(|x| e(x.to_string()))?;
    }
    Ok(Some(svg))
}

fn hex(s: &str) -> RGBColor {
    let v = |i: usize| u8::from_str_radix(&s[i..i + 2], 16).unwrap_or(0);
    RGBColor(v(1), v(3), v(5))
}
