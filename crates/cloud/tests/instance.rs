//! Paper 2's Algorithm 2: the instance closest to the sensor, ties, empty windows, and the crop.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_cloud::instance::*;
use binpick_cloud::{OrganizedCloud, Point, PointCloud};

/// A w x h organized cloud at depth `z(col,row)` (NaN allowed).
fn grid(w: usize, h: usize, z: impl Fn(usize, usize) -> f32) -> OrganizedCloud {
    let pts = (0..w * h)
        .map(|i| {
            Point::new(
                (i % w) as f32 * 0.001,
                (i / w) as f32 * 0.001,
                z(i % w, i / w),
            )
        })
        .collect();
    OrganizedCloud::new(w, h, PointCloud::from_points(pts)).unwrap()
}

fn rect_ids(w: usize, h: usize, rects: &[(u32, usize, usize, usize, usize)]) -> InstanceImage {
    let mut ids = vec![0u32; w * h];
    for &(id, c0, r0, c1, r1) in rects {
        for r in r0..=r1 {
            for c in c0..=c1 {
                ids[r * w + c] = id;
            }
        }
    }
    InstanceImage::new(w, h, ids).unwrap()
}

#[test]
fn closest_is_smallest_mean_window_z() {
    // Instance 1 on the left at 0.9 m, instance 2 on the right at 0.7 m.
    let cloud = grid(60, 40, |c, _| if c < 30 { 0.9 } else { 0.7 });
    let ids = rect_ids(60, 40, &[(1, 2, 2, 25, 37), (2, 35, 2, 57, 37)]);
    let best = closest_instance(&cloud, &ids, &ClosestInstance::default())
        .unwrap()
        .unwrap();
    assert_eq!(best.id, 2);
    assert!((best.mean_z.unwrap() - 0.7).abs() < 1e-6);
    assert_eq!(best.valid, 17 * 17);
    assert_eq!(best.centre, (46, 19));
}

#[test]
fn ties_go_to_the_smaller_id() {
    let cloud = grid(60, 40, |_, _| 0.8);
    let ids = rect_ids(60, 40, &[(5, 35, 2, 57, 37), (3, 2, 2, 25, 37)]);
    assert_eq!(
        closest_instance(&cloud, &ids, &ClosestInstance::default())
            .unwrap()
            .unwrap()
            .id,
        3
    );
}

#[test]
fn empty_window_is_never_chosen_and_all_empty_is_none() {
    // Instance 1's window is all NaN; instance 2 is farther but measurable.
    let cloud = grid(60, 40, |c, _| if c < 30 { f32::NAN } else { 1.5 });
    let ids = rect_ids(60, 40, &[(1, 2, 2, 25, 37), (2, 35, 2, 57, 37)]);
    let d = instance_depths(&cloud, &ids, &ClosestInstance::default()).unwrap();
    assert_eq!(d[0].mean_z, None);
    assert_eq!(d[0].valid, 0);
    assert_eq!(
        closest_instance(&cloud, &ids, &ClosestInstance::default())
            .unwrap()
            .unwrap()
            .id,
        2
    );
    let dark = grid(60, 40, |_, _| f32::NAN);
    assert!(
        closest_instance(&dark, &ids, &ClosestInstance::default())
            .unwrap()
            .is_none()
    );
    let none = rect_ids(60, 40, &[]);
    assert!(
        closest_instance(&cloud, &none, &ClosestInstance::default())
            .unwrap()
            .is_none()
    );
}

#[test]
fn window_is_clipped_at_the_border_and_ignores_nonpositive_z() {
    let cloud = grid(20, 20, |c, r| if c == 0 && r == 0 { -1.0 } else { 0.5 });
    let ids = rect_ids(20, 20, &[(1, 0, 0, 1, 1)]);
    let d = instance_depths(
        &cloud,
        &ids,
        &ClosestInstance {
            window_radius: 8,
            same_instance_only: false,
        },
    )
    .unwrap();
    assert_eq!(d[0].centre, (0, 0));
    assert_eq!(d[0].valid, 9 * 9 - 1); // clipped 9x9 window, minus the z <= 0 pixel
}

#[test]
fn same_instance_only_ignores_background_in_the_window() {
    // An L-shaped instance whose box centre falls on the background (far floor at 2 m).
    let cloud = grid(40, 40, |c, r| if c < 6 || r > 33 { 0.6 } else { 2.0 });
    let mut ids = rect_ids(40, 40, &[(1, 0, 0, 5, 39)]);
    let mut raw = ids.ids().to_vec();
    for r in 34..40 {
        for c in 0..40 {
            raw[r * 40 + c] = 1;
        }
    }
    ids = InstanceImage::new(40, 40, raw).unwrap();
    let paper = instance_depths(
        &cloud,
        &ids,
        &ClosestInstance {
            window_radius: 3,
            same_instance_only: false,
        },
    )
    .unwrap();
    assert_eq!(
        paper[0].mean_z,
        Some(2.0),
        "the paper's window sees only floor at the centre (19, 19)"
    );
    let own = instance_depths(
        &cloud,
        &ids,
        &ClosestInstance {
            window_radius: 16,
            same_instance_only: true,
        },
    )
    .unwrap();
    assert!((own[0].mean_z.unwrap() - 0.6).abs() < 1e-6);
}

#[test]
fn crop_takes_the_instance_valid_points_in_pixel_order() {
    let cloud = grid(10, 10, |c, r| if (c + r) % 4 == 0 { f32::NAN } else { 0.5 });
    let ids = rect_ids(10, 10, &[(7, 2, 2, 5, 5)]);
    let (crop, pix) = crop_instance(&cloud, &ids, 7).unwrap();
    let want: Vec<usize> = (0..100)
        .filter(|&i| {
            (2..=5).contains(&(i % 10)) && (2..=5).contains(&(i / 10)) && (i % 10 + i / 10) % 4 != 0
        })
        .collect();
    assert_eq!(pix, want);
    assert!(crop.is_dense());
    assert_eq!(crop_instance(&cloud, &ids, 99).unwrap().0.len(), 0);
}

#[test]
fn masks_build_an_id_image_earlier_mask_wins() {
    let a: Vec<bool> = (0..16).map(|i| i < 8).collect();
    let b: Vec<bool> = (0..16).map(|i| i >= 4).collect();
    let img = InstanceImage::from_masks(4, 4, &[&a, &b]).unwrap();
    assert_eq!(img.ids(), &[1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2, 2]);
    assert!(InstanceImage::from_masks(4, 4, &[&a[..5]]).is_err());
    let cloud = grid(5, 5, |_, _| 1.0);
    assert!(
        closest_instance(&cloud, &img, &ClosestInstance::default()).is_err(),
        "shape mismatch is an error"
    );
}

#[test]
fn the_mean_rule_measures_a_ring_by_its_own_pixels_where_the_window_sees_its_hole() {
    // A ring (instance 1) at 0.6 m around a hole that shows the floor at 1.0 m; a flat plate
    // (instance 2) at 0.8 m. The centre window of the ring sees only the floor (other pixels
    // are skipped with same_instance_only) or nothing; the mean rule sees the ring.
    let (w, h) = (60usize, 40usize);
    let ring = |c: usize, r: usize| {
        let (dx, dy) = (c as f32 - 15.0, r as f32 - 20.0);
        let d = (dx * dx + dy * dy).sqrt();
        (8.0..14.0).contains(&d)
    };
    let plate = |c: usize, r: usize| (35..55).contains(&c) && (10..30).contains(&r);
    let cloud = grid(w, h, |c, r| {
        if ring(c, r) {
            0.6
        } else if plate(c, r) {
            0.8
        } else if (c + r) % 7 == 0 {
            f32::NAN
        } else {
            1.0
        }
    });
    let ids: Vec<u32> = (0..w * h)
        .map(|i| {
            let (c, r) = (i % w, i / w);
            if ring(c, r) {
                1
            } else if plate(c, r) {
                2
            } else {
                0
            }
        })
        .collect();
    let ids = InstanceImage::new(w, h, ids).unwrap();
    let mean = instance_depths_by(&cloud, &ids, &DepthRule::Mean).unwrap();
    // Brute force: the mean z of each instance's finite pixels.
    for d in &mean {
        let zs: Vec<f32> = (0..w * h)
            .filter(|&i| ids.ids()[i] == d.id)
            .map(|i| cloud.cloud().points[i].z)
            .filter(|z| z.is_finite())
            .collect();
        let want = zs.iter().map(|&z| z as f64).sum::<f64>() / zs.len() as f64;
        assert_eq!(d.valid, zs.len());
        assert!((d.mean_z.unwrap() as f64 - want).abs() < 1e-6, "{d:?}");
    }
    assert_eq!(rank_by_depth(mean)[0].id, 1);
    let window = DepthRule::Window(ClosestInstance {
        window_radius: 4,
        same_instance_only: true,
    });
    let win = rank_by_depth(instance_depths_by(&cloud, &ids, &window).unwrap());
    // The ring's window holds none of its own pixels: it has no depth, the plate wins.
    assert_eq!(win.len(), 1);
    assert_eq!(win[0].id, 2);
}

/// `DepthRule::Near`: a part leaning out of a layer (its top 2.5 cm nearer than the flat part
/// beside it, its lower end 3.5 cm farther) ranks first by its nearest surface, where the mean of its
/// pixels puts it behind the flat part; the depth is the 10th percentile of the instance's
/// finite pixels, as a sort finds it.
#[test]
fn the_near_rule_ranks_a_leaning_part_by_its_top() {
    let (w, h) = (40, 20);
    // Columns 0-19: a slab tilted from 0.82 m (column 0) to 0.88 m (column 19), its mean
    // 0.85 m; 20-39: flat at 0.845 m, with a hole.
    let cloud = grid(w, h, |c, r| {
        if c < 20 {
            0.82 + 0.06 * c as f32 / 19.0
        } else if c == 30 && r == 5 {
            f32::NAN
        } else {
            0.845
        }
    });
    let ids: Vec<u32> = (0..w * h).map(|i| if i % w < 20 { 1 } else { 2 }).collect();
    let ids = InstanceImage::new(w, h, ids).unwrap();
    let mean = rank_by_depth(instance_depths_by(&cloud, &ids, &DepthRule::Mean).unwrap());
    assert_eq!(mean[0].id, 2, "by the mean the flat part is nearer");
    let near = instance_depths_by(&cloud, &ids, &DepthRule::Near).unwrap();
    for d in &near {
        let mut zs: Vec<f32> = (0..w * h)
            .filter(|&i| ids.ids()[i] == d.id)
            .map(|i| cloud.cloud().points[i].z)
            .filter(|z| z.is_finite())
            .collect();
        zs.sort_by(f32::total_cmp);
        assert_eq!(d.valid, zs.len());
        assert!(
            (d.mean_z.unwrap() - zs[zs.len() / 10]).abs() < 1e-6,
            "{d:?}"
        );
    }
    assert_eq!(
        rank_by_depth(near)[0].id,
        1,
        "by its top the leaning part is nearer"
    );
}

/// Boxes, pixel counts and every depth rule: an id image numbered 1..n (kept in a table) and
/// the same image renumbered with ids above 2^16 (kept in a tree) agree, and the boxes match a
/// brute-force scan; `from_masks` gives the first mask each pixel's id, across its parallel
/// blocks (an image of several blocks).
#[test]
fn per_id_tables_agree_with_trees_and_brute_force() {
    let (w, h) = (300, 200); // 60 000 pixels: four of from_masks' blocks
    let cloud = grid(w, h, |c, r| 0.5 + ((c * 7 + r * 13) % 97) as f32 * 0.001);
    let rects = [
        (1, 2, 2, 120, 150),
        (2, 100, 40, 290, 190),
        (3, 0, 160, 299, 199),
        (4, 150, 0, 160, 10),
    ];
    let small = rect_ids(w, h, &rects);
    let big_id = |id: u32| id * 1_000_003 + 70_000;
    let big = InstanceImage::new(
        w,
        h,
        small
            .ids()
            .iter()
            .map(|&i| if i == 0 { 0 } else { big_id(i) })
            .collect(),
    )
    .unwrap();
    let (a, b) = (small.boxes(), big.boxes());
    assert_eq!(a.len(), 4);
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(big_id(x.id), y.id);
        assert_eq!(
            (x.min_col, x.min_row, x.max_col, x.max_row, x.pixels),
            (y.min_col, y.min_row, y.max_col, y.max_row, y.pixels)
        );
        let px: Vec<usize> = (0..w * h).filter(|&i| small.ids()[i] == x.id).collect();
        assert_eq!(x.pixels, px.len());
        assert_eq!(x.min_col, px.iter().map(|i| i % w).min().unwrap());
        assert_eq!(x.max_col, px.iter().map(|i| i % w).max().unwrap());
        assert_eq!(x.min_row, px.iter().map(|i| i / w).min().unwrap());
        assert_eq!(x.max_row, px.iter().map(|i| i / w).max().unwrap());
    }
    for rule in [DepthRule::Mean, DepthRule::Near] {
        let (da, db) = (
            instance_depths_by(&cloud, &small, &rule).unwrap(),
            instance_depths_by(&cloud, &big, &rule).unwrap(),
        );
        assert_eq!(da.len(), 4);
        for (x, y) in da.iter().zip(&db) {
            assert_eq!((big_id(x.id), x.mean_z, x.valid), (y.id, y.mean_z, y.valid));
        }
    }
    // Overlapping masks: the earlier one keeps the pixel.
    let masks: Vec<Vec<bool>> = rects
        .iter()
        .map(|&(id, ..)| small.ids().iter().map(|&i| i == id).collect())
        .chain([vec![true; w * h]])
        .collect();
    let refs: Vec<&[bool]> = masks.iter().map(Vec::as_slice).collect();
    let img = InstanceImage::from_masks(w, h, &refs).unwrap();
    let want: Vec<u32> = (0..w * h)
        .map(|i| refs.iter().position(|m| m[i]).map_or(0, |k| k as u32 + 1))
        .collect();
    assert_eq!(img.ids(), want.as_slice());
}
