//! COCO inputs the `coco` fuzz target found to crash, each now an error naming the problem.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use binpick_seg2d::coco::{CocoDataset, segmentation_mask};

#[test]
fn regression_coco_rle_size_overflow() {
    // An RLE of size [12066666666666666666, 160]: height x width overflowed (a panic in debug
    // builds, a wrapped size in release).
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/fuzz/coco_rle_size_overflow.json");
    let text = std::fs::read_to_string(&p).unwrap();
    let d = CocoDataset::from_json(&text, "fuzz.json").unwrap();
    let bad = d.annotations.iter().find(|a| a.id == 4).unwrap();
    let e = segmentation_mask(bad, "fuzz.json").unwrap_err().to_string();
    assert!(e.contains("annotation 4") && e.contains("at most"), "{e}");
    // The others decode.
    let good = d.annotations.iter().find(|a| a.id == 1).unwrap();
    assert_eq!(
        segmentation_mask(good, "fuzz.json").unwrap().bits.len(),
        160 * 120
    );
}

#[test]
fn masks_beyond_16384_squared_and_polygons_far_off_the_image_are_errors() {
    let rle = r#"{"images": [{"id": 1, "width": 100000, "height": 100000, "file_name": "a.png"}],
        "annotations": [
          {"id": 1, "image_id": 1, "category_id": 1, "segmentation": {"size": [100000, 100000], "counts": [0, 4000000000, 4000000000, 2000000000]}, "bbox": [0,0,1,1], "area": 1, "iscrowd": 0}
        ],
        "categories": [{"id": 1, "name": "part"}]}"#;
    let d = CocoDataset::from_json(rle, "big.json").unwrap();
    let e = segmentation_mask(&d.annotations[0], "big.json")
        .unwrap_err()
        .to_string();
    assert!(e.contains("100000 x 100000"), "{e}");
    let e = binpick_image::mask::polygon_mask(&[0.0, 0.0, 1e12, 0.0, 0.0, 5.0], 10, 10)
        .unwrap_err()
        .to_string();
    assert!(e.contains("far outside the 10 x 10 image"), "{e}");
    // Slightly outside is fine (pycocotools clips).
    let m = binpick_image::mask::polygon_mask(
        &[-1.0, -1.0, 11.0, -1.0, 11.0, 11.0, -1.0, 11.0],
        10,
        10,
    )
    .unwrap();
    assert_eq!(m.bits.iter().filter(|&&b| b).count(), 100);
}

#[test]
fn regression_coco_rle_string_of_thirteen_characters_overflowed_the_sign_shift() {
    // Twelve continuation characters and a negative last one: the sign extension shifted by 65
    // bits. Now the run is decoded (and refused by the mask's size check), never a panic.
    let r = binpick_image::mask::Rle::from_string_form("PPPPPPPPPPPP@", 1, 1);
    if let Ok(rle) = r {
        assert!(rle.to_mask().is_err());
    }
}
