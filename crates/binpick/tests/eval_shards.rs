//! `evaluate` over frame ranges, merged, gives the report of one run over all the frames: the
//! same counts, rates and APs, frame for frame; ranges that overlap, leave a gap or come from
//! another data set are errors naming the report.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::Arc;

use binpick::cell::Cell;
use binpick::eval::{Report, evaluate, merge_reports};
use binpick::pipeline::{Pipeline, PipelineError};
use binpick::synth::dataset::write_dataset;
use binpick::synth::generate::{Preset, SynthConfig};
use binpick::synth::model::Model;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-evshard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The report without what is measured rather than computed (timings).
fn outcome(r: &Report) -> Report {
    let mut r = r.clone();
    r.stages_ms.clear();
    for f in &mut r.per_frame {
        f.stages_ms.clear();
        f.compute_ms = 0.0;
    }
    r
}

fn error(r: Result<Report, PipelineError>) -> (String, String) {
    match r {
        Err(PipelineError::Report { name, msg }) => (name, msg),
        other => panic!("expected a report error, got {other:?}"),
    }
}

#[test]
fn reports_of_frame_ranges_merge_into_the_report_of_all_frames() {
    let dir = tmp("set");
    let block = Arc::new(Model::cuboid("block", [0.05, 0.03, 0.02]).unwrap());
    let mut cfg = SynthConfig::new(Preset::Parts, vec![block]).unwrap();
    (cfg.width, cfg.height, cfg.objects, cfg.seed) = (160, 120, 5, 3);
    write_dataset(&dir, &cfg, 5, &mut |_, _| {}).unwrap();
    let pipe = Pipeline::from_cell(&Cell::load(dir.join("cell.toml")).unwrap()).unwrap();
    let all = evaluate(&pipe, &dir, None, &mut |_, _| {}).unwrap();
    assert_eq!(all.frames, 5);
    assert!(all.picked > 0 && all.precision > 0.0, "{all:?}");
    let parts: Vec<(String, Report)> = [3..5, 0..1, 1..3]
        .into_iter()
        .map(|r| {
            let name = format!("{}..{}", r.start, r.end);
            (
                name,
                evaluate(&pipe, &dir, Some(r), &mut |_, _| {}).unwrap(),
            )
        })
        .collect();
    let merged = merge_reports(&dir, &parts).unwrap();
    assert_eq!(outcome(&merged), outcome(&all));
    assert_eq!(
        merged.stages_ms.keys().collect::<Vec<_>>(),
        all.stages_ms.keys().collect::<Vec<_>>()
    );
    // A report read back from its JSON merges the same.
    let back: Vec<(String, Report)> = parts
        .iter()
        .map(|(n, r)| {
            (
                n.clone(),
                serde_json::from_str(&serde_json::to_string(r).unwrap()).unwrap(),
            )
        })
        .collect();
    assert_eq!(outcome(&merge_reports(&dir, &back).unwrap()), outcome(&all));

    // Overlap, gap, twice, another data set.
    let p = |k: usize| parts[k].clone();
    let (name, msg) = error(merge_reports(
        &dir,
        &[p(1), p(2), ("all".into(), all.clone())],
    ));
    assert_eq!(name, "all");
    assert!(msg.contains("inside report"), "{msg}");
    let (name, msg) = error(merge_reports(&dir, &[p(1), p(0)]));
    assert_eq!(name, "3..5");
    assert!(msg.contains("no report holds frames 1-2"), "{msg}");
    let (name, msg) = error(merge_reports(&dir, &[p(1), p(1)]));
    assert_eq!((name.as_str(), msg.as_str()), ("0..1", "is named twice"));
    let small = tmp("small");
    write_dataset(&small, &cfg, 2, &mut |_, _| {}).unwrap();
    // Frame 2 (of report 1..3) is not in the two-frame data set.
    let (name, msg) = error(merge_reports(&small, &[p(1), p(2), p(0)]));
    assert_eq!(name, "1..3");
    assert!(msg.contains("another data set"), "{msg}");
    // A range past the end is refused when evaluating.
    let e = evaluate(&pipe, &dir, Some(4..9), &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("frames 4-8 asked for, but coco.json lists 5"),
        "{e}"
    );
    for d in [dir, small] {
        let _ = std::fs::remove_dir_all(d);
    }
}
