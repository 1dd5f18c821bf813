//! The frame folder and the data set folder have one definition (`synth::layout`): what
//! `write_dataset` writes is what `Frame::load` and the cell reader read.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use binpick::cell::Cell;
use binpick::pipeline::{Frame, Pipeline};
use binpick::synth::dataset::write_dataset;
use binpick::synth::generate::{Preset, SynthConfig};
use binpick::synth::layout::{DatasetFiles, POLAR_ANGLES};

#[test]
fn a_written_data_set_reads_back_through_its_layout() {
    let root = std::env::temp_dir().join(format!("binpick-layout-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let mut cfg = SynthConfig::new(Preset::Procedural, vec![]).unwrap();
    cfg.width = 160;
    cfg.height = 120;
    cfg.objects = 3;
    write_dataset(&root, &cfg, 2, &mut |_, _| {}).unwrap();
    let set = DatasetFiles::new(&root);
    for p in [set.coco(), set.cell(), set.models()] {
        assert!(p.exists(), "{}", p.display());
    }
    for k in 0..2 {
        let files = set.frame(k);
        let mut all = vec![
            files.intensity(),
            files.raw(),
            files.cloud(),
            files.instances(),
            files.normals(),
            files.truth(),
        ];
        all.extend(POLAR_ANGLES.map(|a| files.polar(a)));
        for p in &all {
            assert!(p.exists(), "{}", p.display());
        }
        let f = Frame::load(&files).unwrap();
        assert_eq!((f.cloud.width(), f.cloud.height()), (160, 120));
        assert_eq!((f.intensity.width, f.intensity.height), (160, 120));
        assert!(f.polar.is_some() && f.ids.as_deref() == Some(files.instances().as_path()));
    }
    // The written cell reads back with the default pipeline, and a pipeline builds from it.
    let cell = Cell::load(set.cell()).unwrap();
    assert_eq!(cell.pipeline, Default::default());
    assert_eq!(
        cell.grasp.file.camera.map(|c| (c.width, c.height)),
        Some((160, 120))
    );
    assert!(Pipeline::from_cell(&cell).is_ok());
    let _ = std::fs::remove_dir_all(&root);
}
