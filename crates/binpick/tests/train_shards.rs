//! Training reads several data sets as one (`binpick train --dataset D1 --dataset D2`): shards
//! give the samples of their merge, in its order; other parts' data sets join categories by
//! name. Needs the `torch` feature (the trainer's reader lives beside the network).
#![cfg(feature = "torch")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::Arc;

use binpick::seg2d::net::Arch;
use binpick::seg2d::net::train::{TrainSet, load_dataset, load_datasets};
use binpick::synth::dataset::write_frames;
use binpick::synth::generate::{Preset, SynthConfig};
use binpick::synth::model::Model;
use binpick::synth::shard::{Transfer, merge};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-trshard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A sample's pixels, mask bits and category names.
type SampleSummary = (Vec<f32>, Vec<Vec<bool>>, Vec<String>);

fn summary(s: &TrainSet) -> Vec<SampleSummary> {
    s.samples
        .iter()
        .map(|x| {
            (
                x.intensity.data.clone(),
                x.masks.iter().map(|m| m.bits.clone()).collect(),
                x.categories
                    .iter()
                    .map(|&c| s.categories[c].name.clone())
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn shards_train_as_their_merge_and_other_parts_join_categories_by_name() {
    let model = |name: &str, size: [f32; 3]| Arc::new(Model::cuboid(name, size).unwrap());
    let mut cfg = SynthConfig::new(
        Preset::Parts,
        vec![
            model("plate", [0.05, 0.03, 0.01]),
            model("block", [0.03, 0.03, 0.03]),
        ],
    )
    .unwrap();
    (cfg.width, cfg.height, cfg.objects, cfg.seed) = (96, 72, 3, 4);
    let (a, b, m) = (tmp("a"), tmp("b"), tmp("m"));
    write_frames(&a, &cfg, 0, 2, &mut |_, _| {}).unwrap();
    write_frames(&b, &cfg, 2, 1, &mut |_, _| {}).unwrap();
    merge(&[a.clone(), b.clone()], &m, Transfer::Copy).unwrap();
    let two = load_datasets(&[&a, &b], Arch::Intensity, None).unwrap();
    let merged = load_dataset(&m, Arch::Intensity, None).unwrap();
    assert_eq!(two.samples.len(), 3);
    assert_eq!(two.categories, merged.categories);
    assert!(
        summary(&two) == summary(&merged),
        "shards differ from their merge"
    );
    // The limit counts over all data sets.
    assert_eq!(
        load_datasets(&[&a, &b], Arch::Intensity, Some(3))
            .unwrap()
            .samples
            .len(),
        3
    );
    assert_eq!(
        load_datasets(&[&a, &b], Arch::Intensity, Some(2))
            .unwrap()
            .samples
            .len(),
        2
    );
    // Another part's data set: its category 1 (`ring`) becomes a new category 3.
    let mut other =
        SynthConfig::new(Preset::Parts, vec![model("ring", [0.04, 0.04, 0.01])]).unwrap();
    (other.width, other.height, other.objects) = (96, 72, 2);
    let c = tmp("c");
    write_frames(&c, &other, 0, 1, &mut |_, _| {}).unwrap();
    let joined = load_datasets(&[&a, &c], Arch::Intensity, None).unwrap();
    let names: Vec<(u32, &str)> = joined
        .categories
        .iter()
        .map(|c| (c.id, c.name.as_str()))
        .collect();
    assert_eq!(names, [(1, "plate"), (2, "block"), (3, "ring")]);
    let last = joined.samples.last().unwrap();
    assert!(!last.categories.is_empty() && last.categories.iter().all(|&k| k == 2));
    assert!(load_datasets(&[] as &[PathBuf], Arch::Intensity, None).is_err());
    for d in [a, b, m, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}
