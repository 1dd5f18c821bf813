//! COCO JSON: a data set, and a results list completed as pycocotools' loadRes does (boxes,
//! areas and masks from RLE or polygons), then every annotation's mask decoded.
#![no_main]
use binpick::seg2d::coco::{CocoDataset, parse_results, segmentation_mask};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(d) = CocoDataset::from_json(text, "fuzz.json") {
        for a in d.annotations.iter().take(16) {
            let _ = segmentation_mask(a, "fuzz.json");
        }
    }
    if let Ok(r) = parse_results(text, "fuzz.json") {
        for a in r.iter().take(16) {
            let _ = segmentation_mask(a, "fuzz.json");
        }
    }
});
