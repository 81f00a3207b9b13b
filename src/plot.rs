//! PNG figures like Figures 5-15 of 000, drawn with plotters.

use crate::scenario::JOINT_NAMES;
use crate::series::Series;
use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use teleop_control::normalise;

/// Most buckets drawn per line: longer series are cut into this many
/// buckets and each drawn as its minimum and maximum (an envelope), so that
/// chatter shows as chatter and a spike is never skipped.
const MAX_BUCKETS: usize = 2000;

/// A joint whose leader and follower stay within this band (rad, half a
/// degree: encoder noise and small disturbances stay below it) does not move
/// in the run and gets no panel.
const STILL_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// Width of the legend column right of each panel (px).
const LEGEND_PX: u32 = 170;

/// One line of a panel (also drawn by `teleop compare --plot`).
pub(crate) struct Line<'a> {
    pub(crate) label: &'a str,
    pub(crate) values: Vec<f64>,
    pub(crate) color: RGBColor,
    /// Drawn thinner and beneath the others (a reference, not the subject).
    pub(crate) background: bool,
}

/// One panel of a figure: its lines against time.
pub(crate) struct Panel<'a> {
    pub(crate) title: String,
    pub(crate) unit: &'a str,
    pub(crate) lines: Vec<Line<'a>>,
}

pub(crate) const LEADER: RGBColor = RGBColor(31, 119, 180);
pub(crate) const FOLLOWER: RGBColor = RGBColor(214, 39, 40);
pub(crate) const TRUE: RGBColor = RGBColor(40, 40, 40);

/// The min/max envelope of `values` over `time`: per bucket of samples, its
/// smallest and largest value in the order they occur. Non-finite values are left out.
fn envelope(time: &[f64], values: &[f64]) -> Vec<(f64, f64)> {
    let n = time.len().min(values.len());
    let per = n.div_ceil(MAX_BUCKETS).max(1);
    let mut out = Vec::with_capacity(2 * n / per + 2);
    let mut i = 0;
    while i < n {
        let end = (i + per).min(n);
        let (mut lo, mut hi) = (None::<usize>, None::<usize>);
        for k in i..end {
            if !values[k].is_finite() {
                continue;
            }
            if lo.is_none_or(|l| values[k] < values[l]) {
                lo = Some(k);
            }
            if hi.is_none_or(|h| values[k] > values[h]) {
                hi = Some(k);
            }
        }
        if let (Some(a), Some(b)) = (lo, hi) {
            let (a, b) = (a.min(b), a.max(b));
            out.push((time[a], values[a]));
            if b != a {
                out.push((time[b], values[b]));
            }
        }
        i = end;
    }
    out
}

/// Draw `panels` stacked against `time` (s) into the PNG file `path`.
pub(crate) fn draw(path: &Path, title: &str, time: &[f64], panels: &[Panel<'_>]) -> Result<()> {
    let root = BitMapBackend::new(path, (1200, 300 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let areas = root.split_evenly((panels.len(), 1));
    let t_start = time.first().copied().unwrap_or(0.0);
    let t_end = time.last().copied().unwrap_or(1.0).max(t_start + 1e-3);
    for (area, panel) in areas.iter().zip(panels) {
        let (w, _) = area.dim_in_pixel();
        let (plot_area, legend_area) = area.split_horizontally(w.saturating_sub(LEGEND_PX));
        let (lo, hi) = panel
            .lines
            .iter()
            .flat_map(|l| l.values.iter().copied())
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo < hi {
            (lo, hi)
        } else if lo.is_finite() {
            (lo - 1.0, lo + 1.0)
        } else {
            (-1.0, 1.0)
        };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .margin_right(24)
            .x_label_area_size(36)
            .y_label_area_size(80)
            .build_cartesian_2d(t_start..t_end, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(panel.unit)
            .draw()?;
        // The range holds every finite value, and the envelope draws only
        // finite values: no line leaves its panel.
        let mut order: Vec<&Line<'_>> = panel.lines.iter().collect();
        order.sort_by_key(|l| !l.background);
        for line in order {
            let style = if line.background {
                line.color.mix(0.55).stroke_width(1)
            } else {
                line.color.stroke_width(2)
            };
            // Two-point segments, not one polyline: plotters joins the
            // segments of a thick polyline with mitres, and on chatter
            // those spike far out of the panel, over its title.
            let pts = envelope(time, &line.values);
            chart.draw_series(
                pts.windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], style)),
            )?;
        }
        for (i, line) in panel.lines.iter().enumerate() {
            let y = 40 + 22 * i as i32;
            legend_area.draw(&PathElement::new(
                vec![(6, y), (30, y)],
                line.color.stroke_width(if line.background { 1 } else { 3 }),
            ))?;
            legend_area.draw(&Text::new(line.label, (36, y - 8), ("sans-serif", 14)))?;
        }
    }
    root.present()?;
    Ok(())
}

/// Whether joint `i` of `series` moves (leader or follower leaves a band of [`STILL_RAD`]).
fn moves(series: &Series, i: usize) -> bool {
    let j = &series.joints[i];
    [&j.leader, &j.follower].iter().any(|v| {
        let (lo, hi) = v
            .iter()
            .filter(|x| x.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        hi - lo > STILL_RAD
    })
}

/// Write the figures for a run into `dir`; returns the files written.
///
/// # Errors
/// If the directory cannot be written or a figure fails to render.
pub fn write_figures(series: &Series, scenario: &str, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
    // Joints that do not move in this run (the base, except in base-free)
    // get no flat-zero panel.
    let moving: Vec<usize> = (0..3).filter(|&i| moves(series, i)).collect();
    let moving = if moving.is_empty() {
        vec![0, 1, 2]
    } else {
        moving
    };
    let per_joint =
        |f: &dyn Fn(usize) -> Vec<Line<'static>>, unit: &'static str| -> Vec<Panel<'static>> {
            moving
                .iter()
                .map(|&j| Panel {
                    title: JOINT_NAMES[j].replace('_', " "),
                    unit,
                    lines: f(j),
                })
                .collect()
        };
    let j = &series.joints;
    let figures: Vec<(&str, &str, Vec<Panel<'_>>)> = vec![
        (
            "tracking",
            "Position tracking, leader vs follower (cf. Figs 5, 8, 11, 14 of 000)",
            per_joint(
                &|i| {
                    vec![
                        Line {
                            label: "leader",
                            values: deg(&j[i].leader),
                            color: LEADER,
                            background: false,
                        },
                        Line {
                            label: "follower",
                            values: deg(&j[i].follower),
                            color: FOLLOWER,
                            background: false,
                        },
                    ]
                },
                "deg",
            ),
        ),
        (
            "error",
            "Tracking error leader - follower (cf. Figs 6, 9, 12 of 000)",
            per_joint(
                &|i| {
                    let e = j[i]
                        .leader
                        .iter()
                        .zip(&j[i].follower)
                        .map(|(l, f)| (l - f).to_degrees())
                        .collect();
                    vec![Line {
                        label: "error",
                        values: e,
                        color: FOLLOWER,
                        background: false,
                    }]
                },
                "deg",
            ),
        ),
        (
            "perturbation",
            "Estimated perturbation J psi_hat (cf. Figs 7ab, 10ab, 13, 15ab of 000)",
            per_joint(
                &|i| {
                    vec![
                        Line {
                            label: "leader",
                            values: j[i].psi_leader.clone(),
                            color: LEADER,
                            background: false,
                        },
                        Line {
                            label: "follower",
                            values: j[i].psi_follower.clone(),
                            color: FOLLOWER,
                            background: false,
                        },
                    ]
                },
                "N m",
            ),
        ),
        (
            "normalised",
            "Normalised perturbation, eqs 50-51 (cf. Figs 7c, 10c, 15c of 000)",
            per_joint(
                &|i| {
                    vec![
                        Line {
                            label: "leader [0,1]",
                            values: normalise::leader(&j[i].psi_leader),
                            color: LEADER,
                            background: false,
                        },
                        Line {
                            label: "follower [-1,0]",
                            values: normalise::follower(&j[i].psi_follower),
                            color: FOLLOWER,
                            background: false,
                        },
                    ]
                },
                "normalised perturbation (1)",
            ),
        ),
        (
            "reaction",
            "Reaction torque: SPO estimate vs true contact torque; hand torque on the leader",
            per_joint(
                &|i| {
                    vec![
                        Line {
                            label: "estimated tau_e",
                            values: j[i].tau_e_hat.clone(),
                            color: FOLLOWER,
                            background: false,
                        },
                        Line {
                            label: "true tau_e",
                            values: j[i].tau_e.clone(),
                            color: TRUE,
                            background: false,
                        },
                        Line {
                            label: "hand tau_h x 50",
                            values: j[i].tau_h.iter().map(|v| v * 50.0).collect(),
                            color: LEADER,
                            background: true,
                        },
                    ]
                },
                "N m",
            ),
        ),
    ];
    let mut written = Vec::new();
    for (name, title, panels) in figures {
        let path = dir.join(format!("{scenario}-{name}.png"));
        draw(&path, title, &series.time, &panels)
            .with_context(|| format!("drawing {}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}
