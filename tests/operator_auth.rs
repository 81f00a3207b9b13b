//! The operator endpoint's bearer token, over real HTTP on loopback: a missing
//! or wrong token gets 401 and changes nothing; the right one works;
//! `GET /status` needs it off loopback; an endpoint off loopback without a
//! token file, or with a bad one, is refused at start; `teleop keygen --operator`.

mod support;

use std::process::ExitStatus;
use std::time::{Duration, Instant};
use support::*;
use teleop_runtime::config::SimConfig;
use teleop_runtime::daemon::{self, Running};
use teleop_runtime::token::OperatorToken;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");
const TELEOP: &str = env!("CARGO_BIN_EXE_teleop");

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

fn exit_within(p: &mut Proc, secs: f64) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = p.child.try_wait().unwrap() {
            return s;
        }
        assert!(
            start.elapsed().as_secs_f64() < secs,
            "still running after {secs} s:\n{}",
            p.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Everything an unauthorised request could have changed.
fn state(d: &Running) -> (u64, bool, bool, bool, bool, bool) {
    let s = d.status();
    (
        s.ack.0,
        s.ack.1.is_some(),
        s.amplifiers,
        s.read,
        s.link,
        s.finished,
    )
}

#[test]
fn missing_or_wrong_token_gets_401_and_changes_nothing_and_the_right_one_works() {
    let _g = serial();
    let (dir, net) = (Dir::new("opauth"), Net::new());
    let keys = dir.keys();
    let cfg = SimConfig::parse(&config(&net, &keys, net.link, ""), "<test>").unwrap();
    let rt = runtime();
    let leader = rt.block_on(daemon::start_leader(&cfg, "<test>")).unwrap();
    let follower = rt.block_on(daemon::start_follower(&cfg, "<test>")).unwrap();
    for port in [net.leader_op, net.follower_op] {
        assert!(
            wait_status(port, 10.0, |s| s["link"] == "green").is_some(),
            "link never green"
        );
    }
    let before = (state(&leader), state(&follower));
    assert_eq!(before.0, (0, false, false, false, true, false));
    assert_eq!(before.1, (0, false, false, false, true, false));

    let right = token().as_str().to_string();
    let other = OperatorToken::random();
    let cases: Vec<(Option<String>, &str)> = vec![
        (None, "missing `Authorization: Bearer <token>`"),
        (Some("Bearer wrong".into()), "wrong operator token"),
        (
            Some(format!("Bearer {}", other.as_str())),
            "wrong operator token",
        ),
        (Some(format!("Bearer {right}x")), "wrong operator token"),
        (
            Some(format!("Bearer {}", &right[..right.len() - 1])),
            "wrong operator token",
        ),
        (Some(right.clone()), "is not `Bearer <token>`"),
        (Some(format!("Basic {right}")), "is not `Bearer <token>`"),
    ];
    let mut refused = 0;
    for port in [net.leader_op, net.follower_op] {
        for path in ["/switch-on", "/read", "/switch-off", "/stop", "/gains"] {
            for (auth, why) in &cases {
                let (code, body) = http_auth(port, "POST", path, auth.as_deref()).unwrap();
                assert_eq!(code, 401, "POST {path} with {auth:?}: {body}");
                let v: serde_json::Value = serde_json::from_str(&body).unwrap();
                assert_eq!(v["ok"], false, "{body}");
                let error = v["error"].as_str().unwrap();
                assert!(error.contains(why), "POST {path} with {auth:?}: {error}");
                refused += 1;
            }
        }
    }
    // whatever reached the control thread would be acknowledged within a few ticks
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!((state(&leader), state(&follower)), before);
    println!("{refused} unauthorised POSTs refused with 401; no acknowledgement, amplifiers off, both daemons running");
    // loopback: /status stays open
    let (code, body) = http_auth(net.leader_op, "GET", "/status", None).unwrap();
    assert_eq!(code, 200, "{body}");

    // the right token, any case of the scheme
    let (code, body) = post(net.leader_op, "/switch-on");
    assert_eq!(code, 200, "{body}");
    assert!(leader.status().amplifiers);
    assert_eq!(leader.status().ack.1, None);
    let auth = format!("bearer {right}");
    let (code, body) = http_auth(net.follower_op, "POST", "/switch-on", Some(&auth)).unwrap();
    assert_eq!(code, 200, "{body}");
    assert!(follower.status().amplifiers);
    assert_eq!(post(net.leader_op, "/switch-off").0, 200);
    assert!(!leader.status().amplifiers);
    assert_eq!(post(net.leader_op, "/stop").0, 200);
    assert_eq!(post(net.follower_op, "/stop").0, 200);
    rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(10), async {
            leader.wait().await;
            follower.wait().await;
        })
        .await
        .expect("daemons did not stop");
    });
}

#[test]
fn off_loopback_every_request_needs_the_token_including_status() {
    let _g = serial();
    let (dir, net) = (Dir::new("opauth-any"), Net::new());
    let keys = dir.keys();
    let cfg = config(&net, &keys, net.link, "").replace(
        &format!("operator = \"127.0.0.1:{}\"", net.leader_op),
        &format!("operator = \"0.0.0.0:{}\"", net.leader_op),
    );
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let auth = format!("Bearer {}", token().as_str());
    let start = Instant::now();
    while http_auth(net.leader_op, "GET", "/status", Some(&auth)).map(|r| r.0) != Some(200) {
        assert!(start.elapsed().as_secs() < 10, "{}", leader.log_text());
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, body) = http_auth(net.leader_op, "GET", "/status", None).unwrap();
    assert_eq!(code, 401, "{body}");
    assert!(body.contains("missing `Authorization"), "{body}");
    let (code, _) = http_auth(net.leader_op, "GET", "/status", Some("Bearer nope")).unwrap();
    assert_eq!(code, 401);
    let (code, _) = http_auth(net.leader_op, "POST", "/switch-on", None).unwrap();
    assert_eq!(code, 401);
    // with the token the command reaches the control thread, which refuses it: no follower
    let (code, body) = http_auth(net.leader_op, "POST", "/switch-on", Some(&auth)).unwrap();
    assert_eq!(code, 409, "{body}");
    assert!(body.contains("link is not up"), "{body}");
    let log = leader.log_text();
    assert!(log.contains("bearer token"), "{log}");
    assert!(log.contains("operator request refused"), "{log}");
}

#[test]
fn off_loopback_without_a_token_file_is_refused_at_start() {
    let _g = serial();
    let (dir, net) = (Dir::new("opauth-open"), Net::new());
    let keys = dir.keys();
    let base = config_with_token(&net, &keys, net.link, "", None);
    for (bin, name, port) in [
        (LEADER, "leader", net.leader_op),
        (FOLLOWER, "follower", net.follower_op),
    ] {
        let cfg = base.replace(
            &format!("operator = \"127.0.0.1:{port}\""),
            "operator = \"0.0.0.0:0\"",
        );
        let mut p = Proc::spawn(bin, &dir, name, &cfg);
        let status = exit_within(&mut p, 10.0);
        let log = p.log_text();
        println!("{name}: {status}: {}", log.trim());
        assert!(!status.success());
        for part in [
            "0.0.0.0:0",
            "is not a loopback address",
            &format!("{name}_daemon.operator_token_file"),
            "teleop keygen --operator",
        ] {
            assert!(log.contains(part), "{part:?} not in {log}");
        }
    }
    // nothing listened
    assert!(std::net::TcpStream::connect(("127.0.0.1", net.link)).is_err());
}

#[test]
fn unusable_token_files_are_refused_at_start_with_the_fix() {
    let _g = serial();
    let (dir, net) = (Dir::new("opauth-file"), Net::new());
    let keys = dir.keys();
    let open = token_file(&keys);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    for (file, expected) in [
        (&open, "chmod 600"),
        (&keys.leader, "teleop keygen --operator"),
    ] {
        let cfg = config_with_token(&net, &keys, net.link, "", Some(file));
        let mut p = Proc::spawn(LEADER, &dir, "leader", &cfg);
        let status = exit_within(&mut p, 10.0);
        let log = p.log_text();
        assert!(!status.success());
        assert!(log.contains(expected), "{expected:?} not in {log}");
        assert!(log.contains(&file.display().to_string()), "{log}");
    }
}

#[test]
fn keygen_operator_writes_a_private_token_and_never_overwrites() {
    let dir = Dir::new("opauth-keygen");
    let file = dir.0.join("operator.token");
    let run = |args: &[&std::ffi::OsStr]| std::process::Command::new(TELEOP).args(args).output();
    let out = run(&["keygen".as_ref(), "--operator".as_ref(), file.as_os_str()]).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("Authorization: Bearer"), "{err}");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&file).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    let token = teleop_runtime::token::load(&file).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    assert_eq!(text, format!("{}\n", token.as_str()));
    let out = run(&["keygen".as_ref(), "--operator".as_ref(), file.as_os_str()]).unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists"));
    assert_eq!(teleop_runtime::token::load(&file).unwrap(), token);
    // a link key pair: private key 0600, public key printed and in .pub
    let key = dir.0.join("follower-1.key");
    let out = run(&[
        "keygen".as_ref(),
        "--identity".as_ref(),
        "follower-1".as_ref(),
        key.as_os_str(),
    ])
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let printed = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let private = teleop_runtime::keyfile::load(&key).unwrap();
    assert_eq!(printed, private.public().to_string());
    assert!(
        err.contains("[leader_daemon.followers] follower-1 = "),
        "{err}"
    );
    let pub_file = std::fs::read_to_string(teleop_runtime::keyfile::public_path(&key)).unwrap();
    assert_eq!(pub_file, format!("{printed} follower-1\n"));
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&key).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    let again = run(&[
        "keygen".as_ref(),
        "--identity".as_ref(),
        "x".as_ref(),
        key.as_os_str(),
    ])
    .unwrap();
    assert!(!again.status.success(), "never overwrites");
}
