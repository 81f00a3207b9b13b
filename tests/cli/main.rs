//! The `teleop` command as a user runs it.

mod commands;
mod sim;

use std::process::Command;

/// Run the `teleop` executable with `args`.
fn teleop(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_teleop"))
        .args(args)
        .output()
        .expect("run teleop")
}
