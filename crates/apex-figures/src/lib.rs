//! # apex-figures — the paper's figures from simulation traces
//!
//! The path on the track map (Fig. 5/9), the time histories of Fig. 6/10 and
//! the gg-diagram (Fig. 7/11), each run labelled (e.g. "baseline" against
//! "O1" or a chosen solution). This is the only place that knows both the
//! simulator's trace and the plot crate; it is its own crate so that the
//! command line (files) and the coordinator (the dashboard) draw the very
//! same figures without the coordinator depending on the CLI.

use apex_plot::{Panel, PlotError, Series, Style, TrackMap};
use apex_sim::track::Side;
use apex_sim::{TraceRow, Track};

/// One run to draw: a label for the legend and its trace.
pub struct Run<'a> {
    pub label: &'a str,
    pub trace: &'a [TraceRow],
    /// Draw as the reference (dashed grey) rather than the highlighted run.
    pub baseline_style: bool,
}

fn style(run: &Run, index: usize) -> Style {
    if run.baseline_style {
        Style::baseline()
    } else if index == 0 {
        Style::optimised()
    } else {
        Style::solid(index)
    }
}

/// The track outline: centre line, edges, curbs and the points A, B, C.
pub fn track_outline(track: &Track) -> TrackMap {
    let end = (track.point_c_m() + 15.0).min(track.length_m());
    // Every 0.5 m on a corner; a whole lap is drawn with about 2000 points an edge.
    let step = (end / 2000.0).max(0.5);
    let samples: Vec<f64> = (0..)
        .map(|i| i as f64 * step)
        .take_while(|s| *s <= end)
        .collect();
    let along = |n: &dyn Fn(f64) -> f64| {
        samples
            .iter()
            .map(|&s| track.world_at(s, n(s)))
            .collect::<Vec<_>>()
    };
    let mut curbs = Vec::new();
    for c in track.curbs() {
        let ss: Vec<f64> = samples
            .iter()
            .copied()
            .filter(|s| *s >= c.from_m && *s <= c.to_m)
            .collect();
        let edge = |s: f64| {
            let (wl, wr) = track.widths_at(s);
            match c.side {
                Side::Left => (wl, wl + track.curb_width_m()),
                Side::Right => (-wr, -wr - track.curb_width_m()),
            }
        };
        let mut poly: Vec<(f64, f64)> = ss.iter().map(|&s| track.world_at(s, edge(s).0)).collect();
        poly.extend(ss.iter().rev().map(|&s| track.world_at(s, edge(s).1)));
        if !poly.is_empty() {
            curbs.push(poly);
        }
    }
    TrackMap {
        centre: along(&|_| 0.0),
        left_edge: along(&|s| track.widths_at(s).0),
        right_edge: along(&|s| -track.widths_at(s).1),
        curbs,
        markers: vec![
            ("A".to_string(), track.world_at(0.0, 0.0)),
            ("B".to_string(), track.world_at(track.point_b_m(), 0.0)),
            ("C".to_string(), track.world_at(track.point_c_m(), 0.0)),
        ],
    }
}

/// Path(s) on the track map, with a tick every second.
pub fn track_map(track: &Track, runs: &[Run]) -> Result<String, PlotError> {
    let paths: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| {
            let xy: Vec<(f64, f64)> = run.trace.iter().map(|r| (r.x_m, r.y_m)).collect();
            let t: Vec<f64> = run.trace.iter().map(|r| r.t_s).collect();
            Series::line(run.label, xy.clone())
                .with_style(style(run, i))
                .with_annotations(apex_plot::time_ticks(&t, &xy, 1.0))
        })
        .collect();
    apex_plot::track_map(
        &format!("Path on the track: {}", track.name()),
        &track_outline(track),
        &paths,
    )
}

/// The channels of the paper's Fig. 6/10.
pub fn time_histories(runs: &[Run]) -> Result<String, PlotError> {
    type Channel = (&'static str, &'static str, fn(&TraceRow) -> f64);
    let channels: [Channel; 8] = [
        ("Steering wheel δh", "δh [deg]", |r| r.steering_wheel_deg),
        ("Brake pedal δb", "δb [-]", |r| r.brake),
        ("Accelerator δa", "δa [-]", |r| r.throttle),
        ("Speed vx", "vx [km/h]", |r| r.speed_kmh),
        ("Yaw rate", "ψ' [deg/s]", |r| r.yaw_rate_degs),
        ("Longitudinal acceleration", "ax [m/s²]", |r| r.ax_ms2),
        ("Lateral acceleration", "ay [m/s²]", |r| r.ay_ms2),
        ("Rear-axle slip angle βt", "βt [deg]", |r| r.rear_slip_deg),
    ];
    let panels: Vec<Panel> = channels
        .iter()
        .map(|(title, unit, f)| {
            let series = runs
                .iter()
                .enumerate()
                .map(|(i, run)| {
                    Series::line(run.label, run.trace.iter().map(|r| (r.t_s, f(r))).collect())
                        .with_style(style(run, i))
                })
                .collect();
            Panel::new(*title, *unit, series)
        })
        .collect();
    apex_plot::time_histories("Driver actions and motion states", "t [s]", &panels)
}

/// ax against ay.
pub fn gg_diagram(runs: &[Run]) -> Result<String, PlotError> {
    let series: Vec<Series> = runs
        .iter()
        .enumerate()
        .map(|(i, run)| {
            Series::line(
                run.label,
                run.trace.iter().map(|r| (r.ay_ms2, r.ax_ms2)).collect(),
            )
            .with_style(style(run, i))
        })
        .collect();
    apex_plot::gg_diagram("gg-diagram", &series, &apex_plot::DEFAULT_GG_CIRCLES)
}

/// All three figures with their file names.
pub fn all(track: &Track, runs: &[Run]) -> Result<Vec<(&'static str, String)>, PlotError> {
    Ok(vec![
        ("track_map.svg", track_map(track, runs)?),
        ("time_histories.svg", time_histories(runs)?),
        ("gg_diagram.svg", gg_diagram(runs)?),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use apex_sim::{Scenario, SimConfig};

    #[test]
    fn the_baseline_run_gives_labelled_figures_with_axes() {
        let scenario = Scenario::baseline();
        let config = SimConfig {
            record_interval_s: Some(0.01),
            ..SimConfig::default()
        };
        let run = scenario.run(&config).expect("the baseline runs");
        assert!(run.trace.len() > 100);
        let runs = [
            Run {
                label: "baseline",
                trace: &run.trace,
                baseline_style: true,
            },
            Run {
                label: "solution 7",
                trace: &run.trace,
                baseline_style: false,
            },
        ];
        let figures = all(&scenario.track, &runs).expect("figures");
        let names: Vec<&str> = figures.iter().map(|(n, _)| *n).collect();
        assert_eq!(
            names,
            ["track_map.svg", "time_histories.svg", "gg_diagram.svg"]
        );
        for (name, svg) in &figures {
            assert!(svg.starts_with("<svg"), "{name}");
            assert!(
                svg.contains("baseline") && svg.contains("solution 7"),
                "{name}: both runs in the legend"
            );
        }
        let track = &figures[0].1;
        assert!(track.contains("x [m]") && track.contains("y [m]"));
        let labels: Vec<&str> = track
            .split("</text>")
            .filter_map(|t| t.rsplit('>').next())
            .map(str::trim)
            .collect();
        for gate in ["A", "B", "C"] {
            assert!(labels.contains(&gate), "gate {gate}");
        }
        let times = &figures[1].1;
        for axis in [
            "δh [deg]",
            "δb [-]",
            "δa [-]",
            "vx [km/h]",
            "[deg/s]",
            "ax [m/s²]",
            "ay [m/s²]",
            "βt [deg]",
            "t [s]",
        ] {
            assert!(times.contains(axis), "time histories: {axis}");
        }
        assert!(figures[2].1.contains("ay [m/s²]") && figures[2].1.contains("ax [m/s²]"));
    }

    #[test]
    fn the_outline_has_edges_curbs_and_the_three_points() {
        let scenario = Scenario::baseline();
        let outline = track_outline(&scenario.track);
        assert_eq!(outline.centre.len(), outline.left_edge.len());
        assert_eq!(outline.centre.len(), outline.right_edge.len());
        assert_eq!(
            outline.curbs.len(),
            scenario.track.curbs().len(),
            "one band per curb"
        );
        let names: Vec<&str> = outline.markers.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["A", "B", "C"]);
    }
}
