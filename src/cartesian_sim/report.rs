//! The 6-DOF run's report: tracking of the tool against its reference (mm,
//! degrees), the sensorless Cartesian force estimate against the
//! simulator's true contact force, and what went wrong.
//!
//! What is measured and what is not: the force sent up is the scheme's (the
//! SPO's `τ̂_e` through the damped `J^{−T}` under the sensorless TSMCSPO, the
//! simulated wrist sensor under KFB, `−F_s` under PEB and wave variables),
//! and the SPO's estimate is measured beside it under every scheme. The
//! "true" force is the simulated environment's, which only the simulator
//! knows; a real arm offers no such comparison. Tracking is the true tool
//! pose (forward kinematics of the true joint angles) against the clutch's
//! reference, i.e. the master's pose as the slave received it (after the
//! link's delay), so it measures the slave's tracking and not the delay.

use super::{RunFault, TickSample};
use nalgebra::Vector3;
use serde::Serialize;
use teleop_control::clutch::Phase;
use teleop_runtime::cartesian::scenario::CartesianScenario;

/// A peak true force below this (N) is no contact: the scenario's tool never
/// reached its surface (for example with a `motion_scale` under 1), and no
/// percentage of it is printed.
pub const NO_CONTACT_N: f64 = 0.5;

/// Cut-off (Hz) that splits the window's error into a slow part (its
/// zero-phase low-pass, a first-order filter run forwards and backwards
/// over the window: bias, such as the joint and surface friction the
/// estimate reads as contact while the tool sticks at a reversal of the
/// stroke) and the fast rest (the contact force's ripple from the master's
/// encoder steps, which the estimate's triple pole does not follow).
pub const ERROR_SPLIT_HZ: f64 = 2.0;

/// RMS (N) of the slow and the fast part of `errors` (N, one per tick,
/// `dt` s apart) split at [`ERROR_SPLIT_HZ`] ([`ERROR_SPLIT_HZ`]'s filter,
/// started on the first and the last sample so that the window's edges
/// make no step); zeros for no samples.
fn split_error(errors: &[Vector3<f64>], dt: f64) -> (f64, f64) {
    let (Some(&first), Some(&last)) = (errors.first(), errors.last()) else {
        return (0.0, 0.0);
    };
    let a = -(-std::f64::consts::TAU * ERROR_SPLIT_HZ * dt).exp_m1();
    let a = if a.is_finite() {
        a.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let mut forward = Vec::with_capacity(errors.len());
    let mut y = first;
    for e in errors {
        y += (e - y) * a;
        forward.push(y);
    }
    let (mut slow_sq, mut fast_sq) = (0.0, 0.0);
    let mut y = last;
    for (e, f) in errors.iter().zip(&forward).rev() {
        y += (f - y) * a;
        slow_sq += y.norm_squared();
        fast_sq += (e - y).norm_squared();
    }
    let n = errors.len() as f64;
    ((slow_sq / n).sqrt(), (fast_sq / n).sqrt())
}

/// `error` as % of `peak`, NaN when there was no contact.
fn percent_of_peak(error: f64, peak: f64) -> f64 {
    if peak >= NO_CONTACT_N {
        100.0 * error / peak
    } else {
        f64::NAN
    }
}

/// Running sums over a run, and the contact window's error vectors.
#[derive(Debug, Clone)]
pub struct Metrics {
    name: &'static str,
    scheme: &'static str,
    window: Option<(f64, f64)>,
    last_t: f64,
    engaged_at: Option<f64>,
    free_ticks: u64,
    max_position: f64,
    max_position_at: f64,
    sum_position: f64,
    max_angle: f64,
    sum_angle: f64,
    free_estimate_sq: f64,
    contact_ticks: u64,
    contact_err_sq: f64,
    contact_spo_sq: f64,
    peak_true: f64,
    peak_estimate: f64,
    sum_reflected_z: f64,
    limit_guard_ticks: u64,
    /// The window's error vectors (N), one per tick, for the split at
    /// [`ERROR_SPLIT_HZ`] (the lockstep run's report, not a control tick).
    window_errors: Vec<Vector3<f64>>,
    /// The whole contact ([`WholeContact`]): first and last tick with a
    /// true force, the last tick counted, ticks counted, squared error
    /// sum, peak true force.
    first_contact: Option<f64>,
    last_contact: f64,
    last_counted: f64,
    whole_ticks: u64,
    whole_err_sq: f64,
    whole_peak: f64,
}

/// Ticks after the true force has gone that still count towards the whole
/// contact's error (s): the estimate's settling after lift-off, four times
/// the 60 rad/s observer's `3/λd` = 50 ms.
pub const AFTER_CONTACT_S: f64 = 0.2;

/// The sent force against the truth over the whole contact, not the
/// scenario's window: from the first tick with a true force over
/// [`NO_CONTACT_N`] to [`AFTER_CONTACT_S`] after the last, so touchdown,
/// lift-off and the phantom force after it count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WholeContact {
    /// From the first contact to the end of the counted ticks (s).
    pub span_s: (f64, f64),
    /// RMSE of the sent force against the true one (N).
    pub rmse_n: f64,
    /// Peak true force over the span (N).
    pub peak_true_n: f64,
    /// RMSE as % of that peak.
    pub rmse_percent_of_peak: f64,
}

/// Tracking of the tool while engaged, out of contact and with the button up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Tracking {
    /// Ticks counted.
    pub ticks: u64,
    /// Largest ‖p − p_ref‖ (mm).
    pub max_position_mm: f64,
    /// When (s).
    pub max_position_at_s: f64,
    /// Mean ‖p − p_ref‖ (mm).
    pub mean_position_mm: f64,
    /// Largest angle between the tool's orientation and its reference (deg).
    pub max_orientation_deg: f64,
    /// Mean angle (deg).
    pub mean_orientation_deg: f64,
    /// RMS of the force estimate ‖F̂‖ where the true force is zero (N): the
    /// estimate's false force in free motion.
    pub free_estimate_rms_n: f64,
}

/// The force estimate over the scenario's contact window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ForceEstimate {
    /// The window (s).
    pub window_s: (f64, f64),
    /// RMSE of ‖F̂ − F‖ (N), force part of the wrench, `F̂` the force sent
    /// up (the scheme's: SPO estimate, wrist sensor, or `−F_s`).
    pub rmse_n: f64,
    /// RMSE of the SPO's sensorless estimate against `F` (N), whichever
    /// scheme ran.
    pub spo_rmse_n: f64,
    /// That as % of the peak true force; NaN (`null` in JSON) when the
    /// tool made no contact ([`NO_CONTACT_N`]).
    pub spo_rmse_percent_of_peak: f64,
    /// Peak true ‖F‖ (N).
    pub peak_true_n: f64,
    /// Peak ‖F̂‖ (N).
    pub peak_estimate_n: f64,
    /// RMSE as % of the peak true force; NaN (`null` in JSON) when the
    /// tool made no contact ([`NO_CONTACT_N`]).
    pub rmse_percent_of_peak: f64,
    /// Mean upward force reflected on the handle (N).
    pub mean_reflected_z_n: f64,
    /// RMS of the error's slow part, its zero-phase low-pass at
    /// [`ERROR_SPLIT_HZ`] (N).
    pub slow_rmse_n: f64,
    /// RMS of the rest (N). The squares of the two add up to the RMSE's
    /// only nearly: the parts are not exactly orthogonal over a window.
    pub fast_rmse_n: f64,
    /// The same error over the whole contact, touchdown and lift-off
    /// included; `None` if the tool never touched.
    pub whole_contact: Option<WholeContact>,
}

/// A 6-DOF run's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CartesianReport {
    /// Scenario.
    pub scenario: &'static str,
    /// The scheme both stations ran.
    pub scheme: &'static str,
    /// Simulated time covered (s).
    pub sim_seconds: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// When the clutch first engaged (the start-up release), s.
    pub engaged_at_s: Option<f64>,
    /// Tracking out of contact.
    pub tracking: Tracking,
    /// The force estimate in contact (contact scenarios).
    pub force: Option<ForceEstimate>,
    /// Ticks with no feasible inverse-kinematics solution (reference held).
    pub no_solution_ticks: u64,
    /// Ticks on which Table 4.3's holding torque replaced a joint's command.
    pub limit_guard_ticks: u64,
    /// The station fault that ended the run, if any.
    pub fault: Option<String>,
}

impl Metrics {
    /// Empty sums for `scenario` under the scheme called `scheme`.
    pub fn new(scenario: &CartesianScenario, scheme: &'static str) -> Self {
        Self {
            name: scenario.name,
            scheme,
            window: scenario.contact_window,
            last_t: 0.0,
            engaged_at: None,
            free_ticks: 0,
            max_position: 0.0,
            max_position_at: 0.0,
            sum_position: 0.0,
            max_angle: 0.0,
            sum_angle: 0.0,
            free_estimate_sq: 0.0,
            contact_ticks: 0,
            contact_err_sq: 0.0,
            contact_spo_sq: 0.0,
            peak_true: 0.0,
            peak_estimate: 0.0,
            sum_reflected_z: 0.0,
            limit_guard_ticks: 0,
            window_errors: Vec::new(),
            first_contact: None,
            last_contact: f64::NEG_INFINITY,
            last_counted: 0.0,
            whole_ticks: 0,
            whole_err_sq: 0.0,
            whole_peak: 0.0,
        }
    }

    /// Add the tick at `t` (s).
    pub fn add(&mut self, t: f64, s: &TickSample) {
        self.last_t = t;
        let engaged = s.phase == Phase::Engaged;
        if engaged && self.engaged_at.is_none() {
            self.engaged_at = Some(t);
        }
        self.limit_guard_ticks += u64::from(s.limit_guard);
        let force = |w: &teleop_control::cartesian::Twist| w.fixed_rows::<3>(0).norm();
        let (f, f_hat) = (force(&s.wrench), force(&s.sent));
        let sent_error = force(&(s.sent - s.wrench));
        if engaged && !s.button && f == 0.0 {
            self.free_ticks += 1;
            let e = s.position_error.norm();
            if e > self.max_position {
                self.max_position = e;
                self.max_position_at = t;
            }
            self.sum_position += e;
            self.max_angle = self.max_angle.max(s.orientation_error);
            self.sum_angle += s.orientation_error;
            self.free_estimate_sq += f_hat * f_hat;
        }
        if f > NO_CONTACT_N {
            self.first_contact.get_or_insert(t);
            self.last_contact = t;
        }
        if self.first_contact.is_some() && t <= self.last_contact + AFTER_CONTACT_S {
            self.whole_ticks += 1;
            self.whole_err_sq += sent_error * sent_error;
            self.whole_peak = self.whole_peak.max(f);
            self.last_counted = t;
        }
        if let Some((a, b)) = self.window {
            if t >= a && t <= b {
                self.contact_ticks += 1;
                self.contact_err_sq += sent_error * sent_error;
                self.window_errors
                    .push((s.sent - s.wrench).fixed_rows::<3>(0).into_owned());
                let e = force(&(s.estimate - s.wrench));
                self.contact_spo_sq += e * e;
                self.peak_true = self.peak_true.max(f);
                self.peak_estimate = self.peak_estimate.max(f_hat);
                self.sum_reflected_z += s.reflected[2];
            }
        }
    }

    /// The report, with the run's wall time, its fault and the IK count.
    pub fn report(
        &self,
        wall_seconds: f64,
        fault: Option<RunFault>,
        no_solution_ticks: u64,
    ) -> CartesianReport {
        let n = self.free_ticks.max(1) as f64;
        let c = self.contact_ticks.max(1) as f64;
        let rmse = (self.contact_err_sq / c).sqrt();
        let spo = (self.contact_spo_sq / c).sqrt();
        let (slow, fast) = self.window.map_or((0.0, 0.0), |(a, b)| {
            split_error(&self.window_errors, (b - a) / c)
        });
        CartesianReport {
            scenario: self.name,
            scheme: self.scheme,
            sim_seconds: self.last_t,
            wall_seconds,
            engaged_at_s: self.engaged_at,
            tracking: Tracking {
                ticks: self.free_ticks,
                max_position_mm: self.max_position * 1e3,
                max_position_at_s: self.max_position_at,
                mean_position_mm: self.sum_position / n * 1e3,
                max_orientation_deg: self.max_angle.to_degrees(),
                mean_orientation_deg: (self.sum_angle / n).to_degrees(),
                free_estimate_rms_n: (self.free_estimate_sq / n).sqrt(),
            },
            force: self.window.map(|w| ForceEstimate {
                window_s: w,
                rmse_n: rmse,
                peak_true_n: self.peak_true,
                peak_estimate_n: self.peak_estimate,
                rmse_percent_of_peak: percent_of_peak(rmse, self.peak_true),
                spo_rmse_n: spo,
                spo_rmse_percent_of_peak: percent_of_peak(spo, self.peak_true),
                mean_reflected_z_n: self.sum_reflected_z / c,
                slow_rmse_n: slow,
                fast_rmse_n: fast,
                whole_contact: self.first_contact.map(|first| {
                    let rmse = (self.whole_err_sq / self.whole_ticks.max(1) as f64).sqrt();
                    WholeContact {
                        span_s: (first, self.last_counted),
                        rmse_n: rmse,
                        peak_true_n: self.whole_peak,
                        rmse_percent_of_peak: percent_of_peak(rmse, self.whole_peak),
                    }
                }),
            }),
            no_solution_ticks,
            limit_guard_ticks: self.limit_guard_ticks,
            fault: fault.map(|f| f.to_string()),
        }
    }
}

impl CartesianReport {
    /// The report as text.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "scenario {} (CRS A465 + twin pantograph), scheme {}: {:.1} s simulated in {:.3} s wall ({:.0}x real time)",
            self.scenario,
            self.scheme,
            self.sim_seconds,
            self.wall_seconds,
            self.sim_seconds / self.wall_seconds.max(1e-9)
        );
        let _ = match self.engaged_at_s {
            Some(t) => writeln!(s, "clutch engaged at the start-up release, t = {t:.3} s"),
            None => writeln!(
                s,
                "clutch never engaged (no start-up release inside the workspace)"
            ),
        };
        let t = &self.tracking;
        let _ = writeln!(
            s,
            "tracking, engaged, out of contact, button up ({} ticks): tool vs its reference max {:.3} mm (at {:.2} s), mean {:.3} mm; orientation max {:.3} deg, mean {:.3} deg",
            t.ticks,
            t.max_position_mm,
            t.max_position_at_s,
            t.mean_position_mm,
            t.max_orientation_deg,
            t.mean_orientation_deg
        );
        let _ = writeln!(
            s,
            "force sent up in free motion (true force 0): RMS {:.2} N",
            t.free_estimate_rms_n
        );
        if let Some(f) = self.force.as_ref().filter(|f| f.peak_true_n < NO_CONTACT_N) {
            let _ = writeln!(
                s,
                "contact {:.2} .. {:.2} s: no contact (peak true force {:.2} N, under {NO_CONTACT_N} N); force sent up RMS {:.2} N",
                f.window_s.0, f.window_s.1, f.peak_true_n, f.rmse_n
            );
        } else if let Some(f) = &self.force {
            let _ = writeln!(
                s,
                "contact {:.2} .. {:.2} s: force sent up vs true force RMSE {:.2} N, peak true {:.1} N, peak sent {:.1} N, RMSE/peak {:.1}%; the SPO's sensorless estimate RMSE {:.2} N ({:.1}%); mean force reflected up on the handle {:.3} N",
                f.window_s.0,
                f.window_s.1,
                f.rmse_n,
                f.peak_true_n,
                f.peak_estimate_n,
                f.rmse_percent_of_peak,
                f.spo_rmse_n,
                f.spo_rmse_percent_of_peak,
                f.mean_reflected_z_n
            );
            let _ = writeln!(
                s,
                "  of that error, below about {ERROR_SPLIT_HZ} Hz (its zero-phase low-pass: bias, e.g. friction read as contact while the tool sticks) RMS {:.2} N ({:.1}% of the peak), the faster rest (ripple the estimate does not follow) RMS {:.2} N ({:.1}%)",
                f.slow_rmse_n,
                percent_of_peak(f.slow_rmse_n, f.peak_true_n),
                f.fast_rmse_n,
                percent_of_peak(f.fast_rmse_n, f.peak_true_n)
            );
            if let Some(w) = &f.whole_contact {
                let _ = writeln!(
                    s,
                    "whole contact {:.2} .. {:.2} s (the window above plus touchdown, lift-off and {AFTER_CONTACT_S} s after it): RMSE {:.2} N, peak true {:.1} N, RMSE/peak {:.1}%",
                    w.span_s.0, w.span_s.1, w.rmse_n, w.peak_true_n, w.rmse_percent_of_peak
                );
            }
        }
        let _ = writeln!(
            s,
            "IK without a feasible solution: {} ticks; Table 4.3 holding torque used: {} ticks",
            self.no_solution_ticks, self.limit_guard_ticks
        );
        let _ = writeln!(s, "fault: {}", self.fault.as_deref().unwrap_or("none"));
        let _ = writeln!(
            s,
            "(measured in simulation: the force sent up is the SPO's τ̂_e through the damped J^-T under tsmcspo (no sensor at the tool), the simulated wrist sensor's reading under kfb, -F_s under peb and wave; the true force is the simulated environment's; tracking is the true tool pose against the master's pose as the slave received it)"
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A constant error is all slow, a 20 Hz one almost all fast, and the
    /// squares of a mix add up to its mean square within 2 %.
    #[test]
    fn the_error_splits_into_its_slow_and_its_fast_part() {
        let dt = 1e-3;
        let wave = |k: usize| (std::f64::consts::TAU * 20.0 * k as f64 * dt).sin();
        let constant: Vec<_> = (0..3000).map(|_| Vector3::new(0.0, 0.0, 2.0)).collect();
        let (slow, fast) = split_error(&constant, dt);
        assert!((slow - 2.0).abs() < 1e-9 && fast < 1e-9, "{slow} {fast}");
        let ripple: Vec<_> = (0..3000)
            .map(|k| Vector3::new(3.0 * wave(k), 0.0, 0.0))
            .collect();
        let (slow, fast) = split_error(&ripple, dt);
        let rms = 3.0 / 2f64.sqrt();
        // (measured: slow 2.4 % of the RMS, from the filter's start at the
        // window's last sample and its 1 % pass at 20 Hz)
        assert!(
            slow < 0.05 * rms && (fast - rms).abs() < 0.02 * rms,
            "{slow} {fast}"
        );
        let mix: Vec<_> = constant.iter().zip(&ripple).map(|(a, b)| a + b).collect();
        let (slow, fast) = split_error(&mix, dt);
        let ms = mix.iter().map(|e| e.norm_squared()).sum::<f64>() / 3000.0;
        assert!(
            (slow * slow + fast * fast - ms).abs() < 0.02 * ms,
            "{slow} {fast} {ms}"
        );
        assert_eq!(split_error(&[], dt), (0.0, 0.0));
    }
}
