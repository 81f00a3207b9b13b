//! The operator console at the HTTP level: `GET /` serves the embedded page
//! with a `default-src 'self'` policy; `GET /events` streams JSON samples
//! under the access rules of `GET /status` (open on loopback, the token
//! elsewhere); `GET /access` answers 200 only to a request that may operate;
//! a page from another origin, or a name rebound to 127.0.0.1, may not operate.
//! The browser test is `tests/console_browser.rs`.

mod support;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};
use support::*;
use teleop_runtime::config::SimConfig;
use teleop_runtime::daemon;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");

/// A response: status code, header lines (lower-case names), body.
struct Answer {
    code: u16,
    headers: Vec<(String, String)>,
    body: String,
}

impl Answer {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }
}

/// One HTTP/1.0 request (the server closes the connection to end the body,
/// so an event stream needs no chunk decoding). `read_for` bounds the time
/// spent reading an endless body.
fn request(port: u16, method: &str, path: &str, extra: &[(&str, &str)], read_for: f64) -> Answer {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut head = format!("{method} {path} HTTP/1.0\r\n");
    if !extra.iter().any(|(n, _)| n.eq_ignore_ascii_case("host")) {
        head += &format!("Host: 127.0.0.1:{port}\r\n");
    }
    for (n, v) in extra {
        head += &format!("{n}: {v}\r\n");
    }
    head += "Content-Length: 0\r\n\r\n";
    s.write_all(head.as_bytes()).unwrap();
    let until = Instant::now() + Duration::from_secs_f64(read_for);
    let mut raw = Vec::new();
    let mut chunk = [0u8; 8192];
    while Instant::now() < until {
        match s.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
            Err(e) => panic!("{e}"),
        }
    }
    let text = String::from_utf8_lossy(&raw).to_string();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let mut lines = head.lines();
    let code = lines
        .next()
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let headers = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    Answer {
        code,
        headers,
        body: body.to_string(),
    }
}

/// The `(event, data)` pairs of an event-stream body; the data parsed as JSON.
fn events(body: &str) -> Vec<(String, serde_json::Value)> {
    body.split("\n\n")
        .filter_map(|block| {
            let mut kind = "message".to_string();
            let mut data = String::new();
            for line in block.lines() {
                if let Some(k) = line.strip_prefix("event:") {
                    kind = k.trim().to_string();
                } else if let Some(d) = line.strip_prefix("data:") {
                    data += d.trim_start();
                }
            }
            serde_json::from_str(&data).ok().map(|v| (kind, v))
        })
        .collect()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn the_page_is_embedded_with_a_self_only_policy_and_the_stream_emits_json_samples() {
    let _g = serial();
    let (dir, net) = (Dir::new("console-http"), Net::new());
    let keys = dir.keys();
    let cfg = SimConfig::parse(&config(&net, &keys, net.link, ""), "<test>").unwrap();
    let rt = runtime();
    let leader = rt.block_on(daemon::start_leader(&cfg, "<test>")).unwrap();
    let port = net.leader_op;

    let page = request(port, "GET", "/", &[], 5.0);
    assert_eq!(page.code, 200, "{}", page.body);
    assert_eq!(
        page.header("content-type"),
        Some("text/html; charset=utf-8")
    );
    let csp = page.header("content-security-policy").unwrap_or_default();
    assert!(csp.starts_with("default-src 'self'"), "{csp}");
    assert!(
        page.body.contains("<script src=\"/console.js\""),
        "{}",
        page.body
    );
    assert!(!page.body.contains("http://") && !page.body.contains("https://"));
    for (path, kind) in [
        ("/console.js", "text/javascript"),
        ("/console.css", "text/css"),
    ] {
        let a = request(port, "GET", path, &[], 5.0);
        assert_eq!(a.code, 200, "{path}");
        assert!(
            a.header("content-type").unwrap().starts_with(kind),
            "{path}"
        );
        assert!(a.body.len() > 1000, "{path}: {} bytes", a.body.len());
        assert!(!a.body.contains("https://"), "{path} names another site");
    }
    // JSON answers carry the policy too
    let status = request(port, "GET", "/status", &[], 5.0);
    assert!(status
        .header("content-security-policy")
        .is_some_and(|c| c.starts_with("default-src 'self'")));

    // loopback: the stream is open like /status
    let start = Instant::now();
    let stream = request(port, "GET", "/events", &[], 1.0);
    let took = start.elapsed().as_secs_f64();
    assert_eq!(stream.code, 200, "{}", stream.body);
    assert_eq!(stream.header("content-type"), Some("text/event-stream"));
    let ev = events(&stream.body);
    let samples: Vec<_> = ev.iter().filter(|(k, _)| k == "sample").collect();
    println!(
        "{} samples and {} status events in {took:.2} s",
        samples.len(),
        ev.len() - samples.len()
    );
    // 50 Hz for ~1 s; generous for a loaded host
    assert!(samples.len() >= 10, "{} samples", samples.len());
    let s = &samples[0].1;
    assert_eq!(s["side"], "leader");
    assert_eq!(s["link"], false);
    assert_eq!(s["amplifiers"], false);
    assert_eq!(s["leader_deg"].as_array().unwrap().len(), 3);
    assert!(
        s["follower_deg"].is_null() && s["error_deg"].is_null(),
        "{s}"
    );
    let arm = s["leader_arm"].as_array().unwrap();
    assert_eq!(arm.len(), 3);
    // the tool point is link 2 + tool (configs/sim.toml: 1.0 + 0.6 m) from the pitch axis at most
    let tool: Vec<f64> = arm[2]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let reach = tool.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(reach > 0.5 && reach <= 1.6 + 1e-9, "{reach}");
    let times: Vec<f64> = samples
        .iter()
        .map(|(_, v)| v["t_s"].as_f64().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[1] >= w[0]), "{times:?}");
    let report = ev
        .iter()
        .find(|(k, _)| k == "status")
        .expect("a status event");
    assert_eq!(report.1["side"], "leader");
    assert!(report.1["control_loop"]["lateness"].is_object());

    // /access: 200 only with the token
    let bearer = format!("Bearer {}", token().as_str());
    let a = request(port, "GET", "/access", &[], 5.0);
    assert_eq!(a.code, 401, "{}", a.body);
    let a = request(
        port,
        "GET",
        "/access",
        &[("Authorization", "Bearer teleop-op-nope")],
        5.0,
    );
    assert_eq!(a.code, 401, "{}", a.body);
    let a = request(port, "GET", "/access", &[("Authorization", &bearer)], 5.0);
    assert_eq!(a.code, 200, "{}", a.body);
    let v: serde_json::Value = serde_json::from_str(&a.body).unwrap();
    assert_eq!(
        (v["control"].as_bool(), v["protected"].as_bool()),
        (Some(true), Some(true))
    );

    // a foreign page, or a foreign name for this host, may not operate, token or not
    let foreign = request(
        port,
        "POST",
        "/switch-off",
        &[
            ("Authorization", &bearer),
            ("Origin", "http://evil.example"),
        ],
        5.0,
    );
    assert_eq!(foreign.code, 403, "{}", foreign.body);
    assert!(foreign.body.contains("cross-origin"), "{}", foreign.body);
    let rebound = request(
        port,
        "POST",
        "/switch-off",
        &[("Host", "evil.example:7701"), ("Authorization", &bearer)],
        5.0,
    );
    assert_eq!(rebound.code, 403, "{}", rebound.body);
    assert!(rebound.body.contains("DNS rebinding"), "{}", rebound.body);
    assert_eq!(
        leader.status().ack.0,
        0,
        "nothing reached the control thread"
    );
    let own = format!("http://127.0.0.1:{port}");
    let same = request(
        port,
        "POST",
        "/switch-off",
        &[("Authorization", &bearer), ("Origin", &own)],
        5.0,
    );
    assert_eq!(same.code, 200, "{}", same.body);

    // the stream ends when the daemon stops
    leader.stop();
    rt.block_on(async {
        tokio::time::timeout(Duration::from_secs(10), leader.wait())
            .await
            .expect("the leader did not stop with a console stream open");
    });
}

#[test]
fn off_loopback_the_stream_needs_the_token_like_status_and_the_page_does_not() {
    let _g = serial();
    let (dir, net) = (Dir::new("console-any"), Net::new());
    let keys = dir.keys();
    let cfg = config(&net, &keys, net.link, "").replace(
        &format!("operator = \"127.0.0.1:{}\"", net.leader_op),
        &format!("operator = \"0.0.0.0:{}\"", net.leader_op),
    );
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let port = net.leader_op;
    let bearer = format!("Bearer {}", token().as_str());
    let start = Instant::now();
    while request(port_ready(port), "GET", "/", &[], 2.0).code != 200 {
        assert!(start.elapsed().as_secs() < 10, "{}", leader.log_text());
        std::thread::sleep(Duration::from_millis(50));
    }
    let page = request(port, "GET", "/", &[], 5.0);
    assert_eq!(page.code, 200, "the page holds no state and no secret");
    for auth in [None, Some("Bearer teleop-op-wrong")] {
        let extra: Vec<(&str, &str)> = auth.map(|a| ("Authorization", a)).into_iter().collect();
        let s = request(port, "GET", "/events", &extra, 1.0);
        assert_eq!(s.code, 401, "{auth:?}: {}", s.body);
        assert!(events(&s.body).is_empty());
        assert_eq!(request(port, "GET", "/status", &extra, 2.0).code, 401);
    }
    let s = request(port, "GET", "/events", &[("Authorization", &bearer)], 1.0);
    assert_eq!(s.code, 200, "{}", s.body);
    assert!(
        events(&s.body).iter().any(|(k, _)| k == "sample"),
        "{}",
        s.body
    );
    let log = leader.log_text();
    assert!(!log.contains(token().as_str()), "the token is in the log");
}

/// `port`, once something listens on it.
fn port_ready(port: u16) -> u16 {
    let start = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed().as_secs() < 10, "nothing listens on {port}");
        std::thread::sleep(Duration::from_millis(20));
    }
    port
}
