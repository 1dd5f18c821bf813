//! Wall-clock milliseconds per named stage: one type for registration's stages and the whole
//! pick's, serialised as a JSON object `{"stage": ms, ...}` in name order.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;

/// Milliseconds per stage, by name.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
#[serde(transparent)]
pub struct StageTimes(BTreeMap<&'static str, f64>);

impl StageTimes {
    /// Every stage in `stages` at 0 ms (so that a skipped stage still reports).
    pub fn zeroed(stages: &[&'static str]) -> StageTimes {
        StageTimes(stages.iter().map(|&s| (s, 0.0)).collect())
    }

    /// Adds `ms` to `stage` (a stage run several times sums its runs).
    pub fn add(&mut self, stage: &'static str, ms: f64) {
        *self.0.entry(stage).or_insert(0.0) += ms;
    }

    /// Adds the milliseconds since `t` to `stage`.
    pub fn add_since(&mut self, stage: &'static str, t: Instant) {
        self.add(stage, ms_since(t));
    }

    /// A stage's milliseconds (0 when it never ran).
    pub fn get(&self, stage: &str) -> f64 {
        self.0.get(stage).copied().unwrap_or(0.0)
    }

    /// Whether `stage` was recorded.
    pub fn contains_key(&self, stage: &str) -> bool {
        self.0.contains_key(stage)
    }

    /// The stages in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        self.0.iter().map(|(k, v)| (*k, *v))
    }

    /// Forgets every stage.
    pub fn clear(&mut self) {
        self.0.clear();
    }
}

/// Milliseconds since `t`.
pub fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_sum_their_runs_and_serialise_in_name_order() {
        let mut s = StageTimes::zeroed(&["icp", "features"]);
        s.add("icp", 1.5);
        s.add("icp", 2.0);
        s.add("crop", 0.25);
        assert_eq!(s.get("icp"), 3.5);
        assert_eq!(s.get("absent"), 0.0);
        assert!(s.contains_key("features") && !s.contains_key("absent"));
        assert_eq!(
            serde_json::to_string(&s).ok().as_deref(),
            Some(r#"{"crop":0.25,"features":0.0,"icp":3.5}"#)
        );
    }
}
