//! The control thread's fault handling with a scripted side, stepped in
//! simulated time: a panic in the tick, a deadline-overrun streak, a single
//! long freeze, a partner gone stale, a link-down the ring dropped, the
//! controlled stop, the step the controller integrates after a stall, and a
//! recording whose writer does not keep up.
//! Every test asserts that the amplifiers are commanded off and after how
//! many ticks of simulated time, and prints it.

mod harness;

use harness::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use teleop_protocol::safety::{Fault, Refused};
use teleop_protocol::CloseCode;
use teleop_runtime::bridge::{Inbound, OperatorCommand};
use teleop_runtime::node::Mode;

#[test]
fn a_panic_in_the_tick_powers_down_latches_and_is_never_trusted_again() {
    let mut h = start(Some(5), Duration::ZERO, 64);
    h.teleoperate();
    let n = h.until("the panic fault", 20, |s| s.fault.is_some());
    let s = *h.status.read();
    println!("panic in teleoperation tick {n} → amplifiers off in that same tick");
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::ControlPanic));
    assert!(!s.amplifiers && !s.teleoperating && h.off());
    assert_eq!(h.signals.take_close(), Some(CloseCode::ControlFailure));
    // the loop is still alive, refuses to move again and keeps the cause
    assert_eq!(
        h.command(OperatorCommand::SwitchOn),
        Some(Refused::ControllerPanicked)
    );
    assert_eq!(
        h.command(OperatorCommand::Read),
        Some(Refused::ControllerPanicked)
    );
    assert_eq!(
        h.status.read().fault.map(|f| f.0),
        Some(Fault::ControlPanic)
    );
    for _ in 0..20 {
        h.feed();
        h.step();
        assert!(h.off());
    }
}

#[test]
fn a_deadline_overrun_streak_powers_down() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    for _ in 0..2 {
        h.feed();
        assert!(h.step_late(Duration::from_millis(3)).fault.is_none());
    }
    h.feed();
    let s = h.step_late(Duration::from_millis(3));
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::DeadlineOverrun));
    assert!(s.loop_stats.misses >= 3, "{:?}", s.loop_stats);
    assert!(h.off());
    assert_eq!(h.signals.take_close(), Some(CloseCode::ControlFailure));
}

#[test]
fn a_single_long_freeze_powers_down_in_that_tick() {
    let mut h = start(None, Duration::from_millis(300), 64);
    h.teleoperate();
    h.feed();
    // One 1 s freeze: the valves held their last command through it.
    let s = h.step_late(Duration::from_secs(1));
    println!("1 s freeze → amplifiers off in the first tick after it");
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::Stalled { ms: 1000 }));
    assert_eq!(s.latest_fault, None, "one fault: the latched one alone");
    assert!(h.off() && !s.holding, "a stall is a category-0 stop");
    // a freeze while nothing is powered is logged but latches nothing
    let mut idle = start(None, Duration::ZERO, 64);
    assert!(idle.step_late(Duration::from_secs(1)).fault.is_none());
}

#[test]
fn the_controller_step_after_a_stall_is_the_measured_one_clamped() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    h.feed();
    h.step_late(Duration::from_micros(500));
    let t = h.last.lock().unwrap().unwrap();
    assert!((t.dt - 1.5e-3).abs() < 1e-9 && (t.elapsed - 1.5e-3).abs() < 1e-9);
    h.feed();
    h.step_late(Duration::from_millis(10));
    let t = h.last.lock().unwrap().unwrap();
    assert!(
        (t.elapsed - 11e-3).abs() < 1e-9,
        "the plant sees the true time"
    );
    assert!(
        (t.dt - 2e-3).abs() < 1e-9,
        "the observers at most two periods"
    );
    assert!(
        h.status.read().fault.is_none(),
        "10 ms is below the stall bound"
    );
}

#[test]
fn a_partner_gone_stale_powers_down_whatever_the_network_says() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    // The session task died: no link-down, no states, nothing.
    let n = h.until("the staleness fault", 200, |s| s.fault.is_some());
    let s = *h.status.read();
    println!("partner silent → amplifiers off after {n} ticks (watchdog 50 ms)");
    assert!((49..=53).contains(&n), "{n} ticks");
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::RemoteStale));
    assert!(h.off());
    assert_eq!(h.signals.take_close(), Some(CloseCode::Watchdog));
}

#[test]
fn a_link_down_the_ring_dropped_still_powers_down() {
    // A ring with room for 2: the link-down cannot get in.
    let mut h = start(None, Duration::ZERO, 2);
    h.teleoperate();
    h.inbound
        .push(Inbound::Remote((true, true, h.now_us)))
        .unwrap();
    h.inbound
        .push(Inbound::Remote((true, true, h.now_us)))
        .unwrap();
    assert!(h
        .inbound
        .push(Inbound::LinkDown(Fault::ConnectionLost))
        .is_err());
    h.signals.set_link_lost();
    let s = h.step();
    println!("link-down dropped by a full ring → amplifiers off in 1 tick");
    assert!(!s.link && !s.amplifiers);
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::ConnectionLost));
    assert!(!h.signals.link_lost_pending(), "the flag is taken");
}

#[test]
fn a_link_fault_stops_under_control_then_powers_off() {
    let mut h = start(None, Duration::from_millis(30), 64);
    h.teleoperate();
    h.inbound
        .push(Inbound::LinkDown(Fault::Closed(CloseCode::Watchdog)))
        .unwrap();
    let s = h.step();
    assert!(!s.amplifiers && s.holding, "category 1: hold, powered");
    assert!(!h.off());
    assert_eq!(h.last.lock().unwrap().unwrap().mode, Mode::Hold);
    let n = h.until("the end of the controlled stop", 100, |s| !s.holding);
    println!("controlled stop held the pose for {} ms, then off", n + 1);
    assert!((29..=31).contains(&(n + 1)), "{n}");
    assert!(h.off());
    assert_eq!(h.last.lock().unwrap().unwrap().mode, Mode::Off);
}

/// A category-0 stop is final: a link loss that follows it, in the same
/// tick or the next, starts no controlled stop (no hold, amplifiers off).
/// Our own close for a control failure comes back from the network as a
/// link-down the tick after, and a freeze leaves the partner's close
/// queued behind it; before the fix either powered the arm for a 300 ms
/// hold after the fault.
#[test]
fn a_link_loss_after_a_category_0_stop_starts_no_hold() {
    let powered_after = |h: &mut Harness| {
        (0..400).any(|_| {
            let s = h.step();
            !h.off() || s.holding
        })
    };
    // A freeze, with the partner's close already queued when the loop resumes.
    let mut h = start(None, Duration::from_millis(300), 64);
    h.teleoperate();
    h.feed();
    h.inbound
        .push(Inbound::LinkDown(Fault::Closed(CloseCode::Watchdog)))
        .unwrap();
    let s = h.step_late(Duration::from_secs(1));
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::Stalled { ms: 1000 }));
    assert!(h.off() && !s.holding, "{s:?}");
    assert!(!powered_after(&mut h), "powered again after the stall");
    // The station's fault, then our own close coming back the next tick.
    let mut h = start_with(None, Some(3), Duration::from_millis(300), 64, None);
    h.teleoperate();
    let n = h.until("the station's fault", 20, |s| s.fault.is_some());
    assert_eq!(
        h.status.read().fault.map(|f| f.0),
        Some(Fault::ControlFault),
        "after {n} ticks"
    );
    assert_eq!(h.signals.take_close(), Some(CloseCode::ControlFailure));
    h.inbound
        .push(Inbound::LinkDown(Fault::Closed(CloseCode::ControlFailure)))
        .unwrap();
    assert!(
        !powered_after(&mut h),
        "powered again after the station's fault"
    );
    assert_eq!(h.last.lock().unwrap().unwrap().mode, Mode::Off);
}

/// A switch-on queued while the loop was frozen is handled in the tick
/// that latches the stall: it is refused, so the cause the operator never
/// saw stays latched and nothing powers up. And two commands handled in
/// one tick each keep their own verdict.
#[test]
fn a_switch_on_behind_a_fault_of_its_tick_is_refused_and_each_command_keeps_its_verdict() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    h.feed();
    h.queue(OperatorCommand::SwitchOn, None);
    let s = h.step_late(Duration::from_secs(1));
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::Stalled { ms: 1000 }));
    assert_eq!(s.ack, (h.seq, Some(Refused::FaultJustRaised)));
    assert!(h.off() && !s.amplifiers);
    // Read (refused: amplifiers off) and a switch-on (accepted), one tick.
    for command in [OperatorCommand::Read, OperatorCommand::SwitchOn] {
        h.queue(command, None);
    }
    let s = h.step();
    let verdict = |seq: u64| s.acks[(seq % teleop_runtime::bridge::ACKS as u64) as usize];
    assert_eq!(
        verdict(h.seq - 1),
        (h.seq - 1, Some(Refused::AmplifiersOff))
    );
    assert_eq!(verdict(h.seq), (h.seq, None));
    assert!(s.amplifiers && s.fault.is_none());
}

/// The partner's state saying it powered down (its switch-off frame still
/// to come, or lost) is the partner leaving a sound arm: category 1, the
/// pose held, also when the switch-off follows in the same tick. And a
/// freeze during that hold, with a switch-on queued behind it, latches the
/// stall and refuses the switch-on, though an older fault was latched first.
#[test]
fn a_partner_powering_down_holds_and_a_freeze_in_the_hold_refuses_a_queued_switch_on() {
    let mut h = start(None, Duration::from_millis(300), 64);
    h.teleoperate();
    h.inbound
        .push(Inbound::Remote((false, true, h.now_us)))
        .unwrap();
    h.inbound.push(Inbound::PartnerSwitchOff).unwrap();
    let s = h.step();
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::PartnerPoweredDown));
    assert!(s.holding && !h.off(), "category 1: hold, powered: {s:?}");
    for _ in 0..10 {
        h.feed();
        assert!(h.step().holding);
    }
    h.queue(OperatorCommand::SwitchOn, None);
    let s = h.step_late(Duration::from_secs(1));
    assert_eq!(s.ack, (h.seq, Some(Refused::FaultJustRaised)));
    assert!(h.off() && !s.holding && !s.amplifiers, "{s:?}");
    // The first cause stays latched; the stall that ended the hold is shown beside it.
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::PartnerPoweredDown));
    assert!(
        matches!(s.latest_fault, Some((Fault::Stalled { .. }, t)) if t == h.now_us),
        "{:?}",
        s.latest_fault
    );
}

#[test]
fn link_loss_powers_down_and_switching_on_again_needs_the_link() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    h.inbound
        .push(Inbound::LinkDown(Fault::ConnectionLost))
        .unwrap();
    let s = h.step();
    assert!(!s.link && !s.amplifiers && s.fault.map(|f| f.0) == Some(Fault::ConnectionLost));
    assert!(h.off());
    assert_eq!(
        h.command(OperatorCommand::SwitchOn),
        Some(Refused::LinkDown)
    );
    h.inbound.push(Inbound::LinkUp).unwrap();
    assert!(h.step().link);
    assert!(
        h.status.read().fault.is_some(),
        "the fault stays latched until the operator acts"
    );
    assert!(h.off());
    assert_eq!(h.command(OperatorCommand::SwitchOn), None);
    assert!(h.status.read().fault.is_none());
}

#[test]
fn a_partner_that_powers_down_powers_us_down_even_without_its_switch_off() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    // Its state says amplifiers off; the SwitchOff frame itself never came.
    h.inbound
        .push(Inbound::Remote((false, true, h.now_us)))
        .unwrap();
    let s = h.step();
    assert!(!s.amplifiers && !s.teleoperating);
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::PartnerPoweredDown));
    assert!(h.off());
    println!("partner's amplifiers off in its state: ours off in the same tick");
}

/// Over UDP a state can arrive behind a newer one (PROTOCOL.md §9.4). One
/// sent before the partner switched on, reordered behind one sent after,
/// is older news: it does not read as the partner powering down (a lossy
/// UDP test powered both sides down so, at start-up, now and then). A
/// newer state that says so still does.
#[test]
fn a_reordered_older_state_is_not_the_partner_powering_down() {
    let mut h = start(None, Duration::ZERO, 64);
    h.teleoperate();
    for _ in 0..10 {
        h.feed();
        h.step();
    }
    let before = h.now_us - 5_000;
    h.feed();
    h.inbound
        .push(Inbound::Remote((false, false, before)))
        .unwrap();
    let s = h.step();
    assert!(s.amplifiers && s.teleoperating, "{:?}", s.fault);
    assert!(!h.off());
    h.inbound
        .push(Inbound::Remote((false, true, h.now_us)))
        .unwrap();
    let s = h.step();
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::PartnerPoweredDown));
    assert!(h.off());
}

#[test]
fn a_full_recording_ring_drops_and_counts_and_the_loop_goes_on() {
    // A writer that never drains: 16 slots, then every record is dropped.
    let (tx, mut rx) = rtrb::RingBuffer::new(16);
    let mut h = start_with(None, None, Duration::ZERO, 64, Some(tx));
    h.teleoperate();
    for _ in 0..200 {
        h.feed();
        let s = h.step();
        assert!(s.teleoperating && s.fault.is_none(), "{s:?}");
    }
    let dropped = h.status.read().dropped_records.unwrap();
    println!("dropped {dropped} records after the ring filled");
    // the 16 slots fill during the procedure; from then on every tick drops
    assert!(dropped >= 180, "{dropped}");
    let mut ticks = 0;
    while let Ok(r) = rx.pop() {
        ticks += u32::from(matches!(r, teleop_runtime::record::Record::Tick(_)));
    }
    assert!(ticks > 0);
    assert!(!h.off());
}

/// A panic outside the tick's guard (here while publishing) ends the loop:
/// the safe command is written, the partner is told to shut down, and a
/// last snapshot says powered down, not holding, a fault latched and the
/// loop not finished (so `/status` reports it as not answering).
#[test]
fn a_panic_outside_the_ticks_guard_ends_the_loop_powered_down() {
    let mut h = start_full(None, None, Some(20), Duration::from_millis(300), 64, None);
    h.teleoperate();
    let Harness {
        node,
        signals,
        amplifiers,
        mut status,
        ..
    } = h;
    let ended = node.run(Arc::new(AtomicBool::new(false)));
    assert_eq!(ended, teleop_runtime::node::Ended::Died);
    assert!(!amplifiers.load(Ordering::SeqCst), "the safe command");
    assert!(signals.shutdown_requested(), "the partner is told");
    let s = *status.read();
    assert!(!s.amplifiers && !s.holding && !s.finished, "{s:?}");
    assert!(s.fault.is_some(), "{s:?}");
    // Whatever was latched first, the panic that ended the loop is shown.
    assert!(
        s.fault.map(|f| f.0) == Some(Fault::ControlPanic)
            || s.latest_fault.map(|f| f.0) == Some(Fault::ControlPanic),
        "{s:?}"
    );
}

/// An operator command that waited over half a second for the loop (its
/// caller, waiting about 1 s, may have given up) is refused, not carried
/// out late; a fresh one is; a switch-off is carried out however late.
#[test]
fn an_operator_command_older_than_half_a_second_is_refused_not_carried_out() {
    let mut h = start(None, Duration::ZERO, 64);
    h.inbound.push(Inbound::LinkUp).unwrap();
    h.feed();
    h.step();
    let push = |h: &mut Harness| {
        let issued_us = h.now_us;
        h.queue(OperatorCommand::SwitchOn, Some(issued_us));
    };
    push(&mut h);
    h.feed();
    let s = h.step_late(Duration::from_millis(600));
    assert_eq!(s.ack, (h.seq, Some(Refused::Expired)));
    assert!(!s.amplifiers && h.off());
    push(&mut h);
    h.feed();
    let s = h.step();
    assert_eq!(s.ack, (h.seq, None));
    assert!(s.amplifiers);
    h.queue(OperatorCommand::SwitchOff, Some(h.now_us));
    h.feed();
    let s = h.step_late(Duration::from_millis(600));
    assert_eq!(s.ack, (h.seq, None), "a late switch-off still switches off");
    assert!(!s.amplifiers && h.off());
}
