//! Inputs the cargo-fuzz targets (fuzz/) found to crash, each now an error or a correct read.
//! The files are in fixtures/fuzz/, as the fuzzer wrote them.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use binpick_cloud::io::{MeshOptions, parse_mesh, read_mesh};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/fuzz")
        .join(name)
}

#[test]
fn regression_obj_relative_texcoord_index_overflow() {
    // `f 4 6/-6/ 4 3` with two `vt` lines: tobj 4.0.5 turned the relative index into a huge one
    // and multiplied it unchecked (an overflow panic, or an out-of-bounds index in release).
    // Texture coordinates are not read any more, so the positions and faces read as they are.
    let p = fixture("obj_relative_texcoord_index_overflow.obj");
    let r = read_mesh(&p, &MeshOptions::default());
    match r {
        Ok(m) => {
            let n = m.vertices.len();
            assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
        }
        Err(e) => assert!(e.to_string().contains("obj_relative"), "{e}"),
    }
    // The same faces without the texture coordinates read the same.
    let text = std::fs::read_to_string(&p).unwrap();
    let plain: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("vt") && !l.trim_start().starts_with("vn"))
        .map(|l| format!("{l}\n"))
        .collect();
    let a = parse_mesh(
        plain.as_bytes(),
        Path::new("plain.obj"),
        &MeshOptions::default(),
    );
    assert_eq!(
        a.as_ref().map(|m| (m.vertices.len(), m.faces.len())).ok(),
        read_mesh(&p, &MeshOptions::default())
            .map(|m| (m.vertices.len(), m.faces.len()))
            .ok()
    );
}

#[test]
fn regression_obj_normal_index_overflow_behind_vertical_tab() {
    // The same overflow through `vn`, on a line that starts with vertical tabs: the first
    // filter trimmed ASCII whitespace only, tobj splits on Unicode whitespace.
    let p = fixture("obj_normal_index_overflow_behind_vertical_tab.obj");
    if let Ok(m) = read_mesh(&p, &MeshOptions::default()) {
        let n = m.vertices.len();
        assert!(m.faces.iter().flatten().all(|&i| (i as usize) < n));
    }
    let tabbed = "v 0 0 0\nv 1 0 0\nv 0 1 0\n\u{b}vn 0 0 1\nf 1//-9 2//-9 3//-9\n";
    let m = parse_mesh(
        tabbed.as_bytes(),
        Path::new("t.obj"),
        &MeshOptions::default(),
    )
    .unwrap();
    assert_eq!(m.faces.len(), 1);
}

#[test]
fn a_cube_with_texcoords_and_normals_reads_its_positions_and_faces() {
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n\
               f 1/1/1 2/2/1 3/3/1\nf 1/-3/-1 3/-1/-1 4//1\n";
    let m = parse_mesh(
        obj.as_bytes(),
        Path::new("quad.obj"),
        &MeshOptions::default(),
    )
    .unwrap();
    assert_eq!(m.faces.len(), 2);
    let area: f32 = (0..m.faces.len()).map(|f| m.face_area(f)).sum();
    assert!((area - 1.0).abs() < 1e-6, "{area}");
}
