//! Recordings for the Rerun viewer (feature `rerun`): what `binpick::record` writes, and its
//! errors. That the viewer's SDK reads the file back is checked by `scripts/check_recording.py`
//! (CI, and the CLI tests when `BINPICK_RERUN_PYTHON` names a Python with rerun-sdk).
#![cfg(feature = "rerun")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use binpick::cell::Cell;
use binpick::pipeline::{Frame, Pipeline, PipelineError, Trace};
use binpick::record::Recorder;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("binpick-record-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn each_pick_is_appended_under_its_own_index_and_flushed_to_the_file() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/synth/fandisk");
    let cell = Cell::load(fixtures.join("cell.toml")).unwrap();
    let pipe = Pipeline::from_cell(&cell).unwrap();
    let frame = Frame::load(fixtures.join("frames/000000")).unwrap();
    let path = tmp("two").join("out.rrd");
    let rec = Recorder::create(&path).unwrap();
    assert_eq!(rec.path(), path);
    let mut sizes = Vec::new();
    for want in 0..2 {
        let mut trace = Trace::default();
        let r = pipe.pick_traced(&frame, &mut trace).unwrap();
        assert_eq!(rec.log_pick(&pipe, &frame, &r, &trace).unwrap(), want);
        rec.flush().unwrap();
        sizes.push(std::fs::metadata(&path).unwrap().len());
    }
    // The scene alone is 4 bytes a coordinate for each of the frame's points: each pick adds at
    // least that, so both picks are in the file once flushed.
    let points = frame.finite_points().len() as u64;
    assert!(sizes[0] > 12 * points, "{sizes:?} for {points} points");
    assert!(sizes[1] - sizes[0] > 12 * points, "{sizes:?}");
    // An .rrd file starts with its magic.
    let head = std::fs::read(&path).unwrap();
    assert_eq!(&head[..3], b"RRF", "{:?}", &head[..4]);
}

#[test]
fn a_recording_that_cannot_be_created_is_an_error_naming_the_file() {
    let path = tmp("bad").join("no-such-folder/out.rrd");
    let e = Recorder::create(&path).unwrap_err();
    assert!(matches!(e, PipelineError::Recording { .. }), "{e:?}");
    assert!(e.to_string().contains("no-such-folder"), "{e}");
}
