//! Wave integral transmission with the energy-conserving filter (001 §1.5.7,
//! eq 1.11, after Niemeyer & Slotine).
//!
//! Instead of the wave `u_in`, the sender transmits its integral
//! `Û_in = ∫u_in dt = (b x + p)/√(2b)` (eq 1.11: position, not velocity,
//! information) and its energy `E_in = ∫½u_in² dt`. A lost, late or
//! repeated packet loses nothing: the next one carries the integrals. The
//! receiver's filter drives its output integral `Û_out` towards the delayed
//! `Û_delay` while spending no more energy than has arrived,
//! `E_out ≤ E_delay` (so the channel stays passive in each direction), and the
//! output wave is the rate at which it does so.
//!
//! ## What `Û_delay` is: a playout delay
//! 001 leaves open which `Û_delay` the filter follows. Following the newest
//! integral received, as this filter first did (closing the gap over a 5 ms
//! horizon), cannot be paid for after a loss burst: while nothing arrives the
//! output stops, and at the end of the burst the gap `G` of the `n` lost
//! waves must be closed on top of the waves that keep coming. With a wave that
//! holds a steady value `c` (a static force on a wave port: the follower
//! holding its arm against its model's error) that takes, by Cauchy-Schwarz,
//! at least `c G = n c² dt` of extra energy, twice the `n ½c² dt` the lost
//! waves carried. The rest of the gap stays, every burst adds to it, and the
//! follower drifts: `teleop sim` on `base-free` with 10 % loss in bursts of 10
//! (or reordering by 3 ms of jitter) put the end effector past its −12° stop
//! in 8-16 s, where plain waves and CSM (whose FIFO is a playout buffer)
//! stayed bounded (`tests/lossy_passivity.rs`).
//!
//! So the receiver plays the integral `playout` behind the newest index it
//! has received (the sender's tick, [`super::bilateral`]'s packet index), as
//! a jitter buffer does: every sample that has arrived by then is used, and
//! a run of lost samples between two that arrived is bridged by linear
//! interpolation of the integral, a constant wave over the gap, which
//! carries the exact integral with no more energy than the lost waves had
//! (Cauchy-Schwarz again). A burst shorter than the playout costs nothing
//! but that constant stretch.
//!
//! ## A burst longer than the playout: the playout grows
//! Such a burst stalls the output at the newest sample. Skipping ahead to
//! `playout` behind the next one, as this filter did next, plays a steady
//! wave faster than real time, which costs more energy than it carried
//! (Jensen: no catch-up after a stall is paid for), and half of each
//! overrun stayed as drift (`teleop sim`, `base-free`, 10 % loss in bursts
//! of 10: past the −12° stop at 12.6-16.6 s on 4 of 4 seeds). Instead the
//! cursor goes on from where it stalled, in real time (as many sender ticks
//! as each of its own ticks spans, so a receiver whose ticks are late or
//! resynchronised does not fall behind), bridging
//! the outage by interpolation: the playout has grown by the burst, up to
//! the `PLAYOUT_CAPACITY − 1` ticks the ring holds (beyond that it skips,
//! as before). It shrinks back one tick at a time, by playing two sender
//! ticks in one, only when that costs no more than the sender had spent up
//! to the tick reached: while the wave changes sign or rests, or from what
//! bridging saved. The filter's energy limit is the sender's energy up to
//! the tick it plays (001's `E_out ≤ E_delay`, interpolated like the
//! integral over a gap), not the newest sample's, so the playout's reserve
//! is not spent on a gap and stays for the next outage.
//!
//! The price is the playout delay itself, added to the link's in each
//! direction, and after long bursts the grown playout with it. The limit is
//! never above the newest sample's energy, whatever the packets say, so a
//! malformed or hostile sequence cannot make the channel active.

use crate::JointVector;

/// Samples the receiver keeps (sender ticks): the longest playout is one less.
pub const PLAYOUT_CAPACITY: usize = 128;

/// Relative round-off allowed between the sender's energy sum and the
/// filter's when deciding whether the playout may shrink: the two sums of the
/// same waves differ in their last digits, which at rest would otherwise
/// keep a grown playout forever.
const ROUND_OFF: f64 = 1e-12;

/// One packet of wave integral transmission, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveIntegral<const N: usize> {
    /// `Û_in = ∫u_in dt` (√J·√s).
    pub integral: JointVector<N>,
    /// `E_in = ∫½u_in² dt` (J).
    pub energy: JointVector<N>,
}

impl<const N: usize> WaveIntegral<N> {
    /// Nothing sent yet.
    pub fn zero() -> Self {
        Self {
            integral: JointVector::zeros(),
            energy: JointVector::zeros(),
        }
    }

    fn is_finite(&self) -> bool {
        self.integral
            .iter()
            .chain(self.energy.iter())
            .all(|v| v.is_finite())
    }
}

/// The sending side: accumulates the outgoing wave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveIntegrator<const N: usize> {
    sent: WaveIntegral<N>,
}

impl<const N: usize> Default for WaveIntegrator<N> {
    fn default() -> Self {
        Self {
            sent: WaveIntegral::zero(),
        }
    }
}

impl<const N: usize> WaveIntegrator<N> {
    /// Add this tick's outgoing wave `u` (held for `dt` s); returns the packet to send.
    pub fn step(&mut self, u: &JointVector<N>, dt: f64) -> WaveIntegral<N> {
        self.sent.integral += u * dt;
        self.sent.energy += u.component_mul(u) * (0.5 * dt);
        self.sent
    }
}

/// The receiving side's energy-conserving filter with its playout buffer
/// (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyConservingFilter<const N: usize> {
    /// Playout delay the filter returns to, behind the newest sample (s).
    playout: f64,
    /// The sender's tick, the time one sample index stands for (s).
    period: f64,
    /// The part of a sender tick this side's ticks have spanned and the
    /// cursor has not yet advanced by (0..1).
    owed: f64,
    /// Received samples by sender tick (`index % PLAYOUT_CAPACITY`; index 0: empty).
    ring: [(u64, WaveIntegral<N>); PLAYOUT_CAPACITY],
    /// The newest sample received and its index (0: none yet).
    newest: (u64, WaveIntegral<N>),
    /// The latest sample at or before the cursor and its index (0: the
    /// sender's start, nothing sent).
    base: (u64, WaveIntegral<N>),
    /// The sender tick being played (≤ 0: before the first; `None`: not started).
    cursor: Option<i64>,
    output: WaveIntegral<N>,
}

impl<const N: usize> EnergyConservingFilter<N> {
    /// A filter at rest that plays `playout` (s) behind the newest sample of
    /// a sender ticking every `period` (s, > 0; the session's control
    /// period); the playout is rounded to ticks and capped at
    /// `PLAYOUT_CAPACITY − 1` ticks. Over a longer outage it grows, up to
    /// that cap, and comes back to `playout` as the energy allows.
    pub fn new(playout: f64, period: f64) -> Self {
        Self {
            playout,
            // A period that is not a positive time would stop the cursor.
            period: if period > 0.0 && period.is_finite() {
                period
            } else {
                1e-3
            },
            owed: 0.0,
            ring: [(0, WaveIntegral::zero()); PLAYOUT_CAPACITY],
            newest: (0, WaveIntegral::zero()),
            base: (0, WaveIntegral::zero()),
            cursor: None,
            output: WaveIntegral::zero(),
        }
    }

    /// The packet of sender tick `index` (from 1) as it arrives, in any
    /// order. One that is not finite, of index 0, already played, or whose
    /// energy is below the newest one's on any joint while its index is
    /// above it (energies only grow), is ignored.
    pub fn receive(&mut self, packet: &WaveIntegral<N>, index: u64) {
        let played = self
            .cursor
            .is_some_and(|c| i64::try_from(index).is_ok_and(|i| i <= c));
        if index == 0 || played || !packet.is_finite() {
            return;
        }
        if index > self.newest.0 {
            let grows = (0..N).all(|j| packet.energy[j] >= self.newest.1.energy[j]);
            if !grows {
                return;
            }
            self.newest = (index, *packet);
        }
        self.ring[(index % PLAYOUT_CAPACITY as u64) as usize] = (index, *packet);
    }

    /// The stored sample of tick `index`, if it is still in the ring.
    fn sample(&self, index: u64) -> Option<WaveIntegral<N>> {
        let (i, p) = &self.ring[(index % PLAYOUT_CAPACITY as u64) as usize];
        (*i == index && index != 0).then_some(*p)
    }

    /// What to play at `cursor`: the sample there, or the line between the
    /// nearest samples around it, integral and energy alike (a constant
    /// wave over a gap, which by Cauchy-Schwarz costs no more than the
    /// energy the line gives it). The energy, the filter's limit
    /// (`E_delay`), is never above the newest sample's. Also returns the
    /// latest sample at or before `cursor`, the next call's `base`.
    fn point(&self, cursor: i64) -> (WaveIntegral<N>, (u64, WaveIntegral<N>)) {
        let (mut at, base) = self.interpolate(cursor);
        at.energy = at.energy.inf(&self.newest.1.energy);
        (at, base)
    }

    /// [`Self::point`] before its energy is capped at the newest sample's.
    fn interpolate(&self, cursor: i64) -> (WaveIntegral<N>, (u64, WaveIntegral<N>)) {
        let Ok(p) = u64::try_from(cursor) else {
            return (WaveIntegral::zero(), self.base);
        };
        if p >= self.newest.0 {
            return (self.newest.1, self.newest);
        }
        if let Some(s) = self.sample(p) {
            return (s, (p, s));
        }
        let window = PLAYOUT_CAPACITY as u64 - 1;
        let floor = p.saturating_sub(window).max(self.base.0 + 1);
        let base = (floor..p)
            .rev()
            .find_map(|i| self.sample(i).map(|s| (i, s)))
            .unwrap_or(self.base);
        let (i0, s0) = base;
        let (i1, s1) = (p + 1..self.newest.0.min(p.saturating_add(window)))
            .find_map(|i| self.sample(i).map(|s| (i, s)))
            .unwrap_or(self.newest);
        if i1 <= i0 || i0 > p {
            return (s1, base);
        }
        let w = (p - i0) as f64 / (i1 - i0) as f64;
        let at = WaveIntegral {
            integral: s0.integral + (s1.integral - s0.integral) * w,
            energy: s0.energy + (s1.energy - s0.energy) * w,
        };
        (at, base)
    }

    /// Whether reaching `at` within one tick of `dt` s costs no more, on
    /// every joint, than the energy `at` allows: `½(Û − Û_out)²/dt ≤ E − E_out`
    /// up to the round-off of the two sides' sums ([`ROUND_OFF`]; the step's
    /// limit itself has no such slack).
    fn affordable(&self, at: &WaveIntegral<N>, dt: f64) -> bool {
        (0..N).all(|j| {
            let d = at.integral[j] - self.output.integral[j];
            0.5 * d * d / dt
                <= at.energy[j] - self.output.energy[j] + ROUND_OFF * at.energy[j].abs()
        })
    }

    /// This tick's output wave `u_out` (held for `dt` s).
    pub fn step(&mut self, dt: f64) -> JointVector<N> {
        if self.newest.0 == 0 || dt.is_nan() || dt <= 0.0 {
            return JointVector::zeros();
        }
        let longest = PLAYOUT_CAPACITY as i64 - 1;
        let delay = ((self.playout / self.period).round().max(0.0) as i64).min(longest);
        // As many sender ticks as this tick's `dt` spans (a late tick plays
        // the ticks it missed, a short one may play none, so the playout is
        // kept in time, not in ticks, whatever each side's clock does), from
        // `delay` behind the first sample, never past the newest (stall: the
        // playout grows by the outage), never more than the ring behind it
        // (skip).
        let span = self.owed + dt / self.period;
        let whole = if span.is_finite() {
            span.floor().clamp(0.0, longest as f64)
        } else {
            1.0
        };
        self.owed = (span - whole).clamp(0.0, 1.0);
        let newest = i64::try_from(self.newest.0).unwrap_or(i64::MAX);
        let next = self
            .cursor
            .map_or(newest - delay, |c| c.saturating_add(whole as i64))
            .max(newest - longest)
            .min(newest);
        let (mut cursor, mut point) = (next, self.point(next));
        // A playout grown past `delay` shrinks by one tick when playing two
        // ticks in one costs no more than the sender had spent by then.
        if newest - next > delay {
            let skip = self.point(next + 1);
            if self.affordable(&skip.0, dt) {
                (cursor, point) = (next + 1, skip);
            }
        }
        self.cursor = Some(cursor);
        let (target, base) = point;
        self.base = base;
        let mut u = JointVector::zeros();
        for j in 0..N {
            let want = (target.integral[j] - self.output.integral[j]) / dt;
            let available = (target.energy[j] - self.output.energy[j]).max(0.0);
            let most = (2.0 * available / dt).sqrt();
            let limited = want.clamp(-most, most);
            u[j] = if limited.is_finite() { limited } else { 0.0 };
        }
        self.output.integral += u * dt;
        self.output.energy += u.component_mul(&u) * (0.5 * dt);
        u
    }

    /// What the filter has output so far (its `Û_out`, `E_out`).
    pub fn output(&self) -> WaveIntegral<N> {
        self.output
    }
}

#[cfg(test)]
mod tests;
