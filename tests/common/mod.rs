//! Helpers shared by the workspace tests.

use teleop::config::SimConfig;
use teleop::report::Report;
use teleop::scenario;
use teleop::sim::Setup;

/// Run a scenario with a configuration given as TOML text.
pub fn run(name: &str, toml: &str) -> Report {
    let cfg = SimConfig::parse(toml, "<test>").expect("config");
    let sc = scenario::find(name).expect("scenario");
    let setup = Setup::new(&cfg, &sc, "<test>").expect("setup");
    setup.run(&sc, false).expect("run").0
}
