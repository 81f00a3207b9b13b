//! The controllers' and the simulated plant's sections: `[run]`,
//! `[follower]`, `[leader]`, `[mismatch]`, `[operator]`, `[environment]`.
//! `[nominal]` is in `model`, `[sim_link]` in `sim_link`.

use super::FollowerSafetyConfig;
use serde::{Deserialize, Serialize};
use teleop_control::impedance::ImpedanceFeedforward;
use teleop_control::law::{ControllerKind, EstimatorKind};

/// Timing and seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Control period (ms), 0.1 ..= 10. Default 1 (1 kHz).
    pub period_ms: f64,
    /// Seed of all random sources (encoder and pressure noise).
    pub seed: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            period_ms: 1.0,
            seed: 1,
        }
    }
}

/// Sliding perturbation observer gains: designed from a pole (eq 34) unless
/// explicit gains or a preset are given.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ObserverConfig {
    /// Desired triple pole `λd` per joint (rad/s), 0.1 ..= 1000.
    pub lambda_d: [f64; 3],
    /// Boundary layer `ε0` per joint (deg), 1e-4 ..= 90.
    pub eps0_deg: [f64; 3],
    /// Explicit `k1` (rad/s); with `k2` and `alpha3`, replaces the pole design
    /// after a stability check.
    pub k1: Option<[f64; 3]>,
    /// Explicit `k2` (rad/s²).
    pub k2: Option<[f64; 3]>,
    /// Explicit `α3` (s^-½).
    pub alpha3: Option<[f64; 3]>,
    /// `"table1"` (000 Table 1 with α3 from eq 34) or `"table1-literal"`
    /// (refused: its link-2 α3 = 10 is unstable). Overrides the rest.
    pub preset: Option<String>,
}

impl Default for ObserverConfig {
    /// `λd = 60 rad/s`, `ε0 = 1°` on every joint, designed by eq 34.
    fn default() -> Self {
        Self {
            lambda_d: [60.0; 3],
            eps0_deg: [1.0; 3],
            k1: None,
            k2: None,
            alpha3: None,
            preset: None,
        }
    }
}

/// Gains of the PD baseline (`follower.controller = "pd"`):
/// `K_p = J_n ω²`, `K_d = 2 ζ J_n ω` on the nominal inertia.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PdConfig {
    /// Closed-loop bandwidth `ω` per joint (rad/s), 0.1 ..= 1000.
    pub bandwidth: [f64; 3],
    /// Damping ratio `ζ`, 0.1 ..= 10.
    pub damping_ratio: f64,
}

impl Default for PdConfig {
    /// The best of the search `teleop sim --tune-pd` on the default plant
    /// (README, "Baselines").
    fn default() -> Self {
        Self {
            bandwidth: [80.0, 60.0, 80.0],
            damping_ratio: 1.0,
        }
    }
}

/// Follower TSMCSPO settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerConfig {
    /// Tracking law: `"tsmcspo"` (000), or the baselines `"smcspo"`, `"pd"`.
    pub controller: ControllerKind,
    /// Reaction-torque estimate: `"spo"` (eqs 45-48 of 000) or `"pressure"`.
    pub estimator: EstimatorKind,
    /// PD baseline gains.
    pub pd: PdConfig,
    /// Observer of the tracking law.
    pub observer: ObserverConfig,
    /// Triple pole `λd` (rad/s) of the estimation observer, the one `τ̂_e`
    /// comes from (its `ε0` is `observer.eps0_deg`); absent: the same gains
    /// as `observer`. 0.1 ..= 1000.
    pub estimation_lambda_d: Option<[f64; 3]>,
    /// `β` of eq 39 (rad^(1−r)/s), 1e-3 ..= 1e4.
    pub beta: [f64; 3],
    /// Terminal exponent `r`, 0.05 ..= 0.99.
    pub r: [f64; 3],
    /// `Δ` of eq 9 (deg), 1e-6 ..= 1.
    pub delta_deg: [f64; 3],
    /// Reaching gain `η3` of eq 26, 0 ..= 1e4.
    pub eta3: [f64; 3],
    /// Perturbation bound `Γ` of eq 26 (rad/s²), 0 ..= 1e5. Default 10, 10
    /// and 20: the end effector, the lightest joint and the one that meets
    /// the wall, leaves the most residual after the SPO; 20 halves its
    /// free-motion error and its release from the wall, and the sweep stays
    /// bounded (README, "Results"); 20 on link 2 too sets it oscillating.
    pub gamma: [f64; 3],
    /// Boundary layer on `ŝ` (deg/s); 0 = pure sign. 0 ..= 1000.
    pub boundary_layer_deg_s: [f64; 3],
    /// Desired acceleration: the leader's measured one (`"leader-rate"`) or
    /// the target impedance's with eq 41's sign corrected or as printed (ERRATA 8).
    pub feedforward: ImpedanceFeedforward,
    /// Valve force-loop bandwidth per valve (link 2, end effector; rad/s),
    /// 1 ..= 2000; one number sets both (the key's form before it was per
    /// valve). Default 100 and 60: at 60 link 2's tracking loop rang
    /// against its force loop on the identified model (a 7 Hz limit cycle
    /// near 80°, README "Link 2's limit cycle"); 100 on the end effector
    /// puts its contact estimate over 8 %.
    #[serde(deserialize_with = "per_valve")]
    pub force_loop_bandwidth: [f64; 2],
    /// Spool overlap the valve driver compensates per valve (link 2, end
    /// effector; fraction of the stroke), 0 ..= 0.3; 0 = none
    /// (`teleop_control::hydraulic::overlap_compensated`).
    pub valve_overlap: [f64; 2],
    /// Share of the nominal Coulomb seal friction taken out of the measured
    /// actuator torque before the estimation observer, 0 ..= 2; 0 = none.
    pub friction_estimate: f64,
    /// Share of the nominal Coulomb seal friction added to the tracking
    /// command along the leader's velocity, 0 ..= 2; 0 = none.
    pub friction_feedforward: f64,
    /// Speed at which the friction's direction counts as certain (deg/s),
    /// 1e-4 ..= 100.
    pub friction_velocity_deg_s: f64,
    /// Per joint, the displacement over which the estimate's seal friction
    /// builds up to its Coulomb level once the joint slides, and which it
    /// keeps while the joint stands (deg), 0 ..= 5; 0 = the velocity law of
    /// `friction_velocity_deg_s` (a Dahl model,
    /// `teleop_control::follower::FrictionCompensation::memory`). Default
    /// none; `teleop identify` writes 0.005° for link 2 (README
    /// "Identification").
    pub friction_memory_deg: [f64; 3],
    /// Largest joint torque the controller commands (N·m), 1 ..= 1e5.
    pub torque_limit: [f64; 3],
    /// `ρ`: the true joint inertias are at least `1 − ρ` times the nominal
    /// model's, 0 ..= 0.9. The leader's target inertia must exceed
    /// `k_f ρ J_n,max` (checked; `TargetImpedance::check_reflected_inertia`).
    pub inertia_uncertainty: f64,
    /// Runaway supervision.
    pub safety: FollowerSafetyConfig,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            controller: ControllerKind::Tsmcspo,
            estimator: EstimatorKind::Spo,
            pd: PdConfig::default(),
            observer: ObserverConfig::default(),
            estimation_lambda_d: None,
            beta: [10.0; 3],
            r: [0.7; 3],
            delta_deg: [1e-3; 3],
            eta3: [5.0; 3],
            gamma: [10.0, 10.0, 20.0],
            boundary_layer_deg_s: [60.0; 3],
            feedforward: ImpedanceFeedforward::LeaderRate,
            // Link 2 at 100 rad/s: at 60 its tracking loop limit-cycled on the
            // identified model. Neither at 150: a plant whose valve gain (flow
            // gain × bulk modulus) is 1.3-1.7 times the nominal model rang the
            // end-effector pressures past the plausibility limit (sweep, README).
            force_loop_bandwidth: [100.0, 60.0],
            // The valves' catalogue overlap (2 % of the stroke each side)
            // less a tolerance: compensating more than the true overlap
            // opens the spool on the null bias's side. 60 %: at 90 % (and
            // 75 %), on either valve, the sweep's lightest plant with the
            // softest oil and the fastest valve (inertia −30 %, damping
            // −50 %, bulk modulus −40 %, flow gain +20 %) swung link 2 past
            // its travel in `link2-free` (−12.2° at 36.5 s); at 60 % it
            // stays within 2.1° (its 5 Hz limit cycle, 2.6° uncompensated).
            valve_overlap: [0.012, 0.012],
            // The nominal seal Coulomb force out of the measured actuator
            // torque: the contact estimate's bias was the friction of the
            // tool sliding along the wall (issue 6; README "Results").
            friction_estimate: 1.0,
            friction_feedforward: 0.0,
            // Above the observer's velocity noise (about 0.04°/s low-passed).
            friction_velocity_deg_s: 0.3,
            friction_memory_deg: [0.0; 3],
            torque_limit: [800.0, 4000.0, 1500.0],
            inertia_uncertainty: 0.3,
            safety: FollowerSafetyConfig::default(),
        }
    }
}

/// Leader impedance settings (eq 38).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderConfig {
    /// Observer estimating `θ̂, θ̂̇, τ̂_h`.
    pub observer: ObserverConfig,
    /// Target inertia `J_d` (kg·m²), 1e-4 ..= 100.
    pub target_inertia: [f64; 3],
    /// Target damping `B_d` (N·m·s/rad), 0 ..= 1000.
    pub target_damping: [f64; 3],
    /// Target stiffness `K` (N·m/rad), 0 ..= 1000.
    pub target_stiffness: [f64; 3],
    /// Force-reflection gain `k_f` (leader N·m per follower N·m), 0 ..= 1.
    pub force_gain: [f64; 3],
}

impl Default for LeaderConfig {
    fn default() -> Self {
        Self {
            observer: ObserverConfig::default(),
            // J_d > k_f ρ J_n,max with ρ = 0.3 even for the heaviest nominal
            // model of the sweep (1/0.7 of the plant: base 96, link 2 88,
            // end effector 5.4 kg·m² at k_f = 0.02 give 0.58, 0.53, 0.033).
            target_inertia: [0.8, 0.8, 0.06],
            // B_d ≥ k_f K_c T_d (TargetImpedance::contact_damping_bound):
            // the stiff wall's 2e5 N/m at levers 0.09 / 1.31 / 0.6 m gives
            // K_c = 1.7e3 / 3.4e5 / 7.2e4 N·m/rad, with T_d = 5 ms:
            // 0.2 / 34 / 7.2 N·m·s/rad. Before: 2 / 2 / 0.6, which rang at
            // 6-16 Hz on the wall once τ̂_e saw the contact (issue 6).
            target_damping: [2.0, 35.0, 8.0],
            target_stiffness: [0.5, 0.5, 0.5],
            force_gain: [0.02; 3],
        }
    }
}

/// The `[mismatch]` shortcut: the true plants are those of `[plant]` and
/// `[leader_device]` with each of these applied (`true = given × (1 + x)`);
/// all zero by default, the per-parameter differences from `[nominal]` being
/// in `[plant]` itself.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MismatchConfig {
    /// Masses and inertias of both arms, −0.9 ..= 10.
    pub inertia: f64,
    /// Viscous damping of both arms, −0.9 ..= 10.
    pub damping: f64,
    /// Oil bulk modulus, −0.9 ..= 10.
    pub bulk_modulus: f64,
    /// Valve flow gain, −0.9 ..= 10.
    pub flow_gain: f64,
    /// A mass at the tool for the whole run (kg), 0 ..= 200.
    pub payload_kg: f64,
}

impl Default for MismatchConfig {
    fn default() -> Self {
        Self {
            inertia: 0.0,
            damping: 0.0,
            bulk_modulus: 0.0,
            flow_gain: 0.0,
            payload_kg: 0.0,
        }
    }
}

/// The operator's hand.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// Hand stiffness (N·m/rad), 0 ..= 1000.
    pub stiffness: [f64; 3],
    /// Hand damping (N·m·s/rad), 0 ..= 100.
    pub damping: [f64; 3],
    /// Delay of the hand's reflex share (ms), 0 ..= 300.
    pub reflex_delay_ms: f64,
    /// Share of stiffness and damping that is reflex (acts on the delayed
    /// device state), 0 ..= 1.
    pub reflex_share: f64,
    /// Tremor amplitude on the hand's target (deg), 0 ..= 2; 0 = none.
    pub tremor_deg: f64,
    /// Tremor frequency (Hz), 1 ..= 30.
    pub tremor_hz: f64,
}

impl Default for OperatorConfig {
    /// A relaxed grip; 30 % of it is stretch reflex with a 30 ms latency (the
    /// short-latency reflex of the forearm); no tremor.
    fn default() -> Self {
        Self {
            stiffness: [60.0, 60.0, 40.0],
            damping: [2.0, 2.0, 1.5],
            reflex_delay_ms: 30.0,
            reflex_share: 0.3,
            tremor_deg: 0.0,
            tremor_hz: 9.0,
        }
    }
}

/// The wall of the contact scenarios and the payload of `payload`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// `"stiff"` or `"compliant"`; `stiffness`/`damping` override it.
    pub preset: String,
    /// Contact stiffness along the wall's normal (N/m), 1 ..= 1e8.
    pub stiffness: Option<f64>,
    /// Contact damping along the normal (N·s/m), 0 ..= 1e6.
    pub damping: Option<f64>,
    /// Coulomb friction coefficient along the wall, 0 ..= 2.
    pub friction: f64,
    /// End-effector angle at which the tool touches the wall, base and link 2
    /// at the scenario's start pose (deg), −10 ..= 100.
    pub position_deg: f64,
    /// Tilt of the wall's normal out of the arm's vertical plane (deg),
    /// −45 ..= 45: the base carries a share of the contact load.
    pub tilt_deg: f64,
    /// Mass the `payload` scenario picks up (kg), 0 ..= 200.
    pub payload_kg: f64,
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        Self {
            preset: "stiff".into(),
            stiffness: None,
            damping: None,
            friction: 0.3,
            position_deg: 45.0,
            tilt_deg: 5.0,
            payload_kg: 10.0,
        }
    }
}

impl EnvironmentConfig {
    /// Resolved `(stiffness N/m, damping N·s/m)`.
    pub fn contact(&self) -> (f64, f64) {
        let (k, b) = teleop_sim::environment::preset(&self.preset).unwrap_or((2.0e5, 1500.0));
        (self.stiffness.unwrap_or(k), self.damping.unwrap_or(b))
    }
}

/// A per-valve value `[link 2, end effector]`, or one number for both.
fn per_valve<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    struct PerValve;
    impl<'de> serde::de::Visitor<'de> for PerValve {
        type Value = [f64; 2];
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a number for both valves or [link 2, end effector]")
        }
        fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<[f64; 2], E> {
            Ok([v, v])
        }
        fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<[f64; 2], E> {
            Ok([v as f64; 2])
        }
        fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<[f64; 2], E> {
            Ok([v as f64; 2])
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 2], A::Error> {
            use serde::de::Error;
            let mut out = [0.0; 2];
            for (i, v) in out.iter_mut().enumerate() {
                *v = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
            }
            if seq.next_element::<f64>()?.is_some() {
                return Err(A::Error::invalid_length(3, &self));
            }
            Ok(out)
        }
    }
    d.deserialize_any(PerValve)
}
