//! The events CSV (`inclino subscribe --events`, `inclino process --events`): one row an
//! event, `t_s,seq,channel,kind,level,v1,...,v6`; `kind` by name (docs/interfaces.md,
//! "Event kinds", and `plugins/sdk/src/event.rs` for what each `v` holds),
//! `level` 1 info, 2 warning, 3 error; an unused or non-finite value is an empty cell.

use std::fmt::Write;

use inclino_sdk::EventKind;

pub const HEADER: &str = "t_s,seq,channel,kind,level,v1,v2,v3,v4,v5,v6\n";

/// Appends one event's row.
pub fn push_row(
    out: &mut String,
    t_s: f64,
    seq: u64,
    channel: u32,
    kind: u32,
    level: u32,
    values: &[f64; 6],
) {
    let name = EventKind::from_u32(kind).map_or("unknown", |k| k.name());
    let _ = write!(out, "{t_s},{seq},{channel},{name},{level}");
    for v in values {
        out.push(',');
        if v.is_finite() {
            let _ = write!(out, "{v}");
        }
    }
    out.push('\n');
}
