//! One-to-one matching at an IoU threshold: precision, recall, F1 and mean IoU counted by hand.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_image::mask::Mask;
use binpick_seg2d::coco::{
    CocoAnnotation, CocoCategory, CocoDataset, CocoImage, Counts, Segmentation,
};
use binpick_seg2d::metrics::match_at;

fn square(x0: usize, y0: usize, s: usize) -> Mask {
    let mut m = Mask::empty(40, 40);
    for y in y0..y0 + s {
        for x in x0..x0 + s {
            m.bits[y * 40 + x] = true;
        }
    }
    m
}

fn ann(m: &Mask, image: u64, crowd: u8, score: Option<f64>) -> CocoAnnotation {
    CocoAnnotation {
        id: 0,
        image_id: image,
        category_id: 1,
        segmentation: Some(Segmentation::Rle {
            size: [40, 40],
            counts: Counts::Compressed(m.to_rle().to_string_form()),
        }),
        bbox: Some(m.bbox()),
        area: m.area() as f64,
        iscrowd: crowd,
        score,
    }
}

#[test]
fn matching_counts_what_a_person_would() {
    let gt = CocoDataset {
        images: vec![CocoImage {
            id: 1,
            width: 40,
            height: 40,
            file_name: String::new(),
        }],
        annotations: vec![
            ann(&square(0, 0, 10), 1, 0, None),
            ann(&square(20, 20, 10), 1, 0, None),
            ann(&square(0, 25, 10), 1, 1, None), // crowd: left out
        ],
        categories: vec![CocoCategory {
            id: 1,
            name: "o".into(),
        }],
    };
    let preds = vec![
        ann(&square(0, 0, 10), 1, 0, Some(0.9)),   // exact: IoU 1
        ann(&square(25, 20, 10), 1, 0, Some(0.8)), // half over the second: IoU 1/3
        ann(&square(30, 0, 8), 1, 0, Some(0.7)),   // nothing there
        ann(&square(20, 20, 10), 1, 0, Some(0.1)), // exact, but below min_score below
    ];
    let m = match_at(&gt, &preds, 0.5, 0.5).unwrap();
    assert_eq!((m.tp, m.fp, m.fn_), (1, 2, 1));
    assert!((m.precision - 1.0 / 3.0).abs() < 1e-12);
    assert!((m.recall - 0.5).abs() < 1e-12);
    assert!((m.f1 - 0.4).abs() < 1e-12);
    assert!((m.mean_iou - 1.0).abs() < 1e-12);
    // With every score kept, the late exact detection takes the second square.
    let m = match_at(&gt, &preds, 0.5, 0.0).unwrap();
    assert_eq!((m.tp, m.fp, m.fn_), (2, 2, 0));
    // No predictions: nothing found, F1 0.
    let m = match_at(&gt, &[], 0.5, 0.0).unwrap();
    assert_eq!((m.tp, m.fp, m.fn_, m.f1), (0, 0, 2, 0.0));
}
