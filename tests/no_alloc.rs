//! The control tick does not allocate: both stations and both plants are
//! stepped for thousands of ticks under a counting global allocator.
//!
//! Only allocations made by the test's own thread are counted (the test
//! harness's threads may allocate at any time).
#![allow(unsafe_code)] // a GlobalAlloc implementation is unsafe by definition

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use teleop::config::SimConfig;
use teleop::scenario;
use teleop::sim::Setup;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn lockstep_ticks_do_not_allocate() {
    // Contact scenario with sensor noise: exercises the wall, the noise
    // sources and every branch of the laws.
    let cfg = SimConfig::parse(
        "[plant]\npressure_noise_std = 20000.0\n[plant.encoder]\ncounts_per_rev = 131072\nnoise_std_deg = 0.002\n",
        "<test>",
    )
    .unwrap();
    let sc = scenario::find("ee-contact").unwrap();
    let mut setup = Setup::new(&cfg, &sc, "<test>").unwrap();
    let dt = setup.period();
    for k in 0..10 {
        setup.step(k as f64 * dt).unwrap();
    }
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let mut contact = false;
    for k in 10..120_000 {
        let s = setup.step(k as f64 * dt).unwrap();
        contact |= s.tau_e[2] > 0.0;
    }
    COUNTING.with(|c| c.set(false));
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(contact, "the run must reach the wall");
    assert_eq!(
        after - before,
        0,
        "the tick allocated {} times",
        after - before
    );
}
