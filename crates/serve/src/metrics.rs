//! The service's counters, in Prometheus's text exposition format (version 0.0.4) for
//! `GET /metrics`: requests by route and status, a latency histogram per route, the pick's time
//! per stage, picks in flight and resident memory.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::time::Duration;

/// The latency histogram's upper bounds, in seconds.
pub const BUCKETS: [f64; 12] = [
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// One route's latency histogram.
#[derive(Debug, Clone, Default)]
struct Histogram {
    counts: [u64; BUCKETS.len()],
    sum: f64,
    count: u64,
}

#[derive(Debug, Default)]
struct Inner {
    requests: BTreeMap<(&'static str, u16), u64>,
    latency: BTreeMap<&'static str, Histogram>,
    stages: BTreeMap<&'static str, f64>,
    picks: u64,
}

/// The counters, shared by every connection.
#[derive(Debug, Default)]
pub struct Metrics {
    inner: Mutex<Inner>,
}

impl Metrics {
    /// Counts one answered request.
    pub fn request(&self, route: &'static str, status: u16, took: Duration) {
        let mut m = self.lock();
        *m.requests.entry((route, status)).or_default() += 1;
        let h = m.latency.entry(route).or_default();
        let s = took.as_secs_f64();
        for (c, &b) in h.counts.iter_mut().zip(&BUCKETS) {
            if s <= b {
                *c += 1;
            }
        }
        h.sum += s;
        h.count += 1;
    }

    /// Adds a finished pick's stage times (milliseconds, as `stages_ms` gives them).
    pub fn stages<'a>(&self, stages: impl Iterator<Item = (&'static str, f64)> + 'a) {
        let mut m = self.lock();
        m.picks += 1;
        for (k, ms) in stages {
            *m.stages.entry(k).or_default() += ms / 1000.0;
        }
    }

    /// How many requests were answered with `status` on `route`.
    pub fn count(&self, route: &str, status: u16) -> u64 {
        self.lock()
            .requests
            .iter()
            .filter(|((r, s), _)| *r == route && *s == status)
            .map(|(_, n)| n)
            .sum()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while counting leaves counts that are still counts.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The text of `GET /metrics`; `in_flight` and `queued` are read by the caller.
    pub fn render(&self, in_flight: usize, admitted: usize) -> String {
        let m = self.lock();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "# HELP binpick_requests_total Requests answered, by route and HTTP status.\n\
             # TYPE binpick_requests_total counter"
        );
        for ((route, status), n) in &m.requests {
            let _ = writeln!(
                s,
                "binpick_requests_total{{route=\"{route}\",status=\"{status}\"}} {n}"
            );
        }
        let _ = writeln!(
            s,
            "# HELP binpick_request_seconds Time from a request's headers to its answer.\n\
             # TYPE binpick_request_seconds histogram"
        );
        for (route, h) in &m.latency {
            for (c, b) in h.counts.iter().zip(&BUCKETS) {
                let _ = writeln!(
                    s,
                    "binpick_request_seconds_bucket{{route=\"{route}\",le=\"{b}\"}} {c}"
                );
            }
            let _ = writeln!(
                s,
                "binpick_request_seconds_bucket{{route=\"{route}\",le=\"+Inf\"}} {}\n\
                 binpick_request_seconds_sum{{route=\"{route}\"}} {}\n\
                 binpick_request_seconds_count{{route=\"{route}\"}} {}",
                h.count, h.sum, h.count
            );
        }
        let _ = writeln!(
            s,
            "# HELP binpick_stage_seconds_total Time the finished picks spent in each stage.\n\
             # TYPE binpick_stage_seconds_total counter"
        );
        for (k, v) in &m.stages {
            let _ = writeln!(s, "binpick_stage_seconds_total{{stage=\"{k}\"}} {v}");
        }
        let _ = writeln!(
            s,
            "# HELP binpick_picks_total Picks that ran to a result (status 200).\n\
             # TYPE binpick_picks_total counter\nbinpick_picks_total {}\n\
             # HELP binpick_picks_in_flight Picks running now.\n\
             # TYPE binpick_picks_in_flight gauge\nbinpick_picks_in_flight {in_flight}\n\
             # HELP binpick_picks_admitted Picks admitted (running, queued or uploading).\n\
             # TYPE binpick_picks_admitted gauge\nbinpick_picks_admitted {admitted}",
            m.picks
        );
        if let Some(rss) = resident_bytes() {
            let _ = writeln!(
                s,
                "# HELP process_resident_memory_bytes Resident memory of the service.\n\
                 # TYPE process_resident_memory_bytes gauge\nprocess_resident_memory_bytes {rss}"
            );
        }
        s
    }
}

/// The process's resident memory (Linux: `VmRSS` of `/proc/self/status`), in bytes; `None`
/// elsewhere.
pub fn resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}
