//! The control thread's share of run-time tuning (`POST /gains`,
//! `PROTOCOL.md` §10): a request from the operator becomes a proposal to
//! the partner, an agreed change starts at the same tick on both sides, and
//! the ramp moves the gains a little every tick ([`crate::gains::Retune`]).

use super::{Node, Side};
use crate::bridge::{GainEvent, LogEvent, Outbound};
use crate::gains::{Answered, GainRefusal, GainRequest, Proposal};
use teleop_protocol::message::Gains;
use teleop_protocol::safety::{Fault, Side as SafetySide};
use teleop_protocol::CloseCode;

impl<S: Side> Node<S> {
    /// A session starts with the configured gains (`PROTOCOL.md` §10.1).
    pub(super) fn gains_session_start(&mut self) {
        let Some(r) = self.retune.as_mut() else {
            return;
        };
        let waiting = r.session_start();
        let g = *r.current();
        if let Some(seq) = waiting {
            self.gain_refused(seq, GainRefusal::LinkDown);
        }
        self.log(LogEvent::Gains(GainEvent::Reset(g)));
        self.apply_gains(&g);
    }

    /// Settle gain request `seq` as refused, and log it.
    pub(super) fn gain_refused(&mut self, seq: u64, why: GainRefusal) {
        self.gains_settled(seq, Some(why));
        self.log(LogEvent::Gains(GainEvent::Refused(why)));
    }

    /// Settle gain request `seq`: carried out (`None`) or refused.
    fn gains_settled(&mut self, seq: u64, verdict: Option<GainRefusal>) {
        self.gains_ack = (seq, verdict);
        self.gains_acks[(seq % crate::bridge::ACKS as u64) as usize] = (seq, verdict);
    }

    /// Leader: the operator's `POST /gains`.
    pub(super) fn gain_request(&mut self, req: &GainRequest, seq: u64, now_us: u64) {
        let link = self.safety.link();
        let proposal = match (S::SIDE, self.retune.as_mut()) {
            (SafetySide::Leader, Some(r)) => r.request(req, now_us, link),
            _ => Err(GainRefusal::NotLeader),
        };
        match proposal {
            Ok(p) => {
                if self.ports.outbound.push(Outbound::GainProposal(p)).is_err() {
                    self.gain_refused(seq, GainRefusal::NetworkBusy);
                    return;
                }
                self.wake();
                if let Some(r) = self.retune.as_mut() {
                    r.proposed(p, seq, now_us);
                }
                self.log(LogEvent::Gains(GainEvent::Proposed(p)));
            }
            Err(why) => self.gain_refused(seq, why),
        }
    }

    /// Follower: the leader's proposal; answered at once.
    pub(super) fn gain_proposal(&mut self, p: &Proposal) {
        let t = self.remote.as_ref().and_then(S::sent_us).unwrap_or(0);
        let verdict = match (S::SIDE, self.retune.as_mut()) {
            (SafetySide::Follower, Some(r)) => r.proposal(p, t),
            _ => return,
        };
        let answer = Outbound::GainAnswer { id: p.id, verdict };
        if self.ports.outbound.push(answer).is_ok() {
            self.wake();
        } else {
            // The leader gives up after its timeout; nothing was started.
            self.log(LogEvent::Gains(GainEvent::Refused(
                GainRefusal::NetworkBusy,
            )));
        }
        self.log(LogEvent::Gains(GainEvent::Answered { id: p.id, verdict }));
    }

    /// Leader: the follower's answer.
    pub(super) fn gain_answer(&mut self, id: u32, verdict: teleop_protocol::GainVerdict) {
        let Some(r) = self.retune.as_mut() else {
            return;
        };
        match r.answer(id, verdict) {
            Answered::Accepted => {}
            Answered::Refused { seq, verdict } => {
                self.gain_refused(seq, GainRefusal::Follower(verdict));
            }
            Answered::Ignored => self.log(LogEvent::Gains(GainEvent::Answered { id, verdict })),
        }
    }

    /// Follower: the leader starts change `id`; one this side did not
    /// accept powers down and closes (`PROTOCOL.md` §10.4).
    pub(super) fn gain_start(&mut self, id: u32, start_us: u64, now_us: u64) {
        let Some(r) = self.retune.as_mut() else {
            return;
        };
        if r.start(id, start_us) {
            if let Some(ramp) = r.ramp().copied() {
                self.log(LogEvent::Gains(GainEvent::Started(ramp)));
            }
        } else {
            self.log(LogEvent::Gains(GainEvent::NotAgreed { id }));
            self.ports.signals.request_close(CloseCode::ConfigMismatch);
            self.hold_until_us = None;
            self.fail(Fault::GainsNotAgreed, now_us);
            self.side.set_amplifiers(false);
        }
    }

    /// This tick's gains: the leader starts an accepted change (its
    /// `GainStart` queued before this tick's state) and evaluates the ramp
    /// at its clock; the follower at the time of the leader state in hand.
    pub(super) fn tick_gains(&mut self, now_us: u64) {
        let Some(r) = self.retune.as_mut() else {
            return;
        };
        let t = match S::SIDE {
            SafetySide::Leader => {
                if let Some((p, seq)) = r.take_start() {
                    let start = Outbound::GainStart {
                        id: p.id,
                        start_us: now_us,
                    };
                    if self.ports.outbound.push(start).is_ok() {
                        r.start_ramp(&p, now_us);
                        let ramp = r.ramp().copied();
                        self.gains_settled(seq, None);
                        if let Some(ramp) = ramp {
                            self.log(LogEvent::Gains(GainEvent::Started(ramp)));
                        }
                    } else {
                        r.abandon();
                        self.gain_refused(seq, GainRefusal::NetworkBusy);
                    }
                }
                now_us
            }
            // The leader's clock in the state this tick uses, a reordered
            // older one included: the same values with the same state on
            // both sides (PROTOCOL.md §10.3).
            SafetySide::Follower => match self.remote.as_ref().and_then(S::sent_us) {
                Some(t) => t,
                None => return,
            },
        };
        self.gains_time_us = t;
        let Some(r) = self.retune.as_mut() else {
            return;
        };
        let (g, changed) = r.at(t);
        let finished = r.take_finished(t);
        if changed {
            self.apply_gains(&g);
        }
        if let Some((id, gains)) = finished {
            self.log(LogEvent::Gains(GainEvent::Finished { id, gains }));
        }
    }

    /// Hand the gains to the side's controller; one it cannot use is a
    /// station fault (never reached within the checked bounds).
    pub(super) fn apply_gains(&mut self, g: &Gains) {
        if self.side.set_gains(g).is_err() {
            self.hold_until_us = None;
            self.fail(Fault::ControlFault, self.now_us);
            self.side.set_amplifiers(false);
        }
    }
}
