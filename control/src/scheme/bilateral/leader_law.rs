//! The leader's half of every scheme.

use super::channel::{Port, WaveLink};
use super::{Downlink, Scheme, SchemeSettings, Uplink};
use crate::error::ControlError;
use crate::scheme::kfb::FourChannel;
use crate::scheme::model_mediated::render;
use crate::scheme::passivity::{PassivityObserver, PortEnergy};
use crate::scheme::peb::PdCoupling;
use crate::scheme::wave::{WaveMaster, WaveTransform};
use crate::JointVector;

/// What the leader applies this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LeaderCommand<const N: usize> {
    /// Eq 38 of 000 (the impedance controller) with this reaction torque (N·m).
    Impedance {
        /// `τ̂_e` to reflect, after any passivity control (follower N·m).
        reaction_torque: JointVector<N>,
    },
    /// A motor torque (leader N·m), already scaled by `k_f`.
    Torque(JointVector<N>),
}

/// The leader's law of a scheme: [`receive`](Self::receive) each packet
/// from the follower, then per tick [`command`](Self::command) and
/// [`packet`](Self::packet).
///
/// Why two calls per tick and not one: under `tsmcspo-impedance` the packet
/// carries the observer's velocity and `τ̂_h` that the station computes
/// together with the command (eq 38), so the packet is made after it.
#[derive(Debug, Clone, Copy)]
pub struct LeaderLaw<const N: usize> {
    settings: SchemeSettings<N>,
    held: Uplink<N>,
    port: Port<N>,
    waves: WaveLink<N>,
    master: WaveMaster<N>,
    /// Channel torque of this tick (channel → device, follower N·m).
    channel: JointVector<N>,
    /// Outgoing wave `u_m` of this tick (√W).
    wave: JointVector<N>,
}

impl<const N: usize> LeaderLaw<N> {
    /// The law for `settings`, holding the follower at rest at `start` (rad)
    /// until its first packet.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a parameter out of range.
    pub fn new(settings: SchemeSettings<N>, start: JointVector<N>) -> Result<Self, ControlError> {
        settings.validate()?;
        let transform = WaveTransform::impedance(&settings.wave_impedance)?;
        Ok(Self {
            settings,
            held: Uplink::at_rest(start),
            port: Port::new(&settings, settings.leader_velocity_filter),
            waves: WaveLink::new(settings.playout, settings.period),
            master: WaveMaster::new(transform, settings.master_cutoff),
            channel: JointVector::zeros(),
            wave: JointVector::zeros(),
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

    /// The passivity observer of the leader's side of the channel (on the
    /// waves under `wave`, `wave-integral` and `csm`, on the port otherwise).
    pub fn observer(&self) -> &PassivityObserver {
        &self.port.observer
    }

    /// The energies through the leader device's port (J).
    pub fn port_energy(&self) -> PortEnergy {
        self.port.energy
    }

    /// The newest packet from the follower.
    pub fn held(&self) -> &Uplink<N> {
        &self.held
    }

    /// Teleoperation (re)starts: restart the local filters. The channel's
    /// cumulative state (wave integrals, CSM index, energies) runs on for
    /// the session, as the other side's does.
    pub fn reset(&mut self) {
        self.port.reset();
        self.master.reset();
    }

    /// A new session (the link came up again): as
    /// [`super::FollowerLaw::new_session`], the held packet, this side's
    /// packet index, the wave receivers, the port's energies and its
    /// passivity observer start again, and the local filters restart.
    pub fn new_session(&mut self) {
        let s = self.settings;
        self.held = Uplink::at_rest(self.held.position);
        self.port = Port::new(&s, s.leader_velocity_filter);
        self.waves = WaveLink::new(s.playout, s.period);
        self.reset();
        self.channel = JointVector::zeros();
        self.wave = JointVector::zeros();
    }

    /// The state of an index-0 packet, keeping the newest index seen.
    fn stateless(p: &Uplink<N>, index: u64) -> Uplink<N> {
        Uplink {
            index,
            position: p.position,
            velocity: p.velocity,
            reaction_torque: p.reaction_torque,
            ..Uplink::at_rest(p.position)
        }
    }

    /// A packet from the follower (every one that arrives, in arrival order).
    /// The newest by index is held, and the wave data of each is used; a
    /// packet of index 0 (the follower not running its law) is held for its
    /// state alone.
    pub fn receive(&mut self, p: &Uplink<N>) {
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

    /// This tick's command from the encoder reading `q` (rad) and the
    /// observer's operator torque `tau_h` (leader N·m), period `dt` (s).
    pub fn command(
        &mut self,
        q: &JointVector<N>,
        tau_h: &JointVector<N>,
        dt: f64,
    ) -> LeaderCommand<N> {
        let st = self.settings;
        let v = self.port.sense(q, dt);
        let h = self.held;
        let coupling = PdCoupling {
            kp: st.kp,
            kd: st.kd,
        };
        let channel = match st.scheme {
            Scheme::TsmcspoImpedance | Scheme::Kfb => -h.reaction_torque,
            Scheme::Peb => coupling.torque((q, &v), (&h.position, &h.velocity)),
            Scheme::FourChannel => FourChannel {
                motion: coupling,
                remote_force: JointVector::repeat(st.remote_force),
                local_force: JointVector::repeat(st.local_force),
            }
            .master(
                (q, &v),
                (&h.position, &h.velocity),
                &h.reaction_torque,
                &tau_h.component_div(&st.force_gain),
            ),
            Scheme::Wave | Scheme::WaveIntegral | Scheme::Csm => {
                let incoming = self.waves.incoming(st.scheme, &h.wave, dt);
                let incoming = self.port.passive_wave(&incoming, dt);
                let m = self.master.step(&v, &incoming, dt);
                self.wave = m.wave;
                self.port.waves(&m.wave, &incoming);
                -m.force
            }
            Scheme::ModelMediated => render(&h.contact, q, st.estimator.max_stiffness),
        };
        self.channel = self.port.passive(&channel, dt);
        match st.scheme {
            Scheme::TsmcspoImpedance => LeaderCommand::Impedance {
                reaction_torque: -self.channel,
            },
            _ => LeaderCommand::Torque(self.channel.component_mul(&st.force_gain)),
        }
    }

    /// This tick's packet: the leader's position (rad), the velocity the
    /// station sends (rad/s; `None`: the law's filtered rate) and `τ̂_h`
    /// (N·m). Records the port's power for the passivity observer.
    pub fn packet(
        &mut self,
        q: &JointVector<N>,
        velocity: Option<&JointVector<N>>,
        tau_h: &JointVector<N>,
        dt: f64,
    ) -> Downlink<N> {
        let s = self.settings.scheme;
        let v = self.port.velocity;
        let index = self.port.account(&self.channel, dt);
        let (wave, wave_energy) = self.waves.outgoing(s, &self.wave, dt);
        Downlink {
            index,
            position: *q,
            velocity: velocity.copied().unwrap_or(v),
            operator_torque: *tau_h,
            wave,
            wave_energy,
            energy_in: self.port.observer.local().input,
        }
    }
}
