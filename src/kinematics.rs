//! `teleop kinematics fk|ik|jacobian`: the kinematics of 001's robots on the
//! command line (issue 10). For `--robot crs-a465` the joint variables are
//! the `θ1..θ6` of Table 2.1 (its offsets such as `θ2 − π/2` are applied
//! inside); for `--robot twin-pantograph` the seven active joints
//! `q1 q2 q3` (top five-bar), `q1 q2 q3` (bottom) and the roll `q4`. Radians,
//! or degrees with `--deg`; poses are in metres with a unit quaternion
//! `w, x, y, z`.

use anyhow::{bail, Context, Result};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::json;
use teleop_control::kinematics::crs_a465::{self, Elbow, Joints, Waist, Wrist};
use teleop_control::kinematics::pantograph::{
    self, jacobian::PantographJacobian, PantographParams,
};

/// `teleop kinematics` options.
#[derive(Debug, clap::Args)]
pub struct KinematicsArgs {
    #[command(subcommand)]
    query: Query,
}

#[derive(Debug, clap::Subcommand)]
enum Query {
    /// Tool pose for a joint vector.
    Fk {
        #[command(flatten)]
        common: Common,
        /// Joint variables Q1,..,Q6 (crs-a465) or Q1,..,Q7 (twin-pantograph).
        #[arg(long, allow_hyphen_values = true)]
        q: String,
    },
    /// All eight inverse-kinematics solutions of a tool pose (crs-a465; the twin pantograph has one), their feasibility and the one selected.
    Ik {
        #[command(flatten)]
        common: Common,
        /// Tool pose X,Y,Z,QW,QX,QY,QZ (m, unit quaternion; a norm within 1e-3 of 1 is normalised). The exit status is 0 also when no solution is feasible: read `selected`.
        #[arg(long, allow_hyphen_values = true)]
        pose: String,
        /// Current joint vector Q1,..,Q6: the selection picks the feasible solution nearest it (default zeros).
        #[arg(long, allow_hyphen_values = true)]
        from: Option<String>,
    },
    /// The geometric Jacobian (rows v, ω; base frame; 6×6, or 6×7 for the twin pantograph) at a joint vector.
    Jacobian {
        #[command(flatten)]
        common: Common,
        /// Joint variables Q1,..,Q6 (crs-a465) or Q1,..,Q7 (twin-pantograph).
        #[arg(long, allow_hyphen_values = true)]
        q: String,
    },
}

#[derive(Debug, clap::Args)]
struct Common {
    /// Robot: crs-a465 (the slave) or twin-pantograph (the master, default link lengths).
    #[arg(long, default_value = "crs-a465", value_parser = ["crs-a465", "twin-pantograph"])]
    robot: String,
    /// Joint values in degrees instead of radians.
    #[arg(long)]
    deg: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn numbers(what: &str, text: &str, n: usize) -> Result<Vec<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} {text:?}: not a comma-separated list of numbers"))?;
    if v.len() != n {
        bail!("{what} {text:?}: {} values, expected {n}", v.len());
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        bail!("{what} {text:?}: {x} is not finite");
    }
    Ok(v)
}

/// Largest `| |q| − 1 |` of a pose's quaternion that is taken (and
/// normalised): four printed decimals of a unit quaternion are off by up to
/// about 1e-4.
const QUATERNION_TOLERANCE: f64 = 1e-3;

/// The pose `X,Y,Z,QW,QX,QY,QZ` of `--pose` (m, quaternion normalised).
fn pose(text: &str) -> Result<Isometry3<f64>> {
    let v = numbers("--pose", text, 7)?;
    let quat = Quaternion::new(v[3], v[4], v[5], v[6]);
    let norm = quat.norm();
    if (norm - 1.0).abs() > QUATERNION_TOLERANCE {
        bail!(
            "--pose {text:?}: the quaternion has norm {norm}, expected a unit quaternion (within {QUATERNION_TOLERANCE})"
        );
    }
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_quaternion(quat),
    ))
}

fn joints(what: &str, text: &str, deg: bool) -> Result<Joints> {
    let v = numbers(what, text, 6)?;
    let scale = if deg {
        std::f64::consts::PI / 180.0
    } else {
        1.0
    };
    Ok(Joints::from_fn(|i, _| v[i] * scale))
}

fn pose_json(p: &Isometry3<f64>) -> serde_json::Value {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    let m = p.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    json!({ "position": [t.x, t.y, t.z], "quaternion": [q.w, q.i, q.j, q.k], "matrix": rows })
}

fn arm_name(w: Waist, e: Elbow) -> String {
    let w = match w {
        Waist::Front => "front",
        Waist::Back => "back",
    };
    let e = match e {
        Elbow::Up => "elbow-up",
        Elbow::Down => "elbow-down",
    };
    format!("{w}-{e}")
}

fn wrist_name(w: Wrist) -> &'static str {
    match w {
        Wrist::NoFlip => "no-flip",
        Wrist::Flip => "flip",
    }
}

/// Run one query and return what to print.
///
/// # Errors
/// A malformed vector or pose, named with its option.
pub fn run(args: &KinematicsArgs) -> Result<String> {
    let common = match &args.query {
        Query::Fk { common, .. } | Query::Ik { common, .. } | Query::Jacobian { common, .. } => {
            common
        }
    };
    if common.robot == "twin-pantograph" {
        return run_pantograph(&args.query);
    }
    let chain = crs_a465::chain();
    let deg = |common: &Common, v: f64| if common.deg { v.to_degrees() } else { v };
    match &args.query {
        Query::Fk { common, q } => {
            let pose = chain.forward(&joints("--q", q, common.deg)?);
            if common.json {
                return Ok(serde_json::to_string_pretty(
                    &json!({ "pose": pose_json(&pose) }),
                )?);
            }
            let t = pose.translation.vector;
            let r = pose.rotation.quaternion();
            let m = pose.rotation.to_rotation_matrix();
            let mut s = format!(
                "position (m)      {:.6} {:.6} {:.6}\nquaternion w,x,y,z {:.6} {:.6} {:.6} {:.6}\nrotation\n",
                t.x, t.y, t.z, r.w, r.i, r.j, r.k
            );
            for row in 0..3 {
                s += &format!(
                    "  {:>9.6} {:>9.6} {:>9.6}\n",
                    m[(row, 0)],
                    m[(row, 1)],
                    m[(row, 2)]
                );
            }
            Ok(s)
        }
        Query::Jacobian { common, q } => {
            let j = chain.jacobian(&joints("--q", q, common.deg)?);
            let rows: Vec<Vec<f64>> = (0..6)
                .map(|r| (0..6).map(|c| j[(r, c)]).collect())
                .collect();
            if common.json {
                return Ok(serde_json::to_string_pretty(
                    &json!({ "jacobian": rows, "frame": "base" }),
                )?);
            }
            Ok(jacobian_table(
                "geometric Jacobian, base frame (rows vx vy vz in m/rad, wx wy wz in rad/rad)",
                &rows,
            ))
        }
        Query::Ik {
            common,
            pose: text,
            from,
        } => {
            let target = pose(text)?;
            let previous = match from {
                Some(f) => joints("--from", f, common.deg)?,
                None => Joints::zeros(),
            };
            let sols = crs_a465::inverse(&target, &previous);
            let selected = crs_a465::select(&sols, &previous);
            if common.json {
                let list: Vec<_> = sols
                    .iter()
                    .map(|s| {
                        let q: Vec<Option<f64>> = s.q.iter().map(|&x| x.is_finite().then(|| deg(common, x))).collect();
                        json!({ "q": q, "feasible": s.feasible, "arm": arm_name(s.waist, s.elbow), "wrist": wrist_name(s.wrist), "singular": s.singular })
                    })
                    .collect();
                return Ok(serde_json::to_string_pretty(&json!({
                    "solutions": list,
                    "selected": selected,
                    "unit": if common.deg { "deg" } else { "rad" }
                }))?);
            }
            let unit = if common.deg { "deg" } else { "rad" };
            let mut s = format!(
                "  # {:<17} {:<7} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  feasible ({unit})\n",
                "arm", "wrist", "q1", "q2", "q3", "q4", "q5", "q6"
            );
            for (i, sol) in sols.iter().enumerate() {
                let mark = if selected == Some(i) { '*' } else { ' ' };
                let q: Vec<String> = sol
                    .q
                    .iter()
                    .map(|&x| {
                        if x.is_finite() {
                            format!("{:>9.4}", deg(common, x))
                        } else {
                            format!("{:>9}", "-")
                        }
                    })
                    .collect();
                s += &format!(
                    "{mark} {i} {:<17} {:<7} {}  {}{}\n",
                    arm_name(sol.waist, sol.elbow),
                    wrist_name(sol.wrist),
                    q.join(" "),
                    if sol.feasible { "yes" } else { "no" },
                    if sol.singular { " (singular)" } else { "" }
                );
            }
            s += &match selected {
                Some(i) => {
                    format!("selected: {i} (feasible, least total joint motion from --from)\n")
                }
                None => {
                    "selected: none: no feasible solution, the arm must not move (001 §4.2.1)\n"
                        .into()
                }
            };
            Ok(s)
        }
    }
}

fn pantograph_joints(what: &str, text: &str, deg: bool) -> Result<pantograph::Joints> {
    let v = numbers(what, text, 7)?;
    let scale = if deg {
        std::f64::consts::PI / 180.0
    } else {
        1.0
    };
    Ok(pantograph::Joints::from_fn(|i, _| v[i] * scale))
}

/// The twin pantograph of 001 chapter 3 with its default link lengths.
fn run_pantograph(query: &Query) -> Result<String> {
    let params = PantographParams::default();
    match query {
        Query::Fk { common, q } => {
            let state = pantograph::forward(&params, &pantograph_joints("--q", q, common.deg)?)
                .map_err(|e| anyhow::anyhow!("--q {q:?}: {e}"))?;
            if common.json {
                return Ok(serde_json::to_string_pretty(
                    &json!({ "pose": pose_json(&state.pose) }),
                )?);
            }
            let t = state.pose.translation.vector;
            let r = state.pose.rotation.quaternion();
            Ok(format!(
                "position (m)      {:.6} {:.6} {:.6}\nquaternion w,x,y,z {:.6} {:.6} {:.6} {:.6}\npassive wrist q5, q6 (rad) {:.6} {:.6}\n",
                t.x, t.y, t.z, r.w, r.i, r.j, r.k, state.q5, state.q6
            ))
        }
        Query::Jacobian { common, q } => {
            let j = PantographJacobian::at(&params, &pantograph_joints("--q", q, common.deg)?)
                .map_err(|e| anyhow::anyhow!("--q {q:?}: {e}"))?;
            let rows: Vec<Vec<f64>> = (0..6)
                .map(|r| (0..7).map(|c| j.jacobian[(r, c)]).collect())
                .collect();
            if common.json {
                return Ok(serde_json::to_string_pretty(
                    &json!({ "jacobian": rows, "frame": "base" }),
                )?);
            }
            Ok(jacobian_table(
                "Jacobian J = H⁺ (eqs 3.39-3.41), base frame, 6×7",
                &rows,
            ))
        }
        Query::Ik {
            common,
            pose: text,
            from,
        } => {
            if from.is_some() {
                bail!("--from picks among the A465's eight solutions; the twin pantograph has one");
            }
            let target = pose(text)?;
            let scale = |x: f64| if common.deg { x.to_degrees() } else { x };
            match pantograph::inverse(&params, &target) {
                Ok(q) => {
                    let q: Vec<f64> = q.iter().map(|&x| scale(x)).collect();
                    if common.json {
                        return Ok(serde_json::to_string_pretty(&json!({
                            "solutions": [{ "q": q, "feasible": true, "arm": "elbows-out", "wrist": "cos-q6-positive" }],
                            "selected": 0,
                            "unit": if common.deg { "deg" } else { "rad" }
                        }))?);
                    }
                    Ok(format!(
                        "q1..q7 ({}): {}\n",
                        if common.deg { "deg" } else { "rad" },
                        q.iter()
                            .map(|x| format!("{x:.6}"))
                            .collect::<Vec<_>>()
                            .join(" ")
                    ))
                }
                Err(e) => {
                    if common.json {
                        return Ok(serde_json::to_string_pretty(
                            &json!({ "solutions": [], "selected": null, "reason": e.to_string() }),
                        )?);
                    }
                    Ok(format!("no solution: {e}\n"))
                }
            }
        }
    }
}

/// A Jacobian as text: a title line, then one row per twist component.
fn jacobian_table(title: &str, rows: &[Vec<f64>]) -> String {
    let mut s = format!("{title}\n");
    for (name, row) in ["vx", "vy", "vz", "wx", "wy", "wz"].iter().zip(rows) {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:>10.6}")).collect();
        s += &format!("{name} {}\n", cells.join(" "));
    }
    s
}
