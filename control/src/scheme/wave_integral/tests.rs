//! The energy-conserving filter's tests: loss, hostile packets, bursts, clocks.
use super::*;
use nalgebra::Vector1;
use proptest::prelude::*;

proptest! {
    /// Under loss, reordering and delay the receiver never outputs more
    /// energy than the sender put in, and once packets flow again its
    /// integral catches up with the sender's (no drift).
    #[test]
    fn passive_and_drift_free_under_loss(
        waves in proptest::collection::vec(-5.0f64..5.0, 50..300),
        lost in proptest::collection::vec(any::<bool>(), 50..300),
        delay in 0usize..80,
        playout in 0usize..30,
    ) {
        let dt = 1e-3;
        let mut tx = WaveIntegrator::<1>::default();
        let mut rx = EnergyConservingFilter::<1>::new(playout as f64 * dt, dt);
        let mut sent = Vec::new();
        let mut energy_out = 0.0;
        let total = waves.len() + delay + 400;
        for k in 0..total {
            let u = if k < waves.len() { waves[k] } else { 0.0 };
            sent.push(tx.step(&Vector1::new(u), dt));
            // Packets sent `delay` ticks ago arrive, unless lost; a lost
            // one is followed by a repeat of an older packet (reordering).
            if k >= delay {
                let i = k - delay;
                if lost.get(i % lost.len()).copied().unwrap_or(false) && k < waves.len() {
                    let old = i.saturating_sub(3);
                    rx.receive(&sent[old], old as u64 + 1);
                } else {
                    rx.receive(&sent[i], i as u64 + 1);
                }
            }
            let out = rx.step(dt)[0];
            energy_out += 0.5 * out * out * dt;
            prop_assert!(energy_out <= sent[k].energy[0] + 1e-12);
        }
        let gap = (rx.output().integral[0] - sent[total - 1].integral[0]).abs();
        // Whatever energy allowed: the output ends within the part of the
        // integral it had no energy left to move.
        let spare = sent[total - 1].energy[0] - rx.output().energy[0];
        prop_assert!(gap < 1e-6 || spare < 1e-6, "gap {gap} with {spare} J unspent");
    }
}

/// The hostile side: packets of any index, integral and energy,
/// including non-finite ones, never make the filter output more energy
/// than the newest packet it took claims (not even a lower-index one
/// claiming more), nor a non-finite wave.
fn arbitrary_packet() -> impl Strategy<Value = (u64, f64, f64)> {
    let value = prop_oneof![
        8 => -1e3f64..1e3,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
        1 => Just(1e300),
    ];
    let index = prop_oneof![
        8 => 0u64..400,
        1 => Just(u64::MAX),
        1 => Just(i64::MAX as u64),
        1 => (i64::MAX as u64 - 300)..=(i64::MAX as u64),
    ];
    (index, value.clone(), value)
}

proptest! {
    #[test]
    fn hostile_packets_cannot_make_the_channel_active(
        packets in proptest::collection::vec(proptest::option::of(arbitrary_packet()), 1..400),
        playout in 0usize..200,
    ) {
        let dt = 1e-3;
        let mut rx = EnergyConservingFilter::<1>::new(playout as f64 * dt, dt);
        for p in &packets {
            if let Some((index, integral, energy)) = *p {
                rx.receive(
                    &WaveIntegral { integral: Vector1::new(integral), energy: Vector1::new(energy) },
                    index,
                );
            }
            let u = rx.step(dt)[0];
            prop_assert!(u.is_finite());
            let newest = rx.newest.1.energy[0];
            prop_assert!(rx.output().energy[0] <= newest * (1.0 + 1e-12) + 1e-12);
        }
    }
}

/// The sender's waves of ticks `1..=ticks`, `c` held, through bursts of
/// `burst` lost packets every 100; returns the receiver's largest gap to
/// the sender's integral `lag` ticks earlier, over the last 500 ticks.
fn steady_wave_through_bursts(playout: usize, burst: usize, lag: usize) -> f64 {
    let (dt, c, ticks) = (1e-3, 2.0, 3000usize);
    let mut tx = WaveIntegrator::<1>::default();
    let mut rx = EnergyConservingFilter::<1>::new(playout as f64 * dt, dt);
    let mut sent = Vec::new();
    let mut worst = 0.0f64;
    for k in 1..=ticks {
        sent.push(tx.step(&Vector1::new(c), dt));
        if k % 100 < 100 - burst {
            rx.receive(&sent[k - 1], k as u64);
        }
        rx.step(dt);
        if k > ticks - 500 {
            let gap = sent[k - 1 - lag].integral[0] - rx.output().integral[0];
            worst = worst.max(gap.abs());
        }
    }
    worst
}

/// A static force on a wave port is a steady wave. A burst shorter than
/// the playout is bridged by interpolation; a longer one stalls the
/// output and the playout grows to the burst, so the integral stays
/// exact, only later. (Skipping ahead to the playout instead, as the
/// filter once did, costs more than the lost waves carried, and the gap
/// grew burst by burst: the follower's drift.)
#[test]
fn a_steady_wave_stays_exact_through_bursts_the_playout_grows_to() {
    assert!(steady_wave_through_bursts(20, 10, 20) < 1e-9);
    assert!(steady_wave_through_bursts(20, 40, 40) < 1e-9);
    assert!(steady_wave_through_bursts(0, 10, 10) < 1e-9);
}

/// A receiver whose ticks each last one and a half sender periods (as a
/// daemon's measured steps can, `controller_step` of the runtime)
/// plays in real time: its playout stays at its setting. Advancing one
/// sender tick per tick (and a second only where the energy allows,
/// which on a steady wave over 1.5 periods it does not), it grew by one
/// tick every three, to the ring's 127 ticks of added delay.
#[test]
fn a_slower_receiver_keeps_its_playout_in_time() {
    let dt = 1e-3;
    let mut tx = WaveIntegrator::<1>::default();
    let mut rx = EnergyConservingFilter::<1>::new(20.0 * dt, dt);
    let mut sent = WaveIntegral::zero();
    // The receiver's next tick, in sender periods.
    let mut tick = 1.5;
    for k in 1..=1500u64 {
        // A steady wave: a playout it grows it never shrinks.
        sent = tx.step(&Vector1::new(1.0), dt);
        rx.receive(&sent, k);
        while tick <= k as f64 {
            rx.step(1.5 * dt);
            tick += 1.5;
        }
    }
    let playout = rx.newest.0 as i64 - rx.cursor.unwrap();
    assert!((19..=22).contains(&playout), "playout {playout} ticks");
    assert!(rx.output().energy[0] <= sent.energy[0] * (1.0 + 1e-12));
}

/// Once the wave stops the grown playout costs nothing to shrink: it
/// comes back to its setting, one tick per tick, and the integral is
/// still exact.
#[test]
fn a_grown_playout_shrinks_back_when_the_energy_allows() {
    let dt = 1e-3;
    let mut tx = WaveIntegrator::<1>::default();
    let mut rx = EnergyConservingFilter::<1>::new(5.0 * dt, dt);
    let playout = |rx: &EnergyConservingFilter<1>| rx.newest.0 as i64 - rx.cursor.unwrap();
    let mut last = WaveIntegral::zero();
    for k in 1..=400u64 {
        let u = if k < 200 { 2.0 } else { 0.0 };
        last = tx.step(&Vector1::new(u), dt);
        // One 50-tick burst while the wave is held.
        if !(100..150).contains(&k) {
            rx.receive(&last, k);
        }
        rx.step(dt);
        if k == 199 {
            assert_eq!(playout(&rx), 50);
        }
    }
    assert_eq!(playout(&rx), 5);
    assert!((rx.output().integral[0] - last.integral[0]).abs() < 1e-9);
    assert!(rx.output().energy[0] <= last.energy[0]);
}

#[test]
fn an_older_packet_does_not_replace_the_newest() {
    let mut rx = EnergyConservingFilter::<1>::new(0.0, 1e-3);
    let newer = WaveIntegral {
        integral: Vector1::new(2.0),
        energy: Vector1::new(1e4),
    };
    let older = WaveIntegral {
        integral: Vector1::new(1.0),
        energy: Vector1::new(1.0),
    };
    rx.receive(&newer, 2);
    rx.receive(&older, 1);
    rx.step(1e-3);
    assert_eq!(rx.output().integral[0], 2.0);
    // A later index with less energy is not a real packet.
    rx.receive(&older, 3);
    rx.step(1e-3);
    assert_eq!(rx.output().integral[0], 2.0);
}
