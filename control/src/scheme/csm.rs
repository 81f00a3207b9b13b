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
}

impl<const N: usize> Default for CsmSender<N> {
    fn default() -> Self {
        Self {
            packet: CsmPacket {
                sum: JointVector::zeros(),
                index: 0,
            },
        }
    }
}

impl<const N: usize> CsmSender<N> {
    /// Add this tick's wave; returns the packet to send.
    pub fn step(&mut self, u: &JointVector<N>) -> CsmPacket<N> {
        self.packet.sum += u;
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
}

impl<const N: usize, const CAP: usize> Default for CsmReceiver<N, CAP> {
    fn default() -> Self {
        Self {
            last: CsmPacket {
                sum: JointVector::zeros(),
                index: 0,
            },
            fifo: [JointVector::zeros(); CAP],
            head: 0,
            len: 0,
            dropped_packets: 0,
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

    /// This tick's output wave (the expander acts when the FIFO runs low).
    pub fn step(&mut self) -> JointVector<N> {
        let Some(u) = self.pop() else {
            return JointVector::zeros();
        };
        if self.len < Self::LOW {
            // Eq 1.16 with n = 2: output one half-energy sample now, keep the other.
            let half = u.map(|x| x.signum() * (x * x / 2.0).sqrt());
            self.push_front(half);
            half
        } else {
            u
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

    #[test]
    fn in_order_packets_pass_through() {
        let mut tx = CsmSender::<1>::default();
        let mut rx = CsmReceiver::<1, 16>::default();
        // Keep the FIFO above its low mark so that the expander stays off.
        for u in [1.0, 1.0, 1.0, 1.0, 1.0] {
            rx.receive(&tx.step(&Vector1::new(u)));
        }
        for u in [2.0, -3.0, 0.5] {
            rx.receive(&tx.step(&Vector1::new(u)));
        }
        let out: Vec<f64> = (0..5).map(|_| rx.step()[0]).collect();
        assert_eq!(&out[..4], &[1.0; 4]);
        // Below the low-water mark (¼ of 16) the expander halves the energy
        // of each sample it outputs and keeps the other half (eq 1.16).
        assert!((out[4] - 0.5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn a_lost_packet_is_interpolated_from_the_next() {
        // Eq 1.14: waves 2 and 4 sent, packet of wave 2 lost: the next packet
        // spreads 6 over two ticks.
        let mut tx = CsmSender::<1>::default();
        let mut rx = CsmReceiver::<1, 64>::default();
        let _lost = tx.step(&Vector1::new(2.0));
        rx.receive(&tx.step(&Vector1::new(4.0)));
        assert_eq!(rx.len(), 2);
        let p = tx.step(&Vector1::new(1.0));
        rx.receive(&p);
        rx.receive(&p); // a repeat is dropped
        assert_eq!(rx.dropped_packets(), 1);
        assert_eq!(rx.len(), 3);
    }

    proptest! {
        /// Whatever the link does (loss, repeats, reordering, bursts), the
        /// output never carries more energy than the waves sent, over every
        /// prefix, and the FIFO never overflows.
        #[test]
        fn never_outputs_more_energy_than_was_sent(
            waves in proptest::collection::vec(-5.0f64..5.0, 1..400),
            fate in proptest::collection::vec(0u8..6, 1..400),
        ) {
            let mut tx = CsmSender::<1>::default();
            let mut rx = CsmReceiver::<1, 32>::default();
            let (mut sent_energy, mut out_energy) = (0.0, 0.0);
            let mut held: Option<CsmPacket<1>> = None;
            let mut previous: Option<CsmPacket<1>> = None;
            for (k, u) in waves.iter().enumerate() {
                sent_energy += u * u;
                let p = tx.step(&Vector1::new(*u));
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
                for _ in 0..(k % 3) {
                    let y = rx.step()[0];
                    out_energy += y * y;
                }
                prop_assert!(out_energy <= sent_energy * (1.0 + 1e-12) + 1e-12);
                prop_assert!(rx.len() <= 32);
            }
        }
    }
}
