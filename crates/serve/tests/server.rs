//! The service in process, with pickers that fail on purpose: a stage that errors is a 500, a
//! stage that panics is a 500, and either way the service goes on answering.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use binpick::cloud::camera::CameraIntrinsics;
use binpick::pipeline::{Frame, PickResult, PipelineError};
use binpick_serve::client::{self, Conn};
use binpick_serve::{Config, Picker, Server};

/// Fails every pick: an error on even calls, a panic on odd ones.
struct Faulty(AtomicUsize);

impl Picker for Faulty {
    fn pick(&self, frame: &Frame) -> Result<PickResult, PipelineError> {
        let n = self.0.fetch_add(1, Ordering::SeqCst);
        if n % 2 == 1 {
            panic!(
                "stage exploded on a {}x{} frame",
                frame.cloud.width(),
                frame.cloud.height()
            );
        }
        Err(PipelineError::Report {
            name: "pose".into(),
            msg: "a stage failed on purpose".into(),
        })
    }
    fn models(&self) -> Vec<String> {
        vec!["faulty".into()]
    }
    fn camera(&self) -> Option<CameraIntrinsics> {
        None
    }
}

fn frame_file(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/synth/fandisk/frames/000000")
        .join(name);
    std::fs::read(p).unwrap()
}

/// A form's parts.
type Form<'a> = Vec<(&'a str, &'a [u8])>;

/// Runs `f` against a service of `picker` on a free port, then shuts it down.
fn with_server(picker: impl Picker, config: Config, f: impl FnOnce(SocketAddr)) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt
        .block_on(
            Server::new(
                picker,
                Config {
                    listen: "127.0.0.1:0".parse().unwrap(),
                    ..config
                },
            )
            .unwrap()
            .bind(),
        )
        .unwrap();
    let addr = bound.local_addr();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = rt.spawn(bound.run(async {
        let _ = rx.await;
    }));
    f(addr);
    tx.send(()).unwrap();
    let left = rt.block_on(handle).unwrap().unwrap();
    assert_eq!(left, 0, "picks left unanswered at shutdown");
}

#[test]
fn a_stage_that_fails_or_panics_is_a_500_and_the_service_keeps_serving() {
    let (img, pcd) = (frame_file("intensity.png"), frame_file("cloud.pcd"));
    with_server(Faulty(AtomicUsize::new(0)), Config::default(), |addr| {
        for round in 0..4 {
            let r = client::pick(addr, &[("intensity", &img), ("cloud", &pcd)]).unwrap();
            assert_eq!(r.status, 500, "{}", r.text());
            let v: serde_json::Value = serde_json::from_slice(&r.body).unwrap();
            let msg = v["error"].as_str().unwrap();
            if round % 2 == 0 {
                assert!(
                    msg.contains("the pick failed") && msg.contains("on purpose"),
                    "{msg}"
                );
            } else {
                assert!(
                    msg.contains("panicked") && msg.contains("stage exploded"),
                    "{msg}"
                );
            }
            let h = client::get(addr, "/v1/health").unwrap();
            assert_eq!(h.status, 200);
            assert!(h.text().contains("\"faulty\""), "{}", h.text());
        }
        let m = client::get(addr, "/metrics").unwrap().text();
        assert!(
            m.contains("binpick_requests_total{route=\"/v1/pick\",status=\"500\"} 4"),
            "{m}"
        );
        assert!(m.contains("binpick_picks_admitted 0"), "{m}");
        // The panicking picks were counted out too.
        assert!(m.contains("binpick_picks_in_flight 0"), "{m}");
    });
}

#[test]
fn a_bad_upload_is_a_400_naming_its_part_before_any_pick_runs() {
    let (img, pcd) = (frame_file("intensity.png"), frame_file("cloud.pcd"));
    let i0 = frame_file("i0.png");
    let calls = AtomicUsize::new(0);
    let faulty = Faulty(calls);
    with_server(faulty, Config::default(), |addr| {
        let cases: Vec<(Form, &str)> = vec![
            (vec![("cloud", &pcd)], "intensity: missing"),
            (vec![("intensity", &img)], "cloud: missing"),
            (
                vec![("intensity", &pcd), ("cloud", &pcd)],
                "intensity: not a readable PNG",
            ),
            (
                vec![("intensity", &img), ("cloud", &pcd[..pcd.len() / 2])],
                "cloud:",
            ),
            (vec![("intensity", &img), ("cloud", &img)], "cloud:"),
            (
                vec![("intensity", &img), ("cloud", &pcd), ("cloud", &pcd)],
                "cloud: given twice",
            ),
            (
                vec![("intensity", &img), ("cloud", &pcd), ("colour", b"x")],
                "colour: not a frame part",
            ),
            (
                vec![
                    ("intensity", &img),
                    ("depth", &img),
                    ("depth_scale", b"0.001"),
                ],
                "depth: the cell has no [camera]",
            ),
            (
                vec![
                    ("intensity", &img),
                    ("cloud", &pcd),
                    ("instances", &i0[..100]),
                ],
                "instances:",
            ),
        ];
        for (parts, want) in cases {
            let r = client::pick(addr, &parts).unwrap();
            assert_eq!(r.status, 400, "{want}: {}", r.text());
            let v: serde_json::Value = serde_json::from_slice(&r.body).unwrap();
            let msg = v["error"].as_str().unwrap();
            assert!(msg.starts_with(want), "{msg} should start with {want}");
            assert!(!msg.contains('\n'));
        }
        // Not multipart at all, and routes that do not exist.
        let mut c = Conn::open(addr, Duration::from_secs(10)).unwrap();
        let r = c
            .send("POST", "/v1/pick", Some("application/json"), b"{}")
            .unwrap();
        assert_eq!(r.status, 400, "{}", r.text());
        assert!(r.text().contains("content-type"));
        assert!(
            r.closes,
            "answered before its body was read: Connection: close"
        );
        let mut c = Conn::open(addr, Duration::from_secs(10)).unwrap();
        let r = c.send("GET", "/v1/pick", None, b"").unwrap();
        assert_eq!(r.status, 405);
        assert!(!r.closes, "a bodiless request keeps its connection");
        let r = c.send("GET", "/nowhere", None, b"").unwrap();
        assert_eq!(r.status, 404);
        assert_eq!(c.send("GET", "/v1/health", None, b"").unwrap().status, 200);
    });
}

/// CI failed on a 400 answered before its two-byte body was read: hyper kept the connection only
/// when those bytes had already arrived, so the next request on it sometimes met a closed socket.
/// Bodies of a few hundred KB broke the other way: the server closed with bytes unread, the
/// socket was reset, and the client's upload ended in a broken pipe instead of the answer. Every
/// answer given with the body unread now says `Connection: close`, the rest of the body is read
/// and discarded for a while (a lingering close), and then the server really closes.
#[test]
fn regression_an_answer_before_the_body_is_read_closes_the_connection_every_time() {
    with_server(Faulty(AtomicUsize::new(0)), Config::default(), |addr| {
        for round in 0..20 {
            let mut c = Conn::open(addr, Duration::from_secs(10)).unwrap();
            let body = vec![b'x'; round * 997 * 150];
            let r = c
                .send("POST", "/v1/pick", Some("application/json"), &body)
                .unwrap();
            assert_eq!(r.status, 400);
            // An empty body is all read: that connection stays open.
            assert_eq!(r.closes, round > 0, "round {round}");
            let next = c.send("GET", "/v1/health", None, b"");
            if round > 0 {
                assert!(
                    next.is_err(),
                    "round {round}: the server read on after Connection: close"
                );
            } else {
                assert_eq!(next.unwrap().status, 200);
            }
            let mut c = Conn::open(addr, Duration::from_secs(10)).unwrap();
            let r = c.send("POST", "/nowhere", None, &body).unwrap();
            assert_eq!(r.status, 404);
            assert_eq!(r.closes, round > 0, "round {round}");
        }
        assert_eq!(client::get(addr, "/v1/health").unwrap().status, 200);
    });
}

#[test]
fn absurd_settings_are_refused_before_listening() {
    for c in [
        Config {
            workers: 0,
            ..Config::default()
        },
        Config {
            body_limit: 10,
            ..Config::default()
        },
        Config {
            read_timeout: Duration::ZERO,
            ..Config::default()
        },
    ] {
        assert!(Server::new(Faulty(AtomicUsize::new(0)), c).is_err());
    }
}
