//! The report's page: one self-contained HTML file (inline CSS and SVG, no script, no
//! external reference), printable (`@media print`: a page per channel group). The numbers
//! are also in `data-` attributes, in the archive's units, as `inclino query` writes them.

use std::fmt::Write;

use inclino_sdk::{AlarmLevel, FLAG_WORDS};

use super::svg::{self, LEVEL_CSS};
use super::{CHANGE, ChannelReport, Report, ReportError, TEMP};
use crate::results_archive::RESULT_F64;
use crate::results_archive::aggregate::utc;

const STYLE: &str = r#"
body { font-family: sans-serif; margin: 1.5em; color: #222; max-width: 960px; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.2em; border-bottom: 1px solid #bbb; margin-top: 1.6em; }
h3 { font-size: 1.05em; margin: 1em 0 0.3em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f0f0f0; }
td.l, th.l { text-align: left; }
.meta { color: #555; font-size: 0.9em; }
.level { display: inline-block; min-width: 4.5em; color: #fff; border-radius: 3px; padding: 0 4px; text-align: center; }
.channel { break-inside: avoid; page-break-inside: avoid; }
.channel svg { width: 100%; height: auto; }
.map svg { width: 520px; max-width: 100%; height: auto; }
details { font-size: 0.85em; }
@media print {
  body { margin: 0; max-width: none; }
  .group { break-before: page; page-break-before: always; }
  details { display: none; }
  a { color: inherit; text-decoration: none; }
}
"#;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn level_name(l: Option<u32>) -> &'static str {
    l.and_then(AlarmLevel::from_code)
        .map_or("-", AlarmLevel::name)
}

fn level_badge(l: Option<u32>) -> String {
    match l {
        Some(l @ 0..=3) => format!(
            "<span class=\"level\" style=\"background:{}\">{}</span>",
            LEVEL_CSS[l as usize],
            level_name(Some(l))
        ),
        _ => "-".into(),
    }
}

/// A number for people: 4 significant digits.
fn num(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        format!("{v:.3e}")
    } else {
        let digits = if a == 0.0 {
            0
        } else {
            (3 - a.log10().floor() as i32).max(0) as usize
        };
        format!("{v:.digits$}")
    }
}

/// A number as `inclino query` writes it (shortest form that reads back exactly).
fn exact(v: f64) -> String {
    format!("{v}")
}

pub fn page(r: &Report) -> Result<String, ReportError> {
    let mut h = String::new();
    head(&mut h, r);
    summary_table(&mut h, r);
    site_map(&mut h, r)?;
    episodes(&mut h, r);
    plots(&mut h, r)?;
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

/// The document head, the title and the period and archive the report covers.
fn head(h: &mut String, r: &Report) {
    let u = r.unit;
    let title = format!(
        "{} — {} to {}",
        r.site.as_deref().unwrap_or("results archive"),
        utc(r.from_s),
        utc(r.to_s)
    );
    let _ = write!(
        h,
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        esc(&title)
    );
    let _ = write!(
        h,
        "<h1>{}</h1>\n<p class=\"meta\" id=\"period\" data-from-s=\"{}\" data-to-s=\"{}\" data-every-s=\"{}\" data-unit=\"{}\">{} to {} (UTC), intervals of {} · archive {} ({} results read in {} file(s) of {} day folder(s)) · made by inclino {}</p>\n",
        esc(r.site.as_deref().unwrap_or("Results archive report")),
        exact(r.from_s),
        exact(r.to_s),
        exact(r.every_s),
        u.name(),
        utc(r.from_s),
        utc(r.to_s),
        esc(&r.every),
        esc(&r.archive.display().to_string()),
        r.rows_read,
        r.files,
        r.days,
        env!("CARGO_PKG_VERSION"),
    );
}

/// Every channel in one table: its change, level, availability and health.
fn summary_table(h: &mut String, r: &Report) {
    let u = r.unit;
    let _ = write!(
        h,
        "<h2>Channels</h2>\n<p class=\"meta\">Change since baseline (<code>tilt_change_deg</code>) in {unit}; levels: {legend}. Plots: {rule}.</p>\n<table id=\"summary\">\n<tr><th>channel</th><th class=\"l\">group</th><th>last change, {unit}</th><th>max change, {unit} (interval mean)</th><th>alert, {unit}</th><th>highest level</th><th>availability</th><th>health flagged</th><th>results</th><th>mean temp, C</th></tr>\n",
        unit = u.symbol(),
        legend = (0..4)
            .map(|l| level_badge(Some(l)))
            .collect::<Vec<_>>()
            .join(" "),
        rule = esc(&r.plot_rule),
    );
    for c in &r.channels {
        let flagged: u64 = c.buckets.iter().map(|(_, b)| b.flagged).sum();
        let (tn, ts) = c.buckets.iter().fold((0u64, 0.0), |(n, s), (_, b)| {
            (n + b.cells[1].n, s + b.cells[1].sum)
        });
        let id = if c.plotted {
            format!("<a href=\"#channel-{0}\">{0}</a>", c.id)
        } else {
            c.id.to_string()
        };
        let _ = writeln!(
            h,
            "<tr data-channel=\"{}\" data-rows=\"{}\" data-flagged=\"{}\" data-last-change-deg=\"{}\" data-max-change-deg=\"{}\" data-level=\"{}\" data-availability=\"{}\"><td>{id}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.1} %</td><td>{:.2} %</td><td>{}</td><td>{}</td></tr>",
            c.id,
            c.totals.rows,
            flagged,
            exact(c.last_change_deg),
            exact(c.max_change_deg),
            level_name(c.max_level),
            exact(c.availability),
            esc(c.group.as_deref().unwrap_or("")),
            num(u.from_deg(c.last_change_deg)),
            num(u.from_deg(c.max_change_deg)),
            c.thresholds_deg[0].map_or("-".into(), |t| num(u.from_deg(t))),
            level_badge(c.max_level),
            100.0 * c.availability,
            100.0 * flagged as f64 / c.totals.rows.max(1) as f64,
            c.totals.rows,
            num(ts / tn as f64),
        );
    }
    h.push_str("</table>\n");
}

/// The site map coloured by level, or how to get one.
fn site_map(h: &mut String, r: &Report) -> Result<(), ReportError> {
    h.push_str("<h2>Site map</h2>\n");
    match svg::site_map(r)? {
        Some(map) => {
            let _ = writeln!(
                h,
                "<div class=\"map\">{map}</div>\n<p class=\"meta\">Colour: the channel's highest level in the period; below alert, light green from half the alert threshold.</p>"
            );
        }
        None => h.push_str(
            "<p class=\"meta\">No channel has a position: give <code>[[channels]] position_m = [x, y, z]</code> (metres, x north, y east, z down) in the site file and <code>--config</code>.</p>\n",
        ),
    }
    Ok(())
}

/// The alarm episodes of the period with their acknowledgements.
fn episodes(h: &mut String, r: &Report) {
    let _ = writeln!(
        h,
        "<h2>Alarm episodes</h2>\n<table id=\"episodes\">\n<tr><th>channel</th><th class=\"l\">rule</th><th>raised</th><th>cleared</th><th>peak level</th><th>peak value</th><th class=\"l\">acknowledged</th></tr>"
    );
    if r.episodes.is_empty() {
        h.push_str("<tr><td colspan=\"7\" class=\"l\">none in the period</td></tr>\n");
    }
    for e in &r.episodes {
        let acks: Vec<String> = e
            .acks
            .iter()
            .map(|a| {
                format!(
                    "<span data-ack=\"{}\">#{} {} at {}{}{}</span>",
                    a.number,
                    a.number,
                    a.level.map_or("", AlarmLevel::name),
                    utc(a.t_s),
                    a.by.as_deref()
                        .map_or(String::new(), |b| format!(" by {}", esc(b))),
                    a.note
                        .as_deref()
                        .map_or(String::new(), |n| format!(": {}", esc(n)))
                )
            })
            .collect();
        let _ = writeln!(
            h,
            "<tr data-channel=\"{}\" data-quantity=\"{}\" data-start-s=\"{}\" data-end-s=\"{}\" data-peak-level=\"{}\"><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{} {}</td><td class=\"l\">{}</td></tr>",
            e.channel,
            e.quantity.map_or("?", |q| q.name()),
            e.start_s.map_or(String::new(), exact),
            e.end_s.map_or(String::new(), exact),
            e.peak_level,
            e.channel,
            e.quantity.map_or("?", |q| q.name()),
            e.start_s.map_or("before the period".into(), utc),
            e.end_s.map_or("still raised".into(), utc),
            level_badge(Some(e.peak_level)),
            num(e.peak_value),
            e.unit.map_or("", |u| u.symbol()),
            if acks.is_empty() {
                "not acknowledged".into()
            } else {
                acks.join("<br>")
            },
        );
    }
    h.push_str("</table>\n");
}

/// Each plotted channel's section, by group.
fn plots(h: &mut String, r: &Report) -> Result<(), ReportError> {
    let mut groups: Vec<Option<&str>> = r
        .channels
        .iter()
        .filter(|c| c.plotted)
        .map(|c| c.group.as_deref())
        .collect();
    groups.sort();
    groups.dedup();
    for g in groups {
        let _ = writeln!(
            h,
            "<section class=\"group\">\n<h2>{}</h2>",
            esc(g.map_or("Channels", |g| g))
        );
        for c in r
            .channels
            .iter()
            .filter(|c| c.plotted && c.group.as_deref() == g)
        {
            channel(h, r, c)?;
        }
        h.push_str("</section>\n");
    }
    Ok(())
}

fn channel(h: &mut String, r: &Report, c: &ChannelReport) -> Result<(), ReportError> {
    let mut flags: Vec<String> = FLAG_WORDS
        .iter()
        .filter_map(|(f, word, _)| {
            let bit = f.0.trailing_zeros() as usize;
            let n = c.totals.flag_bits[bit];
            (n > 0)
                .then(|| format!("<span data-flag=\"{word}\" data-count=\"{n}\">{word} {n}</span>"))
        })
        .collect();
    if flags.is_empty() {
        flags.push("none".into());
    }
    let _ = writeln!(
        h,
        "<article class=\"channel\" id=\"channel-{id}\">\n<h3>Channel {id} · highest level {} · last change {} {} · availability {:.1} %</h3>\n<p class=\"meta\">Sample interval {} s (the median of its first intervals) · health flags: {}</p>",
        level_badge(c.max_level),
        num(r.unit.from_deg(c.last_change_deg)),
        r.unit.symbol(),
        100.0 * c.availability,
        c.totals.sample_interval_s().map_or("-".into(), num),
        flags.join(", "),
        id = c.id,
    );
    h.push_str(&svg::channel(r, c)?);
    let _ = writeln!(
        h,
        "\n<details><summary>the intervals' numbers ({} in the archive's units, as <code>inclino query --every {}</code>)</summary>\n<table class=\"intervals\" data-channel=\"{}\">\n<tr><th>start</th><th class=\"l\">column</th><th>count</th><th>mean</th><th>min</th><th>max</th></tr>",
        c.buckets.len(),
        esc(&r.every),
        c.id
    );
    for (k, b) in &c.buckets {
        let start = *k as f64 * r.every_s;
        for (cell, col) in b.cells.iter().zip([CHANGE, TEMP]) {
            if cell.n == 0 {
                continue;
            }
            let mean = cell.sum / cell.n as f64;
            let _ = writeln!(
                h,
                "<tr data-start-s=\"{}\" data-column=\"{}\" data-count=\"{}\" data-mean=\"{}\" data-min=\"{}\" data-max=\"{}\"><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                exact(start),
                RESULT_F64[col],
                cell.n,
                exact(mean),
                exact(cell.min),
                exact(cell.max),
                utc(start),
                RESULT_F64[col],
                cell.n,
                num(mean),
                num(cell.min),
                num(cell.max),
            );
        }
    }
    h.push_str("</table>\n</details>\n</article>\n");
    Ok(())
}
