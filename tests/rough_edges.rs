//! The daemons' rough edges of issue 11, each shown by the output a new user
//! sees: host names, a missing key file, SIGTERM and the session-end mode,
//! refusals and non-teleop peers explained, command-line values blamed on
//! their option, each cause printed once.

mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");
const TELEOP: &str = env!("CARGO_BIN_EXE_teleop");

/// Run `bin args` to its end; returns (success, stderr).
fn run(bin: &str, args: &[&str], cwd: &std::path::Path) -> (bool, String) {
    let out = Command::new(bin)
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Wait up to `secs` for the process to end; its exit status.
fn wait_exit(p: &mut Proc, secs: f64) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < secs {
        if let Some(st) = p.child.try_wait().unwrap() {
            return Some(st);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

#[test]
fn host_names_are_resolved_for_the_leaders_listen_and_the_followers_connect() {
    let _g = serial();
    let (dir, net) = (Dir::new("names"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.link, "")
        .replace(
            &format!("listen = \"127.0.0.1:{}\"", net.link),
            &format!("listen = \"localhost:{}\"", net.link),
        )
        .replace(
            &format!("connect = \"127.0.0.1:{}\"", net.link),
            &format!("connect = \"localhost:{}\"", net.link),
        );
    assert!(cfg.contains("connect = \"localhost:"));
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    let green = wait_status(net.follower_op, 10.0, |s| s["link"] == "green");
    assert!(
        green.is_some(),
        "{}\n{}",
        leader.log_text(),
        follower.log_text()
    );
}

#[test]
fn a_missing_key_file_names_the_config_key_and_the_keygen_command() {
    let _g = serial();
    let (dir, net) = (Dir::new("nokey"), Net::new());
    let k = dir.keys();
    // no private_key_file: the default, leader.key in the working directory
    let cfg = config(&net, &k, net.link, "").replace(
        &format!("private_key_file = \"{}\"\n", k.leader.display()),
        "",
    );
    let empty = dir.0.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let path = dir.0.join("nokey.toml");
    std::fs::write(&path, cfg).unwrap();
    let (ok, err) = run(LEADER, &["--config", path.to_str().unwrap()], &empty);
    println!("{err}");
    assert!(!ok);
    for says in [
        "`leader_daemon.private_key_file` = \"leader.key\" (the default): no such file",
        "teleop keygen --identity leader leader.key",
    ] {
        assert!(err.contains(says), "{says}: {err}");
    }
}

#[test]
fn sigterm_stops_like_ctrl_c_and_each_daemon_logs_its_own_stop() {
    let _g = serial();
    let (dir, net) = (Dir::new("sigterm"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.link, "");
    let mut leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert_green(net.follower_op, &[&leader, &follower]);
    let ok = Command::new("kill")
        .args(["-TERM", &leader.child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let st = wait_exit(&mut leader, 10.0).expect("the leader did not stop on SIGTERM");
    assert!(st.success(), "{st:?}\n{}", leader.log_text());
    let log = leader.log_text();
    assert!(log.contains("leader stopping on SIGTERM"), "{log}");
    assert!(log.contains("leader stopped"), "{log}");
    assert!(
        follower.wait_for_log("partner shut down", 5.0),
        "the follower got the shutdown notice: {}",
        follower.log_text()
    );
    // and, by default, keeps reconnecting, saying so
    assert!(
        follower.wait_for_log("reconnecting until it is back", 5.0),
        "{}",
        follower.log_text()
    );
}

#[test]
fn on_leader_stop_exit_ends_the_follower_after_the_leaders_stop() {
    let _g = serial();
    let (dir, net) = (Dir::new("onstop"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.link, "") + "on_leader_stop = \"exit\"\n";
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let mut follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert_green(net.follower_op, &[&leader, &follower]);
    assert_eq!(post(net.leader_op, "/stop").0, 200);
    let st = wait_exit(&mut follower, 10.0).expect("the follower kept running");
    let log = follower.log_text();
    assert!(st.success(), "{st:?}\n{log}");
    assert!(log.contains("stopping this follower too"), "{log}");
    assert!(log.contains("follower stopped"), "{log}");
}

#[test]
fn a_follower_pointed_at_the_http_port_is_told_it_is_not_a_teleop_leader() {
    let _g = serial();
    let (dir, net) = (Dir::new("httpport"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.leader_op, "");
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert!(
        follower.wait_for_log("not a teleop leader", 10.0),
        "{}",
        follower.log_text()
    );
    let log = follower.log_text();
    assert!(
        log.contains("HTTP") && log.contains("operator endpoint"),
        "{log}"
    );
}

#[test]
fn a_bad_connect_on_the_command_line_is_blamed_on_the_option() {
    let (dir, net) = (Dir::new("badconnect"), Net::new());
    let k = dir.keys();
    let path = dir.0.join("f.toml");
    std::fs::write(&path, config(&net, &k, net.link, "")).unwrap();
    let (ok, err) = run(
        FOLLOWER,
        &["--config", path.to_str().unwrap(), "--connect", "nonsense"],
        &dir.0,
    );
    println!("{err}");
    assert!(!ok);
    assert!(err.contains("command line: `--connect nonsense`"), "{err}");
    assert!(!err.contains("follower_daemon.connect"), "{err}");
}

#[test]
fn each_cause_of_an_error_is_printed_once() {
    let dir = Dir::new("once");
    let (ok, err) = run(
        TELEOP,
        &[
            "keygen",
            "--identity",
            "follower-1",
            "/nonexistent-dir/follower-1.key",
        ],
        &dir.0,
    );
    println!("{err}");
    assert!(!ok);
    assert!(err.starts_with("teleop: "), "{err}");
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
    assert!(!err.contains("Caused by"), "{err}");
}

#[test]
fn keygen_refuses_an_identity_outside_the_character_set() {
    let dir = Dir::new("badname");
    for bad in ["arm 1", ""] {
        let (ok, err) = run(TELEOP, &["keygen", "--identity", bad, "k.key"], &dir.0);
        assert!(!ok, "{bad:?}");
        assert!(err.contains("ASCII letter, digit"), "{bad:?}: {err}");
        assert!(!dir.0.join("k.key").exists());
    }
}

#[test]
fn a_busy_leader_and_a_refusal_are_explained_with_a_hint() {
    let _g = serial();
    let (dir, net) = (Dir::new("busy"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.link, "");
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let first = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert_green(net.follower_op, &[&leader, &first]);
    // A second follower with the same key and another operator port.
    let other = free_port();
    let second_cfg = cfg.replace(
        &format!("operator = \"127.0.0.1:{}\"", net.follower_op),
        &format!("operator = \"127.0.0.1:{other}\""),
    );
    let second = Proc::spawn(FOLLOWER, &dir, "second", &second_cfg);
    assert!(
        second.wait_for_log("the leader already serves another follower", 10.0),
        "{}",
        second.log_text()
    );
    assert!(second
        .log_text()
        .contains("stop or switch off the follower that holds the session"));
    drop(second);
    // An identity the leader does not list: the refusal says where to look.
    let third_cfg = second_cfg.replace(
        "[follower_daemon]\n",
        "[follower_daemon]\nidentity = \"arm-9\"\n",
    );
    let third = Proc::spawn(FOLLOWER, &dir, "third", &third_cfg);
    assert!(
        third.wait_for_log(
            "[leader_daemon.followers] must list follower_daemon.identity",
            10.0
        ),
        "{}",
        third.log_text()
    );
}

#[test]
fn the_shipped_follower_config_carries_no_leader_section() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/follower.toml"
    ))
    .unwrap();
    let t: toml::Table = text.parse().unwrap();
    assert!(!t.contains_key("leader_daemon"), "configs/follower.toml");
    let l: toml::Table =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/leader.toml"))
            .unwrap()
            .parse()
            .unwrap();
    assert!(!l.contains_key("follower_daemon"), "configs/leader.toml");
}

/// A state out of the session's range (here the leader's base, driven past
/// 5 rad/s by `base-free` at 8× under `csm`, which sends its own rates) is
/// not sent; three in a row close the session with `InvalidData`, and the
/// demo names the variable on the side that could not send it and the
/// close on the other (before: the partner's watchdog, no variable named).
#[test]
fn an_own_state_out_of_range_closes_the_session_naming_the_variable() {
    let _g = serial();
    let dir = Dir::new("own-range");
    let cfg = dir.0.join("csm.toml");
    std::fs::write(&cfg, "scheme = \"csm\"\n").unwrap();
    let (ok, err) = run(
        TELEOP,
        &[
            "demo",
            "--scenario",
            "base-free",
            "--script-start",
            "0",
            "--script-rate",
            "8",
            "--config",
            cfg.to_str().unwrap(),
        ],
        &dir.0,
    );
    assert!(!ok, "{err}");
    assert!(
        err.contains("this side's own velocities[0] was out of the session's range")
            || err.contains("this side's own scheme.velocity[0] was out of the session's range"),
        "{err}"
    );
    assert!(err.contains("connection closed: InvalidData"), "{err}");
}

/// Ctrl-C during `teleop demo` (a new user's likeliest key) stops it the
/// graceful way: the run ends early, the daemons stop, the report of what
/// ran is printed with the point it was interrupted, the temporary
/// directory holding the throwaway private keys and the token is removed,
/// and the exit status is 130.
/// Before, SIGINT killed the process on the spot and left the keys in a
/// world-readable directory.
#[test]
fn ctrl_c_stops_the_demo_gracefully_and_removes_its_keys() {
    let dir = Dir::new("demo-sigint");
    let log = dir.0.join("demo.log");
    let child = Command::new(TELEOP)
        .args(["demo", "--scenario", "ee-free", "--script-rate", "1"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let mut p = Proc { child, log };
    assert!(p.wait_for_log("teleoperating:", 60.0), "{}", p.log_text());
    let text = p.log_text();
    let keys = text
        .split("fresh key pairs (in ")
        .nth(1)
        .and_then(|t| t.split(')').next())
        .map(std::path::PathBuf::from)
        .expect("the demo names its key directory");
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&keys).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "{} is mode {mode:o}", keys.display());
    }
    let sent = Command::new("kill")
        .args(["-INT", &p.child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let status = wait_exit(&mut p, 30.0).expect("the demo ends after Ctrl-C");
    let mut out = String::new();
    std::io::Read::read_to_string(p.child.stdout.as_mut().unwrap(), &mut out).unwrap();
    let err = p.log_text();
    // 128 + SIGINT, after the report: the shell's convention for a run
    // that was interrupted.
    assert_eq!(status.code(), Some(130), "{status:?}\n{err}\n{out}");
    assert!(err.contains("Ctrl-C: stopping gracefully"), "{err}");
    assert!(
        out.contains("interrupted (Ctrl-C or SIGTERM) at script time"),
        "{out}"
    );
    assert!(out.contains("loop and link statistics"), "{out}");
    assert!(!keys.exists(), "{} is left behind", keys.display());
}
