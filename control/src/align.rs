//! Alignment before teleoperation (issue 12): after Read the follower moves
//! to the leader's pose along a rate- and acceleration-limited path while the
//! leader holds with a soft spring; teleoperation starts only once both are
//! within a tolerance of each other.
//!
//! Not from 000: its procedure (§4.1) has the operator bring the leader to
//! the follower's pose before Read, which this project used to enforce by
//! refusing Read beyond 5°. A follower that jumps to a distant leader pose at
//! engagement is what strips gearboxes; a bounded-speed path does not.
//! Everything here is pure: no clock, no I/O, no allocation.

use crate::follower::LeaderState;
use crate::JointVector;

/// The share of [`AlignParams::speed`] the path cruises at: the rest is
/// left for the tracking error. Under TSMCSPO the hydraulic end effector
/// overshoots the path's speed by 5 % (12.64°/s on a 12°/s path,
/// `runtime/tests/align.rs`): the limit is on the arm, the path below it.
pub const PATH_SPEED_SHARE: f64 = 0.8;

/// The path counts as settled below this share of its cruise speed: its
/// braking profile is then within `v²/2a` of the target (0.006° at
/// 0.6°/s and 30°/s²), so engaging steps the reference by no more.
/// Engaging while the path still moved, 1° short (the tolerance), stepped
/// the reference by that degree and TSMCSPO closed it at 17.6°/s.
pub const SETTLED_SHARE: f64 = 0.05;

/// The alignment path's limits and the tolerance that ends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignParams {
    /// Joint speed limit of the arm during the alignment (rad/s), > 0; the
    /// path cruises at [`PATH_SPEED_SHARE`] of it.
    pub speed: f64,
    /// Largest joint acceleration of the path (rad/s²), > 0: the path starts
    /// and stops without a velocity step, which a hydraulic joint tracks.
    pub acceleration: f64,
    /// Both the path and the measured follower pose within this of the
    /// leader's on every joint (rad) ends the alignment.
    pub tolerance: f64,
}

impl AlignParams {
    /// Time (s) the path needs to cover `distance` (rad) from rest to rest:
    /// a trapezoidal speed profile, `d/v + v/a` when the cruise speed is
    /// reached (`d ≥ v²/a`), a triangular one `2 √(d/a)` otherwise.
    pub fn duration(&self, distance: f64) -> f64 {
        let (v, a, d) = (self.cruise(), self.acceleration, distance.abs());
        if d >= v * v / a {
            d / v + v / a
        } else {
            2.0 * (d / a).sqrt()
        }
    }

    /// The path's cruise speed (rad/s): [`PATH_SPEED_SHARE`] of the limit.
    pub fn cruise(&self) -> f64 {
        self.speed * PATH_SPEED_SHARE
    }
}

/// A per-joint path towards a (possibly moving) target whose speed never
/// exceeds [`AlignParams::cruise`] and whose speed changes by at most
/// [`AlignParams::acceleration`] per second: each step it aims at the speed
/// from which it can still brake to the target, `min(v_max, √(2 a |e|))`
/// towards the error `e` (`v_max` the cruise speed), and moves its speed
/// towards that by at most `a·dt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatePath<const N: usize> {
    params: AlignParams,
    position: JointVector<N>,
    velocity: JointVector<N>,
}

impl<const N: usize> RatePath<N> {
    /// A path at rest at `start` (rad).
    pub fn new(params: AlignParams, start: JointVector<N>) -> Self {
        Self {
            params,
            position: start,
            velocity: JointVector::zeros(),
        }
    }

    /// The path's position (rad).
    pub fn position(&self) -> &JointVector<N> {
        &self.position
    }

    /// The path's velocity (rad/s).
    pub fn velocity(&self) -> &JointVector<N> {
        &self.velocity
    }

    /// Advance by `dt` (s) towards `target` (rad); returns the new position.
    /// A non-finite target or step holds the path where it is, at rest.
    pub fn step(&mut self, target: &JointVector<N>, dt: f64) -> &JointVector<N> {
        let (vmax, a) = (self.params.cruise(), self.params.acceleration);
        if !(dt.is_finite() && dt > 0.0) || target.iter().any(|t| !t.is_finite()) {
            self.velocity = JointVector::zeros();
            return &self.position;
        }
        let dv = a * dt;
        for j in 0..N {
            let e = target[j] - self.position[j];
            let v = self.velocity[j];
            // Close enough to stop within this step: arrive at rest. The
            // implied speed is at most a·dt, the implied acceleration a.
            if e.abs() <= dv * dt && v.abs() <= dv {
                self.position[j] = target[j];
                self.velocity[j] = 0.0;
                continue;
            }
            // The speed from which braking at `a` ends at the target, one
            // step's travel early so the discrete path does not overshoot.
            let brake = (2.0 * a * (e.abs() - v.abs() * dt).max(0.0)).sqrt();
            let wanted = e.signum() * brake.min(vmax);
            let next = (v + (wanted - v).clamp(-dv, dv)).clamp(-vmax, vmax);
            self.velocity[j] = next;
            self.position[j] += next * dt;
        }
        &self.position
    }
}

/// Outcome of one follower alignment step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignStep<const N: usize> {
    /// The reference the follower's controller tracks this tick: the path's
    /// position and velocity, no operator torque.
    pub reference: LeaderState<N>,
    /// Whether the path has settled ([`SETTLED_SHARE`]) and it and the
    /// measured pose are both within the tolerance of the leader on every
    /// joint: teleoperation may start.
    pub aligned: bool,
}

/// The follower's alignment phase: a [`RatePath`] from the pose where it
/// began to the leader's current pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerAlignment<const N: usize> {
    params: AlignParams,
    path: Option<RatePath<N>>,
}

impl<const N: usize> FollowerAlignment<N> {
    /// Not started; the first [`step`](Self::step) starts the path at the
    /// follower's measured pose.
    pub fn new(params: AlignParams) -> Self {
        Self { params, path: None }
    }

    /// The limits in use.
    pub fn params(&self) -> &AlignParams {
        &self.params
    }

    /// Forget the path (the phase ended or was cancelled); the next step
    /// starts a new one from where the follower then is.
    pub fn reset(&mut self) {
        self.path = None;
    }

    /// One tick: `leader` is the leader's pose (rad), `measured` the
    /// follower's encoder pose (rad), `dt` (s) the tick.
    pub fn step(
        &mut self,
        leader: &JointVector<N>,
        measured: &JointVector<N>,
        dt: f64,
    ) -> AlignStep<N> {
        let params = self.params;
        let path = self
            .path
            .get_or_insert_with(|| RatePath::new(params, *measured));
        let position = *path.step(leader, dt);
        let tol = self.params.tolerance;
        let settled = SETTLED_SHARE * self.params.cruise();
        let aligned = (0..N).all(|j| {
            (position[j] - leader[j]).abs() <= tol
                && (measured[j] - leader[j]).abs() <= tol
                && path.velocity()[j].abs() <= settled
        });
        AlignStep {
            reference: LeaderState {
                position,
                velocity: *path.velocity(),
                operator_torque: JointVector::zeros(),
            },
            aligned,
        }
    }
}

/// The leader's soft spring while the follower aligns:
/// `τ = clamp(−K (θ − θ₀) − B θ̇, ±τ_max)` about the pose `θ₀` where the
/// phase began. Soft, so the operator's hand is barely held, and bounded, so
/// no estimate error can make it push hard.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HoldSpring<const N: usize> {
    /// `K` (N·m/rad), ≥ 0.
    pub stiffness: JointVector<N>,
    /// `B` (N·m·s/rad), ≥ 0.
    pub damping: JointVector<N>,
    /// `τ_max` (N·m), ≥ 0.
    pub max_torque: JointVector<N>,
}

impl<const N: usize> HoldSpring<N> {
    /// The spring's torque (N·m) at `position` (rad) and `velocity` (rad/s)
    /// about `anchor` (rad); zero for a non-finite input.
    pub fn torque(
        &self,
        position: &JointVector<N>,
        velocity: &JointVector<N>,
        anchor: &JointVector<N>,
    ) -> JointVector<N> {
        JointVector::from_fn(|j, _| {
            let t = -self.stiffness[j] * (position[j] - anchor[j]) - self.damping[j] * velocity[j];
            if t.is_finite() {
                t.clamp(-self.max_torque[j], self.max_torque[j])
            } else {
                0.0
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn params() -> AlignParams {
        AlignParams {
            speed: 15f64.to_radians(),
            acceleration: 30f64.to_radians(),
            tolerance: 1f64.to_radians(),
        }
    }

    /// 30° on one joint and −10° on another: the speed never exceeds the
    /// limit, it never changes faster than the acceleration, the path does
    /// not overshoot and it arrives, at rest, within the trapezoid's time.
    #[test]
    fn the_path_respects_its_limits_and_arrives_in_time() {
        let p = params();
        let dt = 1e-3;
        let target = Vector3::new(30f64.to_radians(), -10f64.to_radians(), 0.0);
        let mut path = RatePath::new(p, Vector3::zeros());
        let need = p.duration(30f64.to_radians());
        // 30° at 12°/s (0.8 of 15) and 30°/s²: 30/12 + 12/30 = 2.9 s.
        assert!((need - 2.9).abs() < 1e-9, "{need}");
        let mut last_v: Vector3<f64> = Vector3::zeros();
        let mut arrived = None;
        for k in 0..5000 {
            let before = *path.position();
            let q = *path.step(&target, dt);
            let v = (q - before) / dt;
            for j in 0..3 {
                assert!(
                    v[j].abs() <= p.cruise() * (1.0 + 1e-9),
                    "joint {j} at {} rad/s",
                    v[j]
                );
                let acc = (v[j] - last_v[j]) / dt;
                assert!(
                    acc.abs() <= p.acceleration * (1.0 + 1e-6),
                    "joint {j} {acc} rad/s²"
                );
                assert!(
                    (q[j] - target[j]) * target[j].signum() <= 1e-12,
                    "joint {j} overshot"
                );
            }
            last_v = v;
            if arrived.is_none() && q == target && path.velocity() == &Vector3::zeros() {
                arrived = Some(k as f64 * dt);
            }
        }
        let t = arrived.expect("the path arrives");
        assert!(t <= need + 0.05, "arrived after {t} s, needs {need} s");
        assert!(
            t >= need - 0.05,
            "arrived after {t} s, faster than {need} s"
        );
    }

    /// The phase ends only when the path has settled and both it and the
    /// measured pose are within the tolerance; a non-finite target holds
    /// the path at rest.
    #[test]
    fn alignment_ends_within_the_tolerance_only() {
        let mut a = FollowerAlignment::<1>::new(params());
        let leader = nalgebra::Vector1::new(0.2);
        let far = nalgebra::Vector1::new(0.0);
        let s = a.step(&leader, &far, 1e-3);
        assert!(!s.aligned && s.reference.position[0] > 0.0);
        // The path has arrived but the arm has not: not aligned.
        for _ in 0..3000 {
            a.step(&leader, &far, 1e-3);
        }
        assert!(!a.step(&leader, &far, 1e-3).aligned);
        assert!(
            a.step(&leader, &nalgebra::Vector1::new(0.195), 1e-3)
                .aligned
        );
        let mut p = RatePath::new(params(), nalgebra::Vector1::new(0.1));
        p.step(&nalgebra::Vector1::new(1.0), 1e-3);
        p.step(&nalgebra::Vector1::new(f64::NAN), 1e-3);
        assert_eq!(p.velocity()[0], 0.0);
        assert!(p.position()[0].is_finite());
    }

    /// The spring pulls back towards its anchor and never beyond its bound.
    #[test]
    fn the_spring_is_bounded() {
        let s = HoldSpring::<1> {
            stiffness: nalgebra::Vector1::new(5.0),
            damping: nalgebra::Vector1::new(0.2),
            max_torque: nalgebra::Vector1::new(2.0),
        };
        let z = nalgebra::Vector1::new(0.0);
        let t = s.torque(&nalgebra::Vector1::new(0.1), &z, &z)[0];
        assert!((t + 0.5).abs() < 1e-12);
        let t = s.torque(&nalgebra::Vector1::new(-3.0), &z, &z)[0];
        assert_eq!(t, 2.0);
        assert_eq!(s.torque(&nalgebra::Vector1::new(f64::NAN), &z, &z)[0], 0.0);
    }
}
