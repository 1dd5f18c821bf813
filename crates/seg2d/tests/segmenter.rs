//! The segmenter interface and the `masks` plugin.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick_seg2d::image::{Image, write_gray_png};
use binpick_seg2d::segment::{Frame, IdImage, PluginConfig, Segmenter, by_name};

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
    let seg = by_name(
        "masks",
        &PluginConfig {
            ids: Some(p.clone()),
            class: Some(4),
        },
    )
    .unwrap();
    assert_eq!(seg.name(), "masks");
    let intensity = Image::filled(12, 8, 100.0);
    let inst = seg
        .segment(&Frame {
            intensity: &intensity,
            polar: None,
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
    let e = by_name("depth", &PluginConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no segmenter `depth`") && e.contains("available: masks"),
        "{e}"
    );
    let e = by_name("masks", &PluginConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs an id image"), "{e}");
    let seg = IdImage::new(ids(), 1).unwrap();
    let small = Image::filled(6, 4, 0.0);
    let e = seg
        .segment(&Frame {
            intensity: &small,
            polar: None,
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
