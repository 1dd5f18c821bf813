//! The segmenter interface and the `masks` plugin.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::image::{Image, write_gray_png};
use binpick_image::mask::{Mask, iou};
use binpick_seg2d::segment::{
    DepthParams, DepthSegmenter, Frame, IdImage, Points, Segmenter, SegmenterConfig, SegmenterKind,
};

fn ids() -> Image {
    // 12 x 8: id 3 a 4 x 3 block at (1, 1), id 900 a column at x = 10, id 7 one pixel.
    let data = (0..96)
        .map(|k| {
            let (x, y) = (k % 12, k / 12);
            if (1..5).contains(&x) && (1..4).contains(&y) {
                3.0
            } else if x == 10 {
                900.0
            } else if (x, y) == (6, 6) {
                7.0
            } else {
                0.0
            }
        })
        .collect();
    Image::new(12, 8, data).unwrap()
}

#[test]
fn the_masks_plugin_reads_an_id_image_into_instances() {
    let p = std::env::temp_dir().join(format!("binpick-ids-{}.png", std::process::id()));
    write_gray_png(&p, &ids(), 16).unwrap();
    let seg = SegmenterConfig::Masks {
        ids: Some(p.clone()),
        class: 4,
    }
    .build()
    .unwrap();
    assert_eq!(seg.name(), "masks");
    let intensity = Image::filled(12, 8, 100.0);
    let inst = seg
        .segment(&Frame {
            intensity: &intensity,
            polar: None,
            rgb: None,
            cloud: None,
        })
        .unwrap();
    assert_eq!(inst.len(), 3);
    assert_eq!(
        inst.iter().map(|i| i.mask.area()).collect::<Vec<_>>(),
        vec![12, 1, 8]
    );
    assert_eq!(inst[0].bbox, [1.0, 1.0, 4.0, 3.0]);
    assert_eq!(inst[2].bbox, [10.0, 0.0, 1.0, 8.0]);
    assert!(inst.iter().all(|i| i.class == 4 && i.score == 1.0));
    // Masks partition the non-zero pixels.
    let covered: usize = inst.iter().map(|i| i.mask.area() as usize).sum();
    assert_eq!(covered, ids().data.iter().filter(|&&v| v != 0.0).count());
    std::fs::remove_file(&p).ok();
}

#[test]
fn segmenter_errors_say_what_is_missing() {
    let e = "maskrcnn".parse::<SegmenterKind>().unwrap_err().to_string();
    assert!(
        e.contains("no segmenter `maskrcnn`") && e.contains("available: masks, depth"),
        "{e}"
    );
    assert_eq!(
        "mask-rcnn".parse::<SegmenterKind>().unwrap().name(),
        "mask-rcnn"
    );
    assert_eq!(
        SegmenterConfig::Depth(DepthParams::default())
            .build()
            .unwrap()
            .name(),
        "depth"
    );
    let e = SegmenterConfig::Masks {
        ids: None,
        class: 1,
    }
    .build()
    .unwrap_err()
    .to_string();
    assert!(e.contains("needs an id image"), "{e}");
    let seg = IdImage::new(ids(), 1).unwrap();
    let small = Image::filled(6, 4, 0.0);
    let e = seg
        .segment(&Frame {
            intensity: &small,
            polar: None,
            rgb: None,
            cloud: None,
        })
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("the id image is 12 x 8 but the frame is 6 x 4"),
        "{e}"
    );
    assert!(IdImage::new(Image::new(1, 1, vec![1.5]).unwrap(), 1).is_err());
}

/// The 160 x 120 pinhole view (60° across) the test scenes are seen with: each pixel's ray
/// `[x, y, 1]` (its point at depth 1 m), row by row.
fn view_rays() -> impl Iterator<Item = [f64; 3]> {
    let (w, h) = (160usize, 120usize);
    let f = w as f64 / (2.0 * 30f64.to_radians().tan());
    (0..h).flat_map(move |v| {
        (0..w).map(move |u| {
            [
                (u as f64 - w as f64 / 2.0) / f,
                (v as f64 - h as f64 / 2.0) / f,
                1.0,
            ]
        })
    })
}

/// A [`view_rays`] view of a floor 1 m away with spheres resting on it, two of
/// them touching; returns the points and the id of what each pixel sees (0 floor).
fn spheres_on_a_floor(noise: f64) -> (Vec<[f32; 3]>, Vec<u32>) {
    let spheres = [
        ([-0.2, -0.1], 0.05),
        ([0.05, 0.0], 0.06),
        ([0.17, 0.0], 0.06), // touches the one before
        ([-0.05, 0.15], 0.04),
        ([0.25, -0.18], 0.05),
    ];
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let mut pts = Vec::new();
    let mut ids = Vec::new();
    for d in view_rays() {
        let (mut t, mut id) = (1.0, 0u32);
        for (k, (c, r)) in spheres.iter().enumerate() {
            let c = [c[0], c[1], 1.0 - r];
            let b = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
            let dd = d[0] * d[0] + d[1] * d[1] + 1.0;
            let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - r * r;
            let disc = b * b - dd * cc;
            if disc >= 0.0 {
                let q = (b - disc.sqrt()) / dd;
                if q > 0.0 && q < t {
                    t = q;
                    id = k as u32 + 1;
                }
            }
        }
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let e = ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * noise;
        let t = t * (1.0 + e);
        pts.push([(d[0] * t) as f32, (d[1] * t) as f32, t as f32]);
        ids.push(id);
    }
    (pts, ids)
}

/// A frame of the organized cloud `pts` (row-major, the image's size) for the depth plugin.
fn depth_frame<'a>(intensity: &'a Image, pts: &'a [[f32; 3]]) -> Frame<'a> {
    Frame {
        intensity,
        polar: None,
        rgb: None,
        cloud: Some(Points {
            width: intensity.width,
            height: intensity.height,
            xyz: pts,
            floor_removed: false,
        }),
    }
}

/// The floor's RANSAC, the normals and the region edges run in parallel: the instances are the
/// same on 1 and 3 threads (masks, boxes and order).
#[test]
fn the_depth_plugin_gives_the_same_instances_on_1_and_3_threads() {
    let (pts, _) = spheres_on_a_floor(0.0003);
    let (w, h) = (160, 120);
    let intensity = Image::filled(w, h, 0.0);
    let frame = depth_frame(&intensity, &pts);
    let run = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| DepthSegmenter::default().segment(&frame).unwrap())
    };
    let one = run(1);
    assert_eq!(one.len(), 5);
    assert_eq!(one, run(3));
}

#[test]
fn the_depth_plugin_finds_each_sphere_on_a_floor_touching_ones_apart() {
    let (pts, ids) = spheres_on_a_floor(0.0003);
    let (w, h) = (160, 120);
    let intensity = Image::filled(w, h, 0.0);
    let seg = DepthSegmenter::default();
    let frame = depth_frame(&intensity, &pts);
    let inst = seg.segment(&frame).unwrap();
    let truth: Vec<Mask> = (1..=5u32)
        .map(|k| Mask {
            width: w,
            height: h,
            bits: ids.iter().map(|&i| i == k).collect(),
        })
        .collect();
    assert_eq!(inst.len(), 5, "{} instances", inst.len());
    for (k, t) in truth.iter().enumerate() {
        let best = inst
            .iter()
            .map(|i| iou(&i.mask, t, false).unwrap())
            .fold(0.0, f64::max);
        eprintln!("sphere {}: {} px, best IoU {best:.3}", k + 1, t.area());
        assert!(best > 0.85, "sphere {}: IoU {best}", k + 1);
    }
    // Nearest first: the first instance's mean depth is the smallest.
    let depth = |m: &Mask| -> f32 {
        let v: Vec<f32> = (0..w * h)
            .filter(|&i| m.bits[i])
            .map(|i| pts[i][2])
            .collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    assert!(
        inst.windows(2)
            .all(|p| depth(&p[0].mask) <= depth(&p[1].mask))
    );
    // Deterministic and 1-thread = N-thread (it is sequential, but the contract holds).
    assert_eq!(seg.segment(&frame).unwrap(), inst);
    // No cloud, or a cloud of another size: a clear error.
    let e = seg
        .segment(&Frame {
            intensity: &intensity,
            polar: None,
            rgb: None,
            cloud: None,
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs one"), "{e}");
    let small = Image::filled(10, 10, 0.0);
    let e = seg
        .segment(&Frame {
            intensity: &small,
            polar: None,
            rgb: None,
            cloud: Some(Points {
                width: w,
                height: h,
                xyz: &pts,
                floor_removed: false,
            }),
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("must match"), "{e}");
    // Without floor removal the floor comes out as one more, huge instance.
    let keep_floor = DepthSegmenter {
        params: binpick_seg2d::segment::DepthParams {
            floor_distance: 0.0,
            ..Default::default()
        },
    };
    let with_floor = keep_floor.segment(&frame).unwrap();
    assert_eq!(with_floor.len(), 6);
    assert!(
        with_floor
            .iter()
            .any(|i| i.mask.area() as usize > w * h / 2)
    );
}

/// A [`view_rays`] view of four flat plates 4 mm thick lying apart on a floor 1 m
/// away, the floor already set to NaN as the pipeline's bin pass-through leaves it: returns
/// the points and the id of what each pixel sees (0: nothing).
fn plates_on_a_removed_floor() -> (Vec<[f32; 3]>, Vec<u32>) {
    // x range, y range (metres, on the plate's top at z = 1 - 0.004).
    let plates = [
        ([-0.30, -0.10], [-0.20, -0.05]),
        ([0.00, 0.20], [-0.20, -0.08]),
        ([-0.25, -0.05], [0.05, 0.18]),
        ([0.05, 0.30], [0.02, 0.20]),
    ];
    let top = 1.0 - 0.004;
    let mut pts = Vec::new();
    let mut ids = Vec::new();
    for d in view_rays() {
        let (x, y) = (d[0] * top, d[1] * top);
        let hit = plates
            .iter()
            .position(|(px, py)| (px[0]..px[1]).contains(&x) && (py[0]..py[1]).contains(&y));
        match hit {
            Some(k) => {
                pts.push([x as f32, y as f32, top as f32]);
                ids.push(k as u32 + 1);
            }
            None => {
                pts.push([f32::NAN; 3]);
                ids.push(0);
            }
        }
    }
    (pts, ids)
}

/// Regression (held-out bracket pile, frame 6): after the pipeline's bin pass-through had
/// removed the floor, the depth segmenter still removed the dominant plane, which was then the
/// tops of the parts lying flat in one layer (a bracket's face was cut in three, its pose
/// turned 90 degrees and verified at 0.92; mask AP50 on the bracket piles 0.27, 0.55 after).
/// With `floor_removed` the layer stays; without it, this frame loses every plate.
#[test]
fn a_layer_of_flat_parts_is_not_taken_for_a_removed_floor() {
    let (pts, ids) = plates_on_a_removed_floor();
    let (w, h) = (160, 120);
    let intensity = Image::filled(w, h, 0.0);
    let seg = DepthSegmenter::default();
    let mut frame = depth_frame(&intensity, &pts);
    assert!(
        seg.segment(&frame).unwrap().is_empty(),
        "looking for a floor of its own, the segmenter takes the layer for it"
    );
    if let Some(c) = frame.cloud.as_mut() {
        c.floor_removed = true;
    }
    let inst = seg.segment(&frame).unwrap();
    assert_eq!(inst.len(), 4, "{} instances", inst.len());
    for k in 1..=4u32 {
        let t = Mask {
            width: w,
            height: h,
            bits: ids.iter().map(|&i| i == k).collect(),
        };
        let best = inst
            .iter()
            .map(|i| iou(&i.mask, &t, false).unwrap())
            .fold(0.0, f64::max);
        assert!(best > 0.9, "plate {k}: IoU {best}");
    }
}

/// A plate lying on another, its top 6 mm nearer, 0.85 m away, seen by a pinhole of focal
/// length `f` pixels over the same 8 x 6 cm field at any `f`; the floor already removed (NaN).
/// Returns the points and the image's size.
fn plate_on_a_plate(f: f64) -> (Vec<[f32; 3]>, usize, usize) {
    let (w, h) = ((0.08 * f / 0.85) as usize, (0.06 * f / 0.85) as usize);
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let mut pts = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let (rx, ry) = ((u as f64 - cx) / f, (v as f64 - cy) / f);
            // The upper plate first: it hides the lower one where they overlap.
            let hit = [
                (0.844, [0.0, 0.05, -0.01, 0.012]),
                (0.85, [-0.035, 0.02, -0.02, 0.02]),
            ]
            .into_iter()
            .find(|(z, b)| (b[0]..b[1]).contains(&(rx * z)) && (b[2]..b[3]).contains(&(ry * z)));
            pts.push(match hit {
                Some((z, _)) => [(rx * z) as f32, (ry * z) as f32, z as f32],
                None => [f32::NAN; 3],
            });
        }
    }
    (pts, w, h)
}

/// At 1920 x 1080 a relative step of 1 % spans 21 pixel pitches, and a part lying on
/// another joined it; the step is also bounded in pitches (`max_jump_pitches`, read against the
/// focal length the cloud itself shows), which leaves VGA as it was.
#[test]
fn a_plate_lying_on_another_is_cut_off_at_high_resolution() {
    let count = |f: f64, pitches: f32| {
        let (pts, w, h) = plate_on_a_plate(f);
        let intensity = Image::filled(w, h, 0.0);
        let mut frame = depth_frame(&intensity, &pts);
        if let Some(c) = frame.cloud.as_mut() {
            c.floor_removed = true;
        }
        let seg = DepthSegmenter {
            params: DepthParams {
                max_jump_pitches: pitches,
                // The field is a crop of a whole frame: drop what `min_fraction` drops there
                // (0.1 % of 1920 x 1080 is 2 000 pixels), such as the 3-pixel strip along the
                // upper plate's edge, whose normals the step tilts.
                min_pixels: 400,
                ..DepthParams::default()
            },
        };
        seg.segment(&frame).unwrap().len()
    };
    // 1920 x 1080's focal length in the synth cell: 10 pitches are 4.0 mm at 0.85 m.
    assert_eq!(count(2142.4, 10.0), 2, "the plates apart at 1080p");
    assert_eq!(
        count(2142.4, 0.0),
        1,
        "without the bound, 1 % of 0.85 m (8.5 mm) joins them"
    );
    // VGA's (952 pixels): 10 pitches are 8.9 mm, more than 1 %: the plates join, as before.
    assert_eq!(count(952.2, 10.0), 1);
    assert_eq!(count(952.2, 0.0), 1);
}

#[test]
fn a_negative_or_nan_pitch_bound_is_refused() {
    let (pts, w, h) = plate_on_a_plate(952.2);
    let intensity = Image::filled(w, h, 0.0);
    let frame = depth_frame(&intensity, &pts);
    for bad in [-1.0, f32::NAN] {
        let seg = DepthSegmenter {
            params: DepthParams {
                max_jump_pitches: bad,
                ..DepthParams::default()
            },
        };
        let e = seg.segment(&frame).unwrap_err().to_string();
        assert!(e.contains("max_jump_pitches"), "{e}");
    }
}
