//! A one-way network link in simulated time: each message arrives a base
//! delay plus a uniformly drawn jitter after it was sent, in the order it
//! was sent, and the receiver holds the newest message that has arrived (as
//! a UDP receiver of state messages does). Deterministic for a seed;
//! allocation-free after construction.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;

/// One direction of the link.
#[derive(Debug, Clone)]
pub struct DelayStage<T> {
    in_flight: VecDeque<(f64, T)>,
    held: T,
    delay: f64,
    jitter: f64,
    last_arrival: f64,
    rng: SmallRng,
}

impl<T: Copy> DelayStage<T> {
    /// A link of `delay + U(0, jitter)` (s) per message, sent at most every
    /// `period` (s); the receiver holds `initial` until the first message
    /// arrives (the handshake has exchanged it).
    pub fn new(initial: T, delay: f64, jitter: f64, period: f64, seed: u64) -> Self {
        let cap = ((delay + jitter) / period.max(1e-6)).ceil() as usize + 2;
        Self {
            in_flight: VecDeque::with_capacity(cap),
            held: initial,
            delay: delay.max(0.0),
            jitter: jitter.max(0.0),
            last_arrival: f64::NEG_INFINITY,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// Send `message` at time `t` (s).
    pub fn send(&mut self, t: f64, message: T) {
        let j = if self.jitter > 0.0 {
            self.rng.gen_range(0.0..=self.jitter)
        } else {
            0.0
        };
        // in order: a message never overtakes the one before it
        let arrival = (t + self.delay + j).max(self.last_arrival);
        self.last_arrival = arrival;
        if self.in_flight.len() == self.in_flight.capacity() {
            // cannot happen at the sizing above; deliver the oldest rather than grow
            if let Some((_, m)) = self.in_flight.pop_front() {
                self.held = m;
            }
        }
        self.in_flight.push_back((arrival, message));
    }

    /// The newest message arrived by time `t` (s).
    pub fn receive(&mut self, t: f64) -> T {
        while let Some(&(arrival, m)) = self.in_flight.front() {
            if arrival > t + 1e-9 {
                break;
            }
            self.held = m;
            self.in_flight.pop_front();
        }
        self.held
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_delay_delivers_at_once_and_delay_holds_the_old_value() {
        let mut now = DelayStage::new(0, 0.0, 0.0, 1e-3, 1);
        now.send(0.0, 5);
        assert_eq!(now.receive(0.0), 5);
        let mut late = DelayStage::new(0, 1.5e-3, 0.0, 1e-3, 1);
        for k in 0..10 {
            let t = k as f64 * 1e-3;
            late.send(t, k);
            // sent 1.5 ms ago: two ticks back
            assert_eq!(late.receive(t), (k - 2).max(0));
        }
    }

    #[test]
    fn jitter_is_bounded_ordered_and_seeded() {
        let run = |seed| {
            let mut l = DelayStage::new(-1, 0.8e-3, 0.4e-3, 1e-3, seed);
            let mut got = Vec::new();
            for k in 0..200 {
                let t = k as f64 * 1e-3;
                l.send(t, k);
                got.push(l.receive(t));
            }
            got
        };
        let a = run(1);
        assert_eq!(a, run(1));
        assert_ne!(a, run(2));
        for (k, &m) in a.iter().enumerate().skip(3) {
            let age = k as i64 - m as i64;
            assert!((1..=2).contains(&age), "tick {k}: message {m}");
        }
        assert!(a.windows(2).all(|w| w[1] >= w[0]));
    }
}
