//! Metrics accumulated tick by tick, and the report printed by `teleop sim`,
//! `teleop demo` and `teleop report`: all three feed [`Metrics::add`] with
//! the two sides' ground truth of each tick (the lockstep simulator directly,
//! the others from a recording, [`crate::replay`]).

use crate::config::SimConfig;
use crate::scenario::{PaperError, JOINT_NAMES, PAPER};
use serde::Serialize;
use teleop_runtime::bridge::Truth;

/// Joint whose contact torque the report evaluates (end effector).
pub const WALL_JOINT: usize = 2;

/// Everything the report accumulates, tick by tick.
#[derive(Debug, Clone, Copy)]
pub struct Metrics {
    joints: [JointMetrics; 3],
    contact: ContactMetrics,
    stiffness: f64,
    force_gain: f64,
    first_t: Option<f64>,
    last_t: f64,
}

impl Metrics {
    /// Empty metrics for a run under `cfg` (its leader's target stiffness
    /// and force gain on the contact joint give what the operator should feel).
    pub fn new(cfg: &SimConfig) -> Self {
        Self {
            joints: [JointMetrics::default(); 3],
            contact: ContactMetrics::default(),
            stiffness: cfg.leader.target_stiffness[WALL_JOINT],
            force_gain: cfg.leader.force_gain[WALL_JOINT],
            first_t: None,
            last_t: 0.0,
        }
    }

    /// Add one tick at script time `t` (s): the leader's and the follower's
    /// ground truth of the same instant.
    pub fn add(&mut self, t: f64, l: &Truth, f: &Truth) {
        self.first_t.get_or_insert(t);
        self.last_t = t;
        for (j, m) in self.joints.iter_mut().enumerate() {
            m.add(
                t,
                l.positions[j] - f.positions[j],
                l.perturbation_torque[j],
                f.perturbation_torque[j],
            );
        }
        let w = WALL_JOINT;
        let felt = l.tau_h[w] - self.stiffness * l.positions[w];
        self.contact.add(
            t,
            f.tau_e[w],
            f.tau_e_hat[w],
            self.force_gain * f.tau_e[w],
            felt,
            l.positions[w] - f.positions[w],
        );
    }

    /// Script time from the first to the last tick added (s).
    pub fn span(&self) -> f64 {
        self.first_t.map_or(0.0, |f| self.last_t - f)
    }

    /// The report: `contact` scenarios evaluate the reaction torque.
    pub fn report(
        &self,
        scenario: &'static str,
        contact: bool,
        sim_seconds: f64,
        wall_seconds: f64,
        mismatch: MismatchReport,
    ) -> Report {
        Report::new(
            scenario,
            sim_seconds,
            wall_seconds,
            &self.joints,
            contact.then_some((WALL_JOINT, &self.contact)),
            mismatch,
        )
    }
}

/// Running tracking and perturbation statistics of one joint.
#[derive(Debug, Clone, Copy, Default)]
pub struct JointMetrics {
    max_abs_error: f64,
    max_error_time: f64,
    sum_abs_error: f64,
    samples: u64,
    peak_psi_leader: f64,
    peak_psi_follower: f64,
}

impl JointMetrics {
    /// Add one tick: tracking error (rad) at time `t` (s) and the two
    /// perturbation estimates as torques (N·m).
    pub fn add(&mut self, t: f64, error: f64, psi_leader: f64, psi_follower: f64) {
        let e = error.abs();
        if e > self.max_abs_error {
            self.max_abs_error = e;
            self.max_error_time = t;
        }
        self.sum_abs_error += e;
        self.samples += 1;
        self.peak_psi_leader = self.peak_psi_leader.max(psi_leader.abs());
        self.peak_psi_follower = self.peak_psi_follower.max(psi_follower.abs());
    }
}

/// Statistics of the reaction-torque estimate over the contact phase.
///
/// The contact phase runs from the first to the last tick at which the true
/// contact torque is non-zero (the follower touches the wall); every tick in
/// between counts, including any momentary loss of contact.
#[derive(Debug, Clone, Copy, Default)]
pub struct ContactMetrics {
    start: Option<f64>,
    end: f64,
    running: [f64; 2],
    running_n: u64,
    closed: [f64; 2],
    closed_n: u64,
    peak_true: f64,
    peak_estimate: f64,
    peak_reflected: f64,
    peak_felt: f64,
    /// Peak hold of |τ_e| decaying with [`RELEASE_PEAK_DECAY_S`] (N·m).
    recent_peak: f64,
    last_t: f64,
    release_max_error: f64,
}

/// Time constant (s) of the decaying peak that marks the end of the hold:
/// long against the ripple of a hold (tens of ms), short against the seconds
/// between an impact's spike and the lighter hold that follows it.
const RELEASE_PEAK_DECAY_S: f64 = 1.0;

impl ContactMetrics {
    /// Add one tick: true and estimated contact torque (N·m), the torque the
    /// leader should reflect `k_f τ_e`, the part of the hand torque the
    /// operator feels beyond the leader's own spring, `τ_h − K θ_m` (N·m),
    /// and the contact joint's tracking error (rad).
    ///
    /// The release runs from the end of the hold, the last tick at which
    /// `|τ_e|` is at least 90 % of its recent peak (a peak hold that decays
    /// with a 1 s time constant), to 1 s after the last tick with contact.
    /// With the peak of the whole contact instead, an impact's spike (three
    /// times the hold's torque in `ee-impact`) would start the "release" at
    /// the impact and count its rebound.
    pub fn add(
        &mut self,
        t: f64,
        tau_true: f64,
        tau_hat: f64,
        reflected: f64,
        felt: f64,
        error: f64,
    ) {
        let touching = tau_true != 0.0;
        if touching && self.start.is_none() {
            self.start = Some(t);
        }
        if self.start.is_none() {
            return;
        }
        let decay = (-(t - self.last_t).max(0.0) / RELEASE_PEAK_DECAY_S).exp();
        self.last_t = t;
        self.recent_peak = (self.recent_peak * decay).max(tau_true.abs());
        if touching && tau_true.abs() >= 0.9 * self.recent_peak {
            self.release_max_error = 0.0;
        } else if t <= self.end + 1.0 {
            self.release_max_error = self.release_max_error.max(error.abs());
        }
        self.running[0] += (tau_hat - tau_true).powi(2);
        self.running[1] += (felt - reflected).powi(2);
        self.running_n += 1;
        if touching {
            self.closed = self.running;
            self.closed_n = self.running_n;
            self.end = t;
            self.peak_true = self.peak_true.max(tau_true.abs());
            self.peak_estimate = self.peak_estimate.max(tau_hat.abs());
            self.peak_reflected = self.peak_reflected.max(reflected.abs());
            self.peak_felt = self.peak_felt.max(felt.abs());
        }
    }
}

/// One joint's line of the report.
#[derive(Debug, Clone, Serialize)]
pub struct JointReport {
    /// `base`, `link2` or `end_effector`.
    pub name: &'static str,
    /// Max |θ_leader − θ_follower| (deg).
    pub max_abs_error_deg: f64,
    /// When it occurred (s).
    pub max_error_time_s: f64,
    /// Mean |θ_leader − θ_follower| (deg).
    pub mean_abs_error_deg: f64,
    /// Peak |J_m ψ̂| of the leader (N·m; 000 reports perturbations in N·m).
    pub peak_perturbation_leader: f64,
    /// Peak |J_n ψ̂| of the follower (N·m).
    pub peak_perturbation_follower: f64,
    /// What 000 reports for this joint: max |error| (deg).
    pub paper_max_abs_error_deg: f64,
    /// What 000 reports for this joint: mean |error| (deg).
    pub paper_mean_abs_error_deg: f64,
}

/// The felt torque against the reflected contact torque.
#[derive(Debug, Clone, Serialize)]
pub struct FeltReport {
    /// RMSE of `(τ_h − K θ_m) − k_f τ_e` over the contact phase (N·m).
    pub rmse_nm: f64,
    /// Peak `k_f |τ_e|` (N·m).
    pub peak_reflected_nm: f64,
    /// Peak `|τ_h − K θ_m|` during contact (N·m).
    pub peak_felt_nm: f64,
    /// `rmse_nm / peak_reflected_nm`.
    pub relative_rmse: f64,
}

/// Reaction-torque estimation over the contact phase.
#[derive(Debug, Clone, Serialize)]
pub struct ReactionReport {
    /// Joint in contact.
    pub joint: &'static str,
    /// First tick with contact (s).
    pub contact_start_s: f64,
    /// Last tick with contact (s).
    pub contact_end_s: f64,
    /// RMSE of τ̂_e against the true τ_e over the phase (N·m).
    pub rmse_nm: f64,
    /// Peak true |τ_e| (N·m).
    pub peak_true_nm: f64,
    /// Peak |τ̂_e| (N·m).
    pub peak_estimate_nm: f64,
    /// `rmse_nm / peak_true_nm`.
    pub relative_rmse: f64,
    /// Max |leader − follower| of the contact joint during the release, from
    /// the end of the hold (last tick at ≥ 90 % of the contact torque's
    /// recent peak, [`ContactMetrics::add`]) to 1 s after the contact ends
    /// (deg).
    pub release_max_abs_error_deg: f64,
    /// What the operator felt.
    pub felt: FeltReport,
}

/// The full report of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: &'static str,
    /// Simulated time (s).
    pub sim_seconds: f64,
    /// Wall-clock time of the run (s).
    pub wall_seconds: f64,
    /// `sim_seconds / wall_seconds`.
    pub realtime_factor: f64,
    /// Per joint.
    pub joints: Vec<JointReport>,
    /// Contact scenarios only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reaction_torque: Option<ReactionReport>,
    /// Nominal-model mismatch in force, as `true/nominal − 1`.
    pub mismatch: MismatchReport,
}

/// The model mismatch the run used.
#[derive(Debug, Clone, Serialize)]
pub struct MismatchReport {
    /// Masses and inertias.
    pub inertia: f64,
    /// Viscous damping.
    pub damping: f64,
    /// Bulk modulus of the force-loop model.
    pub bulk_modulus: f64,
    /// Coulomb friction is in the plant and absent from the nominal model.
    pub coulomb_unmodelled: bool,
    /// Encoder counts per revolution, follower.
    pub encoder_counts_follower: u32,
}

impl Report {
    /// Assemble from the accumulated metrics.
    pub fn new(
        scenario: &'static str,
        sim_seconds: f64,
        wall_seconds: f64,
        joints: &[JointMetrics; 3],
        contact: Option<(usize, &ContactMetrics)>,
        mismatch: MismatchReport,
    ) -> Self {
        let joints = joints
            .iter()
            .zip(JOINT_NAMES)
            .zip(PAPER)
            .map(
                |((m, name), p): ((&JointMetrics, _), PaperError)| JointReport {
                    name,
                    max_abs_error_deg: m.max_abs_error.to_degrees(),
                    max_error_time_s: m.max_error_time,
                    mean_abs_error_deg: (m.sum_abs_error / m.samples.max(1) as f64).to_degrees(),
                    peak_perturbation_leader: m.peak_psi_leader,
                    peak_perturbation_follower: m.peak_psi_follower,
                    paper_max_abs_error_deg: p.max_deg,
                    paper_mean_abs_error_deg: p.mean_deg,
                },
            )
            .collect();
        let reaction_torque = contact.and_then(|(j, c)| {
            let start = c.start?;
            let n = c.closed_n.max(1) as f64;
            let rmse = (c.closed[0] / n).sqrt();
            let felt_rmse = (c.closed[1] / n).sqrt();
            Some(ReactionReport {
                joint: JOINT_NAMES[j],
                contact_start_s: start,
                contact_end_s: c.end,
                rmse_nm: rmse,
                peak_true_nm: c.peak_true,
                peak_estimate_nm: c.peak_estimate,
                relative_rmse: rmse / c.peak_true.max(f64::MIN_POSITIVE),
                release_max_abs_error_deg: c.release_max_error.to_degrees(),
                felt: FeltReport {
                    rmse_nm: felt_rmse,
                    peak_reflected_nm: c.peak_reflected,
                    peak_felt_nm: c.peak_felt,
                    relative_rmse: felt_rmse / c.peak_reflected.max(f64::MIN_POSITIVE),
                },
            })
        });
        Self {
            scenario,
            sim_seconds,
            wall_seconds,
            realtime_factor: sim_seconds / wall_seconds.max(1e-9),
            joints,
            reaction_torque,
            mismatch,
        }
    }

    /// Whether every joint tracks better than 000 reports (max and mean).
    pub fn beats_paper(&self) -> bool {
        self.joints.iter().all(|j| {
            j.max_abs_error_deg < j.paper_max_abs_error_deg
                && j.mean_abs_error_deg < j.paper_mean_abs_error_deg
        })
    }

    /// Human-readable table.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        if self.wall_seconds.is_nan() {
            let _ = writeln!(
                s,
                "scenario {}: {:.1} s simulated (from a lockstep recording: the wall time is not recorded)",
                self.scenario, self.sim_seconds
            );
        } else {
            let _ = writeln!(
                s,
                "scenario {}: {:.1} s simulated in {:.3} s wall ({:.0}x real time)",
                self.scenario, self.sim_seconds, self.wall_seconds, self.realtime_factor
            );
        }
        let m = &self.mismatch;
        let _ = writeln!(
            s,
            "plant vs nominal model: inertia {:+.0}%, damping {:+.0}%, bulk modulus {:+.0}%, Coulomb friction unmodelled: {}, follower encoder {} counts/rev\n",
            m.inertia * 100.0, m.damping * 100.0, m.bulk_modulus * 100.0, m.coulomb_unmodelled, m.encoder_counts_follower
        );
        let _ = writeln!(
            s,
            "{:<13} {:>11} {:>8} {:>9} | {:>12} {:>9} | {:>14} {:>14}",
            "joint",
            "max|e| deg",
            "at s",
            "000 max",
            "mean|e| deg",
            "000 mean",
            "leader pert.",
            "follower pert."
        );
        for j in &self.joints {
            let _ = writeln!(
                s,
                "{:<13} {:>11.4} {:>8.2} {:>9.4} | {:>12.4} {:>9.2} | {:>14.2} {:>14.1}",
                j.name,
                j.max_abs_error_deg,
                j.max_error_time_s,
                j.paper_max_abs_error_deg,
                j.mean_abs_error_deg,
                j.paper_mean_abs_error_deg,
                j.peak_perturbation_leader,
                j.peak_perturbation_follower
            );
        }
        let _ = writeln!(
            s,
            "(pert.: peak |J ψ̂| in N·m, the perturbation observer's estimate of the torque the nominal model leaves out, eq 18 of 000; 000 max/mean: 000's tracking errors, for the script at 1x)"
        );
        if let Some(r) = &self.reaction_torque {
            let _ = writeln!(
                s,
                "\nreaction torque ({}), contact phase {:.2} .. {:.2} s (first to last tick with true contact torque > 0):",
                r.joint, r.contact_start_s, r.contact_end_s
            );
            let _ = writeln!(
                s,
                "  estimate vs true: RMSE {:.2} N·m, peak true {:.1} N·m, peak estimate {:.1} N·m, RMSE/peak {:.2}%",
                r.rmse_nm, r.peak_true_nm, r.peak_estimate_nm, r.relative_rmse * 100.0
            );
            let _ = writeln!(
                s,
                "  release (end of hold to 1 s after contact): max |e| {:.3} deg",
                r.release_max_abs_error_deg
            );
            let f = &r.felt;
            let _ = writeln!(
                s,
                "  operator felt (τ_h − Kθ_m) vs reflected k_f·τ_e: RMSE {:.3} N·m, peak reflected {:.2} N·m, peak felt {:.2} N·m, RMSE/peak {:.2}%",
                f.rmse_nm, f.peak_reflected_nm, f.peak_felt_nm, f.relative_rmse * 100.0
            );
        } else {
            let _ = writeln!(
                s,
                "\nbetter than 000 on every joint (max and mean): {}",
                if self.beats_paper() { "yes" } else { "NO" }
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::ContactMetrics;

    /// An impact's spike (600 N·m, with a 1 rad rebound error), a lighter
    /// hold (200 N·m, 0.1 rad), and a release (0.3 rad): the release is
    /// measured from the end of the hold, not from the spike, so the rebound
    /// does not count; a release with a larger error is still seen.
    #[test]
    fn release_starts_at_the_end_of_the_hold_not_at_an_impact_spike() {
        let run = |release_error: f64| {
            let mut m = ContactMetrics::default();
            for k in 0..8000 {
                let t = k as f64 * 1e-3;
                let (tau, e) = match t {
                    t if t < 1.0 => (0.0, 0.0),
                    t if t < 1.1 => (600.0, 0.2),
                    t if t < 1.5 => (200.0, 1.0),
                    t if t < 5.0 => (200.0, 0.1),
                    t if t < 5.2 => (200.0 * (5.2 - t) / 0.2, release_error),
                    _ => (0.0, 0.05),
                };
                m.add(t, tau, tau, 0.0, 0.0, e);
            }
            m.release_max_error
        };
        assert_eq!(run(0.3), 0.3);
        assert_eq!(run(2.0), 2.0);
    }
}
