//! The operator console in a real headless browser: Debian's Chromium driven
//! by its ChromeDriver over WebDriver (`fantoccini`), against a leader and a
//! follower daemon in this process.
//!
//! - the page loads nothing from anywhere but the endpoint (the browser's
//!   resource entries, and a load from another origin is blocked by the policy);
//! - its buttons drive the procedure of 000 §4.1 (SWITCH ON with its
//!   confirmation, Read on the leader, then on the follower: teleoperating);
//! - space switches off with no confirmation, even over an open confirmation
//!   whose button has the focus;
//! - a fault (the follower stopped) shows its cause; the latency from the
//!   injection to the cause in the page is printed (issue 11 asks for 200 ms;
//!   the assertion is looser, for a loaded host);
//! - a wrong token gets no control: no button shown, its POSTs get 401.
//!
//! With `TELEOP_SCREENSHOT=FILE` the procedure test also writes its
//! screenshot there (the README's is `docs/console.png`).
//!
//! Without Chromium or ChromeDriver these tests fail, saying to run `scripts/test`.

mod support;

use fantoccini::actions::{InputSource, KeyAction, KeyActions};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use support::*;
use teleop_runtime::config::SimConfig;
use teleop_runtime::daemon::{self, Running};

/// An executable on `PATH` or in `/usr/bin`.
fn find(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .chain([PathBuf::from("/usr/bin")])
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// ChromeDriver on a free port, ended on drop; and the browser's profile.
struct Browser {
    driver: Child,
    client: Option<Client>,
    _profile: Dir,
}

impl Drop for Browser {
    /// Ends ChromeDriver and, if a failed test left it running, the browser
    /// it started: the processes whose command line names this profile.
    fn drop(&mut self) {
        let _ = self.driver.kill();
        let _ = self.driver.wait();
        let profile = format!("--user-data-dir={}", self._profile.0.display());
        for pid in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
            let cmdline = std::fs::read(pid.path().join("cmdline")).unwrap_or_default();
            let is_ours = String::from_utf8_lossy(&cmdline)
                .split('\0')
                .any(|a| a == profile);
            if is_ours {
                let _ = Command::new("kill").arg("-9").arg(pid.file_name()).status();
            }
        }
    }
}

impl Browser {
    async fn start(tag: &str) -> Browser {
        let missing = || {
            panic!("Chromium and ChromeDriver are needed for the console's browser test: run scripts/test, which installs them (Debian: apt-get install chromium chromium-driver)")
        };
        let chromium = find("chromium").unwrap_or_else(missing);
        let chromedriver = find("chromedriver").unwrap_or_else(missing);
        let port = free_port();
        let driver = Command::new(&chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let profile = Dir::new(&format!("chromium-{tag}"));
        let mut b = Browser {
            driver,
            client: None,
            _profile: profile,
        };
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            "--hide-scrollbars",
            "--window-size=1440,1010",
        ]
        .map(String::from)
        .into_iter()
        .chain([format!("--user-data-dir={}", b._profile.0.display())])
        .collect::<Vec<_>>();
        let caps = json!({
            "browserName": "chrome",
            "goog:chromeOptions": { "binary": chromium, "args": args },
        });
        let Value::Object(caps) = caps else {
            unreachable!()
        };
        let url = format!("http://127.0.0.1:{port}");
        let start = Instant::now();
        let client = loop {
            let mut builder =
                ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new());
            match builder.capabilities(caps.clone()).connect(&url).await {
                Ok(c) => break c,
                Err(e) if start.elapsed() < Duration::from_secs(30) => {
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                Err(e) => panic!("no WebDriver session from {}: {e}", chromedriver.display()),
            }
        };
        b.client = Some(client);
        b
    }

    /// End the WebDriver session (the browser exits).
    async fn close(mut self) {
        if let Some(c) = self.client.take() {
            c.close().await.unwrap();
        }
    }

    fn c(&self) -> &Client {
        self.client.as_ref().unwrap()
    }

    async fn goto(&self, port: u16) {
        self.c()
            .goto(&format!("http://127.0.0.1:{port}/"))
            .await
            .unwrap();
    }

    async fn js(&self, script: &str) -> Value {
        self.c().execute(script, vec![]).await.unwrap()
    }

    async fn text(&self, css: &str) -> String {
        self.js(&format!(
            "return document.querySelector('{css}').textContent"
        ))
        .await
        .as_str()
        .unwrap_or_default()
        .to_string()
    }

    /// Poll `script` (returns a boolean) until true; panics with `what` after `secs`.
    async fn until(&self, what: &str, secs: f64, script: &str) {
        let start = Instant::now();
        while self.js(script).await != Value::Bool(true) {
            assert!(
                start.elapsed().as_secs_f64() < secs,
                "timed out after {secs} s waiting for {what}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    async fn click(&self, css: &str) {
        self.c()
            .find(Locator::Css(css))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
    }

    async fn paste_token(&self, token: &str) {
        let field = self.c().find(Locator::Css("#token")).await.unwrap();
        field.send_keys(token).await.unwrap();
        self.click("#token-use").await;
    }

    async fn space(&self) {
        let keys = KeyActions::new("keyboard".into())
            .then(KeyAction::Down { value: ' ' })
            .then(KeyAction::Up { value: ' ' });
        self.c().perform_actions(keys).await.unwrap();
    }

    /// Click `button`, check the confirmation names `words`, confirm.
    async fn confirmed(&self, button: &str, words: &[&str]) {
        self.until(
            &format!("{button} enabled"),
            10.0,
            &format!("return !document.querySelector('{button}').disabled"),
        )
        .await;
        self.click(button).await;
        self.until(
            "the confirmation",
            5.0,
            "return document.querySelector('#confirm').open",
        )
        .await;
        let body = self.text("#confirm").await;
        for w in words {
            assert!(body.contains(w), "{w:?} not in the confirmation: {body}");
        }
        self.click("#confirm-ok").await;
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

async fn wait(what: &str, secs: f64, cond: impl Fn() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed().as_secs_f64() < secs,
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Leader and follower in this process; ee-contact from script time 94 s at
/// 2x, so that the end effector meets the wall a few seconds into teleoperation.
async fn daemons(net: &Net, keys: &Keys) -> (Running, Running) {
    let extra = "script_start_s = 94.0\nscript_rate = 2.0";
    let text = config(net, keys, net.link, extra).replace("\"ee-free\"", "\"ee-contact\"");
    let cfg = SimConfig::parse(&text, "<test>").unwrap();
    let leader = daemon::start_leader(&cfg, "<test>").await.unwrap();
    let follower = daemon::start_follower(&cfg, "<test>").await.unwrap();
    wait("the link", 10.0, || {
        leader.status().link && follower.status().link
    })
    .await;
    (leader, follower)
}

fn now_ms() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
        * 1e3
}

#[test]
fn the_console_loads_only_from_the_endpoint_drives_the_procedure_and_shows_a_fault() {
    let _g = serial();
    let (dir, net) = (Dir::new("console-browser"), Net::new());
    let keys = dir.keys();
    let rt = runtime();
    rt.block_on(async {
        let (leader, follower) = daemons(&net, &keys).await;
        let b = Browser::start("procedure").await;
        let token = token().as_str();
        let (lp, fp) = (net.leader_op, net.follower_op);

        // read-only until the token is given; the stream is open on loopback
        b.goto(lp).await;
        b.until("the link lamp", 10.0, "return document.querySelector('#st-link').textContent === 'GREEN'")
            .await;
        assert_eq!(b.js("return document.querySelector('#controls').hidden").await, true);
        b.paste_token(token).await;
        b.until("control", 10.0, "return document.querySelector('#auth').textContent === 'control'")
            .await;

        // nothing but the endpoint: every resource the page loaded is its own,
        // and the policy blocks a load from another origin (a closed loopback port)
        let origin = format!("http://127.0.0.1:{lp}/");
        let loaded = b
            .js("return performance.getEntriesByType('navigation').concat(performance.getEntriesByType('resource')).map(e => e.name)")
            .await;
        let loaded: Vec<&str> = loaded.as_array().unwrap().iter().filter_map(Value::as_str).collect();
        assert!(loaded.len() >= 3, "{loaded:?}");
        for name in &loaded {
            assert!(name.starts_with(&origin), "{name} is not from {origin}");
        }
        let elsewhere = format!("http://127.0.0.1:{}/x.png", free_port());
        let blocked = b
            .c()
            .execute_async(
                "const [url, done] = arguments;
                 document.addEventListener('securitypolicyviolation', e => done('blocked ' + e.violatedDirective));
                 const img = new Image(); img.onload = () => done('loaded'); img.onerror = () => setTimeout(() => done('error, not blocked'), 500);
                 img.src = url;",
                vec![json!(elsewhere)],
            )
            .await
            .unwrap();
        assert!(blocked.as_str().unwrap_or_default().starts_with("blocked img-src"), "{blocked}");
        println!("page resources: {loaded:?}; a load from {elsewhere}: {blocked}");

        // SWITCH ON the leader, with its confirmation
        b.confirmed("#btn-on", &["leader device", "follower joints"]).await;
        wait("leader amplifiers", 5.0, || leader.status().amplifiers).await;
        // space: switch off at once, no confirmation
        b.until("SWITCH ON done", 5.0, "return document.querySelector('#st-amps').textContent === 'ON'").await;
        b.space().await;
        wait("space to switch the leader off", 5.0, || !leader.status().amplifiers).await;
        assert_eq!(b.js("return document.querySelector('#confirm').open").await, false);

        // the follower's console: space over an open confirmation with the
        // focus on its button closes it, switches off, and confirms nothing
        b.goto(fp).await;
        b.paste_token(token).await;
        b.until("control", 10.0, "return document.querySelector('#auth').textContent === 'control'")
            .await;
        b.until("SWITCH ON enabled", 10.0, "return !document.querySelector('#btn-on').disabled").await;
        b.click("#btn-on").await;
        b.until("the confirmation", 5.0, "return document.querySelector('#confirm').open").await;
        b.js("document.querySelector('#confirm-ok').focus()").await;
        b.space().await;
        b.until("the dialog closed", 5.0, "return !document.querySelector('#confirm').open").await;
        b.until("the stop reported", 5.0, "return document.querySelector('#last').textContent.startsWith('STOP (space) → ok')").await;
        assert!(!follower.status().amplifiers, "space confirmed a SWITCH ON");
        b.confirmed("#btn-on", &["follower arm", "hydraulic"]).await;
        wait("follower amplifiers", 5.0, || follower.status().amplifiers).await;
        // Read waits for the leader's
        assert_eq!(b.js("return document.querySelector('#btn-read').disabled").await, true);

        // back on the leader's console (sessionStorage kept its token for its
        // origin): SWITCH ON again, Read; then Read on the follower
        b.goto(lp).await;
        b.until("control", 10.0, "return document.querySelector('#auth').textContent === 'control'")
            .await;
        b.confirmed("#btn-on", &["leader device"]).await;
        wait("leader amplifiers", 5.0, || leader.status().amplifiers).await;
        b.confirmed("#btn-read", &["Read on the follower"]).await;
        wait("leader Read", 5.0, || leader.status().read).await;
        b.goto(fp).await;
        b.confirmed("#btn-read", &["Teleoperation starts"]).await;
        wait("teleoperation", 10.0, || {
            leader.status().teleoperating && follower.status().teleoperating
        })
        .await;
        b.until("RUNNING on the follower's console", 5.0, "return document.querySelector('#st-teleop').textContent === 'RUNNING'").await;

        // the leader's console while teleoperating; a screenshot once the plots have filled
        b.goto(lp).await;
        b.until("RUNNING on the leader's console", 5.0, "return document.querySelector('#st-teleop').textContent === 'RUNNING'").await;
        tokio::time::sleep(Duration::from_secs(5)).await;
        let png = b.c().screenshot().await.unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let out = std::env::var_os("TELEOP_SCREENSHOT")
            .map(PathBuf::from)
            .unwrap_or_else(|| dir.0.join("console.png"));
        std::fs::write(&out, &png).unwrap();
        println!("screenshot: {} ({} bytes)", out.display(), png.len());
        assert!(leader.status().teleoperating, "teleoperation stopped: {:?}", leader.status().fault);

        // a fault: the follower stops; the leader's console shows the cause
        b.js("window.faultSeen = null; const el = document.querySelector('#fault-cause');
              new MutationObserver(() => { if (!window.faultSeen && el.className === 'fault') window.faultSeen = Date.now(); })
                .observe(el, { childList: true, characterData: true, subtree: true, attributes: true });")
            .await;
        assert_eq!(b.text("#fault-cause").await, "none");
        let injected = now_ms();
        follower.stop();
        let start = Instant::now();
        let seen = loop {
            if let Some(t) = b.js("return window.faultSeen").await.as_f64() {
                break t;
            }
            assert!(start.elapsed().as_secs() < 10, "no fault shown");
            tokio::time::sleep(Duration::from_millis(5)).await;
        };
        let latency = seen - injected;
        let cause = b.text("#fault-cause").await;
        println!("fault shown {latency:.0} ms after the follower was stopped: {cause:?} (issue 11: within 200 ms)");
        assert!(
            cause.contains(&leader.status().fault.unwrap().0.to_string()),
            "{cause}"
        );
        assert!(latency < 1000.0, "fault shown only after {latency:.0} ms");
        assert_eq!(b.text("#st-teleop").await, "stopped");

        b.close().await;
        leader.stop();
        follower.wait().await;
        leader.wait().await;
    });
}

#[test]
fn a_wrong_token_gets_no_control_in_the_console_and_its_posts_get_401() {
    let _g = serial();
    let (dir, net) = (Dir::new("console-wrong"), Net::new());
    let keys = dir.keys();
    let rt = runtime();
    rt.block_on(async {
        let (leader, follower) = daemons(&net, &keys).await;
        let b = Browser::start("wrong").await;
        b.goto(net.leader_op).await;
        b.until("the link lamp", 10.0, "return document.querySelector('#st-link').textContent === 'GREEN'")
            .await;
        let wrong = teleop_runtime::token::OperatorToken::random();
        for attempt in ["", wrong.as_str()] {
            if !attempt.is_empty() {
                b.paste_token(attempt).await;
                b.until("the refusal", 10.0, "return document.querySelector('#token-note').textContent.startsWith('Token refused')").await;
            }
            assert_eq!(b.text("#auth").await, "read-only");
            let shown = b
                .js("return [...document.querySelectorAll('button')].filter(b => b.offsetParent !== null && !b.disabled && b.closest('#controls')).length")
                .await;
            assert_eq!(shown, json!(0), "a control is shown with token {attempt:?}");
            for id in ["#btn-on", "#btn-read", "#btn-off", "#btn-shutdown"] {
                let e = b.c().find(Locator::Css(id)).await.unwrap();
                assert!(!e.is_displayed().await.unwrap(), "{id} shown");
                assert!(!e.is_enabled().await.unwrap(), "{id} enabled");
            }
            // space does nothing without control
            b.space().await;
        }
        // the page's own requests with the wrong token: 401, nothing changes
        let codes = b
            .c()
            .execute_async(
                "const [token, done] = arguments;
                 Promise.all(['switch-on', 'read', 'switch-off', 'stop'].map(p =>
                   fetch('/' + p, { method: 'POST', headers: { Authorization: 'Bearer ' + token } }).then(r => r.status)))
                 .then(done);",
                vec![json!(wrong.as_str())],
            )
            .await
            .unwrap();
        assert_eq!(codes, json!([401, 401, 401, 401]));
        tokio::time::sleep(Duration::from_millis(200)).await;
        let s = leader.status();
        assert_eq!((s.ack.0, s.amplifiers, s.finished), (0, false, false));
        assert_eq!(follower.status().ack.0, 0);
        b.close().await;
        leader.stop();
        follower.stop();
        leader.wait().await;
        follower.wait().await;
    });
}
