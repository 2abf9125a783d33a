//! The layout sent with the recording. Overview first (the structure in 3D, the tilt
//! change of every channel, the event log), then one view per quantity with every channel
//! in it, the health of the data and of the sink, and a detail tab per chosen channel.
//! Views hold many channels each, so the layout is the same size for 5 channels or 5000.

use rerun::SeriesLines;
use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    BarChartView, Blueprint, ContainerLike, Grid, Horizontal, Spatial3DView, Tabs,
    TextDocumentView, TextLogView, TimeSeriesView, Vertical,
};
use rerun::blueprint::{BlueprintPanel, SelectionPanel, TimePanel};

use crate::layout::{self, QUANTITIES};
use crate::monitor::Watch;

/// The blueprint for a site with `channels` (in slot order); `detail` are the channels
/// that get their own tab.
pub fn blueprint(site: &str, channels: &[u32], detail: &[u32]) -> Blueprint {
    let overview = Horizontal::new([
        Spatial3DView::new(format!("{site}: structure (colour: tilt change)"))
            .with_origin(layout::STRUCTURE)
            .into(),
        ContainerLike::from(
            Vertical::new([
                TimeSeriesView::new("tilt change since start, every channel, deg")
                    .with_origin(format!("series/{}", layout::TILT_CHANGE))
                    .into(),
                BarChartView::new("tilt change now, by channel (site order), deg")
                    .with_origin(layout::TILT_BARS)
                    .into(),
                TextLogView::new("events")
                    .with_origin(layout::EVENTS)
                    .into(),
            ])
            .with_row_shares([0.4, 0.25, 0.35]),
        ),
    ])
    .with_column_shares([0.55, 0.45])
    .with_name("overview");
    let mut tabs: Vec<ContainerLike> =
        vec![overview.into(), all_tab().into(), health_tab(None).into()];
    for id in detail {
        tabs.push(detail_tab(*id, channels, None).into());
    }
    finish(tabs)
}

/// The blueprint of a monitoring site (docs/rerun-monitoring.md): the overview leads with
/// state (the structure coloured by alarm state, the table of the channels nearest their
/// thresholds, the smoothed change of those with the thresholds, the count per state,
/// the alarm log); per-channel lines only in a tab per `[[channels]] group` and in the
/// detail tabs, each with its rules' thresholds beside the change.
pub fn monitoring_blueprint(
    site: &str,
    channels: &[u32],
    detail: &[u32],
    watch: &Watch,
) -> Blueprint {
    let unit = watch.unit.symbol();
    let overview = Horizontal::new([
        Spatial3DView::new(format!(
            "{site}: structure by alarm state (green normal, yellow alert, orange alarm, red action, grey no data)"
        ))
        .with_origin(layout::STRUCTURE)
        .into(),
        ContainerLike::from(
            Vertical::new([
                TextDocumentView::new("state: the channels nearest their thresholds")
                    .with_origin(layout::STATE_TABLE)
                    .into(),
                TimeSeriesView::new(format!(
                    "smoothed tilt change since baseline of the channels near their thresholds, {unit}"
                ))
                .with_origin("/")
                .with_contents([format!("{}/**", layout::NEAREST), format!("{}/**", layout::THRESHOLDS)])
                .into(),
                ContainerLike::from(
                    Horizontal::new([
                        TimeSeriesView::new("channels per state")
                            .with_origin(layout::LEVEL_COUNTS)
                            .into(),
                        TextLogView::new("alarm events")
                            .with_origin(layout::ALARMS)
                            .into(),
                    ])
                    .with_column_shares([0.35, 0.65]),
                ),
            ])
            .with_row_shares([0.5, 0.3, 0.2]),
        ),
    ])
    .with_column_shares([0.42, 0.58])
    .with_name("overview");
    let mut tabs: Vec<ContainerLike> = vec![overview.into()];
    for (group, slots) in watch.groups() {
        let ids: Vec<u32> = slots.iter().map(|s| channels[*s]).collect();
        let mask: Vec<bool> = (0..channels.len()).map(|s| slots.contains(&s)).collect();
        let change = change_view(
            format!("group {group}: tilt change since baseline, {unit}, every channel of it"),
            watch,
            &slots,
            &mask,
        );
        let log = TextLogView::new(format!("group {group}: alarm events"))
            .with_origin("/")
            .with_contents(ids.iter().map(|id| format!("{}/ch{id}", layout::ALARMS)));
        tabs.push(
            Vertical::new([change.into(), log.into()])
                .with_row_shares([0.7, 0.3])
                .with_name(format!("group {group}"))
                .into(),
        );
    }
    tabs.push(all_tab().into());
    tabs.push(
        health_tab(Some(
            TextLogView::new("events, every channel").with_origin(layout::EVENTS),
        ))
        .into(),
    );
    for id in detail {
        let Some(slot) = channels.iter().position(|c| c == id) else {
            continue;
        };
        let mask: Vec<bool> = channels.iter().map(|c| c == id).collect();
        let change = change_view(
            format!("ch {id}: tilt change since baseline, {unit}, with its thresholds"),
            watch,
            &[slot],
            &mask,
        );
        tabs.push(detail_tab(*id, channels, Some(change)).into());
    }
    // The tabs are the way round a large site: the blueprint tree and the streams list
    // are folded away (a click opens them), so the state gets the room; the time panel
    // keeps its one-line time control.
    finish(tabs)
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(
            TimePanel::new()
                .with_timeline(crate::sink::TIMELINE)
                .with_state(PanelState::Collapsed),
        )
}

/// The change since baseline of the channels of `mask`, with the thresholds of the tilt
/// rules that cover `slots`.
fn change_view(title: String, watch: &Watch, slots: &[usize], mask: &[bool]) -> TimeSeriesView {
    let path = layout::change_path(watch.unit);
    let thresholds = watch
        .tilt_rules_of(slots)
        .into_iter()
        .map(|r| format!("{}/line{}/**", layout::THRESHOLDS, watch.rules[r].line));
    TimeSeriesView::new(title)
        .with_origin("/")
        .with_contents([path.clone()].into_iter().chain(thresholds))
        .with_override(
            path.as_str(),
            &SeriesLines::new().with_visible_series(mask.iter().copied()),
        )
}

fn all_tab() -> Grid {
    let mut all = Vec::new();
    for q in QUANTITIES {
        all.push(
            TimeSeriesView::new(format!("{}, every channel", q.title))
                .with_origin(format!("series/{}", q.path))
                .into(),
        );
    }
    all.push(
        TimeSeriesView::new("flag bits, every channel")
            .with_origin(format!("series/{}", layout::FLAGS))
            .into(),
    );
    Grid::new(all)
        .with_grid_columns(3)
        .with_name("all channels")
}

fn health_tab(events: Option<TextLogView>) -> Grid {
    let mut views: Vec<ContainerLike> = vec![
        TimeSeriesView::new("channels flagged, by flag")
            .with_origin(layout::FLAG_COUNTS)
            .into(),
        TimeSeriesView::new("sink: samples received, missed, decimated")
            .with_origin(layout::SINK)
            .with_contents(["$origin/**", "- $origin/log"])
            .into(),
        TextLogView::new("sink log")
            .with_origin(layout::SINK_LOG)
            .into(),
    ];
    views.extend(events.map(ContainerLike::from));
    Grid::new(views).with_grid_columns(3).with_name("health")
}

/// Every quantity of one channel alone, its tilt change, flags and events (and `extra`).
fn detail_tab(id: u32, channels: &[u32], extra: Option<TimeSeriesView>) -> Grid {
    // The channel's instance alone is visible in each view of this tab.
    let mask: Vec<bool> = channels.iter().map(|c| *c == id).collect();
    let only = |view: TimeSeriesView, paths: &[String]| {
        paths.iter().fold(view, |v, p| {
            v.with_override(
                p.as_str(),
                &SeriesLines::new().with_visible_series(mask.iter().copied()),
            )
        })
    };
    let mut views: Vec<ContainerLike> = Vec::new();
    views.extend(extra.map(ContainerLike::from));
    for q in QUANTITIES {
        let paths = [
            layout::series_path(q.path),
            layout::envelope_path(q.path, "min"),
            layout::envelope_path(q.path, "max"),
        ];
        let view = TimeSeriesView::new(format!("ch {id}: {} (with min/max)", q.title))
            .with_origin("/")
            .with_contents(paths.iter().cloned());
        views.push(only(view, &paths).into());
    }
    for (path, title) in [
        (layout::TILT_CHANGE, "tilt change, deg"),
        (layout::FLAGS, "flag bits"),
    ] {
        let paths = [layout::series_path(path)];
        let view = TimeSeriesView::new(format!("ch {id}: {title}"))
            .with_origin(paths[0].as_str())
            .with_contents(["$origin"]);
        views.push(only(view, &paths).into());
    }
    views.push(
        TextLogView::new(format!("ch {id}: events"))
            .with_origin(format!("{}/ch{id}", layout::EVENTS))
            .into(),
    );
    Grid::new(views)
        .with_grid_columns(4)
        .with_name(format!("channel {id}"))
}

fn finish(tabs: Vec<ContainerLike>) -> Blueprint {
    // The selection panel opens when something is selected; closed, the views get its room.
    Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline(crate::sink::TIMELINE))
}
