//! The layout sent with the recording. Overview first (the structure in 3D, the tilt
//! change of every channel, the event log), then one view per quantity with every channel
//! in it, the health of the data and of the sink, and a detail tab per chosen channel.
//! Views hold many channels each, so the layout is the same size for 5 channels or 5000.

use rerun::SeriesLines;
use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    BarChartView, Blueprint, ContainerLike, Grid, Horizontal, Spatial3DView, Tabs, TextLogView,
    TimeSeriesView, Vertical,
};
use rerun::blueprint::{SelectionPanel, TimePanel};

use crate::layout::{self, QUANTITIES};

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
    let all = Grid::new(all)
        .with_grid_columns(3)
        .with_name("all channels");

    let health = Grid::new([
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
    ])
    .with_grid_columns(3)
    .with_name("health");

    let mut tabs: Vec<ContainerLike> = vec![overview.into(), all.into(), health.into()];
    for id in detail {
        // The channel's instance alone is visible in each view of this tab.
        let mask: Vec<bool> = channels.iter().map(|c| c == id).collect();
        let only = |view: TimeSeriesView, paths: &[String]| {
            paths.iter().fold(view, |v, p| {
                v.with_override(
                    p.as_str(),
                    &SeriesLines::new().with_visible_series(mask.iter().copied()),
                )
            })
        };
        let mut views = Vec::new();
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
            (layout::TILT_CHANGE, "tilt change since start, deg"),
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
        tabs.push(
            Grid::new(views)
                .with_grid_columns(4)
                .with_name(format!("channel {id}"))
                .into(),
        );
    }
    // The selection panel opens when something is selected; closed, the views get its room.
    Blueprint::new(Tabs::new(tabs))
        .with_auto_views(false)
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        .with_time_panel(TimePanel::new().with_timeline(crate::sink::TIMELINE))
}
