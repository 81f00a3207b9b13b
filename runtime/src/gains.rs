//! Run-time changes of the force-reflection gain and the leader's target
//! impedance (`POST /gains`, `PROTOCOL.md` §10): the bounds check, the
//! exchange that makes both sides agree, and the ramp, as pure logic in
//! the control thread's time (µs). Nothing here allocates, locks or logs.
//!
//! The leader proposes ([`Retune::request`]), the follower checks and
//! answers ([`Retune::proposal`]), the leader starts its ramp at its next
//! tick ([`Retune::take_start`]) and tells the follower when
//! ([`Retune::start`]). Both evaluate the same ramp at the leader's clock
//! time of the state in hand ([`Retune::at`]): the leader at its tick's
//! time, the follower at the `time_us` of the leader state it uses.

use crate::config::GainBounds;
use serde::Deserialize;
use teleop_control::impedance::TargetImpedance;
use teleop_control::JointVector;
use teleop_protocol::message::{GainVerdict, Gains};

mod refusal;
pub use refusal::GainRefusal;

/// How long the leader waits for the follower's answer (µs): `PROTOCOL.md` §10.2.
pub const ANSWER_TIMEOUT_US: u64 = 500_000;

/// What `POST /gains` asks for: any of the four values per joint (SI, as
/// `[leader]`); the others keep their current target.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GainRequest {
    /// `k_f` per joint.
    pub force_gain: Option<[f64; 3]>,
    /// `J_d` per joint (kg·m²).
    pub target_inertia: Option<[f64; 3]>,
    /// `B_d` per joint (N·m·s/rad).
    pub target_damping: Option<[f64; 3]>,
    /// `K` per joint (N·m/rad).
    pub target_stiffness: Option<[f64; 3]>,
}

impl GainRequest {
    /// `base` with the values this request gives.
    pub fn apply(&self, base: &Gains) -> Gains {
        Gains {
            force_gain: self.force_gain.unwrap_or(base.force_gain),
            target_inertia: self.target_inertia.unwrap_or(base.target_inertia),
            target_damping: self.target_damping.unwrap_or(base.target_damping),
            target_stiffness: self.target_stiffness.unwrap_or(base.target_stiffness),
        }
    }
}

/// A change under way: `from` to `to` over `duration_us` from the leader's
/// clock time `start_us`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    /// The proposal's number.
    pub id: u32,
    /// Values at the start.
    pub from: Gains,
    /// Values at the end.
    pub to: Gains,
    /// Start on the leader's clock (µs).
    pub start_us: u64,
    /// Duration (µs), > 0.
    pub duration_us: u64,
}

impl Ramp {
    /// Progress at leader time `t_us`: `clamp((t − start) / duration, 0, 1)`.
    pub fn progress(&self, t_us: u64) -> f64 {
        if t_us <= self.start_us {
            return 0.0;
        }
        ((t_us - self.start_us) as f64 / self.duration_us.max(1) as f64).min(1.0)
    }

    /// The values at leader time `t_us` (`PROTOCOL.md` §10.3).
    pub fn at(&self, t_us: u64) -> Gains {
        self.from.blend(&self.to, self.progress(t_us))
    }
}

/// A proposal the leader sends (`Message::GainProposal`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    /// Its number.
    pub id: u32,
    /// Ramp duration (ms).
    pub ramp_ms: u32,
    /// The values now.
    pub from: Gains,
    /// The values asked for.
    pub to: Gains,
}

/// What became of the leader's outstanding proposal on an answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answered {
    /// Accepted: [`Retune::take_start`] starts it at the next tick.
    Accepted,
    /// Refused by the follower: the operator request `seq` is answered so.
    Refused {
        /// The operator request.
        seq: u64,
        /// Why.
        verdict: GainVerdict,
    },
    /// Not the outstanding proposal (late, or never asked): ignored.
    Ignored,
}

/// What `/status` shows of the gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainStatus {
    /// The values in use this tick.
    pub current: Gains,
    /// Where they are going (= `current` without a change).
    pub target: Gains,
    /// Progress of the last change, 0 ..= 1 (1 without one).
    pub progress: f64,
    /// Its ramp time (ms).
    pub ramp_ms: u32,
    /// A proposal awaits the partner's answer or start.
    pub pending: bool,
    /// Changes started in this session.
    pub changes: u32,
}

impl Default for GainStatus {
    fn default() -> Self {
        let z = Gains {
            force_gain: [0.0; 3],
            target_inertia: [0.0; 3],
            target_damping: [0.0; 3],
            target_stiffness: [0.0; 3],
        };
        Self {
            current: z,
            target: z,
            progress: 1.0,
            ramp_ms: 0,
            pending: false,
            changes: 0,
        }
    }
}

/// One side's run-time gains.
#[derive(Debug, Clone)]
pub struct Retune {
    bounds: GainBounds,
    configured: Gains,
    current: Gains,
    ramp: Option<Ramp>,
    /// The current ramp's end was reported ([`Retune::take_finished`]).
    finish_reported: bool,
    changes: u32,
    /// Leader: the last proposal's number in this session.
    last_id: u32,
    /// Leader: the proposal awaiting an answer, the operator request it
    /// answers, and when it is given up (µs).
    outstanding: Option<(Proposal, u64, u64)>,
    /// Leader: accepted, to start at the next tick, and its request.
    accepted_leader: Option<(Proposal, u64)>,
    /// Follower: the accepted proposal awaiting its start.
    accepted: Option<Proposal>,
}

impl Retune {
    /// At start: the configured values, no change.
    pub fn new(bounds: GainBounds, configured: Gains) -> Self {
        Self {
            bounds,
            configured,
            current: configured,
            ramp: None,
            finish_reported: false,
            changes: 0,
            last_id: 0,
            outstanding: None,
            accepted_leader: None,
            accepted: None,
        }
    }

    /// The values in use.
    pub fn current(&self) -> &Gains {
        &self.current
    }

    /// A session starts: back to the configured values (`PROTOCOL.md`
    /// §10.1); a change under way or awaiting an answer is dropped, and the
    /// operator request waiting on it, if any, is returned.
    pub fn session_start(&mut self) -> Option<u64> {
        self.current = self.configured;
        self.ramp = None;
        self.changes = 0;
        self.last_id = 0;
        self.accepted = None;
        let waiting = self
            .outstanding
            .take()
            .map(|(_, seq, _)| seq)
            .or(self.accepted_leader.take().map(|(_, seq)| seq));
        self.accepted_leader = None;
        waiting
    }

    /// The values in use once no ramp runs: the last change's end.
    fn settled(&self) -> Gains {
        self.ramp.map_or(self.current, |r| r.to)
    }

    fn ramping(&self, t_us: u64) -> Option<f64> {
        self.ramp.map(|r| r.progress(t_us)).filter(|&p| p < 1.0)
    }

    /// Leader: the operator asks for `req` at `now_us` with the session
    /// `link` up or not. Returns the proposal to send (then
    /// [`proposed`](Self::proposed) once it is handed to the network).
    ///
    /// # Errors
    /// Why not: the link down, a change under way, a value out of bounds.
    pub fn request(
        &mut self,
        req: &GainRequest,
        now_us: u64,
        link: bool,
    ) -> Result<Proposal, GainRefusal> {
        if !link {
            return Err(GainRefusal::LinkDown);
        }
        if self.outstanding.is_some() || self.accepted_leader.is_some() {
            return Err(GainRefusal::Busy { progress: 0.0 });
        }
        if let Some(progress) = self.ramping(now_us) {
            return Err(GainRefusal::Busy { progress });
        }
        let from = self.settled();
        let to = req.apply(&from);
        self.bounds.check(&to).map_err(GainRefusal::OutOfBounds)?;
        Ok(Proposal {
            id: self.last_id + 1,
            ramp_ms: self.bounds.ramp_ms,
            from,
            to,
        })
    }

    /// Leader: the proposal `p` of request `seq` was handed to the network
    /// at `now_us`; its answer is awaited until the timeout.
    pub fn proposed(&mut self, p: Proposal, seq: u64, now_us: u64) {
        self.last_id = p.id;
        self.outstanding = Some((p, seq, now_us + ANSWER_TIMEOUT_US));
    }

    /// Leader: the follower's answer to proposal `id`.
    pub fn answer(&mut self, id: u32, verdict: GainVerdict) -> Answered {
        match self.outstanding {
            Some((p, seq, _)) if p.id == id => {
                self.outstanding = None;
                if verdict == GainVerdict::Accepted {
                    self.accepted_leader = Some((p, seq));
                    Answered::Accepted
                } else {
                    Answered::Refused { seq, verdict }
                }
            }
            _ => Answered::Ignored,
        }
    }

    /// Leader: the request whose answer is overdue at `now_us`, given up.
    pub fn overdue(&mut self, now_us: u64) -> Option<u64> {
        match self.outstanding {
            Some((_, seq, deadline)) if now_us >= deadline => {
                self.outstanding = None;
                Some(seq)
            }
            _ => None,
        }
    }

    /// Leader: an accepted proposal to start at this tick, if any, with its
    /// operator request; [`start`](Self::start) it once its `GainStart` is
    /// queued, or [`abandon`](Self::abandon) it.
    pub fn take_start(&mut self) -> Option<(Proposal, u64)> {
        self.accepted_leader.take()
    }

    /// Leader: the accepted proposal could not be started (the network
    /// would not take its `GainStart`): nothing changes.
    pub fn abandon(&mut self) {
        self.accepted_leader = None;
    }

    /// Start the ramp of proposal `p` at the leader's clock time `start_us`
    /// (both sides).
    pub fn start_ramp(&mut self, p: &Proposal, start_us: u64) {
        self.current = self.settled();
        self.ramp = Some(Ramp {
            id: p.id,
            from: self.current,
            to: p.to,
            start_us,
            duration_us: u64::from(p.ramp_ms) * 1000,
        });
        self.finish_reported = false;
        self.changes += 1;
    }

    /// The ramp that has reached its end at leader time `t_us`, once.
    pub fn take_finished(&mut self, t_us: u64) -> Option<(u32, Gains)> {
        let r = self.ramp?;
        if self.finish_reported || r.progress(t_us) < 1.0 {
            return None;
        }
        self.finish_reported = true;
        Some((r.id, r.to))
    }

    /// The ramp under way or last finished.
    pub fn ramp(&self) -> Option<&Ramp> {
        self.ramp.as_ref()
    }

    /// Follower: the leader proposes `p`; `leader_time_us` is the `time_us`
    /// of the latest leader state used. Returns the answer to send.
    pub fn proposal(&mut self, p: &Proposal, leader_time_us: u64) -> GainVerdict {
        if self.ramping(leader_time_us).is_some() {
            return GainVerdict::Busy;
        }
        if let Err(e) = self.bounds.check(&p.to) {
            return GainVerdict::OutOfBounds {
                key: e.key,
                joint: e.joint,
            };
        }
        if p.from != self.settled() {
            return GainVerdict::Disagree;
        }
        if p.ramp_ms != self.bounds.ramp_ms {
            return GainVerdict::RampDiffers;
        }
        self.accepted = Some(*p);
        GainVerdict::Accepted
    }

    /// Follower: the leader starts proposal `id` at its clock time
    /// `start_us`. Returns `false` if `id` is not the accepted proposal:
    /// the leader ramps to values this side did not accept (the caller
    /// powers down and closes, `PROTOCOL.md` §10.4).
    pub fn start(&mut self, id: u32, start_us: u64) -> bool {
        match self.accepted.take() {
            Some(p) if p.id == id => {
                self.start_ramp(&p, start_us);
                true
            }
            other => {
                self.accepted = other;
                false
            }
        }
    }

    /// The values at the leader's clock time `t_us` (the leader: its
    /// tick's time; the follower: the `time_us` of the leader state it
    /// uses), made current. Returns them and whether they changed.
    pub fn at(&mut self, t_us: u64) -> (Gains, bool) {
        let g = self.ramp.map_or(self.current, |r| r.at(t_us));
        let changed = g != self.current;
        self.current = g;
        (g, changed)
    }

    /// What `/status` shows at the leader's clock time `t_us`.
    pub fn status(&self, t_us: u64) -> GainStatus {
        GainStatus {
            current: self.current,
            target: self.ramp.map_or(self.current, |r| r.to),
            progress: self.ramp.map_or(1.0, |r| r.progress(t_us)),
            ramp_ms: self.bounds.ramp_ms,
            pending: self.outstanding.is_some()
                || self.accepted_leader.is_some()
                || self.accepted.is_some(),
            changes: self.changes,
        }
    }
}

/// The four values compactly, for the log: `k_f [..] J_d [..] B_d [..] K [..]`.
pub struct Shown<'a>(pub &'a Gains);

impl core::fmt::Display for Shown<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let g = self.0;
        write!(
            f,
            "k_f {:?} J_d {:?} B_d {:?} K {:?}",
            g.force_gain, g.target_inertia, g.target_damping, g.target_stiffness
        )
    }
}

impl core::fmt::Display for crate::bridge::GainEvent {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        use crate::bridge::GainEvent as E;
        match self {
            E::Proposed(p) => write!(
                f,
                "gain change {} proposed to the follower: {} → {}",
                p.id,
                Shown(&p.from),
                Shown(&p.to)
            ),
            E::Answered { id, verdict } => write!(f, "gain change {id}: {verdict}"),
            E::Started(r) => write!(
                f,
                "gain change {} ramping over {} ms from leader time {} µs: {} → {}",
                r.id,
                r.duration_us / 1000,
                r.start_us,
                Shown(&r.from),
                Shown(&r.to)
            ),
            E::Finished { id, gains } => {
                write!(f, "gain change {id} done: {}", Shown(gains))
            }
            E::Refused(why) => write!(f, "gain change refused: {why}"),
            E::NotAgreed { id } => write!(
                f,
                "the leader started gain change {id}, which this follower did not accept: powering down"
            ),
            E::Reset(g) => write!(f, "session start: configured gains {}", Shown(g)),
        }
    }
}

/// The gains as the control laws take them.
pub fn impedance(g: &Gains) -> TargetImpedance<3> {
    TargetImpedance {
        inertia: JointVector::<3>::from(g.target_inertia),
        damping: JointVector::<3>::from(g.target_damping),
        stiffness: JointVector::<3>::from(g.target_stiffness),
        force_gain: JointVector::<3>::from(g.force_gain),
    }
}

/// The bounds in effect (`[gains]`) and the configured gains (`[leader]`).
pub fn bounds(cfg: &crate::config::SimConfig) -> (GainBounds, Gains) {
    let l = &cfg.leader;
    let g = Gains {
        force_gain: l.force_gain,
        target_inertia: l.target_inertia,
        target_damping: l.target_damping,
        target_stiffness: l.target_stiffness,
    };
    (cfg.gains.resolve(l), g)
}

#[cfg(test)]
mod tests;
