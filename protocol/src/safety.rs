//! The safety state machine shared by both daemons (000 §4.1).
//!
//! Amplifiers are commanded down at start and stay down until the link is
//! authenticated **and** the operator switches them on. The operator then
//! presses Read on the leader, then on the follower. The follower then
//! *aligns*: it moves to the leader's pose along a rate-limited path while
//! the leader holds with a soft spring (`teleop_control::align`); once the
//! follower's station reports both within the tolerance ([`Safety::aligned`])
//! the follower teleoperates and reports `read` to the leader, which then
//! teleoperates too. Teleoperation runs while both sides are switched on and
//! have Read pressed, and the follower is aligned. SWITCH OFF powers down at
//! any time, alignment included. Every fault powers down and latches its cause; only switching on
//! again over a re-established link clears it.

mod fault;
pub use fault::{Fault, HardwareFault, StopCategory};

/// An operator action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// SWITCH ON: power the amplifiers.
    SwitchOn,
    /// SWITCH OFF: power down (both sides).
    SwitchOff,
    /// Read: start streaming/following (leader first, then follower).
    Read,
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refused {
    /// The link is not up and authenticated.
    #[error("the link is not up")]
    LinkDown,
    /// Read needs the amplifiers on.
    #[error("switch the amplifiers on first")]
    AmplifiersOff,
    /// The follower's Read needs the leader's Read first.
    #[error("press Read on the leader first")]
    LeaderNotReading,
    /// The follower's Read needs the leader's pose within the follower's
    /// joint limits: the alignment could not reach it.
    #[error(
        "joint {joint}: the leader's pose is outside the follower's joint limits; the follower cannot align to it, move the leader within them first"
    )]
    OutOfReach {
        /// Joint index.
        joint: u8,
    },
    /// The hardware is not ready (driver, e-stop, amplifier, encoders).
    #[error("the hardware is not ready: {0}")]
    Hardware(HardwareFault),
    /// The control thread panicked: this process never powers the arm
    /// again, and its latched cause stays.
    #[error(
        "the control thread panicked, and this process never powers the arm again: restart the daemon"
    )]
    ControllerPanicked,
    /// A fault was latched in the tick that handled this switch-on (it was
    /// queued before the operator could have seen the fault).
    #[error(
        "a fault was raised as this command was handled (the log names it; /status keeps the first cause latched): read it, then switch on again"
    )]
    FaultJustRaised,
    /// The command waited too long for the control thread (a stall, a busy
    /// loop) and was dropped rather than carried out late.
    #[error(
        "the command waited over 0.5 s for the control thread (stalled or busy) and was dropped: give it again"
    )]
    Expired,
}

/// A change the daemon logs (one structured event each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// Link green/red.
    Link(bool),
    /// Amplifiers on/off, with the fault that powered them down, if any.
    Amplifiers(bool, Option<Fault>),
    /// Teleoperation started/stopped.
    Teleoperation(bool),
    /// Alignment (follower: moving to the leader's pose; leader: holding
    /// on its spring until the follower is aligned) started/ended.
    Alignment(bool),
}

/// Which side this machine runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Leader.
    Leader,
    /// Follower.
    Follower,
}

/// The safety state of one daemon.
#[derive(Debug, Clone)]
pub struct Safety {
    side: Side,
    link: bool,
    amplifiers: bool,
    read: bool,
    partner_amplifiers: bool,
    partner_read: bool,
    fault: Option<(Fault, u64)>,
    teleoperating: bool,
    /// Follower: the station reported the alignment done since Read.
    aligned: bool,
    aligning: bool,
    changes: Vec<Change>,
}

impl Safety {
    /// At start: link down, amplifiers commanded off.
    pub fn new(side: Side) -> Self {
        Self {
            side,
            link: false,
            amplifiers: false,
            read: false,
            partner_amplifiers: false,
            partner_read: false,
            fault: None,
            teleoperating: false,
            aligned: false,
            aligning: false,
            changes: Self::change_buffer(),
        }
    }

    /// Room for the changes of many operator commands and faults in one
    /// tick, allocated here so that the control thread, which takes every
    /// change each tick ([`Safety::next_change`]), never grows it.
    fn change_buffer() -> Vec<Change> {
        let mut changes = Vec::with_capacity(64);
        changes.push(Change::Amplifiers(false, None));
        changes
    }

    /// Whether the amplifiers must be powered now.
    pub fn amplifiers(&self) -> bool {
        self.amplifiers
    }

    /// Whether Read has been pressed on this side.
    pub fn read(&self) -> bool {
        self.read
    }

    /// Link status (green when true).
    pub fn link(&self) -> bool {
        self.link
    }

    /// Whether teleoperation runs: link up, both sides on and reading, and
    /// (follower) aligned.
    pub fn teleoperating(&self) -> bool {
        self.teleoperating
    }

    /// Whether this side is in its alignment phase. Follower: link up, both
    /// sides on and reading, not yet aligned. Leader: link up, on and
    /// reading, the follower not yet reporting `read` (it is aligning, or
    /// its Read has not been pressed yet).
    pub fn aligning(&self) -> bool {
        self.aligning
    }

    /// The `read` flag this side reports in its state frames: the leader's
    /// Read; the follower's only once it teleoperates, so that the leader
    /// starts reflecting forces only after the alignment (PROTOCOL.md §5).
    pub fn reported_read(&self) -> bool {
        match self.side {
            Side::Leader => self.read,
            Side::Follower => self.teleoperating,
        }
    }

    /// The follower's station reports the alignment done: teleoperation
    /// starts if the conditions still hold. Ignored outside the alignment
    /// and on the leader.
    pub fn aligned(&mut self) {
        if self.side == Side::Follower && self.aligning {
            self.aligned = true;
            self.update();
        }
    }

    /// The latched fault and when it happened (µs), if any.
    pub fn fault(&self) -> Option<(Fault, u64)> {
        self.fault
    }

    /// Take the changes since the last call (for logging).
    pub fn drain_changes(&mut self) -> impl Iterator<Item = Change> + '_ {
        self.changes.drain(..)
    }

    /// Take the oldest change not yet taken. Keeps the buffer's capacity, so
    /// a caller that takes every change each tick never allocates.
    pub fn next_change(&mut self) -> Option<Change> {
        (!self.changes.is_empty()).then(|| self.changes.remove(0))
    }

    fn update(&mut self) {
        let ready = self.link
            && self.amplifiers
            && self.read
            && self.partner_amplifiers
            && self.partner_read;
        // Any interruption (switch-off, a fault, the link) cancels the
        // alignment and a later Read aligns again.
        if !ready {
            self.aligned = false;
        }
        let (t, aligning) = match self.side {
            Side::Follower => (ready && self.aligned, ready && !self.aligned),
            Side::Leader => (ready, self.link && self.amplifiers && self.read && !ready),
        };
        if aligning != self.aligning {
            self.aligning = aligning;
            self.changes.push(Change::Alignment(aligning));
        }
        if t != self.teleoperating {
            self.teleoperating = t;
            self.changes.push(Change::Teleoperation(t));
        }
    }

    fn power_down(&mut self, fault: Option<Fault>) {
        if self.amplifiers {
            self.changes.push(Change::Amplifiers(false, fault));
        }
        self.amplifiers = false;
        self.read = false;
        self.update();
    }

    /// The session was authorised.
    pub fn link_up(&mut self) {
        if !self.link {
            self.link = true;
            self.changes.push(Change::Link(true));
        }
        self.partner_amplifiers = false;
        self.partner_read = false;
        self.update();
    }

    /// The link is gone: power down and latch `fault` at `now_us`.
    pub fn link_down(&mut self, fault: Fault, now_us: u64) {
        if self.link {
            self.link = false;
            self.changes.push(Change::Link(false));
        }
        self.partner_amplifiers = false;
        self.partner_read = false;
        self.raise(fault, now_us);
    }

    /// A fault: power down and latch it (the first cause is kept).
    pub fn raise(&mut self, fault: Fault, now_us: u64) {
        if self.fault.is_none() {
            self.fault = Some((fault, now_us));
        }
        self.power_down(Some(fault));
    }

    /// Whether the partner's latest state frame said its amplifiers were on.
    pub fn partner_amplifiers(&self) -> bool {
        self.partner_amplifiers
    }

    /// What the partner reports of itself in its state frames.
    pub fn partner(&mut self, amplifiers: bool, read: bool) {
        self.partner_amplifiers = amplifiers;
        self.partner_read = read;
        self.update();
    }

    /// An operator command.
    ///
    /// # Errors
    /// [`Refused`] if the procedure does not allow it now; nothing changes then.
    pub fn command(&mut self, cmd: Command) -> Result<(), Refused> {
        match cmd {
            Command::SwitchOff => self.power_down(None),
            Command::SwitchOn => {
                if !self.link {
                    return Err(Refused::LinkDown);
                }
                self.fault = None;
                if !self.amplifiers {
                    self.amplifiers = true;
                    self.changes.push(Change::Amplifiers(true, None));
                }
                self.update();
            }
            Command::Read => {
                if !self.link {
                    return Err(Refused::LinkDown);
                }
                if !self.amplifiers {
                    return Err(Refused::AmplifiersOff);
                }
                if self.side == Side::Follower && !self.partner_read {
                    return Err(Refused::LeaderNotReading);
                }
                self.read = true;
                self.update();
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::CloseCode;

    #[test]
    fn procedure_of_000() {
        let mut l = Safety::new(Side::Leader);
        let mut f = Safety::new(Side::Follower);
        assert!(!l.amplifiers());
        assert_eq!(l.command(Command::SwitchOn), Err(Refused::LinkDown));
        l.link_up();
        f.link_up();
        assert_eq!(l.command(Command::Read), Err(Refused::AmplifiersOff));
        l.command(Command::SwitchOn).unwrap();
        f.command(Command::SwitchOn).unwrap();
        assert_eq!(f.command(Command::Read), Err(Refused::LeaderNotReading));
        l.command(Command::Read).unwrap();
        assert!(l.aligning() && !l.teleoperating());
        f.partner(true, true);
        f.command(Command::Read).unwrap();
        // The follower aligns first, and tells the leader nothing yet.
        assert!(f.aligning() && !f.teleoperating() && !f.reported_read());
        l.partner(true, f.reported_read());
        assert!(l.aligning() && !l.teleoperating());
        f.aligned();
        assert!(!f.aligning() && f.teleoperating() && f.reported_read());
        l.partner(true, f.reported_read());
        assert!(l.teleoperating() && f.teleoperating() && !l.aligning());
        // a fault powers down and latches; re-linking alone does not power up
        f.link_down(Fault::Closed(CloseCode::Watchdog), 42);
        assert!(!f.amplifiers() && !f.teleoperating());
        assert_eq!(f.fault(), Some((Fault::Closed(CloseCode::Watchdog), 42)));
        f.link_up();
        assert!(!f.amplifiers() && f.fault().is_some());
        f.command(Command::SwitchOn).unwrap();
        assert!(f.fault().is_none() && !f.read());
        let changes: Vec<_> = f.drain_changes().collect();
        assert!(changes.contains(&Change::Amplifiers(
            false,
            Some(Fault::Closed(CloseCode::Watchdog))
        )));
        assert!(changes.contains(&Change::Teleoperation(false)));
        // Read again aligns again; switch-off cancels the alignment.
        f.partner(true, true);
        f.command(Command::Read).unwrap();
        assert!(f.aligning());
        f.command(Command::SwitchOff).unwrap();
        assert!(!f.aligning() && !f.teleoperating());
        f.aligned();
        assert!(!f.teleoperating(), "aligned outside the phase is ignored");
        let changes: Vec<_> = f.drain_changes().collect();
        assert!(changes.contains(&Change::Alignment(true)));
        assert!(changes.contains(&Change::Alignment(false)));
    }
}
