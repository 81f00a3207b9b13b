//! PNG figures like Figures 5-15 of 000, drawn with plotters.

use crate::scenario::JOINT_NAMES;
use crate::series::Series;
use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use teleop_control::normalise;

/// Most points drawn per line; longer series are decimated evenly.
const MAX_POINTS: usize = 4000;

struct Line<'a> {
    label: &'a str,
    values: Vec<f64>,
    color: RGBColor,
}

struct Panel<'a> {
    title: String,
    unit: &'a str,
    lines: Vec<Line<'a>>,
}

const LEADER: RGBColor = RGBColor(31, 119, 180);
const FOLLOWER: RGBColor = RGBColor(214, 39, 40);
const TRUE: RGBColor = RGBColor(40, 40, 40);

fn draw(path: &Path, title: &str, time: &[f64], panels: &[Panel<'_>]) -> Result<()> {
    let root = BitMapBackend::new(path, (1200, 300 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let areas = root.split_evenly((panels.len(), 1));
    let step = (time.len() / MAX_POINTS).max(1);
    let t_end = time.last().copied().unwrap_or(1.0);
    for (area, panel) in areas.iter().zip(panels) {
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
        } else {
            (lo - 1.0, lo + 1.0)
        };
        let pad = 0.05 * (hi - lo);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(panel.unit)
            .draw()?;
        for line in &panel.lines {
            let pts = time
                .iter()
                .zip(&line.values)
                .step_by(step)
                .map(|(&t, &v)| (t, v));
            let color = line.color;
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
                .label(line.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Write the figures for a run into `dir`; returns the files written.
///
/// # Errors
/// If the directory cannot be written or a figure fails to render.
pub fn write_figures(series: &Series, scenario: &str, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let deg = |v: &[f64]| v.iter().map(|x| x.to_degrees()).collect::<Vec<_>>();
    let per_joint =
        |f: &dyn Fn(usize) -> Vec<Line<'static>>, unit: &'static str| -> Vec<Panel<'static>> {
            (0..3)
                .map(|j| Panel {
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
                        },
                        Line {
                            label: "follower",
                            values: deg(&j[i].follower),
                            color: FOLLOWER,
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
                        },
                        Line {
                            label: "follower",
                            values: j[i].psi_follower.clone(),
                            color: FOLLOWER,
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
                        },
                        Line {
                            label: "follower [-1,0]",
                            values: normalise::follower(&j[i].psi_follower),
                            color: FOLLOWER,
                        },
                    ]
                },
                "-",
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
                        },
                        Line {
                            label: "true tau_e",
                            values: j[i].tau_e.clone(),
                            color: TRUE,
                        },
                        Line {
                            label: "hand tau_h x 50",
                            values: j[i].tau_h.iter().map(|v| v * 50.0).collect(),
                            color: LEADER,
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
