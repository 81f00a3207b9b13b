//! The follower's half of every scheme.

use super::channel::{Port, WaveLink};
use super::{Downlink, PebVariant, Scheme, SchemeSettings, Uplink};
use crate::error::ControlError;
use crate::follower::LeaderState;
use crate::scheme::kfb::{FourChannel, KfbSlave};
use crate::scheme::model_mediated::{ContactEstimator, JointContact};
use crate::scheme::passivity::{PassivityObserver, PortEnergy};
use crate::scheme::peb::{PdCoupling, PebForm, VelocityPi};
use crate::scheme::wave::{WaveSlave, WaveTransform};
use crate::JointVector;

/// What the follower does this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowerCommand<const N: usize> {
    /// Track this reference through TSMCSPO (`FollowerController`).
    Track(LeaderState<N>),
    /// Apply this joint torque (N·m, gravity not included) through the
    /// valve force loops.
    Torque(JointVector<N>),
}

/// What the follower's law is given each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerInput<const N: usize> {
    /// Encoder positions (rad).
    pub position: JointVector<N>,
    /// The SPO's reaction-torque estimate `τ̂_e` of this tick (N·m).
    pub reaction_torque: JointVector<N>,
    /// The force/torque sensor's reading as joint torque (N·m), if fitted.
    pub sensed_torque: Option<JointVector<N>>,
    /// Period (s).
    pub dt: f64,
}

/// The follower's law of a scheme: [`receive`](Self::receive) each packet
/// from the leader, then per tick [`command`](Self::command) and
/// [`packet`](Self::packet) (see [`super::LeaderLaw`] for why two calls).
#[derive(Debug, Clone, Copy)]
pub struct FollowerLaw<const N: usize> {
    settings: SchemeSettings<N>,
    held: Downlink<N>,
    port: Port<N>,
    waves: WaveLink<N>,
    slave: WaveSlave<N>,
    pi: VelocityPi<N>,
    kfb: KfbSlave<N>,
    estimator: ContactEstimator<N>,
    contact: [JointContact; N],
    /// Channel torque of this tick (channel → device, N·m).
    channel: JointVector<N>,
    wave: JointVector<N>,
    /// The reaction torque of this tick's packet (N·m).
    reflected: JointVector<N>,
}

impl<const N: usize> FollowerLaw<N> {
    /// The law for `settings`, holding the leader at rest at `start` (rad)
    /// until its first packet.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a parameter out of range.
    pub fn new(settings: SchemeSettings<N>, start: JointVector<N>) -> Result<Self, ControlError> {
        settings.validate()?;
        let transform = WaveTransform::impedance(&settings.wave_impedance)?;
        let form = match settings.peb_form {
            PebVariant::PositionCorrected => PebForm::PositionCorrected,
            _ => PebForm::VelocityPi,
        };
        let tau_c = JointVector::repeat(settings.follower_velocity_filter);
        Ok(Self {
            settings,
            held: Downlink::at_rest(start),
            port: Port::new(&settings, settings.follower_velocity_filter),
            waves: WaveLink::new(settings.playout, settings.period),
            slave: WaveSlave::new(transform, settings.slave_cutoff),
            pi: VelocityPi::new(settings.kp, settings.kd, form),
            kfb: KfbSlave::new(settings.kp, settings.kd, tau_c),
            estimator: ContactEstimator::new(settings.estimator),
            contact: [JointContact::default(); N],
            channel: JointVector::zeros(),
            wave: JointVector::zeros(),
            reflected: JointVector::zeros(),
        })
    }

    /// The scheme.
    pub fn scheme(&self) -> Scheme {
        self.settings.scheme
    }

    /// Scale the channel by the force-reflection gain `k` from the next
    /// tick on (a run-time change, ramped by the caller).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a gain the scheme cannot use
    /// ([`SchemeSettings::validate`]); the gain is then not used.
    pub fn set_force_gain(&mut self, k: JointVector<N>) -> Result<(), ControlError> {
        let settings = SchemeSettings {
            force_gain: k,
            ..self.settings
        };
        settings.validate()?;
        self.settings = settings;
        Ok(())
    }

    /// The passivity observer of the follower's side of the channel (as
    /// [`super::LeaderLaw::observer`]).
    pub fn observer(&self) -> &PassivityObserver {
        &self.port.observer
    }

    /// The energies through the follower's port (J).
    pub fn port_energy(&self) -> PortEnergy {
        self.port.energy
    }

    /// The newest packet from the leader.
    pub fn held(&self) -> &Downlink<N> {
        &self.held
    }

    /// The leader's state as the tracking law and the supervision see it.
    pub fn reference(&self) -> LeaderState<N> {
        LeaderState {
            position: self.held.position,
            velocity: self.held.velocity,
            operator_torque: self.held.operator_torque,
        }
    }

    /// The position error as the law itself sees it (rad), where it keeps
    /// one apart from the received position: eq 4.3's integral of the
    /// velocity error under PEB's velocity-PI form (001 Fig 5.4), or the
    /// transmitted position error in the position-corrected form. `None`
    /// for the other schemes and PEB's PD form, whose error is the received
    /// position minus the encoder's.
    pub fn controller_error(&self) -> Option<JointVector<N>> {
        (self.settings.scheme == Scheme::Peb && self.settings.peb_form != PebVariant::Pd)
            .then(|| self.pi.position_error())
    }

    /// Teleoperation (re)starts with both arms aligned: restart the local
    /// filters, eq 4.3's integral and the contact model.
    pub fn reset(&mut self) {
        self.port.reset();
        self.slave.reset();
        self.pi.reset();
        self.kfb.reset();
        self.estimator.reset();
    }

    /// A new session (the link came up again): the partner numbers its
    /// packets from 1 again and starts its wave integrals and energies from
    /// zero (PROTOCOL.md §2.1), so everything the channel accumulated goes:
    /// the held packet (kept at rest where it was), this side's packet
    /// index, the wave receivers, the port's energies and its passivity
    /// observer, and the local filters as at [`Self::reset`]. Holding the
    /// old session's index would ignore the new partner's packets until its
    /// index passed it, tracking a stale pose, then jump.
    pub fn new_session(&mut self) {
        let s = self.settings;
        self.held = Downlink::at_rest(self.held.position);
        self.port = Port::new(&s, s.follower_velocity_filter);
        self.waves = WaveLink::new(s.playout, s.period);
        self.reset();
        self.contact = [JointContact::default(); N];
        self.channel = JointVector::zeros();
        self.wave = JointVector::zeros();
        self.reflected = JointVector::zeros();
    }

    /// The state of an index-0 packet, keeping the newest index seen.
    fn stateless(p: &Downlink<N>, index: u64) -> Downlink<N> {
        Downlink {
            index,
            position: p.position,
            velocity: p.velocity,
            operator_torque: p.operator_torque,
            ..Downlink::at_rest(p.position)
        }
    }

    /// A packet from the leader (every one that arrives, in arrival order):
    /// as [`super::LeaderLaw::receive`].
    pub fn receive(&mut self, p: &Downlink<N>) {
        if p.index == 0 {
            // The other side is not running its law: its state, no scheme data.
            self.held = Self::stateless(p, self.held.index);
            return;
        }
        let s = self.settings.scheme;
        self.waves.receive(s, &p.wave, &p.wave_energy, p.index);
        self.port.observer.receive(p.energy_in);
        if p.index > self.held.index {
            self.held = *p;
        }
    }

    /// This tick's command.
    pub fn command(&mut self, input: &FollowerInput<N>) -> FollowerCommand<N> {
        let st = self.settings;
        let (q, dt) = (&input.position, input.dt);
        let v = self.port.sense(q, dt);
        let h = self.held;
        let coupling = PdCoupling {
            kp: st.kp,
            kd: st.kd,
        };
        self.reflected = input.reaction_torque;
        let torque = match st.scheme {
            Scheme::TsmcspoImpedance => return FollowerCommand::Track(self.reference()),
            Scheme::Peb => match st.peb_form {
                PebVariant::Pd => coupling.torque((q, &v), (&h.position, &h.velocity)),
                _ => self.pi.step((&h.position, &h.velocity), (q, &v), dt),
            },
            Scheme::Kfb => {
                self.reflected = input.sensed_torque.unwrap_or(input.reaction_torque);
                self.kfb.step(&h.position, q, dt)
            }
            Scheme::FourChannel => FourChannel {
                motion: coupling,
                remote_force: JointVector::repeat(st.remote_force),
                local_force: JointVector::repeat(st.local_force),
            }
            .slave(
                (q, &v),
                (&h.position, &h.velocity),
                &h.operator_torque.component_div(&st.force_gain),
                &input.reaction_torque,
            ),
            Scheme::Wave | Scheme::WaveIntegral | Scheme::Csm => {
                let incoming = self.waves.incoming(st.scheme, &h.wave, dt);
                let incoming = self.port.passive_wave(&incoming, dt);
                let (gain, offset) = self.pi.affine(&v, dt);
                let s = self.slave.step_affine(&gain, &offset, &incoming, dt);
                self.pi.commit(&s.velocity, &v, dt);
                self.wave = s.wave;
                self.port.waves(&s.wave, &incoming);
                s.force
            }
            Scheme::ModelMediated => {
                self.contact = self.estimator.step(q, &input.reaction_torque, dt);
                self.kfb.step(&h.position, q, dt)
            }
        };
        self.channel = self.port.passive(&torque, dt);
        FollowerCommand::Torque(self.channel)
    }

    /// This tick's packet, after the station has run: the follower's
    /// position (rad), the velocity to send (rad/s; `None`: the law's
    /// filtered rate) and, under `tsmcspo-impedance`, the controller's `τ̂_e`
    /// of this tick (N·m), which is also the port's channel torque there
    /// (the power the channel delivers to the environment side).
    pub fn packet(
        &mut self,
        q: &JointVector<N>,
        velocity: Option<&JointVector<N>>,
        tracked_reaction: Option<&JointVector<N>>,
        dt: f64,
    ) -> Uplink<N> {
        let s = self.settings.scheme;
        if let Some(r) = tracked_reaction {
            self.reflected = *r;
            self.channel = *r;
        }
        self.port.sense_once(q, dt);
        let v = self.port.velocity;
        let index = self.port.account(&self.channel, dt);
        let (wave, wave_energy) = self.waves.outgoing(s, &self.wave, dt);
        Uplink {
            index,
            position: *q,
            velocity: velocity.copied().unwrap_or(v),
            reaction_torque: self.reflected,
            wave,
            wave_energy,
            contact: self.contact,
            energy_in: self.port.observer.local().input,
        }
    }
}
