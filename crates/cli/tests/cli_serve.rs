//! `binpick serve` as a process: the answer is `pick --json`'s object, concurrent clients get
//! the same answers, and faults (oversized, stalled, vanishing uploads, a full queue, SIGTERM
//! under load) each leave it answering `/v1/health` or exiting cleanly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{bin, bundled_pick_args, fixture, json, untimed};

use std::io::{BufRead, BufReader, Write};
use std::net::SocketAddr;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use binpick_serve::client::{self, Conn, form};

/// A `binpick serve` child on a free port.
struct Served {
    child: Child,
    addr: SocketAddr,
}

impl Served {
    fn start(extra: &[&str]) -> Served {
        Served::start_with(&fixture("synth/fandisk/cell.toml"), extra)
    }

    fn start_with(cell: &str, extra: &[&str]) -> Served {
        let mut child = bin()
            .args(["serve", "--cell", cell])
            .args(["--listen", "127.0.0.1:0"])
            .args(extra)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut err = BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        err.read_line(&mut line).unwrap();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .parse()
            .unwrap();
        // Keep draining stderr so the child never blocks on it.
        std::thread::spawn(move || for _ in err.lines() {});
        Served { child, addr }
    }

    fn healthy(&self) {
        self.healthy_with(&["fandisk"]);
    }

    fn healthy_with(&self, models: &[&str]) {
        let h = client::get(self.addr, "/v1/health").unwrap();
        assert_eq!(h.status, 200, "{}", h.text());
        let v: serde_json::Value = serde_json::from_slice(&h.body).unwrap();
        assert_eq!(v["status"], "ok");
        assert_eq!(v["models"], serde_json::json!(models));
    }

    fn metric(&self, name: &str) -> f64 {
        let m = client::get(self.addr, "/metrics").unwrap().text();
        m.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
            .unwrap_or(0.0)
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Writes a `POST /v1/pick` request's head only (the body follows, or never does).
fn post_head(c: &mut Conn, ct: &str, len: usize) {
    write!(
        c.stream(),
        "POST /v1/pick HTTP/1.1\r\nHost: x\r\nContent-Type: {ct}\r\nContent-Length: {len}\r\n\r\n"
    )
    .unwrap();
}

fn frame() -> (Vec<u8>, Vec<u8>) {
    let d = fixture("synth/fandisk/frames/000000");
    (
        std::fs::read(format!("{d}/intensity.png")).unwrap(),
        std::fs::read(format!("{d}/cloud.pcd")).unwrap(),
    )
}

#[test]
fn serve_answers_pick_json_exactly_and_the_same_to_concurrent_clients() {
    let args = bundled_pick_args();
    let want = untimed(json(&args.iter().map(String::as_str).collect::<Vec<_>>()));
    assert!(want["instance_id"].as_u64().is_some(), "{want}");
    let s = Served::start(&["--workers", "2", "--queue", "8"]);
    s.healthy();
    let (img, pcd) = frame();
    let answers: Vec<serde_json::Value> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..4)
            .map(|_| {
                sc.spawn(|| {
                    (0..3)
                        .map(|_| {
                            let r = client::pick(s.addr, &[("intensity", &img), ("cloud", &pcd)])
                                .unwrap();
                            assert_eq!(r.status, 200, "{}", r.text());
                            serde_json::from_slice(&r.body).unwrap()
                        })
                        .collect::<Vec<serde_json::Value>>()
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(answers.len(), 12);
    for a in answers {
        assert!(a["compute_ms"].as_f64().unwrap() > 0.0);
        assert_eq!(untimed(a), want);
    }
    assert_eq!(s.metric("binpick_picks_total"), 12.0);
    assert!(s.metric("process_resident_memory_bytes") > 1e6);
    s.healthy();
}

#[test]
fn serve_faults_each_leave_it_answering_health() {
    let s = Served::start(&["--body-limit", "1M", "--read-timeout", "1"]);
    let (img, pcd) = frame();
    // Truncated and garbage uploads: 400 naming what is wrong.
    let (ct, body) = form(&[("intensity", &img), ("cloud", &pcd)]);
    let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
    let r = c
        .send("POST", "/v1/pick", Some(&ct), &body[..body.len() / 2])
        .unwrap();
    assert_eq!(r.status, 400, "{}", r.text());
    assert!(r.text().contains("truncated"), "{}", r.text());
    s.healthy();
    let garbage: Vec<u8> = (0..50_000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
    let r = c.send("POST", "/v1/pick", Some(&ct), &garbage).unwrap();
    assert_eq!(r.status, 400, "{}", r.text());
    s.healthy();
    // Oversized, declared: 413 before the body is read.
    let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
    post_head(&mut c, &ct, 5_000_000);
    let r = c.read_reply().unwrap();
    assert_eq!(r.status, 413, "{}", r.text());
    assert!(r.closes);
    s.healthy();
    // Oversized, chunked (no length given): 413 once the limit is passed.
    let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
    write!(
        c.stream(),
        "POST /v1/pick HTTP/1.1\r\nHost: x\r\nContent-Type: {ct}\r\nTransfer-Encoding: chunked\r\n\r\n"
    )
    .unwrap();
    let chunk = vec![b'a'; 256 * 1024];
    for _ in 0..5 {
        if write!(c.stream(), "{:x}\r\n", chunk.len()).is_err()
            || c.stream().write_all(&chunk).is_err()
            || c.stream().write_all(b"\r\n").is_err()
        {
            break;
        }
    }
    let r = c.read_reply().unwrap();
    assert_eq!(r.status, 413, "{}", r.text());
    s.healthy();
    // A client that stalls mid-upload: 408 after the read timeout (1 s).
    let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
    post_head(&mut c, &ct, body.len());
    c.stream().write_all(&body[..1000]).unwrap();
    let t = Instant::now();
    let r = c.read_reply().unwrap();
    assert_eq!(r.status, 408, "{}", r.text());
    assert!(t.elapsed() < Duration::from_secs(20));
    s.healthy();
    // Clients that disconnect mid-upload and mid-pick.
    for cut in [1000, body.len()] {
        let mut c = Conn::open(s.addr, Duration::from_secs(30)).unwrap();
        post_head(&mut c, &ct, body.len());
        c.stream().write_all(&body[..cut]).unwrap();
        drop(c);
        s.healthy();
    }
    // Everything admitted is given back, and a good pick still works.
    let t = Instant::now();
    while s.metric("binpick_picks_admitted") > 0.0 && t.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(s.metric("binpick_picks_admitted"), 0.0);
    let r = client::pick(s.addr, &[("intensity", &img), ("cloud", &pcd)]).unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
}

#[test]
fn serve_answers_429_when_the_queue_is_full() {
    let s = Served::start(&["--workers", "1", "--queue", "0"]);
    let (img, pcd) = frame();
    let (ct, body) = form(&[("intensity", &img), ("cloud", &pcd)]);
    // A holds the only slot while its upload is half sent.
    let mut a = Conn::open(s.addr, Duration::from_secs(60)).unwrap();
    post_head(&mut a, &ct, body.len());
    a.stream().write_all(&body[..body.len() / 2]).unwrap();
    let t = Instant::now();
    while s.metric("binpick_picks_admitted") < 1.0 && t.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let r = client::pick(s.addr, &[("intensity", &img), ("cloud", &pcd)]).unwrap();
    assert_eq!(r.status, 429, "{}", r.text());
    assert!(r.text().contains("queue is full"));
    assert!(r.closes, "a 429 leaves its body unread: Connection: close");
    s.healthy();
    a.stream().write_all(&body[body.len() / 2..]).unwrap();
    let r = a.read_reply().unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
}

#[test]
fn serve_finishes_the_picks_in_flight_on_sigterm_and_exits_0() {
    let mut s = Served::start(&["--workers", "1", "--queue", "4"]);
    let (img, pcd) = frame();
    let addr = s.addr;
    let replies = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..3)
            .map(|_| {
                sc.spawn(|| client::pick(addr, &[("intensity", &img), ("cloud", &pcd)]).unwrap())
            })
            .collect();
        let t = Instant::now();
        while s.metric("binpick_picks_admitted") < 3.0 && t.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(5));
        }
        common::sigterm(&s.child);
        hs.into_iter()
            .map(|h| h.join().unwrap())
            .collect::<Vec<_>>()
    });
    for r in &replies {
        assert_eq!(r.status, 200, "{}", r.text());
    }
    let status = s.child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    assert!(
        client::get(addr, "/v1/health").is_err(),
        "still listening after exit"
    );
}

#[test]
fn serve_pick_on_depth_equals_pick_on_the_pcd() {
    let out = common::synth_depth("serve-depth", 6, 256, 192, 7);
    let frame = format!("{out}/frames/000000");
    let cell = format!("{out}/cell.toml");
    let want = untimed(json(&[
        "pick", "--cell", &cell, "--frame", &frame, "--json",
    ]));
    assert!(want["instance_id"].as_u64().is_some(), "{want}");
    let s = Served::start_with(&cell, &[]);
    let read = |f: &str| std::fs::read(format!("{frame}/{f}")).unwrap();
    let (img, depth) = (read("intensity.png"), read("depth.png"));
    // camera.json's depth_scale is millimetres per unit (BOP); the service takes metres.
    let r = client::pick(
        s.addr,
        &[
            ("intensity", &img),
            ("depth", &depth),
            ("depth_scale", b"0.0001"),
        ],
    )
    .unwrap();
    assert_eq!(r.status, 200, "{}", r.text());
    let got = untimed(serde_json::from_slice(&r.body).unwrap());
    assert_eq!(got, want);
    // A depth image of another size than the cell's camera, and a scale that is not one.
    let small = format!("{out}/small.png");
    let img16 = binpick::image::image::Image::filled(10, 10, 5000.0);
    binpick::image::image::write_gray_png(&small, &img16, 16).unwrap();
    let small = std::fs::read(&small).unwrap();
    for (parts, want) in [
        (
            vec![
                ("intensity", img.as_slice()),
                ("depth", &small),
                ("depth_scale", b"0.0001"),
            ],
            "depth: 10x10 but the cell's camera is 256x192",
        ),
        (
            vec![
                ("intensity", img.as_slice()),
                ("depth", &depth),
                ("depth_scale", b"mm"),
            ],
            "depth_scale: `mm` is not metres per unit",
        ),
        (
            vec![("intensity", img.as_slice()), ("depth", &depth)],
            "depth_scale: missing",
        ),
        (
            vec![
                ("intensity", img.as_slice()),
                ("depth", &img),
                ("depth_scale", b"0.0001"),
            ],
            "depth: 8-bit",
        ),
    ] {
        let r = client::pick(s.addr, &parts).unwrap();
        assert_eq!(r.status, 400, "{}", r.text());
        assert!(r.text().contains(want), "{} should say {want}", r.text());
    }
    s.healthy_with(&["fandisk"]);
}

/// `serve --rerun`: every pick is appended, each under its own index, and the file is whole
/// after SIGTERM.
#[cfg(feature = "rerun")]
#[test]
fn serve_rerun_appends_every_pick_to_one_recording() {
    let out = common::tmp("serve.rrd");
    let mut s = Served::start(&["--workers", "2", "--rerun", &out]);
    let (img, pcd) = frame();
    let addr = s.addr;
    std::thread::scope(|sc| {
        let hs: Vec<_> = (0..3)
            .map(|_| {
                sc.spawn(|| client::pick(addr, &[("intensity", &img), ("cloud", &pcd)]).unwrap())
            })
            .collect();
        for h in hs {
            let r = h.join().unwrap();
            assert_eq!(r.status, 200, "{}", r.text());
        }
    });
    common::sigterm(&s.child);
    assert!(s.child.wait().unwrap().success());
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..3], b"RRF");
    common::sdk_check(&out, 3);
}
