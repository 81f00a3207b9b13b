//! Communication signal management (001 §1.5.7, eqs 1.12-1.16, after
//! Chopra, Spong and others): waves over a datagram link that loses, repeats,
//! reorders and bunches packets.
//!
//! * The sender ([`CsmSender`]) transmits the running sum of its waves `Σu`
//!   and the time index `t` of the latest one.
//! * The receiver ([`CsmReceiver`]) differences consecutive packets
//!   (`ũ = Σu − Σu_prev`, eq 1.12; `t̃ = t − t_prev`, eq 1.13), so a lost
//!   packet's waves arrive with the next one, and the interpolator spreads them
//!   over the `t̃` ticks they cover (`û = ũ/t̃`, eq 1.14); by Cauchy-Schwarz
//!   that never carries more energy than the waves sent. A packet with
//!   `t ≤ t_prev` is a repeat or arrived out of order and is dropped.
//! * A FIFO of capacity `CAP` smooths the output, one wave per tick. Above
//!   its high-water mark the compressor merges the two oldest samples into one
//!   with the same energy (`ū = sgn(Σû) √(Σû²)`, eq 1.15); below its low-water
//!   mark the expander splits the next sample into two with the same energy
//!   (`sgn(u) √(u²/2)`, eq 1.16). An empty FIFO outputs zero (no energy).
//!   001 leaves the switching rule open ("discrete ON/OFF or a membership
//!   function"); this is the discrete one, with marks at ¾ and ¼ of `CAP`.
//!
//! ## Samples of one period, ticks of any length (a departure from 001)
//! 001's CSM counts energy in samples: `Σu²` in, `Σu²` out, which is the
//! energy `∫½u² dt` only if every sample lasts the same period on both
//! sides. The daemons step by their own measured tick (0.25-2 periods after
//! a late one, `controller_step` of the runtime), and a sample that took
//! 0.5 ms to send and 2 ms to play delivers four times the energy it
//! carried: through the daemons over UDP CSM's observers read −2.3 mJ, and
//! `bilateral`'s test `lossy_wave_channels_stay_passive_on_two_jittering_clocks`
//! (two seeded pacers, simulated time) drove them to −0.19 to −0.43 J in
//! 20 s (of 155-179 J sent), with or without 10 % loss, while with the same
//! pacers on time they never went below zero. The scheme was wrong, not the
//! observer, which integrates the waves over the steps the laws actually
//! took.
//!
//! So each sample here stands for one nominal period `T` (the session's
//! control period): the sender puts the wave `u` it held for `dt` in as
//! `u √(dt/T)` (the same energy `½u² dt` over `T`), and the receiver plays
//! its FIFO out by time, `dt/T` samples per tick, a fraction of the head
//! sample where the tick ends inside it, its output wave carrying the
//! energy of what it consumed (`v = sgn(Σ fᵢ ûᵢ) √(Σ fᵢ ûᵢ² · T/dt)`,
//! eq 1.15 over fractions `fᵢ` of samples). With every tick one period this
//! is 001's CSM exactly; otherwise the energy out never exceeds the energy
//! in, and the cost is amplitude: a sample sent over a short tick is
//! smaller, one over a long tick larger, for one period.

use crate::JointVector;

/// One CSM packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsmPacket<const N: usize> {
    /// `Σu` of every wave sent so far, per joint (√W).
    pub sum: JointVector<N>,
    /// Time index of the latest wave in the sum (ticks, from 1).
    pub index: u64,
}

/// The sending side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsmSender<const N: usize> {
    packet: CsmPacket<N>,
    /// The period one sample stands for (s).
    period: f64,
}

impl<const N: usize> CsmSender<N> {
    /// Nothing sent yet; each sample stands for `period` (s, > 0).
    pub fn new(period: f64) -> Self {
        Self {
            packet: CsmPacket {
                sum: JointVector::zeros(),
                index: 0,
            },
            period,
        }
    }

    /// Add this tick's wave `u` (√W), held for `dt` (s), as the sample
    /// `u √(dt/T)` of one period `T` (the module documentation); returns the
    /// packet to send. A step that is not finite and positive adds nothing.
    pub fn step(&mut self, u: &JointVector<N>, dt: f64) -> CsmPacket<N> {
        let ticks = dt / self.period;
        if ticks.is_finite() && ticks > 0.0 {
            self.packet.sum += u * ticks.sqrt();
        }
        self.packet.index += 1;
        self.packet
    }
}

/// The receiving side with a FIFO of `CAP` samples (`CAP ≥ 4`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsmReceiver<const N: usize, const CAP: usize> {
    last: CsmPacket<N>,
    fifo: [JointVector<N>; CAP],
    head: usize,
    len: usize,
    dropped_packets: u64,
    /// The period one sample stands for (s).
    period: f64,
    /// The sample being played and the fraction of it not yet played.
    playing: (JointVector<N>, f64),
}

impl<const N: usize, const CAP: usize> CsmReceiver<N, CAP> {
    /// An empty receiver whose samples each stand for `period` (s, > 0).
    pub fn new(period: f64) -> Self {
        Self {
            last: CsmPacket {
                sum: JointVector::zeros(),
                index: 0,
            },
            fifo: [JointVector::zeros(); CAP],
            head: 0,
            len: 0,
            dropped_packets: 0,
            period,
            playing: (JointVector::zeros(), 0.0),
        }
    }
}

impl<const N: usize, const CAP: usize> CsmReceiver<N, CAP> {
    const HIGH: usize = CAP * 3 / 4;
    const LOW: usize = CAP / 4;

    /// A packet as it arrives (eqs 1.12-1.14, then the compressor).
    pub fn receive(&mut self, packet: &CsmPacket<N>) {
        if packet.index <= self.last.index || packet.sum.iter().any(|v| !v.is_finite()) {
            self.dropped_packets += 1;
            return;
        }
        let span = packet.index - self.last.index;
        let u = (packet.sum - self.last.sum) / span as f64;
        self.last = *packet;
        // More samples than the FIFO holds are compressed as they come in, so
        // a burst after a long outage costs at most CAP pushes' worth of work.
        let pushes = span.min(CAP as u64 * 4);
        let u = if pushes < span {
            // Merge the surplus into each pushed sample, keeping the energy:
            // `span` samples of `u` are `pushes` samples of `u √(span/pushes)`.
            u * (span as f64 / pushes as f64).sqrt()
        } else {
            u
        };
        for _ in 0..pushes {
            self.push(u);
        }
    }

    /// This tick's output wave (√W) for a tick of `dt` (s): `dt/T` samples
    /// played out, eq 1.15 over the fractions consumed (the module
    /// documentation). The expander acts on each sample taken from the FIFO
    /// while it runs low; an empty FIFO plays zero for the rest of the tick.
    pub fn step(&mut self, dt: f64) -> JointVector<N> {
        let ticks = dt / self.period;
        if !(ticks.is_finite() && ticks > 0.0) {
            return JointVector::zeros();
        }
        // A tick longer than the FIFO plays at most what it holds; bounding
        // `need` bounds the loop whatever `dt` says.
        let mut need = ticks.min(2.0 * CAP as f64);
        let (mut sum, mut energy) = (JointVector::<N>::zeros(), JointVector::<N>::zeros());
        while need > 0.0 {
            if self.playing.1 <= 0.0 {
                let Some(u) = self.take() else {
                    break;
                };
                self.playing = (u, 1.0);
            }
            let (u, left) = self.playing;
            let f = need.min(left);
            sum += u * f;
            energy += u.component_mul(&u) * f;
            self.playing.1 = left - f;
            need -= f;
        }
        JointVector::from_fn(|j, _| sum[j].signum() * (energy[j] / ticks).sqrt())
    }

    /// The next sample from the FIFO, through the expander.
    fn take(&mut self) -> Option<JointVector<N>> {
        let u = self.pop()?;
        if self.len < Self::LOW {
            // Eq 1.16 with n = 2: output one half-energy sample now, keep the other.
            let half = u.map(|x| x.signum() * (x * x / 2.0).sqrt());
            self.push_front(half);
            Some(half)
        } else {
            Some(u)
        }
    }

    /// Samples waiting in the FIFO.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the FIFO is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Packets dropped as repeated, reordered or not finite.
    pub fn dropped_packets(&self) -> u64 {
        self.dropped_packets
    }

    fn push(&mut self, u: JointVector<N>) {
        while self.len >= Self::HIGH.max(2) {
            // Eq 1.15 with n = 2 on the two oldest samples.
            let a = self.pop().unwrap_or_else(JointVector::zeros);
            let b = self.pop().unwrap_or_else(JointVector::zeros);
            let merged = JointVector::from_fn(|j, _| {
                (a[j] + b[j]).signum() * (a[j] * a[j] + b[j] * b[j]).sqrt()
            });
            self.push_front(merged);
        }
        let tail = (self.head + self.len) % CAP;
        self.fifo[tail] = u;
        self.len += 1;
    }

    fn push_front(&mut self, u: JointVector<N>) {
        self.head = (self.head + CAP - 1) % CAP;
        self.fifo[self.head] = u;
        self.len += 1;
    }

    fn pop(&mut self) -> Option<JointVector<N>> {
        if self.len == 0 {
            return None;
        }
        let u = self.fifo[self.head];
        self.head = (self.head + 1) % CAP;
        self.len -= 1;
        Some(u)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;
    use proptest::prelude::*;

    const T: f64 = 1e-3;

    #[test]
    fn in_order_packets_pass_through() {
        let mut tx = CsmSender::<1>::new(T);
        let mut rx = CsmReceiver::<1, 16>::new(T);
        // Keep the FIFO above its low mark so that the expander stays off.
        for u in [1.0, 1.0, 1.0, 1.0, 1.0] {
            rx.receive(&tx.step(&Vector1::new(u), T));
        }
        for u in [2.0, -3.0, 0.5] {
            rx.receive(&tx.step(&Vector1::new(u), T));
        }
        let out: Vec<f64> = (0..5).map(|_| rx.step(T)[0]).collect();
        assert_eq!(&out[..4], &[1.0; 4]);
        // Below the low-water mark (¼ of 16) the expander halves the energy
        // of each sample it outputs and keeps the other half (eq 1.16).
        assert!((out[4] - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_lost_packet_is_interpolated_from_the_next() {
        // Eq 1.14: waves 2 and 4 sent, packet of wave 2 lost: the next packet
        // spreads 6 over two ticks.
        let mut tx = CsmSender::<1>::new(T);
        let mut rx = CsmReceiver::<1, 64>::new(T);
        let _lost = tx.step(&Vector1::new(2.0), T);
        rx.receive(&tx.step(&Vector1::new(4.0), T));
        assert_eq!(rx.len(), 2);
        let p = tx.step(&Vector1::new(1.0), T);
        rx.receive(&p);
        rx.receive(&p); // a repeat is dropped
        assert_eq!(rx.dropped_packets(), 1);
        assert_eq!(rx.len(), 3);
    }

    /// Hand-derived: a wave of 2 √W held for half a period is the sample
    /// `2 √½` (`û² = 2`); a tick of 1.5 periods then plays it and half of
    /// the next sample (1): `v = √((2 + ½·1)/1.5)`, the energy
    /// `½(2 + ½)T` of what it consumed.
    #[test]
    fn samples_stand_for_one_period_whatever_the_ticks() {
        let mut tx = CsmSender::<1>::new(T);
        let mut rx = CsmReceiver::<1, 16>::new(T);
        let mut sent = 0.0;
        for (u, dt) in [
            (2.0, 0.5 * T),
            (1.0, T),
            (1.0, T),
            (1.0, T),
            (1.0, T),
            (1.0, T),
        ] {
            rx.receive(&tx.step(&Vector1::new(u), dt));
            sent += 0.5 * u * u * dt;
        }
        let v = rx.step(1.5 * T)[0];
        assert!((v - (2.5f64 / 1.5).sqrt()).abs() < 1e-12, "{v}");
        // The rest: 4.5 samples of 1, played over ticks of 0.5 and 2 periods.
        let mut out = 0.5 * v * v * 1.5 * T;
        for dt in [0.5 * T, 2.0 * T, 2.0 * T, 2.0 * T] {
            let v = rx.step(dt)[0];
            out += 0.5 * v * v * dt;
        }
        assert!(out <= sent * (1.0 + 1e-12), "{out} J out of {sent} J");
    }

    proptest! {
        /// Whatever the link does (loss, repeats, reordering, bursts) and
        /// however long each side's ticks are (0.25-2 periods, as the
        /// daemons step), the output never carries more energy than the
        /// waves sent, over every prefix, and the FIFO never overflows.
        #[test]
        fn never_outputs_more_energy_than_was_sent(
            waves in proptest::collection::vec(-5.0f64..5.0, 1..400),
            fate in proptest::collection::vec(0u8..6, 1..400),
            send_ticks in proptest::collection::vec(0.25f64..2.0, 1..50),
            play_ticks in proptest::collection::vec(0.25f64..2.0, 1..50),
        ) {
            let mut tx = CsmSender::<1>::new(T);
            let mut rx = CsmReceiver::<1, 32>::new(T);
            let (mut sent_energy, mut out_energy) = (0.0, 0.0);
            let mut held: Option<CsmPacket<1>> = None;
            let mut previous: Option<CsmPacket<1>> = None;
            for (k, u) in waves.iter().enumerate() {
                let dt = send_ticks[k % send_ticks.len()] * T;
                sent_energy += 0.5 * u * u * dt;
                let p = tx.step(&Vector1::new(*u), dt);
                match fate[k % fate.len()] {
                    0 => {}                                  // lost
                    1 => { held = Some(p); }                 // late: arrives later
                    2 => { rx.receive(&p); rx.receive(&p); } // repeated
                    3 => {                                   // reordered
                        rx.receive(&p);
                        if let Some(old) = previous { rx.receive(&old); }
                    }
                    _ => {
                        rx.receive(&p);
                        if let Some(h) = held.take() { rx.receive(&h); }
                    }
                }
                previous = Some(p);
                for i in 0..(k % 3) {
                    let dt = play_ticks[(k + i) % play_ticks.len()] * T;
                    let y = rx.step(dt)[0];
                    out_energy += 0.5 * y * y * dt;
                }
                prop_assert!(out_energy <= sent_energy * (1.0 + 1e-12) + 1e-15);
                prop_assert!(rx.len() <= 32);
            }
        }
    }
}
