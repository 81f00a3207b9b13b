//! `teleop identify`: least-squares identification of the follower's gravity
//! parameters from a slow sweep, written as a `[nominal]` file the
//! controllers then load (`teleop sim --config FILE`).
//!
//! ## What is fitted
//! The gravity term of eq 1 of 000 (`g(θ)` of [`ArmParams::gravity`]) is
//! linear in two mass × centre-of-mass products:
//!
//! * `P1 = m2 l_c2 + m3 L2` (kg·m), link 2's own and the end effector's
//!   moment about joint 2;
//! * `P2 = m3 l_c3` (kg·m), the end effector's moment about joint 3;
//!
//! `g1 = g (P1 sin θ1 + P2 sin(θ1+θ2))`, `g2 = g P2 sin(θ1+θ2)`, the base
//! carries none. The sweep drives the true plant (`[plant]`) under the
//! follower station, and only through its sensors: encoders and the chamber
//! pressures. Each tick with a pitch joint moving faster than
//! [`MIN_SPEED_DEG_S`] gives one row of the regressor per moving joint:
//!
//! `r_j p_a A_a,n − D_n,j x̂2,j = Y_j(θ) · [P1, P2] + A_b,j r_j p_b + F_c,j r_j sign(x̂2,j)`
//!
//! with `r_j` the moment arm, `p_a, p_b` the chamber pressures, `A_a,n` the
//! nominal piston area, `D_n` the nominal viscous damping, and fitted beside
//! the gravity products: the annulus area `A_b` and a Coulomb seal force
//! `F_c` per cylinder. The sweep runs every pose in both directions, so
//! friction does not leak into `P1, P2`. Inertia is left out: the sweep's
//! accelerations (below 3°/s²) give less than 3 N·m on link 2.
//!
//! Why the annulus area: the actuator torque the controller measures is
//! `r (p_a A_a − p_b A_b)` on its nominal areas, and an area a few per cent
//! off adds a torque that follows the chamber pressure *level*, not the
//! pose (the default plant's areas are 2-5 % off: 50-130 N·m). Fitted on
//! gravity alone, that error bent `P1` by −32 %. The force
//! `p_a A_a − p_b A_b` fixes only the ratio of the areas from pressures and
//! pose (scaling both areas and `P` together changes nothing but the
//! damping term), so the piston area, the bore of the drawing, is kept and
//! the annulus area fitted; what remains is a common scale error of the
//! piston area (3 % of the load at most in the default plant). A departure
//! from the gravity-only fit, made because without it the fit did
//! not recover the plant.
//!
//! ## Writing the model
//! `[nominal.arm]` holds masses and centres of mass, not products. The
//! centres of mass (a drawing's geometry) are kept and the masses solved:
//! `m3 = P2 / l_c3`, `m2 = (P1 − m3 L2) / l_c2`. The inertias follow the new
//! masses (rods of the same lengths). The fitted annulus areas replace the
//! nominal ones in `[nominal.cylinders]`; the force loops and the measured
//! actuator torque use them.
//!
//! ## The estimation observer tuned for the identified model
//! Beside `[nominal]`, the file sets `[follower] estimation_lambda_d` to
//! [`ESTIMATION_LAMBDA_D`]: once the model's gravity and area bias is gone,
//! what is left of the contact estimate's error on link 2 and the end
//! effector is the estimation observer's lag behind the contact torque, and
//! a faster pole on those two joints takes some of it out. On the datasheet
//! model the same poles make link 2's estimate worse (its error there is
//! the bias, which no pole removes; README "Results"), so they are not the
//! default. It also sets `friction_memory_deg` to [`FRICTION_MEMORY_DEG`]:
//! with the bias gone, link 2's free-space `τ̂_e` is the seals' friction in
//! its stick-slip while it stands, which a friction that follows the
//! displacement (Dahl's model) takes out and the velocity law does not.
//! And it sets the end effector's `boundary_layer_deg_s` to
//! [`END_EFFECTOR_BOUNDARY_LAYER_DEG_S`]: what is then left of its contact estimate's
//! error is the tool's stick-slip along the wall while held there, which a
//! stiffer sliding loop makes smaller. Neither was measured on the
//! datasheet model, so neither is the default. Last, it sets the law
//! observer's pole on link 2 ([`LINK2_LAW_LAMBDA_D`]), which balances the two
//! contact estimates on this model.

use crate::config::{NominalConfig, SimConfig};
use crate::scenario::Scenario;
use crate::sim::Setup;
use nalgebra::{SMatrix, SVector, Vector3};

/// Unknowns of the fit: `P1, P2, A_b` × 2, `F_c` × 2.
const UNKNOWNS: usize = 6;
type Row = SVector<f64, UNKNOWNS>;
use serde::Serialize;
use teleop_control::arm::{ArmParams, GRAVITY};
use teleop_control::follower::LeaderState;
use teleop_runtime::assemble::{follower_plant, follower_station, true_arm};
use teleop_sim::Trajectory;

/// Triple pole `λd` per joint (rad/s) of the estimation observer (the one
/// `τ̂_e` comes from) that `teleop identify` writes beside the fitted model:
/// 60 on the base (the law observer's), 90 on link 2, 100 on the end
/// effector. With 60 everywhere the contact estimate is 8.0-8.3 % (link 2)
/// and 9.7-10.0 % (end effector) in `ee-contact`: a faster pole takes out
/// part of the observer's lag behind the contact torque. Chosen, and
/// checked again with [`LINK2_LAW_LAMBDA_D`], on the default plant with the
/// identified model (link 2's force loop at 80 or 100 rad/s, its law pole
/// 45-60, this pole 75 or 90 on link 2 and 100-140 on the end effector;
/// seeds 1-3 of `ee-contact`, `ee-impact`, the free scenarios and the
/// sweep; README "Results"). The end effector's pole is bounded by the sweep's lightest,
/// softest plant (inertia −30 %, damping −50 %, bulk modulus −40 %): there
/// its τ̂_e carries the inertia error up to the leader, and at 160 a cycle
/// of link 2 and the end effector through the leader over-speeds link 2
/// (five cells fault), where `ee-contact` would be at 7.3-7.5 %.
pub const ESTIMATION_LAMBDA_D: [f64; 3] = [60.0, 90.0, 100.0];

/// Triple pole `λd` (rad/s) of the law's observer on link 2
/// (`follower.observer.lambda_d[1]`, 60 by default) that `teleop identify`
/// writes beside the fitted model; the other joints keep the
/// configuration's. With link 2's force loop at 100 rad/s the two contact
/// estimates trade against each other on the identified model: with 60 on
/// link 2 the end effector's estimate is 7.8-8.2 % in `ee-contact` (seeds
/// 1-3), with 50 it is 7.4-7.6 % and link 2's 7.5-7.7 %; 40-45 bring link 2
/// to 8.0-8.4 % (README "Results").
pub const LINK2_LAW_LAMBDA_D: f64 = 50.0;

/// The estimate's seal-friction memory per joint (deg, Dahl's `x0`;
/// `follower.friction_memory_deg`) that `teleop identify` writes beside the
/// fitted model: 0.005° (about two encoder counts) on link 2, none on the
/// base and the end effector. Once the gravity bias is gone, what is left
/// of link 2's free-space `τ̂_e` is its stick-slip while it stands (slips
/// of 0.01-0.05° about once a second), whose friction the velocity law
/// misses. Seeds 1-3 of `ee-contact`: the free-space RMS 22.9-23.6 →
/// 18.0-18.2 N·m, the contact estimate 6.9-7.4 → 6.9-7.1 %; on the end
/// effector it made the contact estimate no better (8.2-8.4 %, seed 1,
/// x0 = 0.005-0.02°). Chosen over 0.002-0.02° (README "Results").
pub const FRICTION_MEMORY_DEG: [f64; 3] = [0.0, 0.005, 0.0];

/// The TSMC's boundary layer on `ŝ` of the end effector (deg/s;
/// `follower.boundary_layer_deg_s[2]`, 60 by default) that `teleop
/// identify` writes beside the fitted model; the other joints keep the
/// configuration's. With the model's
/// bias gone, what is left of the end effector's contact estimate in
/// `ee-contact` is the stick-slip of the tool along the tilted wall while
/// it is held there (the true torque swinging by ±60 N·m about once a
/// second; under SMC or PD with the same estimate it is 5.8-6.3 %). The
/// narrower layer (1.5 times the gain on `ŝ` inside it) holds the joint
/// more stiffly: seeds 1-3, the end effector's estimate 8.3-8.8 → 7.8-7.9 %,
/// link 2's 6.9-7.1 → 7.4-7.5 %, the end effector's max error 0.20-0.22 →
/// 0.15-0.16° in `ee-contact` and 1.18 → 0.81° in `ee-impact`; 30 and 20
/// brought link 2 to 7.9-8.4 %, 50 the end effector to 7.9-8.5 %
/// (README "Results").
pub const END_EFFECTOR_BOUNDARY_LAYER_DEG_S: f64 = 40.0;

/// Joints slower than this do not enter the fit (deg/s): at rest, stiction
/// holds any torque within its break-away band.
pub const MIN_SPEED_DEG_S: f64 = 1.0;

/// Each row of the fit is the mean over a window of this many control ticks
/// (100 ms at 1 kHz): seal stick-slip and valve hunting accelerate link 2 by
/// several rad/s² for tens of ms (`M11 ≈ 70 kg·m²`), and the window's mean
/// of `M θ̈` is `M Δθ̇ / window`, small on a slow sweep.
const WINDOW: usize = 100;

/// The two gravity products of eq 1 (kg·m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GravityParams {
    /// `P1 = m2 l_c2 + m3 L2`.
    pub link2: f64,
    /// `P2 = m3 l_c3`.
    pub end_effector: f64,
}

impl GravityParams {
    /// The products of an arm's mass properties.
    pub fn of(arm: &ArmParams) -> Self {
        Self {
            link2: arm.link2_mass * arm.link2_com + arm.ee_mass * arm.link2_length,
            end_effector: arm.ee_mass * arm.ee_com,
        }
    }

    /// `arm` with the masses that give these products at its own centres of
    /// mass and lengths (see the module docs).
    ///
    /// # Errors
    /// A message if a mass would not be positive.
    pub fn apply(&self, arm: &ArmParams) -> Result<ArmParams, String> {
        let ee_mass = self.end_effector / arm.ee_com;
        let link2_mass = (self.link2 - ee_mass * arm.link2_length) / arm.link2_com;
        if !(ee_mass > 0.0 && link2_mass > 0.0) {
            return Err(format!(
                "the fitted products P1 = {:.3} kg·m, P2 = {:.3} kg·m give non-positive masses \
                 (link 2 {link2_mass:.2} kg, end effector {ee_mass:.2} kg)",
                self.link2, self.end_effector
            ));
        }
        Ok(ArmParams {
            link2_mass,
            ee_mass,
            ..*arm
        })
    }
}

/// Free-space reaction-torque estimate of the follower, and the contact
/// that follows, in one run of a contact scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FreeSpaceBias {
    /// Mean `τ̂_e` per joint from 1 s to the first contact (N·m).
    pub mean_nm: [f64; 3],
    /// RMS of `τ̂_e` per joint over the same span (N·m).
    pub rms_nm: [f64; 3],
    /// Peak true contact torque per joint over the run (N·m).
    pub contact_peak_nm: [f64; 3],
}

/// Result of [`identify`].
#[derive(Debug, Clone, Serialize)]
pub struct Identification {
    /// The products in the configuration's `[nominal]` before the fit.
    pub nominal: GravityParams,
    /// The fitted products.
    pub fitted: GravityParams,
    /// The true plant's products (known only because the plant is simulated).
    pub plant: GravityParams,
    /// Fitted Coulomb seal force per cylinder (N).
    pub coulomb_n: [f64; 2],
    /// Fitted annulus area per cylinder (m²).
    pub annulus_area_m2: [f64; 2],
    /// The nominal annulus area per cylinder before the fit (m²).
    pub nominal_annulus_area_m2: [f64; 2],
    /// The plant's annulus area per cylinder (m², truth, simulated).
    pub plant_annulus_area_m2: [f64; 2],
    /// Rows that entered the fit.
    pub rows: usize,
    /// RMS of the fit's residual per pitch joint (N·m).
    pub residual_rms_nm: [f64; 2],
    /// The `[nominal]` model with the fitted masses.
    pub model: NominalConfig,
}

/// The slow sweep: base held, link 2 10 → 80 → 10° twice in 80 s, the end
/// effector 0 → 90 → 0° three times in 78 s (periods 40 and 26 s, so the
/// two gravity regressors are not proportional), peak speeds 6.6 and
/// 13°/s (minimum-jerk segments).
pub fn sweep_scenario() -> Scenario {
    let deg = |w: &[(f64, f64)]| w.iter().map(|&(t, a)| (t, a.to_radians())).collect();
    Scenario {
        name: "identify",
        description: "slow gravity sweep for teleop identify",
        experiments: "-",
        duration: 84.0,
        start: Vector3::new(0.0, 10f64.to_radians(), 0.0),
        trajectory: Trajectory {
            joints: [
                deg(&[(0.0, 0.0)]),
                deg(&[
                    (2.0, 10.0),
                    (22.0, 80.0),
                    (42.0, 10.0),
                    (62.0, 80.0),
                    (82.0, 10.0),
                ]),
                deg(&[
                    (2.0, 0.0),
                    (15.0, 90.0),
                    (28.0, 0.0),
                    (41.0, 90.0),
                    (54.0, 0.0),
                    (67.0, 90.0),
                    (80.0, 0.0),
                ]),
            ],
        },
        contact: false,
        payload: None,
        give: None,
    }
}

/// Sums over one window of ticks for one cylinder's row.
#[derive(Debug, Clone, Copy, Default)]
struct Window {
    a: Row,
    y: f64,
    v: f64,
    n: usize,
}

/// Run the sweep on the configuration's true plant under its follower
/// station and fit the gravity products by least squares.
///
/// # Errors
/// A message if the station faults, the fit is singular, or the fitted
/// masses are not positive.
pub fn identify(cfg: &SimConfig) -> Result<Identification, String> {
    let sc = sweep_scenario();
    let mut station = follower_station(cfg, sc.start, "<identify>").map_err(|e| e.to_string())?;
    let mut arm = follower_plant(cfg, &sc, sc.start);
    arm.set_amplifiers(true);
    let dt = cfg.period();
    let nominal = &cfg.nominal;
    let mut ata = SMatrix::<f64, UNKNOWNS, UNKNOWNS>::zeros();
    let mut aty = Row::zeros();
    let mut rows: Vec<(Row, f64, usize)> = Vec::new();
    let min_speed = MIN_SPEED_DEG_S.to_radians();
    let ticks = (sc.duration / dt).round() as usize;
    let mut window = [Window::default(); 2];
    for k in 0..=ticks {
        let t = k as f64 * dt;
        let (position, velocity) = sc.trajectory.sample(t);
        let leader = LeaderState {
            position,
            velocity,
            operator_torque: Vector3::zeros(),
        };
        let tick = station.tick(&mut arm, &leader, dt);
        let Some(out) = tick.output else {
            return Err(format!(
                "the follower station faulted at t = {t:.3} s during the sweep: {}",
                tick.fault
                    .map_or_else(|| "unknown".to_string(), |f| f.to_string())
            ));
        };
        arm.step(dt);
        if t < 2.0 {
            continue;
        }
        let q = tick.sensors.positions;
        let (s1, s12) = (q[1].sin(), (q[1] + q[2]).sin());
        for i in 0..2 {
            let j = i + 1;
            let v = out.estimate.velocity[j];
            let cyl = &nominal.cylinders[i];
            let r = cyl.mount.moment_arm(q[j]);
            let [pa, pb] = tick.sensors.pressures[i];
            let damping = nominal.joint_damping[j] + cyl.viscous_friction * r * r;
            let w = &mut window[i];
            w.y += r * pa * cyl.piston_area - damping * v;
            if j == 1 {
                w.a[0] += GRAVITY * s1;
            }
            w.a[1] += GRAVITY * s12;
            w.a[2 + i] += r * pb;
            w.a[4 + i] += r;
            w.v += v;
            w.n += 1;
            if w.n < WINDOW {
                continue;
            }
            let n = w.n as f64;
            let (mut a, y, v) = (w.a / n, w.y / n, w.v / n);
            *w = Window::default();
            if v.abs() < min_speed {
                continue;
            }
            a[4 + i] *= v.signum();
            ata += a * a.transpose();
            aty += a * y;
            rows.push((a, y, i));
        }
    }
    let x = ata
        .cholesky()
        .ok_or("the sweep's regressor is singular (too few moving samples)")?
        .solve(&aty);
    let mut sq = [0.0; 2];
    let mut n = [0usize; 2];
    for (a, y, i) in &rows {
        sq[*i] += (y - a.dot(&x)).powi(2);
        n[*i] += 1;
    }
    let fitted = GravityParams {
        link2: x[0],
        end_effector: x[1],
    };
    let mut model = *nominal;
    model.arm = fitted.apply(&nominal.arm)?;
    for i in 0..2 {
        let c = &mut model.cylinders[i];
        if !(x[2 + i] > 0.0 && x[2 + i] < c.piston_area) {
            return Err(format!(
                "the fitted annulus area of cylinder {i}, {:.6} m², is not within (0, piston area {:.6} m²)",
                x[2 + i], c.piston_area
            ));
        }
        c.annulus_area = x[2 + i];
    }
    let plant = true_arm(cfg);
    Ok(Identification {
        nominal: GravityParams::of(&nominal.arm),
        fitted,
        plant: GravityParams::of(&plant.arm),
        coulomb_n: [x[4], x[5]],
        annulus_area_m2: [x[2], x[3]],
        nominal_annulus_area_m2: nominal.cylinders.map(|c| c.annulus_area),
        plant_annulus_area_m2: plant.cylinders.map(|c| c.annulus_area),
        rows: rows.len(),
        residual_rms_nm: [0, 1].map(|i| (sq[i] / n[i].max(1) as f64).sqrt()),
        model,
    })
}

/// Run contact scenario `sc` and measure the follower's `τ̂_e` in free space
/// before the first contact, and the peak true contact torque.
///
/// # Errors
/// A message if the configuration is refused or a station faults.
pub fn free_space_bias(cfg: &SimConfig, sc: &Scenario) -> Result<FreeSpaceBias, String> {
    let mut setup = Setup::new(cfg, sc, "<identify>").map_err(|e| e.to_string())?;
    let dt = setup.period();
    let ticks = (sc.duration / dt).round() as usize;
    let (mut sum, mut sq, mut n) = (Vector3::zeros(), Vector3::zeros(), 0usize);
    let mut peak = [0.0f64; 3];
    let mut touched = false;
    for k in 0..=ticks {
        let t = k as f64 * dt;
        let s = setup.step(t).map_err(|e| e.to_string())?;
        touched |= s.tau_e.iter().any(|&x| x != 0.0);
        for (p, x) in peak.iter_mut().zip(s.tau_e.iter()) {
            *p = p.max(x.abs());
        }
        if !touched && t >= 1.0 {
            sum += s.tau_e_hat;
            sq += s.tau_e_hat.component_mul(&s.tau_e_hat);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    Ok(FreeSpaceBias {
        mean_nm: (sum / n).into(),
        rms_nm: (sq / n).map(f64::sqrt).into(),
        contact_peak_nm: peak,
    })
}

/// `cfg` with the identified model, [`ESTIMATION_LAMBDA_D`],
/// [`FRICTION_MEMORY_DEG`], the end effector's boundary layer
/// [`END_EFFECTOR_BOUNDARY_LAYER_DEG_S`] and link 2's law-observer pole
/// [`LINK2_LAW_LAMBDA_D`]: what loading [`model_toml`]'s file over `cfg`
/// gives.
pub fn identified_config(cfg: &SimConfig, id: &Identification) -> SimConfig {
    let mut c = cfg.clone();
    c.nominal = id.model;
    c.follower.estimation_lambda_d = Some(ESTIMATION_LAMBDA_D);
    c.follower.observer.lambda_d[1] = LINK2_LAW_LAMBDA_D;
    c.follower.friction_memory_deg = FRICTION_MEMORY_DEG;
    c.follower.boundary_layer_deg_s[2] = END_EFFECTOR_BOUNDARY_LAYER_DEG_S;
    c
}

/// The configuration file `teleop identify` writes for `cfg`: the
/// `[nominal]` section and the `[follower]` and `[follower.observer]` keys
/// that [`identified_config`] sets, with a header saying where they came
/// from. The values are taken from [`identified_config`], so the file is
/// that configuration (`tests/identify.rs` loads it back).
///
/// # Errors
/// A TOML serialisation error.
pub fn model_toml(cfg: &SimConfig, id: &Identification) -> Result<String, toml::ser::Error> {
    #[derive(Serialize)]
    struct File<'a> {
        nominal: &'a NominalConfig,
    }
    let body = toml::to_string(&File { nominal: &id.model })?;
    let f = identified_config(cfg, id).follower;
    let [b, l, e] = f.estimation_lambda_d.unwrap_or(ESTIMATION_LAMBDA_D);
    let [fb, fl, fe] = f.friction_memory_deg;
    let [bb, bl, be] = f.boundary_layer_deg_s;
    let [ob, ol, oe] = f.observer.lambda_d;
    Ok(format!(
        "# [nominal] written by `teleop identify`: gravity products fitted by least squares\n\
         # from {} rows of a slow sweep through the sensors (src/identify.rs).\n\
         # P1 = m2·l_c2 + m3·L2 = {:.4} kg·m (was {:.4}), P2 = m3·l_c3 = {:.4} kg·m (was {:.4});\n\
         # centres of mass kept, masses solved; annulus areas {:.4e} / {:.4e} m² (were {:.4e} / {:.4e}).\n\
         # [follower] estimation_lambda_d: the estimation observer's poles for this model\n\
         # (rad/s; identify::ESTIMATION_LAMBDA_D); friction_memory_deg: the estimate's\n\
         # seal-friction memory (deg; identify::FRICTION_MEMORY_DEG); boundary_layer_deg_s:\n\
         # the TSMC's boundary layer, the end effector's for this model (deg/s;\n\
         # identify::END_EFFECTOR_BOUNDARY_LAYER_DEG_S). [follower.observer] lambda_d: the law\n\
         # observer's poles, link 2's for this model (rad/s; identify::LINK2_LAW_LAMBDA_D).\n\
         # Load with `teleop sim --config FILE`, or merge these keys into the same tables of\n\
         # your configuration (a second [follower] or [follower.observer] table is an error).\n\
         [follower]\n\
         estimation_lambda_d = [{b:.1}, {l:.1}, {e:.1}]\n\
         friction_memory_deg = [{fb:?}, {fl:?}, {fe:?}]\n\
         boundary_layer_deg_s = [{bb:.1}, {bl:.1}, {be:.1}]\n\n\
         [follower.observer]\n\
         lambda_d = [{ob:.1}, {ol:.1}, {oe:.1}]\n\n{body}",
        id.rows,
        id.fitted.link2,
        id.nominal.link2,
        id.fitted.end_effector,
        id.nominal.end_effector,
        id.annulus_area_m2[0],
        id.annulus_area_m2[1],
        id.nominal_annulus_area_m2[0],
        id.nominal_annulus_area_m2[1],
    ))
}
