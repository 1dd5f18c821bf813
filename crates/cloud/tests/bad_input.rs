//! Bad input gets a typed error with a useful message, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use binpick_cloud::filter::*;
use binpick_cloud::io::{self, MeshOptions, pcd::parse_pcd};
use binpick_cloud::normals::{Neighbourhood, NormalEstimation, estimate_normals};
use binpick_cloud::sample::{sample_poisson_disk, sample_uniform};
use binpick_cloud::{CloudError, Point, PointCloud, io::TriMesh};
use common::*;

fn parse(s: &[u8]) -> Result<PointCloud, CloudError> {
    parse_pcd(s, "t.pcd".as_ref()).map(|r| r.0)
}

const HDR: &str =
    "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\n";

#[test]
fn truncated_ascii_names_the_count() {
    let e = parse(format!("{HDR}DATA ascii\n1 2 3\n4 5 6\n").as_bytes()).unwrap_err();
    assert!(
        e.to_string().contains("truncated") && e.to_string().contains("t.pcd"),
        "{e}"
    );
}

#[test]
fn truncated_binary_and_compressed() {
    let mut b = format!("{HDR}DATA binary\n").into_bytes();
    b.extend_from_slice(&[0u8; 30]);
    assert!(parse(&b).unwrap_err().to_string().contains("truncated"));
    let real = std::fs::read(fixture("pcl/milk.pcd")).unwrap();
    // Cuts inside the header, the size words and the LZF stream.
    for cut in [real.len() / 2, 300, 200, 120] {
        match parse(&real[..cut]) {
            Err(CloudError::Format { .. }) => {}
            Err(e) => panic!("cut {cut}: wrong error {e}"),
            Ok(c) => panic!("cut {cut}: parsed {} points", c.len()),
        }
    }
}

#[test]
fn lying_headers() {
    let lie = HDR.replace("POINTS 3", "POINTS 4");
    assert!(
        parse(format!("{lie}DATA ascii\n1 2 3\n").as_bytes())
            .unwrap_err()
            .to_string()
            .contains("POINTS 4")
    );
    let bad_type = HDR.replace("TYPE F F F", "TYPE F X F");
    assert!(
        parse(format!("{bad_type}DATA ascii\n").as_bytes())
            .unwrap_err()
            .to_string()
            .contains("TYPE")
    );
    let bad_size = HDR.replace("SIZE 4 4 4", "SIZE 4 3 4");
    assert!(parse(format!("{bad_size}DATA ascii\n").as_bytes()).is_err());
    let no_z = HDR.replace("FIELDS x y z", "FIELDS x y w");
    assert!(
        parse(format!("{no_z}DATA ascii\n").as_bytes())
            .unwrap_err()
            .to_string()
            .contains("`z`")
    );
    let few = HDR.replace("SIZE 4 4 4", "SIZE 4 4");
    assert!(parse(format!("{few}DATA ascii\n").as_bytes()).is_err());
    assert!(parse(b"not a pcd file at all").is_err());
    assert!(parse(format!("{HDR}DATA foo\n").as_bytes()).is_err());
    // compressed: declared uncompressed size that does not match the header
    let mut b = format!("{HDR}DATA binary_compressed\n").into_bytes();
    b.extend_from_slice(&8u32.to_le_bytes());
    b.extend_from_slice(&999u32.to_le_bytes());
    b.extend_from_slice(&[0u8; 8]);
    assert!(
        parse(&b)
            .unwrap_err()
            .to_string()
            .contains("uncompressed size")
    );
    // compressed: 8 bytes cannot expand to the 12 MB a lying header declares
    let lie = HDR
        .replace("WIDTH 3", "WIDTH 1000000")
        .replace("POINTS 3", "POINTS 1000000");
    let mut b = format!("{lie}DATA binary_compressed\n").into_bytes();
    b.extend_from_slice(&8u32.to_le_bytes());
    b.extend_from_slice(&12_000_000u32.to_le_bytes());
    b.extend_from_slice(&[0u8; 8]);
    assert!(parse(&b).unwrap_err().to_string().contains("cannot expand"));
}

#[test]
fn ascii_bad_token_names_the_line() {
    let e = parse(format!("{HDR}DATA ascii\n1 2 3\n4 x 6\n7 8 9\n").as_bytes()).unwrap_err();
    let s = e.to_string();
    // 8 header lines + DATA: data line 1 is file line 10, the bad one line 11.
    assert!(s.contains("line 11") && s.contains("`x`"), "{s}");
}

#[test]
fn unknown_fields_are_read_past() {
    let h = "FIELDS x label y z\nSIZE 4 2 4 4\nTYPE F U F F\nCOUNT 1 2 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 7 7 2 3\n4 8 8 5 6\n";
    let c = parse(h.as_bytes()).unwrap();
    assert_eq!(c.points[1], Point::new(4.0, 5.0, 6.0));
}

#[test]
fn missing_files_and_unknown_extensions() {
    let e = io::read_cloud("/nonexistent/x.pcd").unwrap_err();
    assert!(matches!(e, CloudError::Io { .. }) && e.to_string().contains("/nonexistent/x.pcd"));
    assert!(matches!(
        io::read_cloud("x.xyz").unwrap_err(),
        CloudError::UnsupportedFormat { .. }
    ));
    assert!(io::read_mesh("/nonexistent/m.obj", &MeshOptions::default()).is_err());
    assert!(io::read_mesh("/nonexistent/m.stl", &MeshOptions::default()).is_err());
    assert!(io::read_mesh(fixture("pcl/cube.ply"), &MeshOptions { scale: 0.0 }).is_err());
}

#[test]
fn truncated_ply_is_an_error() {
    let real = std::fs::read(fixture("pcl/cube.ply")).unwrap();
    let dir = std::env::temp_dir().join(format!("binpick-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for cut in [real.len() - 3, 250, 40] {
        let p = dir.join(format!("t{cut}.ply"));
        std::fs::write(&p, &real[..cut]).unwrap();
        assert!(io::read_cloud(&p).is_err(), "cut at {cut}");
        assert!(
            io::read_mesh(&p, &MeshOptions::default()).is_err(),
            "cut at {cut}"
        );
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn meshes_with_bad_indices_or_only_degenerate_faces() {
    let dir = std::env::temp_dir().join(format!("binpick-badmesh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("bad.obj");
    std::fs::write(&p, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    assert!(io::read_mesh(&p, &MeshOptions::default()).is_err());
    let p = dir.join("bad.ply");
    std::fs::write(&p, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").unwrap();
    let e = io::read_mesh(&p, &MeshOptions::default()).unwrap_err();
    assert!(e.to_string().contains("vertex 7"), "{e}");
    let p = dir.join("bad.stl");
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&5u32.to_le_bytes());
    b.extend_from_slice(&[0u8; 60]);
    std::fs::write(&p, b).unwrap();
    assert!(
        io::read_mesh(&p, &MeshOptions::default())
            .unwrap_err()
            .to_string()
            .contains("truncated")
    );
    std::fs::remove_dir_all(dir).ok();
    let flat = TriMesh {
        vertices: vec![
            Point::origin(),
            Point::new(1.0, 0.0, 0.0),
            Point::new(2.0, 0.0, 0.0),
        ],
        faces: vec![[0, 1, 2]],
    };
    assert!(
        sample_uniform(&flat, 100, 1)
            .unwrap_err()
            .to_string()
            .contains("degenerate")
    );
    let ok = TriMesh {
        vertices: vec![
            Point::origin(),
            Point::new(1.0, 0.0, 0.0),
            Point::new(0.0, 1.0, 0.0),
        ],
        faces: vec![[0, 1, 2]],
    };
    assert!(sample_uniform(&ok, 0, 1).is_err());
    assert!(sample_poisson_disk(&ok, 10, 1, 1).is_err());
}

#[test]
fn absurd_filter_parameters() {
    let c = load("pcl/bun0.pcd");
    for leaf in [0.0, -0.01, f32::NAN, f32::INFINITY] {
        assert!(
            matches!(
                voxel_grid(
                    &c,
                    &VoxelGrid {
                        leaf,
                        min_points: 1
                    }
                ),
                Err(CloudError::InvalidParameter { .. })
            ),
            "leaf {leaf}"
        );
    }
    assert!(
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.01,
                min_points: 0
            }
        )
        .is_err()
    );
    assert!(
        statistical_outlier(
            &c,
            &StatisticalOutlier {
                k: 0,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        statistical_outlier(
            &c,
            &StatisticalOutlier {
                std_mul: f32::NAN,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        radius_outlier(
            &c,
            &RadiusOutlier {
                radius: -1.0,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        passthrough(
            &c,
            &PassThrough {
                min: 1.0,
                max: 0.0,
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        passthrough(
            &c,
            &PassThrough {
                min: f32::NAN,
                ..Default::default()
            }
        )
        .is_err()
    );
    for nb in [
        Neighbourhood::Knn(2),
        Neighbourhood::Radius(0.0),
        Neighbourhood::Radius(f32::NAN),
    ] {
        assert!(
            estimate_normals(
                &c,
                &NormalEstimation {
                    neighbourhood: nb,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}

#[test]
fn empty_and_all_nan_clouds() {
    let empty = PointCloud::default();
    let nan = PointCloud::from_points(vec![
        Point::new(f32::NAN, 0.0, 0.0),
        Point::new(0.0, f32::INFINITY, 0.0),
    ]);
    for c in [&empty, &nan] {
        assert!(matches!(
            voxel_grid(c, &VoxelGrid::default()),
            Err(CloudError::EmptyCloud { .. })
        ));
        assert!(matches!(
            statistical_outlier(c, &StatisticalOutlier::default()),
            Err(CloudError::EmptyCloud { .. })
        ));
        assert!(matches!(
            radius_outlier(c, &RadiusOutlier::default()),
            Err(CloudError::EmptyCloud { .. })
        ));
        assert!(matches!(
            passthrough(c, &PassThrough::default()),
            Err(CloudError::EmptyCloud { .. })
        ));
        assert!(matches!(
            estimate_normals(c, &NormalEstimation::default()),
            Err(CloudError::EmptyCloud { .. })
        ));
    }
    let one = PointCloud::from_points(vec![Point::origin()]);
    assert!(matches!(
        statistical_outlier(&one, &StatisticalOutlier::default()),
        Err(CloudError::TooFewPoints { .. })
    ));
}

#[test]
fn nan_and_inf_points_never_reach_an_output() {
    let mut c = load("pcl/bun0.pcd");
    for i in (0..c.len()).step_by(7) {
        c.points[i] = Point::new(f32::NAN, 0.0, f32::INFINITY);
    }
    c.points[1].y = f32::NEG_INFINITY;
    let finite = c.finite_len();
    let outs = [
        voxel_grid(
            &c,
            &VoxelGrid {
                leaf: 0.01,
                min_points: 1,
            },
        )
        .unwrap(),
        statistical_outlier(&c, &StatisticalOutlier::default()).unwrap(),
        statistical_outlier(
            &c,
            &StatisticalOutlier {
                negative: true,
                ..Default::default()
            },
        )
        .unwrap(),
        radius_outlier(
            &c,
            &RadiusOutlier {
                radius: 0.02,
                min_neighbors: 3,
                negative: true,
            },
        )
        .unwrap(),
        passthrough(
            &c,
            &PassThrough {
                negative: true,
                min: 0.0,
                max: 0.0,
                ..Default::default()
            },
        )
        .unwrap(),
        estimate_normals(&c, &NormalEstimation::default()).unwrap(),
    ];
    for o in &outs {
        assert!(o.is_dense());
        assert!(o.len() <= finite);
    }
    assert_eq!(outs[4].len(), finite);
}
