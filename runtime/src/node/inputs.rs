//! What reaches the control thread each tick: the network's messages, the
//! partner's states, and the operator's commands.

use super::{Node, Side};
use crate::bridge::{Inbound, LogEvent, OperatorCommand};
use crate::gains::GainRefusal;
use teleop_protocol::safety::{Command, Fault, Refused};
use teleop_protocol::CloseCode;

impl<S: Side> Node<S> {
    /// Drain the network's and the operator's rings, apply them to the
    /// safety machine, and judge the partner's freshness.
    pub(super) fn drain_inputs(&mut self, now_us: u64) {
        while let Ok(m) = self.ports.inbound.pop() {
            match m {
                Inbound::LinkUp => {
                    self.safety.link_up();
                    self.side.new_session();
                    // A new session: the partner's clock may have restarted.
                    self.newest_remote_sent_us = 0;
                    self.last_remote_us = now_us;
                    self.gains_session_start();
                }
                Inbound::GainProposal(p) => self.gain_proposal(&p),
                Inbound::GainAnswer { id, verdict } => self.gain_answer(id, verdict),
                Inbound::GainStart { id, start_us } => self.gain_start(id, start_us, now_us),
                Inbound::LinkDown(f) => self.link_down(f, now_us),
                Inbound::Remote(r) => self.remote_state(r, now_us),
                Inbound::PartnerSwitchOff => self.raise(Fault::PartnerSwitchOff, now_us),
                Inbound::PartnerShutdown => self.raise(Fault::PartnerShutdown, now_us),
            }
        }
        // The backstop for a LinkDown the ring could not take.
        if self.ports.signals.take_link_lost() && self.safety.link() {
            self.link_down(Fault::ConnectionLost, now_us);
        }
        let stale = now_us.saturating_sub(self.last_remote_us)
            > self.timing.remote_timeout.as_micros() as u64;
        if self.safety.link() && stale {
            let was_teleoperating = self.teleoperating;
            if self.safety.fault().is_none() || self.safety.amplifiers() {
                self.safety.raise(Fault::RemoteStale, now_us);
                self.begin_stop(Fault::RemoteStale, was_teleoperating, now_us);
                self.ports.signals.request_close(CloseCode::Watchdog);
            }
            self.remote = None;
        }
        self.operator_commands(now_us);
        if let Some(seq) = self.retune.as_mut().and_then(|r| r.overdue(now_us)) {
            self.gain_refused(seq, GainRefusal::NoAnswer);
        }
        if self.panicked {
            // A panicked controller is never trusted again in this process.
            let _ = self.safety.command(Command::SwitchOff);
        }
        self.log_changes();
    }

    /// One partner state: the watchdog, the scheme's input, and (unless it
    /// was reordered behind a newer one) the partner's flags and echo.
    fn remote_state(&mut self, r: S::Remote, now_us: u64) {
        self.remote = Some(r);
        self.last_remote_us = now_us;
        // A state reordered behind a newer one (UDP, PROTOCOL.md §9.4) feeds
        // the watchdog and the scheme, but its flags and echo are older news
        // than those already taken: a follower's state from before its
        // switch-on, arriving after one from after it, is not its amplifiers
        // going off. Only within the watchdog of the newest: a partner's time
        // far below it is no reordering (a bogus stamp taken before must not
        // hide every later power-down).
        let horizon = self.timing.remote_timeout.as_micros() as u64;
        let sent = S::sent_us(&r);
        if sent.is_some_and(|t| {
            t < self.newest_remote_sent_us && self.newest_remote_sent_us - t <= horizon
        }) {
            return;
        }
        self.newest_remote_sent_us = sent.unwrap_or(0);
        let (a, read) = S::partner_flags(&r);
        if let Some((echo, held)) = S::echo(&r) {
            if echo != self.last_echo_us {
                self.last_echo_us = echo;
                let rtt = now_us.saturating_sub(echo).saturating_sub(held);
                self.rtt_us = Some(rtt as f64);
            }
        }
        // The partner powered down: follow it even if its
        // `SwitchOff` frame never arrived (PROTOCOL.md §5).
        let dropped = self.safety.partner_amplifiers() && !a;
        self.safety.partner(a, read);
        if dropped && self.safety.amplifiers() {
            self.raise(Fault::PartnerPoweredDown, now_us);
        }
    }

    /// The operator's commands, each answered with an acknowledgement.
    fn operator_commands(&mut self, now_us: u64) {
        while let Ok(req) = self.ports.commands.pop() {
            // A switch-off is carried out however late: that is always safe.
            let stale = req.command != OperatorCommand::SwitchOff
                && req
                    .issued_us
                    .is_some_and(|t| now_us.saturating_sub(t) > crate::bridge::COMMAND_EXPIRY_US);
            if let OperatorCommand::Gains(g) = req.command {
                if stale {
                    self.gain_refused(req.seq, crate::gains::GainRefusal::Expired);
                } else {
                    self.gain_request(&g, req.seq, now_us);
                }
                continue;
            }
            let result = match req.command {
                // Nothing clears a hardware condition but the hardware:
                // the e-stop released, the driver answering again.
                // Nor a panic: switching on would clear its latched cause.
                OperatorCommand::SwitchOn | OperatorCommand::Read if self.panicked => {
                    Err(Refused::ControllerPanicked)
                }
                _ if stale => Err(Refused::Expired),
                OperatorCommand::SwitchOn => match (self.hardware, self.last_fault) {
                    // A standing hardware condition is the reason to give,
                    // even when another fault came in this tick (a link
                    // that keeps dropping because the wrapped joint's state
                    // is out of range).
                    (Some(h), _) => Err(Refused::Hardware(h)),
                    // A switch-on queued behind a fault of this very tick
                    // (a stall, say) would clear a cause the operator
                    // never saw.
                    (None, Some((_, t))) if t == now_us => Err(Refused::FaultJustRaised),
                    (None, _) => self.safety.command(Command::SwitchOn),
                },
                OperatorCommand::SwitchOff => {
                    self.ports.signals.request_switch_off();
                    self.hold_until_us = None;
                    self.safety.command(Command::SwitchOff)
                }
                OperatorCommand::Read => self
                    .side
                    .check_read(self.remote.as_ref())
                    .and_then(|()| self.safety.command(Command::Read)),
                OperatorCommand::Gains(_) => Ok(()),
            };
            self.log(match result {
                Ok(()) => LogEvent::Accepted(req.command),
                Err(r) => LogEvent::Refused(req.command, r),
            });
            self.ack = (req.seq, result.err());
            self.acks[(req.seq % crate::bridge::ACKS as u64) as usize] = self.ack;
        }
    }
}
