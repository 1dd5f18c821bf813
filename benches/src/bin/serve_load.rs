//! Load generator for `binpick serve` (`benches/peers/serve_load.sh` runs it): N clients, each
//! on its own keep-alive connection, post M frames (cycling over a data set's frames) and time
//! every answer. Prints one JSON object: errors, p50/p90/p99 latency, picks per second, and the
//! service's resident memory after the first 100 picks and at the end (from `/metrics`).
//!
//! ```text
//! serve_load ADDR DATASET CLIENTS PICKS_PER_CLIENT
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use binpick_serve::client::{self, Conn, form};

fn rss(addr: SocketAddr) -> f64 {
    let m = client::get(addr, "/metrics").unwrap().text();
    m.lines()
        .find_map(|l| {
            l.strip_prefix("process_resident_memory_bytes ")?
                .parse()
                .ok()
        })
        .unwrap_or(f64::NAN)
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 5 {
        eprintln!("usage: serve_load ADDR DATASET CLIENTS PICKS_PER_CLIENT");
        std::process::exit(2);
    }
    let addr: SocketAddr = args[1].parse().unwrap();
    let mut dirs: Vec<_> = std::fs::read_dir(format!("{}/frames", args[2]))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    dirs.sort();
    let bodies: Vec<(String, Vec<u8>)> = dirs
        .iter()
        .map(|d| {
            let img = std::fs::read(d.join("intensity.png")).unwrap();
            let pcd = std::fs::read(d.join("cloud.pcd")).unwrap();
            form(&[("intensity", &img), ("cloud", &pcd)])
        })
        .collect();
    let (clients, picks): (usize, usize) = (args[3].parse().unwrap(), args[4].parse().unwrap());
    let done = AtomicUsize::new(0);
    let rss_100 = Mutex::new(None);
    let errors = AtomicUsize::new(0);
    let rss_start = rss(addr);
    let t0 = Instant::now();
    let mut lat: Vec<f64> = std::thread::scope(|sc| {
        let hs: Vec<_> = (0..clients)
            .map(|c| {
                let (bodies, done, rss_100, errors) = (&bodies, &done, &rss_100, &errors);
                sc.spawn(move || {
                    let mut conn = Conn::open(addr, Duration::from_secs(300)).unwrap();
                    let mut ms = Vec::with_capacity(picks);
                    for k in 0..picks {
                        let (ct, body) = &bodies[(c * picks + k) % bodies.len()];
                        let t = Instant::now();
                        let r = conn.send("POST", "/v1/pick", Some(ct), body);
                        ms.push(t.elapsed().as_secs_f64() * 1e3);
                        match r {
                            Ok(r) if r.status == 200 => {}
                            Ok(r) => {
                                errors.fetch_add(1, Ordering::SeqCst);
                                eprintln!("status {}: {}", r.status, r.text());
                            }
                            Err(e) => {
                                errors.fetch_add(1, Ordering::SeqCst);
                                eprintln!("{e}");
                                conn = Conn::open(addr, Duration::from_secs(300)).unwrap();
                            }
                        }
                        if done.fetch_add(1, Ordering::SeqCst) + 1 == 100 {
                            *rss_100.lock().unwrap() = Some(rss(addr));
                        }
                    }
                    ms
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let wall = t0.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let rss_end = rss(addr);
    let rss_100 = rss_100.lock().unwrap().unwrap_or(f64::NAN);
    println!(
        "{}",
        serde_json::json!({
            "clients": clients,
            "picks": lat.len(),
            "frames": bodies.len(),
            "errors": errors.load(Ordering::SeqCst),
            "p50_ms": quantile(&lat, 0.5),
            "p90_ms": quantile(&lat, 0.9),
            "p99_ms": quantile(&lat, 0.99),
            "max_ms": lat[lat.len() - 1],
            "picks_per_s": lat.len() as f64 / wall,
            "wall_s": wall,
            "rss_start_mb": rss_start / 1048576.0,
            "rss_after_100_mb": rss_100 / 1048576.0,
            "rss_end_mb": rss_end / 1048576.0,
            "rss_growth": rss_end / rss_100 - 1.0,
        })
    );
}
