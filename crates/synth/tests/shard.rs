//! Shards (`write_frames` over a range) merged equal one run, file for file; and every way a set
//! of shards can fail to be one data set gets an error naming the shard.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use binpick_synth::SynthError;
use binpick_synth::dataset::{write_dataset, write_frames};
use binpick_synth::generate::{Preset, SynthConfig};
use binpick_synth::shard::{Manifest, Transfer, merge};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-shard-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn cfg() -> SynthConfig {
    let mut c = SynthConfig::new(Preset::Procedural, vec![]).expect("config");
    c.width = 96;
    c.height = 72;
    c.objects = 3;
    c.seed = 77;
    c
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).expect("prefix").display().to_string();
                out.insert(rel, std::fs::read(&p).expect("file"));
            }
        }
    }
    out
}

fn shard(dir: &Path, cfg: &SynthConfig, first: usize, count: usize, threads: usize) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| write_frames(dir, cfg, first, count, &mut |_, _| {}))
        .expect("shard");
}

fn message(r: Result<impl std::fmt::Debug, SynthError>) -> (PathBuf, String) {
    match r {
        Err(SynthError::Shard { shard, msg }) => (shard, msg),
        other => panic!("expected a shard error, got {other:?}"),
    }
}

#[test]
fn three_shards_of_four_frames_merged_equal_one_run_of_twelve_file_for_file() {
    let c = cfg();
    let one = tmp("one");
    write_dataset(&one, &c, 12, &mut |_, _| {}).expect("one run");
    let dirs: Vec<PathBuf> = (0..3).map(|k| tmp(&format!("s{k}"))).collect();
    // On different thread counts, and given to the merge out of order.
    for (k, d) in dirs.iter().enumerate() {
        shard(d, &c, 4 * k, 4, k + 1);
    }
    let merged = tmp("merged");
    let shuffled = [dirs[2].clone(), dirs[0].clone(), dirs[1].clone()];
    let sum = merge(&shuffled, &merged, Transfer::Copy).expect("merge");
    assert_eq!((sum.shards, sum.frames), (3, 12));
    let (a, b) = (files(&one), files(&merged));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the same files"
    );
    for (name, bytes) in &a {
        assert!(&b[name] == bytes, "{name} differs from the single run's");
    }
    assert!(a.contains_key("coco.json") && a.contains_key("frames/000011/gt.json"));
    let m = Manifest::read(&merged).expect("manifest");
    assert_eq!((m.first_frame, m.count), (0, 12));
    // Copying left the shards whole; a move empties them and gives the same bytes.
    let moved = tmp("moved");
    merge(&dirs, &moved, Transfer::Move).expect("move");
    assert_eq!(files(&moved), b);
    assert!(!dirs[1].join("frames/000004").exists());
    for d in dirs.iter().chain([&one, &merged, &moved]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn gaps_overlaps_other_settings_missing_frames_and_non_shards_are_errors_naming_the_shard() {
    let c = cfg();
    let (a, b, gap, over) = (tmp("a"), tmp("b"), tmp("gap"), tmp("over"));
    shard(&a, &c, 0, 2, 2);
    shard(&b, &c, 2, 2, 2);
    shard(&gap, &c, 5, 1, 2);
    shard(&over, &c, 3, 2, 2);
    let out = tmp("out");
    let (s, m) = message(merge(&[a.clone(), gap.clone()], &out, Transfer::Copy));
    assert_eq!(s, gap);
    assert!(m.contains("no shard holds frames 2-4"), "{m}");
    let (s, m) = message(merge(
        &[b.clone(), a.clone(), over.clone()],
        &out,
        Transfer::Copy,
    ));
    assert_eq!(s, over);
    assert!(
        m.contains("frame 3") && m.contains(&b.display().to_string()),
        "{m}"
    );
    let (s, m) = message(merge(std::slice::from_ref(&b), &out, Transfer::Copy));
    assert_eq!(s, b);
    assert!(m.contains("no shard holds frames 0-1"), "{m}");
    let (s, m) = message(merge(&[a.clone(), a.clone()], &out, Transfer::Copy));
    assert_eq!((s, m.as_str()), (a.clone(), "is named twice"));
    // Other settings: more objects; another mesh (the procedural box, larger).
    let mut more = c.clone();
    more.objects = 4;
    let other = tmp("other");
    shard(&other, &more, 2, 2, 2);
    let (s, m) = message(merge(&[a.clone(), other.clone()], &out, Transfer::Copy));
    assert_eq!(s, other);
    assert!(
        m.contains("objects = 4") && m.contains("objects = 3"),
        "{m}"
    );
    let mut mesh = c.clone();
    mesh.models[2] = std::sync::Arc::new(
        binpick_synth::model::Model::cuboid("box", [0.05, 0.025, 0.015]).expect("box"),
    );
    let meshes = tmp("meshes");
    shard(&meshes, &mesh, 2, 2, 2);
    let (s, m) = message(merge(&[a.clone(), meshes.clone()], &out, Transfer::Copy));
    assert_eq!(s, meshes);
    assert!(m.contains("models/box.stl"), "{m}");
    // The same frames and settings, but a cell edited by hand.
    let cell = tmp("cell");
    shard(&cell, &c, 2, 2, 2);
    let toml = cell.join("cell.toml");
    let text = std::fs::read_to_string(&toml).expect("cell") + "\n# edited\n";
    std::fs::write(&toml, text).expect("write");
    let (s, m) = message(merge(&[a.clone(), cell.clone()], &out, Transfer::Copy));
    assert_eq!(s, cell);
    assert!(m.contains("cell.toml differs"), "{m}");
    // A frame lost (a shard that did not finish), and a folder that is no shard.
    std::fs::remove_dir_all(b.join("frames/000003")).expect("rm");
    let (s, m) = message(merge(&[a.clone(), b.clone()], &out, Transfer::Copy));
    assert_eq!(s, b);
    assert!(m.contains("frame 3 is missing"), "{m}");
    std::fs::remove_file(a.join("synth.json")).expect("rm");
    let (s, m) = message(merge(std::slice::from_ref(&a), &out, Transfer::Copy));
    assert_eq!(s, a);
    assert!(m.contains("no synth.json"), "{m}");
    // Nothing was written by any of the failed merges.
    assert!(!out.exists());
    // The output must be new or empty.
    shard(&b, &c, 0, 1, 1);
    let full = tmp("full");
    std::fs::create_dir_all(&full).expect("mkdir");
    std::fs::write(full.join("x"), b"x").expect("write");
    assert!(matches!(
        merge(std::slice::from_ref(&b), &full, Transfer::Copy),
        Err(SynthError::BadParam { what: "out", .. })
    ));
    for d in [a, b, gap, over, other, meshes, cell, full] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_shard_past_the_last_frame_index_or_of_no_frames_is_refused() {
    let c = cfg();
    let d = tmp("far");
    for (first, count) in [(999_999, 2), (0, 0)] {
        assert!(matches!(
            write_frames(&d, &c, first, count, &mut |_, _| {}),
            Err(SynthError::BadParam { .. })
        ));
    }
    assert!(!d.exists());
}
