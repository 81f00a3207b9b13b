//! The long fuzzing run: `cargo run --release -p teleop-protocol --example
//! fuzz -- [INPUTS] [SEED]` (default 10^7 inputs, seed 1). Every input runs
//! under `catch_unwind`; prints the count, the panics and the invariant
//! failures, and exits non-zero on any.

#[path = "../tests/common/mod.rs"]
mod common;

use common::fuzz::Fuzzer;
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let inputs: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(10_000_000);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    std::panic::set_hook(Box::new(|_| {}));
    let t = Instant::now();
    let mut fuzzer = Fuzzer::new(seed);
    let (mut panics, mut failures) = (0u64, 0u64);
    for i in 0..inputs {
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| fuzzer.case())) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                failures += 1;
                if failures <= 10 {
                    eprintln!("input {i}: {e}");
                }
            }
            Err(_) => {
                panics += 1;
                fuzzer = Fuzzer::new(seed.wrapping_add(i));
            }
        }
        if (i + 1) % 1_000_000 == 0 {
            eprintln!("{} inputs, {:.0} s", i + 1, t.elapsed().as_secs_f64());
        }
    }
    println!(
        "fuzz: {inputs} inputs (seed {seed}) in {:.1} s: {panics} panics, {failures} invariant failures",
        t.elapsed().as_secs_f64()
    );
    if panics + failures > 0 {
        std::process::exit(1);
    }
}
