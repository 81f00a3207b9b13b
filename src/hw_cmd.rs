//! The options of `teleop mock-driver` and `teleop calibrate` (HARDWARE.md).

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use teleop::config::SimConfig;

/// Which side's hardware.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SideArg {
    /// The leader device.
    Leader,
    /// The follower arm.
    Follower,
}

fn load(config: &Option<PathBuf>) -> Result<SimConfig> {
    Ok(match config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    })
}

#[derive(clap::Args)]
pub struct MockDriverArgs {
    /// Which side's simulated plant to drive.
    #[arg(long, value_enum)]
    side: SideArg,
    /// The daemon's TOML configuration (plant, scenario, `[*_daemon.hardware]`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Socket to bind (default: the side's `hardware.driver_socket`).
    #[arg(long)]
    socket: Option<PathBuf>,
    /// Drop the amplifier-enable line after this long without a command frame (ms), 0.1 ..= 60000;
    /// default: the daemon's own tolerance of a late tick, `realtime.max_stall_ms` (50 ms under SCHED_FIFO).
    #[arg(long)]
    watchdog_ms: Option<f64>,
    /// Simulate joint J mounted mirrored (encoder and actuator reversed); repeatable.
    #[arg(long, value_name = "J")]
    mirror: Vec<usize>,
    /// Simulate joint J's single-turn encoder wrapped at power-up (one revolution off); repeatable.
    #[arg(long, value_name = "J")]
    wrap: Vec<usize>,
    /// The hardware e-stop input reads pressed while this file exists.
    #[arg(long, value_name = "FILE")]
    estop_file: Option<PathBuf>,
    /// Run on the driver's own clock at the control period, half a period after the daemon's
    /// sends (take the newest command frame, step, answer, sleep) instead of answering each
    /// command frame as it comes (HARDWARE.md §3, "A driver on its own clock").
    #[arg(long)]
    paced: bool,
}

pub fn run_mock_driver(args: MockDriverArgs) -> Result<()> {
    if let Some(w) = args.watchdog_ms.filter(|w| !(0.1..=60_000.0).contains(w)) {
        bail!("--watchdog-ms {w} is outside 0.1 ..= 60000");
    }
    for j in args.mirror.iter().chain(&args.wrap) {
        if *j > 2 {
            bail!("joint {j} does not exist (0, 1 or 2)");
        }
    }
    let mut opts =
        teleop::mock_driver::MockOptions::new(load(&args.config)?, args.side == SideArg::Leader);
    opts.socket = args.socket;
    if let Some(w) = args.watchdog_ms {
        opts.watchdog_ms = w;
    }
    opts.mirror = args.mirror;
    opts.wrap = args.wrap;
    opts.estop_file = args.estop_file;
    opts.paced = args.paced;
    teleop::mock_driver::run(&opts)
}

#[derive(clap::Args)]
pub struct CalibrateArgs {
    /// Which side's driver.
    #[arg(long, value_enum)]
    side: SideArg,
    /// The daemon's TOML configuration (`[*_daemon.hardware]`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The pose the operator holds, three joint angles (deg), e.g. `0,30,45`
    /// (or `0 30 45`).
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 1..=3,
        required = true,
        allow_hyphen_values = true
    )]
    pose_deg: Vec<f64>,
    /// Keep counts per revolution, direction, ranges and scaling from this calibration file.
    #[arg(long)]
    from: Option<PathBuf>,
    /// Write the calibration here (refused if it exists).
    #[arg(long)]
    out: PathBuf,
    /// Frames to average, 1 ..= 100000.
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// Largest spread of a joint over the frames (deg).
    #[arg(long, default_value_t = 0.05)]
    max_spread_deg: f64,
}

pub fn run_calibrate(args: CalibrateArgs) -> Result<()> {
    if !(1..=100_000).contains(&args.frames) {
        bail!("--frames {} is outside 1 ..= 100000", args.frames);
    }
    let [a, b, c] = args.pose_deg[..] else {
        bail!(
            "--pose-deg needs three angles (deg), e.g. 0,30,45; got {}",
            args.pose_deg.len()
        );
    };
    if args.out.exists() {
        bail!(
            "{} exists; calibration never overwrites a file",
            args.out.display()
        );
    }
    let opts = teleop::calibrate::CalibrateOptions {
        leader: args.side == SideArg::Leader,
        config: load(&args.config)?,
        pose_deg: [a, b, c],
        from: args.from,
        frames: args.frames,
        max_spread_deg: args.max_spread_deg,
    };
    let cal = teleop::calibrate::run(&opts)?;
    std::fs::write(&args.out, cal.to_toml())
        .with_context(|| format!("writing {}", args.out.display()))?;
    let offsets: Vec<String> = cal
        .joints
        .iter()
        .map(|j| j.zero_offset.to_string())
        .collect();
    eprintln!(
        "wrote {} (zero offsets {}); name it in hardware.calibration_file",
        args.out.display(),
        offsets.join(", ")
    );
    Ok(())
}
