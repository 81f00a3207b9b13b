//! Time series recorded by `teleop sim --out/--plot`: one row per control tick.

use std::io::Write;
use teleop_control::normalise;
use teleop_runtime::bridge::Truth;

/// Per-joint columns.
#[derive(Debug, Clone, Default)]
pub struct JointSeries {
    /// True leader angle (rad).
    pub leader: Vec<f64>,
    /// True follower angle (rad).
    pub follower: Vec<f64>,
    /// Leader perturbation estimate as torque `J_m ψ̂` (N·m).
    pub psi_leader: Vec<f64>,
    /// Follower perturbation estimate as torque `J_n ψ̂` (N·m).
    pub psi_follower: Vec<f64>,
    /// Estimated reaction torque `τ̂_e` (N·m).
    pub tau_e_hat: Vec<f64>,
    /// True contact torque `τ_e` (N·m).
    pub tau_e: Vec<f64>,
    /// Hand torque on the leader `τ_h` (N·m).
    pub tau_h: Vec<f64>,
}

/// The whole recording.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Time (s).
    pub time: Vec<f64>,
    /// Joints in order base, link 2, end effector.
    pub joints: [JointSeries; 3],
}

/// One tick's values for one joint, in the order of [`JointSeries`]'s fields.
pub type JointSample = [f64; 7];

impl Series {
    /// Preallocate for `n` ticks (recording allocates only here).
    pub fn with_capacity(n: usize) -> Self {
        let col = || Vec::with_capacity(n);
        let joint = || JointSeries {
            leader: col(),
            follower: col(),
            psi_leader: col(),
            psi_follower: col(),
            tau_e_hat: col(),
            tau_e: col(),
            tau_h: col(),
        };
        Self {
            time: col(),
            joints: [joint(), joint(), joint()],
        }
    }

    /// Append one tick.
    pub fn push(&mut self, t: f64, samples: &[JointSample; 3]) {
        self.time.push(t);
        for (j, s) in self.joints.iter_mut().zip(samples) {
            j.leader.push(s[0]);
            j.follower.push(s[1]);
            j.psi_leader.push(s[2]);
            j.psi_follower.push(s[3]);
            j.tau_e_hat.push(s[4]);
            j.tau_e.push(s[5]);
            j.tau_h.push(s[6]);
        }
    }

    /// Append one tick from the two sides' ground truth.
    pub fn push_truths(&mut self, t: f64, l: &Truth, f: &Truth) {
        let joint = |j: usize| {
            [
                l.positions[j],
                f.positions[j],
                l.perturbation_torque[j],
                f.perturbation_torque[j],
                f.tau_e_hat[j],
                f.tau_e[j],
                l.tau_h[j],
            ]
        };
        self.push(t, &[joint(0), joint(1), joint(2)]);
    }

    /// Write CSV, angles in degrees, with normalised perturbations (eqs 50-51).
    ///
    /// # Errors
    /// I/O errors of `out`.
    pub fn write_csv(&self, out: &mut impl Write) -> std::io::Result<()> {
        let names = crate::scenario::JOINT_NAMES;
        write!(out, "time_s")?;
        for n in names {
            write!(
                out,
                ",{n}_leader_deg,{n}_follower_deg,{n}_error_deg,{n}_psi_leader_nm,{n}_psi_follower_nm,\
                 {n}_psi_leader_norm,{n}_psi_follower_norm,{n}_tau_e_hat_nm,{n}_tau_e_true_nm,{n}_tau_h_nm"
            )?;
        }
        writeln!(out)?;
        let norms: Vec<(Vec<f64>, Vec<f64>)> = self
            .joints
            .iter()
            .map(|j| {
                (
                    normalise::leader(&j.psi_leader),
                    normalise::follower(&j.psi_follower),
                )
            })
            .collect();
        for i in 0..self.time.len() {
            write!(out, "{:.4}", self.time[i])?;
            for (j, (nl, nf)) in self.joints.iter().zip(&norms) {
                let (l, f) = (j.leader[i].to_degrees(), j.follower[i].to_degrees());
                write!(
                    out,
                    ",{l:.5},{f:.5},{:.5},{:.4},{:.4},{:.5},{:.5},{:.4},{:.4},{:.4}",
                    l - f,
                    j.psi_leader[i],
                    j.psi_follower[i],
                    nl[i],
                    nf[i],
                    j.tau_e_hat[i],
                    j.tau_e[i],
                    j.tau_h[i]
                )?;
            }
            writeln!(out)?;
        }
        Ok(())
    }
}
