//! The operator console: a single page served at `GET /`, everything in the
//! binary (the files of `runtime/assets/console/`, by `include_str!`), and its
//! live stream `GET /events`.
//!
//! The stream is Server-Sent Events (`text/event-stream`). Every 20 ms (50 Hz)
//! it **samples** the latest control snapshot (the 1 kHz status triple buffer):
//! the ticks in between are not sent, so this is neither an average nor a
//! min/max envelope, and a 1 kHz chatter aliases. Each `sample` event is one
//! [`Sample`] in JSON; every 25th sample is followed by a `status` event, the
//! full `GET /status` report (loop and link statistics). The stream ends when
//! the daemon stops.
//!
//! The page reads the stream with `fetch`, not `EventSource`, so that it can
//! send the token in the `Authorization` header: off loopback the stream obeys
//! the rules of `GET /status`, and the token never goes into a URL.

use super::Operator;
use crate::bridge::{FaultReport, Status};
use crate::config::SimConfig;
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::sse::{Event, Sse};
use axum::response::Response;
use axum::routing::get;
use axum::Router;
use futures_util::Stream;
use nalgebra::Vector3;
use serde::Serialize;
use std::sync::Arc;
use std::time::Duration;
use teleop_sim::ToolKinematics;

/// The period of the stream's samples.
pub const SAMPLE_PERIOD: Duration = Duration::from_millis(20);

/// Samples between two `status` events.
const STATUS_EVERY: u64 = 25;

/// The `Content-Security-Policy` of every response: nothing but this
/// endpoint may be loaded, framed, or posted to.
pub const CSP: &str =
    "default-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// The embedded files: path, content type, body.
const ASSETS: [(&str, &str, &str); 4] = [
    (
        "/",
        "text/html; charset=utf-8",
        include_str!("../../assets/console/index.html"),
    ),
    (
        "/console.js",
        "text/javascript; charset=utf-8",
        include_str!("../../assets/console/console.js"),
    ),
    (
        "/console.css",
        "text/css; charset=utf-8",
        include_str!("../../assets/console/console.css"),
    ),
    (
        "/favicon.svg",
        "image/svg+xml",
        include_str!("../../assets/console/favicon.svg"),
    ),
];

/// Whether `path` is one of the console's static files.
pub fn is_asset(path: &str) -> bool {
    ASSETS.iter().any(|(p, _, _)| *p == path)
}

/// The console's routes: its files and `/events`.
pub(super) fn routes() -> Router<Arc<Operator>> {
    let mut r = Router::new().route("/events", get(events));
    for (path, kind, body) in ASSETS {
        r = r.route(
            path,
            get(move || async move { ([(header::CONTENT_TYPE, kind)], body) }),
        );
    }
    r
}

/// Added to every response of the endpoint: [`CSP`], no sniffing, no
/// referrer, no caching (the state changes every tick, the page with the build).
pub(super) async fn security_headers(mut r: Response) -> Response {
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r
}

/// The geometry the stick view draws: the follower arm's link 2 and tool
/// lengths (`plant.arm.link2_length`, `plant.tool_length`). The leader's
/// joints are drawn on the same geometry: they are the follower's commanded
/// joint angles.
pub fn kinematics(cfg: &SimConfig) -> ToolKinematics {
    ToolKinematics {
        link2_length: cfg.plant.arm.link2_length,
        tool_length: cfg.plant.tool_length,
    }
}

/// The pitch joint, the wrist (joint 2) and the tool point (m) at joint
/// angles `q` (rad), by the forward kinematics of [`ToolKinematics`] (frame:
/// origin on the pitch axis, `z` up).
fn stick(k: &ToolKinematics, q: [f64; 3]) -> [[f64; 3]; 3] {
    let q = Vector3::from(q);
    let wrist = ToolKinematics {
        tool_length: 0.0,
        ..*k
    }
    .position(&q);
    let tool = k.position(&q);
    [[0.0; 3], wrist.into(), tool.into()]
}

/// A partner's flags as the console shows them.
#[derive(Debug, Clone, Serialize)]
pub struct PartnerFlags {
    /// The partner's amplifiers are on.
    pub amplifiers: bool,
    /// The partner has Read pressed.
    pub read: bool,
}

/// One `sample` event: the state and the joints, named by arm rather than by
/// "this side" and "the partner", so the page draws both consoles alike.
/// What this side does not know (the partner's state while the link is down
/// or stale) is `null`.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// `leader` or `follower`: which daemon this is.
    pub side: &'static str,
    /// The snapshot's time on the daemon's control clock (s since its start).
    pub t_s: f64,
    /// Link green.
    pub link: bool,
    /// This side's amplifiers are on.
    pub amplifiers: bool,
    /// A controlled stop is holding the pose, amplifiers still powered.
    pub holding: bool,
    /// Read pressed on this side.
    pub read: bool,
    /// Teleoperation running.
    pub teleoperating: bool,
    /// In the alignment phase after Read.
    pub aligning: bool,
    /// The control thread has finished.
    pub finished: bool,
    /// The partner's flags from its latest state.
    pub partner: Option<PartnerFlags>,
    /// Latched fault and its cause.
    pub fault: Option<FaultReport>,
    /// Last station fault (sensor or command out of range).
    pub station_fault: Option<String>,
    /// Leader joint angles (deg).
    pub leader_deg: Option<[f64; 3]>,
    /// Follower joint angles (deg).
    pub follower_deg: Option<[f64; 3]>,
    /// Leader minus follower (deg).
    pub error_deg: Option<[f64; 3]>,
    /// τ̂_e, the follower's reaction-torque estimate (N·m).
    pub tau_e_nm: Option<[f64; 3]>,
    /// τ̂_h, the leader's operator-torque estimate (N·m).
    pub tau_h_nm: Option<[f64; 3]>,
    /// Stick figure of the leader's joints: pitch joint, wrist, tool (m).
    pub leader_arm: Option<[[f64; 3]; 3]>,
    /// Stick figure of the follower's joints (m).
    pub follower_arm: Option<[[f64; 3]; 3]>,
}

impl Sample {
    /// The sample of snapshot `s` on the `side` daemon, with the stick
    /// figures if the arm's geometry `k` is known.
    pub fn new(side: &'static str, s: &Status, k: Option<&ToolKinematics>) -> Self {
        let own = s.joints.positions;
        let partner = s.joints.partner;
        let theirs = partner.map(|p| p.positions);
        let (leader, follower, tau_e, tau_h) = if side == "leader" {
            (
                Some(own),
                theirs,
                partner.map(|p| p.estimated_torque),
                Some(s.joints.estimated_torque),
            )
        } else {
            (
                theirs,
                Some(own),
                Some(s.joints.estimated_torque),
                partner.map(|p| p.estimated_torque),
            )
        };
        let deg = |q: [f64; 3]| q.map(f64::to_degrees);
        Self {
            side,
            t_s: s.time_us as f64 * 1e-6,
            link: s.link,
            amplifiers: s.amplifiers,
            holding: s.holding,
            read: s.read,
            teleoperating: s.teleoperating,
            aligning: s.aligning,
            finished: s.finished,
            partner: partner.map(|p| PartnerFlags {
                amplifiers: p.amplifiers,
                read: p.read,
            }),
            fault: s.fault.map(|(f, t)| FaultReport {
                cause: f.to_string(),
                at_s: t as f64 * 1e-6,
            }),
            station_fault: s.station_fault.map(|f| f.to_string()),
            leader_deg: leader.map(deg),
            follower_deg: follower.map(deg),
            error_deg: leader
                .zip(follower)
                .map(|(l, f)| deg([0, 1, 2].map(|j| l[j] - f[j]))),
            tau_e_nm: tau_e,
            tau_h_nm: tau_h,
            leader_arm: k.zip(leader).map(|(k, q)| stick(k, q)),
            follower_arm: k.zip(follower).map(|(k, q)| stick(k, q)),
        }
    }
}

struct Feed {
    op: Arc<Operator>,
    tick: tokio::time::Interval,
    stop: tokio::sync::watch::Receiver<bool>,
    n: u64,
    status_next: bool,
    done: bool,
}

async fn next(mut f: Feed) -> Option<(Result<Event, axum::Error>, Feed)> {
    if f.done || *f.stop.borrow() {
        return None;
    }
    if std::mem::take(&mut f.status_next) {
        let e = Event::default().event("status").json_data(f.op.report());
        return Some((e, f));
    }
    f.tick.tick().await;
    let s = f.op.snapshot();
    let e = Event::default().event("sample").json_data(Sample::new(
        f.op.side,
        &s,
        f.op.kinematics.get(),
    ));
    f.n += 1;
    f.status_next = f.n % STATUS_EVERY == 1;
    f.done = s.finished;
    Some((e, f))
}

/// `GET /events`: the live stream (see the module docs).
async fn events(
    State(op): State<Arc<Operator>>,
) -> Sse<impl Stream<Item = Result<Event, axum::Error>>> {
    let mut tick = tokio::time::interval(SAMPLE_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let feed = Feed {
        stop: op.stop.subscribe(),
        op,
        tick,
        n: 0,
        status_next: false,
        done: false,
    };
    Sse::new(futures_util::stream::unfold(feed, next))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::{Joints, Partner};

    #[test]
    fn samples_name_the_arms_whichever_side_sends_them() {
        let k = ToolKinematics {
            link2_length: 1.0,
            tool_length: 0.6,
        };
        let half = std::f64::consts::FRAC_PI_2;
        let mut s = Status {
            time_us: 2_500_000,
            link: true,
            joints: Joints {
                positions: [0.0, half, 0.0],
                estimated_torque: [1.0, 2.0, 3.0],
                partner: Some(Partner {
                    positions: [0.0, half, half],
                    estimated_torque: [4.0, 5.0, 6.0],
                    amplifiers: true,
                    read: false,
                }),
                ..Joints::default()
            },
            ..Status::default()
        };
        let l = Sample::new("leader", &s, Some(&k));
        assert_eq!(l.t_s, 2.5);
        assert_eq!(l.tau_h_nm, Some([1.0, 2.0, 3.0]));
        assert_eq!(l.tau_e_nm, Some([4.0, 5.0, 6.0]));
        let e = l.error_deg.unwrap();
        assert!(e[0].abs() < 1e-12 && (e[2] + 90.0).abs() < 1e-9, "{e:?}");
        // link 2 horizontal: wrist 1 m out; follower's tool then points up
        let la = l.leader_arm.unwrap();
        let fa = l.follower_arm.unwrap();
        assert!((la[1][0] - 1.0).abs() < 1e-12 && la[1][2].abs() < 1e-12);
        assert!((la[2][0] - 1.6).abs() < 1e-12, "{la:?}");
        assert!((fa[2][0] - 1.0).abs() < 1e-12 && (fa[2][2] - 0.6).abs() < 1e-12);
        let f = Sample::new("follower", &s, None);
        assert_eq!(f.tau_e_nm, Some([1.0, 2.0, 3.0]));
        assert_eq!(f.tau_h_nm, Some([4.0, 5.0, 6.0]));
        assert!(f.leader_arm.is_none());
        assert!((f.error_deg.unwrap()[2] - 90.0).abs() < 1e-9);
        // the partner unknown: nothing about it is made up
        s.joints.partner = None;
        let l = Sample::new("leader", &s, Some(&k));
        assert!(l.follower_deg.is_none() && l.error_deg.is_none() && l.tau_e_nm.is_none());
        assert!(l.partner.is_none() && l.follower_arm.is_none());
        assert!(l.leader_deg.is_some());
    }
}
