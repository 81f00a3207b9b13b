//! The exchange and the ramp in simulated time (µs), both sides driven by hand.

use super::*;

fn sides() -> (Retune, Retune) {
    let cfg = crate::config::SimConfig::default();
    let (b, g) = bounds(&cfg);
    (Retune::new(b, g), Retune::new(b, g))
}

fn lower_gain() -> GainRequest {
    GainRequest {
        force_gain: Some([0.01, 0.02, 0.005]),
        ..GainRequest::default()
    }
}

/// Run the whole exchange at leader time `t0`; returns the proposal.
fn agree(leader: &mut Retune, follower: &mut Retune, req: &GainRequest, t0: u64) -> Proposal {
    let p = leader.request(req, t0, true).unwrap();
    leader.proposed(p, 7, t0);
    assert_eq!(follower.proposal(&p, t0), GainVerdict::Accepted);
    assert_eq!(
        leader.answer(p.id, GainVerdict::Accepted),
        Answered::Accepted
    );
    let (q, seq) = leader.take_start().unwrap();
    assert_eq!((q, seq), (p, 7));
    leader.start_ramp(&q, t0 + 1000);
    assert!(follower.start(q.id, t0 + 1000));
    p
}

#[test]
fn both_sides_ramp_linearly_to_the_target_with_no_step() {
    let (mut l, mut f) = sides();
    let before = *l.current();
    let p = agree(&mut l, &mut f, &lower_gain(), 5_000_000);
    assert_eq!(p.from, before);
    assert_eq!(p.to.force_gain, [0.01, 0.02, 0.005]);
    assert_eq!(p.to.target_inertia, before.target_inertia);
    let start = 5_001_000u64;
    let duration = u64::from(p.ramp_ms) * 1000;
    let mut last = before;
    let mut largest_step = 0.0f64;
    // One leader tick per ms; the follower sees the same times later.
    for k in 0..=(duration / 1000 + 10) {
        let t = start + k * 1000;
        let (gl, _) = l.at(t);
        let (gf, _) = f.at(t);
        assert_eq!(gl, gf, "the sides disagree at t = {t}");
        largest_step = largest_step.max((gl.force_gain[0] - last.force_gain[0]).abs());
        last = gl;
    }
    assert_eq!(last, p.to, "ends exactly at the target");
    // 0.01 over 1000 ticks: 1e-5 per tick.
    let per_tick = (before.force_gain[0] - p.to.force_gain[0]) / (duration as f64 / 1000.0);
    assert!(
        (largest_step - per_tick).abs() < 1e-12,
        "{largest_step} vs {per_tick}"
    );
    assert_eq!(l.status(start + duration).progress, 1.0);
    assert_eq!(l.status(start + duration / 2).progress, 0.5);
}

#[test]
fn the_follower_evaluates_at_the_leader_time_however_late_the_state_arrives() {
    let (mut l, mut f) = sides();
    let p = agree(&mut l, &mut f, &lower_gain(), 0);
    let t = 1000 + u64::from(p.ramp_ms) * 250; // a quarter through
    let (gl, _) = l.at(t);
    // The follower uses that state 40 ms later on its own clock: same values.
    let (gf, _) = f.at(t);
    assert_eq!(gl, gf);
    assert!((l.status(t).progress - 0.25).abs() < 1e-12);
    // Before the start, the old values.
    let mut f2 = sides().1;
    assert_eq!(f2.at(500).0, p.from);
}

#[test]
fn a_second_change_is_refused_while_the_first_is_pending_or_ramping() {
    let (mut l, mut f) = sides();
    let p = l.request(&lower_gain(), 0, true).unwrap();
    l.proposed(p, 1, 0);
    assert_eq!(
        l.request(&lower_gain(), 10, true),
        Err(GainRefusal::Busy { progress: 0.0 })
    );
    assert_eq!(f.proposal(&p, 0), GainVerdict::Accepted);
    l.answer(p.id, GainVerdict::Accepted);
    let (q, _) = l.take_start().unwrap();
    l.start_ramp(&q, 1000);
    assert!(f.start(q.id, 1000));
    let half = 1000 + u64::from(q.ramp_ms) * 500;
    l.at(half);
    match l.request(&lower_gain(), half, true) {
        Err(GainRefusal::Busy { progress }) => assert!((progress - 0.5).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
    // A proposal reaching the follower mid-ramp is refused there too.
    let mut again = q;
    again.id = 2;
    again.from = q.to;
    assert_eq!(f.proposal(&again, half), GainVerdict::Busy);
    // Once finished, the next change starts from the first's target.
    let end = 1000 + u64::from(q.ramp_ms) * 1000;
    l.at(end);
    let r = l
        .request(
            &GainRequest {
                target_stiffness: Some([1.0; 3]),
                ..GainRequest::default()
            },
            end,
            true,
        )
        .unwrap();
    assert_eq!((r.id, r.from), (2, q.to));
    assert_eq!(f.proposal(&r, end), GainVerdict::Accepted);
}

#[test]
fn out_of_bounds_is_refused_with_the_range_on_either_side() {
    let (mut l, mut f) = sides();
    let high = GainRequest {
        force_gain: Some([0.05, 0.02, 0.02]),
        ..GainRequest::default()
    };
    let e = l.request(&high, 0, true).unwrap_err();
    assert!(e.is_bad_request());
    assert_eq!(
        e.to_string(),
        "`leader.force_gain`[0] = 0.05 is outside the bounds of [gains]; allowed 0.002 ..= 0.02"
    );
    // A leader with wider bounds proposes it: the follower refuses, naming the value.
    let mut cfg = crate::config::SimConfig::default();
    cfg.gains.max_force_gain = Some([0.1; 3]);
    let mut wide_leader = Retune::new(bounds(&cfg).0, *l.current());
    let p = wide_leader.request(&high, 0, true).unwrap();
    assert_eq!(
        f.proposal(&p, 0),
        GainVerdict::OutOfBounds { key: 0, joint: 0 }
    );
    let mut nan = p;
    nan.to.force_gain = [0.01; 3];
    nan.to.target_damping[1] = f64::NAN;
    assert_eq!(
        f.proposal(&nan, 0),
        GainVerdict::OutOfBounds { key: 2, joint: 1 }
    );
}

#[test]
fn a_mismatch_between_the_sides_is_refused_and_a_start_not_agreed_is_an_error() {
    let (mut l, _) = sides();
    // A follower configured with another stiffness: `from` differs.
    let mut cfg = crate::config::SimConfig::default();
    cfg.leader.target_stiffness = [1.0; 3];
    let (b, g) = bounds(&cfg);
    let mut f = Retune::new(b, g);
    let p = l.request(&lower_gain(), 0, true).unwrap();
    assert_eq!(f.proposal(&p, 0), GainVerdict::Disagree);
    assert!(!f.start(p.id, 1000), "never accepted");
    // Another ramp time.
    let mut cfg = crate::config::SimConfig::default();
    cfg.gains.ramp_ms = 2000;
    let mut f = Retune::new(bounds(&cfg).0, *l.current());
    assert_eq!(f.proposal(&p, 0), GainVerdict::RampDiffers);
    // The leader hands a refusal to the operator and stays where it was.
    l.proposed(p, 9, 0);
    assert_eq!(
        l.answer(p.id, GainVerdict::Disagree),
        Answered::Refused {
            seq: 9,
            verdict: GainVerdict::Disagree
        }
    );
    assert!(l.take_start().is_none());
    assert_eq!(l.at(10_000_000).0, p.from);
}

#[test]
fn no_answer_gives_up_and_a_late_answer_is_ignored() {
    let (mut l, _) = sides();
    assert_eq!(
        l.request(&lower_gain(), 0, false),
        Err(GainRefusal::LinkDown)
    );
    let p = l.request(&lower_gain(), 0, true).unwrap();
    l.proposed(p, 1, 0);
    assert_eq!(l.overdue(ANSWER_TIMEOUT_US - 1), None);
    assert_eq!(l.overdue(ANSWER_TIMEOUT_US), Some(1));
    assert_eq!(l.answer(p.id, GainVerdict::Accepted), Answered::Ignored);
    assert!(l.take_start().is_none());
    // The next proposal has the next number.
    let q = l.request(&lower_gain(), ANSWER_TIMEOUT_US, true).unwrap();
    assert_eq!(q.id, 2);
}

#[test]
fn a_new_session_starts_from_the_configured_values() {
    let (mut l, mut f) = sides();
    let configured = *l.current();
    let p = agree(&mut l, &mut f, &lower_gain(), 0);
    l.at(10_000_000);
    f.at(10_000_000);
    assert_eq!(*l.current(), p.to);
    assert_eq!(l.session_start(), None);
    f.session_start();
    assert_eq!(*l.current(), configured);
    assert_eq!(*f.current(), configured);
    assert_eq!(l.status(0).changes, 0);
    // A request waiting on an answer is handed back to be refused.
    let p = l.request(&lower_gain(), 0, true).unwrap();
    l.proposed(p, 5, 0);
    assert_eq!(l.session_start(), Some(5));
}
