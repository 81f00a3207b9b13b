//! `teleop compare --plot`: per cell, its position errors and forces
//! against time, like 001 Figs 5.3-5.25 (error at the controller and by
//! forward kinematics; the force the operator feels and the one the
//! environment applies).

use super::cell::{Cell, Trace};
use crate::plot::{draw, Line, Panel, FOLLOWER, LEADER, TRUE};
use anyhow::Result;
use std::path::{Path, PathBuf};

/// Write the cell's figure into `dir`; returns its path.
///
/// # Errors
/// If the figure cannot be rendered or written.
pub fn write(cell: &Cell, trace: &Trace, dir: &Path) -> Result<PathBuf> {
    let path = dir.join(format!(
        "{}-{}-{:.0}ms.png",
        cell.scheme.replace('+', "-"),
        cell.environment,
        cell.delay_ms
    ));
    let mm = |v: &[f64]| v.iter().map(|x| x * 1e3).collect::<Vec<_>>();
    let panels = vec![
        Panel {
            title: "position error (tool point)".into(),
            unit: "mm",
            lines: vec![
                Line {
                    label: "at the controller",
                    values: mm(&trace.error),
                    color: LEADER,
                    background: false,
                },
                Line {
                    label: "true",
                    values: mm(&trace.error_true),
                    color: FOLLOWER,
                    background: false,
                },
            ],
        },
        Panel {
            title: "end-effector joint torque: felt (τ_h / k_f) and environment (τ_e)".into(),
            unit: "N·m",
            lines: vec![
                Line {
                    label: "felt",
                    values: trace.felt.clone(),
                    color: LEADER,
                    background: false,
                },
                Line {
                    label: "environment",
                    values: trace.contact.clone(),
                    color: TRUE,
                    background: true,
                },
            ],
        },
        Panel {
            title: "contact force at the tool".into(),
            unit: "N",
            lines: vec![Line {
                label: "|F|",
                values: trace.force.clone(),
                color: TRUE,
                background: false,
            }],
        },
    ];
    let title = format!(
        "{} · {} · {:.0} ms: {}",
        cell.scheme,
        cell.environment,
        cell.delay_ms,
        cell.verdict.name()
    );
    draw(&path, &title, &trace.time, &panels)?;
    Ok(path)
}
