//! The robustness sweep as a test: a coarse grid of plant-vs-model errors at
//! the ends of the ranges that decide stability, every cell bounded under
//! TSMCSPO; and the lighter-plant defect it fixed, reproduced with the old
//! gains.

mod common;

use teleop::config::SimConfig;
use teleop::sweep::{self, Grid, Verdict};

/// The corners of inertia ±30 % and bulk modulus ±40 % (with damping −50 %
/// and flow gain +20 %, the harder ends) on a free and a contact scenario:
/// every cell runs to its end with every joint's error bounded. The full
/// grid is `teleop sim --sweep` (README, "Robustness").
#[test]
fn coarse_grid_is_bounded_under_tsmcspo() {
    let grid = Grid {
        scenarios: vec!["ee-free".into(), "ee-contact".into()],
        inertia: vec![-0.3, 0.3],
        damping: vec![-0.5],
        bulk_modulus: vec![-0.4, 0.4],
        flow_gain: vec![0.2],
        payload_kg: vec![0.0],
    };
    let out = sweep::run(&SimConfig::default(), &grid, sweep::Shard::ALL, 2, &|_| {});
    assert_eq!(out.cells.len(), 8);
    for c in &out.cells {
        assert_eq!(c.verdict, Verdict::Bounded, "{c:?}");
        let worst = c
            .max_error_deg
            .unwrap()
            .iter()
            .fold(0.0f64, |a, &b| a.max(b));
        assert!(worst < 5.0, "{c:?}");
    }
    assert_eq!(out.counts(), (8, 0, 0));
}

/// A lighter plant (`[plant]` 30 % down: link 2 about 20 % below the
/// nominal model) with the old leader target inertia (0.06 kg·m² on link 2):
/// the station now refuses it and says why; with the check switched off
/// (ρ = 0) it faults as issue 6 reported, and with the default gains it tracks.
#[test]
fn lighter_plant_old_gains_are_refused_and_would_fault() {
    let old = "[leader]\ntarget_inertia = [0.06, 0.06, 0.04]\ntarget_damping = [0.8, 0.8, 0.5]\n[mismatch]\ninertia = -0.3\n";
    let cfg = SimConfig::parse(old, "<test>").unwrap();
    let sc = teleop::scenario::find("ee-free").unwrap();
    let err = teleop::sim::Setup::new(&cfg, &sc, "<test>")
        .err()
        .expect("refused");
    let msg = err.to_string();
    assert!(
        msg.contains("leader.target_inertia") && msg.contains("negative"),
        "{msg}"
    );

    let unchecked = format!("{old}[follower]\ninertia_uncertainty = 0.0\n");
    let cfg = SimConfig::parse(&unchecked, "<test>").unwrap();
    let setup = teleop::sim::Setup::new(&cfg, &sc, "<test>").unwrap();
    let fault = setup.run(&sc, false).expect_err("the old gains fault");
    assert!(fault.time < 60.0, "{fault}");

    let r = common::run("ee-free", "[mismatch]\ninertia = -0.3\n");
    assert!(
        r.joints.iter().all(|j| j.max_abs_error_deg < 0.5),
        "{:?}",
        r.joints
    );
}

/// Shards partition the grid and merge back into it; a cell twice is refused.
#[test]
fn shards_partition_the_grid_and_merge() {
    let grid = Grid {
        scenarios: vec!["link2-free".into()],
        inertia: vec![0.0],
        damping: vec![0.5],
        bulk_modulus: vec![0.0],
        flow_gain: vec![-0.2, 0.2],
        payload_kg: vec![0.0],
    };
    let cfg = SimConfig::default();
    let parts: Vec<_> = (1..=2)
        .map(|k| sweep::run(&cfg, &grid, sweep::Shard { part: k, count: 2 }, 1, &|_| {}))
        .collect();
    assert_eq!(parts[0].cells.len(), 1);
    assert_eq!(parts[1].cells[0].cell.index, 1);
    let all = sweep::merge(parts.clone()).unwrap();
    assert_eq!(all.cells.len(), grid.cells().len());
    assert!(sweep::merge(vec![parts[0].clone(), parts[0].clone()]).is_err());
    assert!(sweep::Shard::parse("0/2").is_err() && sweep::Shard::parse("3/2").is_err());
    assert_eq!(
        sweep::Shard::parse("2/3").unwrap(),
        sweep::Shard { part: 2, count: 3 }
    );
}
