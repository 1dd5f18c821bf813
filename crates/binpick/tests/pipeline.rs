//! The whole pick on rendered bins of a part no other test uses (a flanged bushing, made here),
//! scored against the renderer's ground truth: ADD-S pose error, the picked object's rank by
//! depth, grasps and timings; an empty bin; bad frames.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::sync::Arc;

use binpick::cell::Cell;
use binpick::pipeline::{Frame, Pipeline, PoseMethod, Status};
use binpick::synth::dataset::{FrameTruth, frame_dir, write_dataset, write_frames};
use binpick::synth::generate::{Preset, SynthConfig};
use binpick::synth::model::{Model, lathe};
use nalgebra::Matrix4;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-pipe-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn bushing() -> Arc<Model> {
    let profile = [
        (0.0, 0.0),
        (0.035, 0.0),
        (0.035, 0.012),
        (0.018, 0.012),
        (0.018, 0.06),
        (0.0, 0.06),
    ];
    Arc::new(Model::from_mesh("bushing", lathe(&profile, 48)).unwrap())
}

fn iso(m: &[[f64; 4]; 4]) -> nalgebra::Isometry3<f64> {
    let h = Matrix4::from_fn(|i, j| m[i][j]);
    nalgebra::try_convert(h).unwrap()
}

/// Renders 10 bins of `part` (`objects` a bin, `seed`) and picks each: the ADD-S successes and
/// the picks among the 3 closest visible objects.
fn pick_bins(
    name: &str,
    part: Arc<Model>,
    objects: usize,
    seed: u64,
    method: PoseMethod,
) -> (usize, usize) {
    pick_frames(name, part, objects, seed, method, 0..10)
}

/// [`pick_bins`] on the bins `frames` of the data set (as a run of all frames up to their end
/// renders them).
fn pick_frames(
    name: &str,
    part: Arc<Model>,
    objects: usize,
    seed: u64,
    method: PoseMethod,
    frames: std::ops::Range<usize>,
) -> (usize, usize) {
    let dir = tmp(name);
    let mut cfg = SynthConfig::new(Preset::Parts, vec![part]).unwrap();
    cfg.objects = objects;
    cfg.seed = seed;
    write_frames(&dir, &cfg, frames.start, frames.len(), &mut |_, _| {}).unwrap();
    let mut cell = Cell::load(dir.join("cell.toml")).unwrap();
    cell.pipeline.method = method;
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let pm = &pipe.models[0];
    let diameter = pm.diameter;
    let (mut good, mut closest) = (0, 0);
    for f in frames {
        let fd = frame_dir(&dir, f);
        let frame = Frame::load(&fd).unwrap();
        let gt: FrameTruth =
            serde_json::from_str(&std::fs::read_to_string(fd.join("gt.json")).unwrap()).unwrap();
        let r = pipe.pick(&frame).unwrap();
        for k in ["segment", "choose", "crop", "filter", "pose", "grasp"] {
            assert!(r.stages_ms.contains_key(k), "frame {f}: no {k} timing");
        }
        let Some(picked) = &r.picked else {
            eprintln!("frame {f}: {} ({:?})", r.status, r.attempts);
            continue;
        };
        let (id, g, pose) = (picked.instance_id, &picked.grasp, picked.pose);
        assert!(!g.name.is_empty() && g.feasible);
        // The true object under the chosen mask the pose is of (the least ADD-S among those
        // with 50 pixels or more under it, as `binpick eval` judges a split crop's pick).
        let ids = binpick::image::image::read_png(fd.join("instances.png"))
            .unwrap()
            .image;
        let mask = &r.detections[id as usize - 1].mask;
        let mut votes = std::collections::BTreeMap::new();
        for (i, &b) in mask.iter().enumerate() {
            if b && ids.data[i] > 0.0 {
                *votes.entry(ids.data[i] as u16).or_insert(0usize) += 1;
            }
        }
        let most = votes.iter().max_by_key(|(_, v)| **v).map(|(k, _)| *k);
        let Some((err, gid)) = votes
            .iter()
            .filter(|&(&o, &n)| n >= 50 || Some(o) == most)
            .map(|(&o, _)| {
                let truth = gt.instances.iter().find(|t| t.id == o).unwrap();
                (
                    binpick::eval::add_s(&pm.points, &pose, &iso(&truth.pose)),
                    o,
                )
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
        else {
            continue;
        };
        if err < 0.1 * diameter {
            good += 1;
        }
        // Rank of the true object among the visible ones by the mean depth of their pixels.
        let pts = &frame.cloud.cloud().points;
        let mut depth: Vec<(f64, u16)> = gt
            .instances
            .iter()
            .filter(|o| o.visible_pixels > 50)
            .filter_map(|o| {
                let mut zs: Vec<f64> = (0..pts.len())
                    .filter(|&i| ids.data[i] as u16 == o.id && pts[i].z.is_finite())
                    .map(|i| pts[i].z as f64)
                    .collect();
                zs.sort_by(f64::total_cmp);
                // The object's top: the 10th percentile of its visible depths.
                (!zs.is_empty()).then(|| (zs[zs.len() / 10], o.id))
            })
            .collect();
        depth.sort_by(|a, b| a.0.total_cmp(&b.0));
        let rank = depth.iter().position(|d| d.1 == gid).unwrap_or(usize::MAX);
        if rank < 3 {
            closest += 1;
        }
        eprintln!(
            "{name} {method:?} frame {f}: instance {id} -> object {gid} (depth rank {rank}), ADD-S {:.1} mm, grasp {}, {:.0} ms",
            err * 1e3,
            g.name,
            r.compute_ms
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    (good, closest)
}

/// The bushing with both pose methods, at the floor of 9 poses of 10 and 9 picks among
/// the 3 closest; FPFH and RANSAC at 7 among the closest. Since the piles spread over the
/// floor (before, every layer fell onto the same grid and stood in columns), both get 10 of 10
/// poses; PPF (the default) 9 of 10 among the closest (frame 9's pick is the 5th, which shares
/// its crop with the nearer part), FPFH and RANSAC 7 (frames 2, 3 and 9: the three closest
/// fail and the 4th is picked; it got 9 of 10 on the columns).
#[test]
fn picks_on_rendered_bins_of_an_unseen_part_are_accurate_and_closest() {
    // Both methods run before either is judged, so that a failure shows the two side by side.
    let runs: Vec<_> = [(PoseMethod::FpfhRansac, 7), (PoseMethod::Ppf, 9)]
        .into_iter()
        .map(|(method, near_floor)| {
            let (good, closest) = pick_bins("bushing", bushing(), 8, 11, method);
            (method, near_floor, good, closest)
        })
        .collect();
    for (method, near_floor, good, closest) in runs {
        assert!(
            good >= 9,
            "{method:?}: {good} of 10 frames within 10 % of the diameter (ADD-S)"
        );
        assert!(
            closest >= near_floor,
            "{method:?}: {closest} of 10 picks among the 3 closest visible objects"
        );
    }
}

/// The prism over a counter-clockwise polygon (x, y) of `depth` along z, its ends closed by
/// fans from `centre`, a point that sees every vertex.
fn extrude(poly: &[(f32, f32)], centre: (f32, f32), depth: f32) -> binpick::cloud::io::TriMesh {
    let n = poly.len() as u32;
    let mut vertices: Vec<nalgebra::Point3<f32>> = Vec::new();
    for z in [0.0, depth] {
        vertices.extend(poly.iter().map(|&(x, y)| nalgebra::Point3::new(x, y, z)));
    }
    vertices.push(nalgebra::Point3::new(centre.0, centre.1, 0.0));
    vertices.push(nalgebra::Point3::new(centre.0, centre.1, depth));
    let (cb, ct) = (2 * n, 2 * n + 1);
    let mut faces = Vec::new();
    for i in 0..n {
        let j = (i + 1) % n;
        faces.extend([
            [cb, j, i],
            [ct, n + i, n + j],
            [i, j, n + j],
            [i, n + j, n + i],
        ]);
    }
    binpick::cloud::io::TriMesh { vertices, faces }
}

/// The L-shaped sheet bracket's profile (8 x 2.5 cm, 4 mm sheet; extruded 4 cm), as
/// `benches/poses/make_parts.py` makes it, and the point its end fans start from.
const BRACKET: [(f32, f32); 6] = [
    (0.0, 0.0),
    (0.08, 0.0),
    (0.08, 0.004),
    (0.004, 0.004),
    (0.004, 0.025),
    (0.0, 0.025),
];
const BRACKET_CENTRE: (f32, f32) = (0.002, 0.002);

/// The box's profile (9 x 17 cm; extruded 4 cm), as `make_parts.py` makes it, and its centre.
const BOX: [(f32, f32); 4] = [(0.0, 0.0), (0.09, 0.0), (0.09, 0.17), (0.0, 0.17)];
const BOX_CENTRE: (f32, f32) = (0.045, 0.085);

/// A flat part no other test uses: an L-shaped sheet bracket, 8 x 4 x 2.5 cm, 4 mm sheet, in
/// piles of 16 (issue 16: FPFH and RANSAC got 7 of 10 poses and 2 of 10 among the closest).
#[test]
fn picks_on_piles_of_a_flat_sheet_bracket_are_accurate_and_closest() {
    let bracket =
        Arc::new(Model::from_mesh("bracket", extrude(&BRACKET, BRACKET_CENTRE, 0.04)).unwrap());
    let (good, closest) = pick_bins("bracket", bracket, 16, 201, PoseMethod::Ppf);
    assert!(
        good >= 9,
        "{good} of 10 frames within 10 % of the diameter (ADD-S)"
    );
    assert!(
        closest >= 9,
        "{closest} of 10 picks among the 3 closest visible objects"
    );
}

/// The prism [`extrude`] makes, written as `benches/poses/make_parts.py` writes it (an OBJ in
/// metres, six decimals) into `dir` and read as `binpick synth --mesh` reads it: piles are
/// chaotic, and the same part built in memory falls into another pile than the benchmark's.
fn prism_file(
    dir: &Path,
    name: &str,
    poly: &[(f32, f32)],
    centre: (f32, f32),
    depth: f32,
) -> Arc<Model> {
    std::fs::create_dir_all(dir).unwrap();
    let n = poly.len();
    let mut obj = String::new();
    for z in [0.0, depth] {
        for (x, y) in poly {
            obj += &format!("v {x:.6} {y:.6} {z:.6}\n");
        }
    }
    for z in [0.0, depth] {
        obj += &format!("v {:.6} {:.6} {z:.6}\n", centre.0, centre.1);
    }
    let (cb, ct) = (2 * n, 2 * n + 1);
    for i in 0..n {
        let j = (i + 1) % n;
        for f in [
            [cb, j, i],
            [ct, n + i, n + j],
            [i, j, n + j],
            [i, n + j, n + i],
        ] {
            obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
    }
    let path = dir.join(format!("{name}.obj"));
    std::fs::write(&path, obj).unwrap();
    Arc::new(Model::from_mesh_file(&path, 1.0).unwrap())
}

/// Picks frame `frame` of a pile of 16 `name` prisms (`poly` extruded 4 cm, as
/// [`prism_file`] writes them; `seed`) with PPF and asserts that the pose is within 10 % of the
/// diameter (ADD-S) and the pick among the 3 closest.
fn assert_frame_picked(
    name: &str,
    poly: &[(f32, f32)],
    centre: (f32, f32),
    seed: u64,
    frame: usize,
) {
    let dir = tmp(&format!("{name}-{frame}-mesh"));
    let part = prism_file(&dir, name, poly, centre, 0.04);
    let run = format!("{name}-{frame}");
    let (good, closest) = pick_frames(&run, part, 16, seed, PoseMethod::Ppf, frame..frame + 1);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(
        good, 1,
        "frame {frame}'s pose is not within 10 % of the diameter (ADD-S)"
    );
    assert_eq!(
        closest, 1,
        "frame {frame}'s pick is not among the 3 closest"
    );
}

/// Regression (stop 40): frame 11 of the benchmark's bracket piles (`benches/poses/run.sh`, 16
/// a frame, seed 201). The nearest bracket's crop voted its true pose below the 8th PPF
/// cluster; none of the first 8 verified (the best, 11 mm off, scored 0.64) and the pick took
/// it. The full search's last resort ranks the clusters after the 8th, up to 24, and finds the
/// true pose (0.5 mm off, 0.93).
#[test]
fn a_bracket_whose_true_pose_votes_below_the_eighth_cluster_is_found() {
    assert_frame_picked("bracket", &BRACKET, BRACKET_CENTRE, 201, 11);
}

/// Regression (stop 44): frame 6 of the held-out bracket piles (seed 1201). The bin
/// pass-through had removed the floor, and the depth segmenter still removed the dominant plane
/// left, a layer of parts' tops: the nearest bracket's face was cut in three, and its crop's
/// best pose, turned 90 degrees and 22 mm off, verified at 0.92 (its true pose scores 0.99 on
/// that crop, but no hypothesis found it). The pipeline now tells the segmenter the floor is
/// gone.
#[test]
fn a_layer_of_parts_is_not_cut_away_as_the_floor() {
    assert_frame_picked("bracket", &BRACKET, BRACKET_CENTRE, 1201, 6);
}

/// Regression (stop 40): frame 9 of the benchmark's piles of 16 boxes (`run.sh OUT 20 32 box`,
/// seed 203). With the last resort's clusters verified at `accept_pose_score` like the first
/// 8, a box 9 cm off and turned over (its visible end fitted, the rest behind other parts)
/// scored 0.88 in the third-nearest crop and was picked over the nearest box's right pose,
/// unverified at 0.78. Those clusters now verify only 0.1 higher.
#[test]
fn a_box_posed_from_a_late_cluster_does_not_outrank_the_nearest() {
    assert_frame_picked("box", &BOX, BOX_CENTRE, 203, 9);
}

/// Regression (stop 40): frame 11 of piles of 16 boxes with a seed no benchmark uses (1213).
/// A box posed 81 % outside the image, the 19 % in view fitted to the visible end of the
/// second-nearest box, scored 0.93 and was picked, 27 mm off: the score judges only what is in
/// view. A pose with more than half its model out of view is no longer verified; the search
/// goes on and finds that box's pose 13 mm off (0.82; the bound is 19 mm).
#[test]
fn a_pose_mostly_outside_the_image_is_not_verified() {
    assert_frame_picked("box", &BOX, BOX_CENTRE, 1213, 11);
}

/// A box no other test uses, 17 x 9 x 4 cm (a sugar box), in piles of 16, at the 9 of
/// 10 (19 of 20): 9 of 10 poses (frame 6 is 25 mm off) and 10 of 10 among the 3 closest. Its
/// floors were 7 and 6 while every layer of a pile fell onto the same grid: 16 such boxes
/// stood in a tower up to 0.8 m tall, its top box 0.3 m from the camera and cut by the image's
/// edge; and crops two boxes shared scored their right poses low until they were split.
#[test]
fn picks_on_piles_of_boxes_are_closest_and_mostly_accurate() {
    let part = Arc::new(Model::from_mesh("box", extrude(&BOX, BOX_CENTRE, 0.04)).unwrap());
    let (good, closest) = pick_bins("box", part, 16, 203, PoseMethod::Ppf);
    assert!(
        good >= BOX_FLOOR,
        "{good} of 10 frames within 10 % of the diameter (ADD-S)"
    );
    assert!(
        closest >= 9,
        "{closest} of 10 picks among the 3 closest visible objects"
    );
}

/// The box test's floor of poses within 10 % of the diameter, of 10.
const BOX_FLOOR: usize = 9;

#[test]
fn an_empty_bin_is_a_result_not_an_error() {
    let dir = tmp("empty");
    let mut cfg = SynthConfig::new(Preset::Parts, vec![bushing()]).unwrap();
    cfg.objects = 0;
    cfg.width = 320;
    cfg.height = 240;
    write_dataset(&dir, &cfg, 1, &mut |_, _| {}).unwrap();
    let pipe = Pipeline::from_cell(&Cell::load(dir.join("cell.toml")).unwrap()).unwrap();
    let r = pipe
        .pick(&Frame::load(frame_dir(&dir, 0)).unwrap())
        .unwrap();
    assert_eq!(r.instance_id(), None);
    assert!(
        r.grasp().is_none() && matches!(r.status, Status::NoInstances | Status::NothingGraspable),
        "{}",
        r.status
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_frames_and_settings_get_clear_errors() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
    let e = Frame::load(fixtures.join("cells")).unwrap_err().to_string();
    assert!(e.contains("intensity.png"), "{e}");
    // A frame whose size does not match the cell's camera.
    let cell = Cell::load(fixtures.join("synth/fandisk/cell.toml")).unwrap();
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let mut f = Frame::load(fixtures.join("synth/fandisk/frames/000000")).unwrap();
    let w = f.cloud.width();
    let pts = f.cloud.cloud().points[..w * 10].to_vec();
    f.cloud =
        binpick::cloud::OrganizedCloud::new(w, 10, binpick::cloud::PointCloud::from_points(pts))
            .unwrap();
    let e = pipe.pick(&f).unwrap_err().to_string();
    assert!(e.contains("camera"), "{e}");
    // An unknown pipeline key.
    let text = std::fs::read_to_string(fixtures.join("synth/fandisk/cell.toml")).unwrap();
    let text = format!("{text}\n[pipeline]\nvox = 0.1\n");
    let e = Cell::from_toml(&text, "cell.toml").unwrap_err().to_string();
    assert!(e.contains("vox"), "{e}");
}

#[test]
fn the_bundled_frame_is_picked_identically_on_one_and_two_threads() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    let cell = Cell::load(fixtures.join("cell.toml")).unwrap();
    let run = |n: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        pool.install(|| {
            let pipe = Pipeline::from_cell(&cell).unwrap();
            let mut r = pipe
                .pick(&Frame::load(fixtures.join("frames/000000")).unwrap())
                .unwrap();
            r.stages_ms.clear();
            r.compute_ms = 0.0;
            serde_json::to_string(&r).unwrap()
        })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
    assert!(
        a.contains("\"grasp\":{"),
        "the bundled frame has a pick: {a}"
    );
}

/// A cell whose `[pipeline]` names the `masks` segmenter used to fail while building the
/// pipeline: the plugin was built once, at `Pipeline::from_cell`, from `instances.png` in the
/// working directory. It now reads each frame's own `instances.png`.
#[test]
fn regression_masks_segmenter_in_a_cell_reads_each_frames_ids() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    let text = std::fs::read_to_string(fixtures.join("cell.toml")).unwrap();
    let text = format!("{text}\n[pipeline]\nsegmenter = \"masks\"\n");
    let cell = Cell::from_toml(&text, &fixtures.join("cell.toml").display().to_string()).unwrap();
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let frame = Frame::load(fixtures.join("frames/000000")).unwrap();
    let truth = binpick::image::image::read_png(fixtures.join("frames/000000/instances.png"))
        .unwrap()
        .image;
    let r = pipe.pick(&frame).unwrap();
    // One detection per object id in the frame's own id image, and a pick.
    let mut ids: Vec<u32> = truth
        .data
        .iter()
        .map(|&v| v as u32)
        .filter(|&v| v > 0)
        .collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(r.detections.len(), ids.len());
    assert_eq!(r.status, Status::Picked, "{:?}", r.attempts);
}

/// When none of the closest `max_attempts` instances can be picked, the next ones are tried
/// (`fallback_attempts`) instead of ending "nothing to pick" with parts in view. Here the
/// nearest instance is a speck of 25 pixels (the frame's 25 nearest readings, too few points
/// to register), and `max_attempts = 1`.
#[test]
fn when_the_closest_instances_fail_the_next_ones_are_tried_before_nothing_to_pick() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    let text = std::fs::read_to_string(fixtures.join("cell.toml")).unwrap();
    let frame = Frame::load(fixtures.join("frames/000000")).unwrap();
    let mut ids = binpick::image::image::read_png(fixtures.join("frames/000000/instances.png"))
        .unwrap()
        .image;
    let pts = &frame.cloud.cloud().points;
    let mut near: Vec<usize> = (0..pts.len())
        .filter(|&i| ids.data[i] > 0.0 && pts[i].z.is_finite())
        .collect();
    near.sort_by(|&a, &b| pts[a].z.total_cmp(&pts[b].z));
    let speck = ids.data.iter().fold(0.0f32, |a, &b| a.max(b)) + 1.0;
    for &i in &near[..25] {
        ids.data[i] = speck;
    }
    let frame = frame.with_instances(ids).unwrap();
    let pick = |fallback: usize| {
        let text = format!(
            "{text}\n[pipeline]\nsegmenter = \"masks\"\nmax_attempts = 1\nfallback_attempts = {fallback}\n"
        );
        let cell =
            Cell::from_toml(&text, &fixtures.join("cell.toml").display().to_string()).unwrap();
        Pipeline::from_cell(&cell).unwrap().pick(&frame).unwrap()
    };
    let alone = pick(0);
    assert_eq!(
        alone.status,
        Status::NothingGraspable,
        "{:?}",
        alone.attempts
    );
    assert_eq!(alone.attempts.len(), 1);
    assert!(
        alone.attempts[0]
            .outcome
            .to_string()
            .contains("points after filtering"),
        "{:?}",
        alone.attempts
    );
    let on = pick(8);
    assert_eq!(on.status, Status::Picked, "{:?}", on.attempts);
    assert!(on.attempts.len() >= 2 && on.instance_id() != Some(alone.attempts[0].instance_id));
    // It stops at the first that can be picked.
    assert!(matches!(
        on.attempts.last().map(|a| &a.outcome),
        Some(binpick::pipeline::Outcome::Picked { .. })
    ));
}

#[test]
fn frame_new_checks_that_its_parts_fit() {
    use binpick::cloud::{OrganizedCloud, PointCloud};
    use binpick::image::image::Image;
    use binpick::pipeline::PipelineError;
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk/frames/000000");
    let f = Frame::load(&dir).unwrap();
    // The folder's parts, put together in memory, make the same frame.
    let again = Frame::new(f.intensity.clone(), f.cloud.clone(), None, f.polar.clone()).unwrap();
    assert_eq!(again.intensity, f.intensity);
    let small = Image::filled(4, 3, 0.0);
    let e = Frame::new(small.clone(), f.cloud.clone(), None, None).unwrap_err();
    assert!(matches!(e, PipelineError::BadFrame { .. }), "{e}");
    assert!(e.to_string().contains("the intensity image is 4x3"), "{e}");
    let grid =
        OrganizedCloud::new(4, 3, PointCloud::from_points(vec![Default::default(); 12])).unwrap();
    let mut polar = binpick::image::polar::Channels {
        i0: small.clone(),
        i45: small.clone(),
        i90: small.clone(),
        i135: small.clone(),
    };
    Frame::new(small.clone(), grid.clone(), None, Some(polar.clone())).unwrap();
    polar.i90 = Image::filled(2, 2, 0.0);
    let e = Frame::new(small.clone(), grid.clone(), None, Some(polar)).unwrap_err();
    assert!(e.to_string().contains("i90"), "{e}");
    let lying = Image {
        width: 4,
        height: 3,
        data: vec![0.0; 5],
    };
    let e = Frame::new(lying, grid, None, None).unwrap_err();
    assert!(e.to_string().contains("holds 5 values"), "{e}");
}

#[test]
fn pick_traced_returns_the_same_pick_and_keeps_what_each_try_saw() {
    use binpick::pipeline::Trace;
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    let cell = Cell::load(fixtures.join("cell.toml")).unwrap();
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let frame = Frame::load(fixtures.join("frames/000000")).unwrap();
    let untimed = |mut r: binpick::pipeline::PickResult| {
        r.stages_ms.clear();
        r.compute_ms = 0.0;
        serde_json::to_string(&r).unwrap()
    };
    let plain = pipe.pick(&frame).unwrap();
    let mut trace = Trace::default();
    // A trace left from another pick is cleared.
    trace.tries.push(binpick::pipeline::TracedTry {
        instance_id: 99,
        crop: vec![],
        aligned: None,
        candidates: vec![],
    });
    let traced = pipe.pick_traced(&frame, &mut trace).unwrap();
    let ids: Vec<u32> = traced.attempts.iter().map(|a| a.instance_id).collect();
    let tried: Vec<u32> = trace.tries.iter().map(|t| t.instance_id).collect();
    assert_eq!(ids, tried, "one try per attempt, in order");
    let picked = traced
        .picked
        .as_ref()
        .expect("the bundled frame has a pick");
    let t = trace.of(picked.instance_id).unwrap();
    // The crop is the instance's own points: inside its mask, in front of the camera.
    assert!(t.crop.len() >= pipe.settings.min_points, "{}", t.crop.len());
    assert!(
        t.crop
            .iter()
            .all(|p| p.z > 0.0 && p.coords.iter().all(|v| v.is_finite()))
    );
    // The aligned model is the picked pose applied to the model, and lies on the crop.
    let a = t.aligned.as_ref().unwrap();
    assert_eq!(a.model, picked.model);
    assert!(
        (a.pose.to_homogeneous() - picked.pose.to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    let near = t
        .crop
        .iter()
        .filter(|c| a.points.iter().any(|m| (m - *c).norm() < 0.004))
        .count();
    assert!(
        near * 10 >= t.crop.len() * 9,
        "{near} of {} crop points on the model",
        t.crop.len()
    );
    // Every candidate is kept, the chosen grasp among them, rejected ones with their reasons.
    assert!(t.candidates.len() > picked.alternatives.len());
    let chosen = t
        .candidates
        .iter()
        .find(|c| c.name == picked.grasp.name)
        .unwrap();
    assert!(chosen.feasible);
    assert!(
        t.candidates
            .iter()
            .all(|c| c.feasible == c.reasons.is_empty())
    );
    assert_eq!(untimed(plain), untimed(traced));
}

#[test]
fn a_cells_stated_symmetries_replace_the_found_ones_and_a_wrong_one_is_refused() {
    let part = Arc::new(Model::from_mesh("box", extrude(&BOX, BOX_CENTRE, 0.04)).unwrap());
    let dir = tmp("stated-symmetries");
    let mut cfg = SynthConfig::new(Preset::Parts, vec![part]).unwrap();
    cfg.objects = 1;
    cfg.width = 160;
    cfg.height = 120;
    write_dataset(&dir, &cfg, 1, &mut |_, _| {}).unwrap();
    let text = std::fs::read_to_string(dir.join("cell.toml")).unwrap();
    assert!(text.contains("[models.box]\n"), "{text}");
    let path = dir.join("cell.toml").display().to_string();
    let with = |syms: &str| {
        text.replacen(
            "[models.box]\n",
            &format!("[models.box]\nsymmetries = {syms}\n"),
            1,
        )
    };
    let symmetries = |t: &str| {
        let cell = Cell::from_toml(t, &path).unwrap();
        Pipeline::from_cell(&cell).map(|p| p.models[0].model.symmetries.clone())
    };
    // Found from the mesh: a box's three half turns.
    let found = symmetries(&text).unwrap();
    assert_eq!(found.len(), 3);
    // Stated as none: none, though the mesh has them.
    assert!(symmetries(&with("[]")).unwrap().is_empty());
    // Stated: a half turn about the box's vertical axis only (say its top and bottom differ in
    // ways the mesh does not show), and it is what the pipeline uses. The mesh's frame has a
    // corner at its origin, so the axis goes through the box's centre.
    let c = "point = [0.045, 0.085, 0.02]";
    let z = symmetries(&with(&format!(
        "[{{ axis = [0.0, 0.0, 1.0], order = 2, {c} }}]"
    )))
    .unwrap();
    assert_eq!(z.len(), 1);
    assert!((z[0].rotation.angle() - std::f64::consts::PI).abs() < 1e-9);
    assert!(z[0].rotation.axis().unwrap().z.abs() > 1.0 - 1e-9);
    assert!(
        (z[0] * nalgebra::Point3::new(0.045, 0.085, 0.0)
            - nalgebra::Point3::new(0.045, 0.085, 0.0))
        .norm()
            < 1e-9
    );
    // The same turn about the frame's origin (a corner), and a quarter turn about the centre
    // (no symmetry of a 9 x 17 cm box), are refused, naming the key.
    let e = symmetries(&with("[{ axis = [0.0, 0.0, 1.0], order = 2 }]"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no symmetry of this part"), "{e}");
    let e = symmetries(&with(&format!(
        "[{{ axis = [0.0, 0.0, 1.0], order = 4, {c} }}]"
    )))
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("`models.box.symmetries`") && e.contains("no symmetry of this part"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Touching parts in one mask (a segmenter that found no edge between them): the right pose
/// of any explains only its share of the crop and scores low. With `split_shared` (the
/// default) the rest of the crop is registered on its own, part by part, and the pick's pose,
/// scored on its own part, is verified and right for one of them. Here the true masks of the
/// `k` most touching parts of the data set's first frame (the most touching pair, then the
/// part that touches those most) are joined and every other part is removed.
fn split_joined_parts(fixtures: &Path, k: usize) {
    let fd = frame_dir(fixtures, 0);
    let text = std::fs::read_to_string(fixtures.join("cell.toml")).unwrap();
    let frame = Frame::load(&fd).unwrap();
    let gt: FrameTruth =
        serde_json::from_str(&std::fs::read_to_string(fd.join("gt.json")).unwrap()).unwrap();
    let mut ids = binpick::image::image::read_png(fd.join("instances.png"))
        .unwrap()
        .image;
    let (w, len) = (frame.cloud.width(), ids.data.len());
    // Pairs of parts by their 4-neighbouring pixels.
    let mut touching = std::collections::BTreeMap::new();
    for i in 0..len {
        for j in [i + 1, i + w] {
            let (a, b) = (ids.data[i] as u16, ids.data.get(j).map_or(0, |&v| v as u16));
            if (j == i + 1 && j % w == 0) || a == 0 || b == 0 || a == b {
                continue;
            }
            *touching.entry((a.min(b), a.max(b))).or_insert(0usize) += 1;
        }
    }
    let mut joined: Vec<u16> = Vec::new();
    while joined.len() < k {
        // The pair (or, once some are joined, the part touching them) sharing the most edges.
        let next = touching
            .iter()
            .filter(|((a, b), _)| joined.is_empty() || joined.contains(a) != joined.contains(b))
            .max_by_key(|(_, n)| **n)
            .map(|(&pair, &n)| (pair, n));
        let Some(((a, b), n)) = next else {
            panic!("no part touches the {} joined", joined.len());
        };
        assert!(n >= 10, "the parts joined share only {n} pixel edges");
        for o in [a, b] {
            if !joined.contains(&o) {
                joined.push(o);
            }
        }
    }
    joined.truncate(k);
    for v in ids.data.iter_mut() {
        *v = if joined.contains(&(*v as u16)) {
            1.0
        } else {
            0.0
        };
    }
    let frame = frame.with_instances(ids).unwrap();
    let pick = |split: bool| {
        let text = format!("{text}\n[pipeline]\nsegmenter = \"masks\"\nsplit_shared = {split}\n");
        let cell =
            Cell::from_toml(&text, &fixtures.join("cell.toml").display().to_string()).unwrap();
        let pipe = Pipeline::from_cell(&cell).unwrap();
        let r = pipe.pick(&frame).unwrap();
        let pm = &pipe.models[0];
        // The pose's error against the nearest of the joined parts' true poses.
        let err = r.picked.as_ref().map(|p| {
            joined
                .iter()
                .map(|&o| {
                    let t = gt.instances.iter().find(|x| x.id == o).unwrap();
                    binpick::eval::add_s(&pm.points, &p.pose, &iso(&t.pose))
                })
                .fold(f64::INFINITY, f64::min)
                / pm.diameter
        });
        (r, err)
    };
    let (unsplit, _) = pick(false);
    let score = unsplit.picked.as_ref().map_or(0.0, |p| p.score.score);
    assert!(score < 0.8, "unsplit, the shared mask scores {score:.3}");
    let (split, err) = pick(true);
    let p = split.picked.as_ref().expect("the split crop is picked");
    assert!(
        p.score.score >= 0.8 && p.score.set_aside >= 0.2,
        "{k} parts joined, split: {:?}",
        p.score
    );
    let err = err.unwrap();
    assert!(
        err < 0.1,
        "ADD-S {err:.3} of the diameter to the nearest part"
    );
}

/// The bundled fandisk frame's two most touching parts.
#[test]
fn a_mask_two_touching_parts_share_is_split_by_their_poses() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    split_joined_parts(&fixtures, 2);
}

/// Regression: the split registered one more part only, so the depth segmenter's mask over
/// three touching flat T-pieces (benches/poses, frame 16 of the T-piece piles) kept scoring
/// 0.65 with the best of its two poses, and the pick went to a farther part. Three touching
/// T-pieces (6 x 4.5 x 1.8 cm) of a rendered pile of 16.
#[test]
fn a_mask_three_touching_parts_share_is_split_part_by_part() {
    let tee = [
        (-0.0075, 0.0),
        (0.0075, 0.0),
        (0.0075, 0.03),
        (0.03, 0.03),
        (0.03, 0.045),
        (-0.03, 0.045),
        (-0.03, 0.03),
        (-0.0075, 0.03),
    ];
    let part = Arc::new(Model::from_mesh("tpiece", extrude(&tee, (0.0, 0.035), 0.018)).unwrap());
    let dir = tmp("three-touching");
    let mut cfg = SynthConfig::new(Preset::Parts, vec![part]).unwrap();
    cfg.objects = 16;
    cfg.seed = 202;
    write_dataset(&dir, &cfg, 1, &mut |_, _| {}).unwrap();
    split_joined_parts(&dir, 3);
    let _ = std::fs::remove_dir_all(&dir);
}
