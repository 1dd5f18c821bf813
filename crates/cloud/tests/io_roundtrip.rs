//! PCD and PLY reading of real files, round trips through every encoding, and meshes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::io::{
    self, MeshOptions, PcdEncoding, PlyEncoding, TriMesh, mesh::encode_stl_binary, pcd,
};
use binpick_cloud::{Point, PointCloud};
use common::*;
use nalgebra::Vector3;

fn sample_cloud(n: usize) -> PointCloud {
    let mut rng = Rng(7);
    let mut c = PointCloud::from_points(random_cloud(&mut rng, n));
    c.points[3] = Point::new(f32::NAN, f32::NAN, f32::NAN);
    c.normals = Some(
        (0..n)
            .map(|i| Vector3::new(i as f32, 1.0, -0.5).normalize())
            .collect(),
    );
    c.curvature = Some((0..n).map(|i| i as f32 * 1e-3).collect());
    c.intensity = Some((0..n).map(|i| (i * 3) as f32).collect());
    c.colors = Some(
        (0..n)
            .map(|i| [i as u8, (i * 7) as u8, 255 - i as u8])
            .collect(),
    );
    c
}

fn same(a: &PointCloud, b: &PointCloud) {
    assert_eq!(a.len(), b.len());
    for (p, q) in a.points.iter().zip(&b.points) {
        for k in 0..3 {
            assert!(
                p[k] == q[k] || (p[k].is_nan() && q[k].is_nan()),
                "{p:?} vs {q:?}"
            );
        }
    }
    assert_eq!(a.normals, b.normals);
    assert_eq!(a.curvature, b.curvature);
    assert_eq!(a.intensity, b.intensity);
    assert_eq!(a.colors, b.colors);
}

#[test]
fn reads_milk_binary_compressed() {
    let (c, h) = io::read_pcd(fixture("pcl/milk.pcd")).unwrap();
    assert_eq!(c.len(), 13_704);
    assert_eq!(h.encoding, PcdEncoding::BinaryCompressed);
    assert!(c.is_dense());
    let (lo, hi) = c.bounds().unwrap();
    assert!(lo.z > 0.7 && hi.z < 0.9, "{lo:?} {hi:?}");
}

#[test]
fn reads_organized_scenes() {
    for (f, finite) in [
        ("pcl/milk_cartoon_all_small_clorox.pcd", 241_407),
        ("pcl/table_scene_mug_stereo_textured.pcd", 209_280),
    ] {
        let c = io::read_cloud(fixture(f)).unwrap();
        assert_eq!(
            (c.width, c.height, c.cloud.len()),
            (640, 480, 307_200),
            "{f}"
        );
        assert_eq!(c.cloud.finite_len(), finite, "{f}");
        assert!(c.cloud.colors.is_some());
        let o = c.into_organized().unwrap();
        assert_eq!(o.to_unorganized().0.len(), finite);
    }
}

#[test]
fn pcd_round_trips_every_encoding_with_attributes_and_organization() {
    let c = sample_cloud(600);
    for enc in [
        PcdEncoding::Ascii,
        PcdEncoding::Binary,
        PcdEncoding::BinaryCompressed,
    ] {
        let bytes = pcd::encode_pcd(&c, enc, Some((20, 30))).unwrap();
        let (d, h) = pcd::parse_pcd(&bytes, "<memory>".as_ref()).unwrap();
        assert_eq!((h.width, h.height), (20, 30));
        same(&c, &d);
    }
}

#[test]
fn ply_round_trips_every_encoding_with_organization() {
    let c = sample_cloud(600);
    let dir = std::env::temp_dir().join(format!("binpick-ply-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (i, enc) in [
        PlyEncoding::Ascii,
        PlyEncoding::BinaryLittleEndian,
        PlyEncoding::BinaryBigEndian,
    ]
    .into_iter()
    .enumerate()
    {
        let p = dir.join(format!("c{i}.ply"));
        io::write_ply(&p, &c, enc, Some((30, 20))).unwrap();
        let d = io::read_cloud(&p).unwrap();
        assert_eq!((d.width, d.height), (30, 20));
        same(&c, &d.cloud);
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn pcl_cube_ply_reads_as_mesh_and_cloud() {
    let m = io::read_mesh(fixture("pcl/cube.ply"), &MeshOptions::default()).unwrap();
    assert_eq!((m.vertices.len(), m.faces.len()), (24, 12));
    let total: f32 = (0..12).map(|f| m.face_area(f)).sum();
    assert!(
        (total - 24.0).abs() < 1e-4,
        "a 2x2x2 cube has area 24, got {total}"
    );
    assert_eq!(
        io::read_cloud(fixture("pcl/cube.ply")).unwrap().cloud.len(),
        24
    );
}

#[test]
fn obj_ply_stl_read_the_same_cube_and_scale() {
    let dir = std::env::temp_dir().join(format!("binpick-mesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let m = unit_cube();
    let mut obj = String::new();
    for p in &m.vertices {
        obj += &format!("v {} {} {}\n", p.x * 1000.0, p.y * 1000.0, p.z * 1000.0);
    }
    // one quad face, the rest triangles: tobj triangulates
    obj += "f 1 3 4 2\n";
    for f in &m.faces[2..] {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(dir.join("c.obj"), obj).unwrap();
    let scaled = TriMesh {
        vertices: m.vertices.iter().map(|p| p * 1000.0).collect(),
        faces: m.faces.clone(),
    };
    std::fs::write(dir.join("c.stl"), encode_stl_binary(&scaled)).unwrap();
    let mut ascii = String::from("solid cube\n");
    for f in 0..scaled.faces.len() {
        ascii += " facet normal 0 0 0\n  outer loop\n";
        for k in 0..3 {
            let p = scaled.vertices[scaled.faces[f][k] as usize];
            ascii += &format!("   vertex {} {} {}\n", p.x, p.y, p.z);
        }
        ascii += "  endloop\n endfacet\n";
    }
    ascii += "endsolid cube\n";
    std::fs::write(dir.join("a.stl"), ascii).unwrap();
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        m.faces.len()
    );
    for p in &scaled.vertices {
        ply += &format!("{} {} {}\n", p.x, p.y, p.z);
    }
    for f in &m.faces {
        ply += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    std::fs::write(dir.join("c.ply"), ply).unwrap();
    for name in ["c.obj", "c.stl", "a.stl", "c.ply"] {
        let r = io::read_mesh(dir.join(name), &MeshOptions::millimetres()).unwrap();
        assert_eq!(r.faces.len(), 12, "{name}");
        let area: f32 = (0..r.faces.len()).map(|f| r.face_area(f)).sum();
        assert!((area - 6.0).abs() < 1e-4, "{name}: area {area}");
        let (lo, hi) = r.bounds().unwrap();
        assert!(
            lo.coords.norm() < 1e-6 && (hi.coords - Vector3::repeat(1.0)).norm() < 1e-5,
            "{name}"
        );
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn write_cloud_encoded_names_every_encoding_and_refuses_what_a_format_lacks() {
    let c = sample_cloud(50);
    let dir = std::env::temp_dir().join(format!("binpick-enc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["ascii", "binary", "binary_compressed", "binary-compressed"] {
        let enc: io::Encoding = name.parse().unwrap();
        let p = dir.join(format!("c_{name}.pcd"));
        io::write_cloud_encoded(&p, &c, Some((5, 10)), enc).unwrap();
        let back = io::read_cloud(&p).unwrap();
        assert_eq!(back.organization(), Some((5, 10)), "{name}");
        same(&c, &back.cloud);
    }
    for name in ["ascii", "binary", "binary_big_endian"] {
        let p = dir.join(format!("c_{name}.ply"));
        io::write_cloud_encoded(&p, &c, None, name.parse().unwrap()).unwrap();
        same(&c, &io::read_cloud(&p).unwrap().cloud);
    }
    let e = io::write_cloud_encoded(dir.join("x.pcd"), &c, None, io::Encoding::BinaryBigEndian)
        .unwrap_err();
    assert!(e.to_string().contains("PCD has no big-endian"), "{e}");
    let e = io::write_cloud_encoded(dir.join("x.ply"), &c, None, io::Encoding::BinaryCompressed)
        .unwrap_err();
    assert!(e.to_string().contains("PLY has no compressed"), "{e}");
    let e = "zip".parse::<io::Encoding>().unwrap_err();
    assert!(e.to_string().contains("encoding"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn read_or_sample_samples_meshes_and_reads_clouds() {
    use binpick_cloud::sample::read_or_sample;
    let mesh = read_or_sample(&fixture("meshes/fandisk.obj"), 0.02, 3000).unwrap();
    assert_eq!(mesh.len(), 3000);
    assert!(mesh.normals.is_some(), "mesh samples carry face normals");
    // Seeded: the same points twice.
    assert_eq!(
        mesh,
        read_or_sample(&fixture("meshes/fandisk.obj"), 0.02, 3000).unwrap()
    );
    // A cloud file is read as it is, unscaled, whatever the count asked.
    let bun = read_or_sample(&fixture("pcl/bun0.pcd"), 0.5, 10).unwrap();
    assert_eq!(bun, io::read_cloud(fixture("pcl/bun0.pcd")).unwrap().cloud);
    assert!(read_or_sample(&fixture("nope.obj"), 1.0, 10).is_err());
}

#[test]
fn mesh_vertex_colours_from_ply_and_obj_and_none_without_them() {
    use binpick_cloud::io::{MeshOptions, parse_mesh_with_colors};
    let ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
               property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
               element face 1\nproperty list uchar int vertex_indices\nend_header\n\
               0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n3 0 1 2\n";
    let (m, c) = parse_mesh_with_colors(
        ply.as_bytes(),
        std::path::Path::new("t.ply"),
        &MeshOptions::default(),
    )
    .unwrap();
    assert_eq!(m.faces.len(), 1);
    assert_eq!(c, Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255]]));
    // OBJ's `v x y z r g b` (0..1).
    let obj = "v 0 0 0 1 0 0\nv 1 0 0 0 0.5 0\nv 0 1 0 0 0 1\nf 1 2 3\n";
    let (_, c) = parse_mesh_with_colors(
        obj.as_bytes(),
        std::path::Path::new("t.obj"),
        &MeshOptions::default(),
    )
    .unwrap();
    assert_eq!(c, Some(vec![[255, 0, 0], [0, 128, 0], [0, 0, 255]]));
    // No colours: none (not white).
    let (_, c) = parse_mesh_with_colors(
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        std::path::Path::new("t.obj"),
        &MeshOptions::default(),
    )
    .unwrap();
    assert_eq!(c, None);
}

#[test]
fn obj_texture_coordinates_line_up_with_the_faces_read() {
    let dir = std::env::temp_dir().join(format!("binpick-objtex-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("m")).unwrap();
    // A quad (two triangles, negative indices) of the textured material, then a triangle of
    // another material and one without coordinates.
    let obj = dir.join("part.obj");
    let text = "mtllib m/part.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\n\
                vt 0 1\nusemtl wood\nf -4/-4 -3/-3 -2/-2 -1/-1\nusemtl steel\nf 1/1 2/2 3/3\n\
                usemtl wood\nf 1 3 4\n";
    std::fs::write(&obj, text).unwrap();
    std::fs::write(
        dir.join("m/part.mtl"),
        "newmtl steel\nKd 0.5 0.5 0.5\nnewmtl wood\nmap_Kd wood.jpg\n",
    )
    .unwrap();
    let opts = MeshOptions { scale: 0.01 };
    let mesh = io::read_mesh(&obj, &opts).unwrap();
    let t = io::read_obj_texture(&obj, &opts, &mesh)
        .unwrap()
        .expect("a texture");
    assert_eq!(t.image, dir.join("m/wood.jpg"));
    assert_eq!(t.face_uvs.len(), mesh.faces.len());
    assert_eq!(mesh.faces.len(), 4);
    // Each textured corner's (u, v) is its position's (x, y) here.
    for (f, uv) in mesh.faces.iter().zip(&t.face_uvs).take(2) {
        let uv = uv.expect("the quad is textured");
        for k in 0..3 {
            let p = mesh.vertices[f[k] as usize];
            assert_eq!([p.x / 0.01, p.y / 0.01], uv[k], "face {f:?}");
        }
    }
    assert_eq!(t.face_uvs[2], None, "another material");
    assert_eq!(t.face_uvs[3], None, "no coordinates");
    // Without the MTL, or against another mesh, there is no texture (the shape is still read).
    let other = io::read_mesh(&obj, &MeshOptions { scale: 0.02 }).unwrap();
    assert_eq!(io::read_obj_texture(&obj, &opts, &other).unwrap(), None);
    std::fs::remove_file(dir.join("m/part.mtl")).unwrap();
    assert_eq!(io::read_obj_texture(&obj, &opts, &mesh).unwrap(), None);
    let _ = std::fs::remove_dir_all(&dir);
}
