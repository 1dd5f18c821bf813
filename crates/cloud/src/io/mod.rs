//! Reading and writing clouds and meshes. Files are chosen by extension: `.pcd`, `.ply` for
//! clouds; `.obj`, `.ply`, `.stl` for meshes. Naming: one module per format (`pcd/`, split into
//! header, records and writing; `ply.rs`; `mesh.rs` for all mesh formats; `obj_texture.rs` for
//! an OBJ's texture coordinates and `map_Kd`; `lzf.rs` for PCD's compression).

mod lzf;
pub mod mesh;
pub mod obj_texture;
pub mod pcd;
pub mod ply;

use std::path::Path;

pub use mesh::{
    MeshOptions, TriMesh, VertexColors, parse_mesh, parse_mesh_with_colors, read_mesh,
    read_mesh_with_colors,
};
pub use obj_texture::{ObjTexture, parse_obj_texture, read_mesh_textured, read_obj_texture};
pub use pcd::{PcdEncoding, PcdHeader, read_pcd, write_pcd};
pub use ply::{PlyEncoding, write_ply};

use crate::cloud::{OrganizedCloud, PointCloud};
use crate::error::{CloudError, Result};

/// A cloud as read from a file, with its grid size and field names.
#[derive(Debug, Clone)]
pub struct LoadedCloud {
    /// The points, row-major for an organized cloud, NaN points kept.
    pub cloud: PointCloud,
    /// Columns (the point count for an unorganized cloud).
    pub width: usize,
    /// Rows (1 for an unorganized cloud).
    pub height: usize,
    /// Field names as the file spells them.
    pub fields: Vec<String>,
}

impl LoadedCloud {
    /// `true` when the file is organized (`height > 1`).
    pub fn is_organized(&self) -> bool {
        self.height > 1
    }

    /// The organized view (fails for an unorganized file only if its size is inconsistent).
    pub fn into_organized(self) -> Result<OrganizedCloud> {
        OrganizedCloud::new(self.width, self.height, self.cloud)
    }

    /// `(width, height)` when organized, for writing the cloud back.
    pub fn organization(&self) -> Option<(usize, usize)> {
        self.is_organized().then_some((self.width, self.height))
    }
}

fn ext_of(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default()
}

/// Reads a `.pcd` or `.ply` cloud.
pub fn read_cloud(path: impl AsRef<Path>) -> Result<LoadedCloud> {
    let path = path.as_ref();
    if !matches!(ext_of(path).as_str(), "pcd" | "ply") {
        return Err(CloudError::UnsupportedFormat {
            path: path.into(),
            what: "point cloud",
            expected: ".pcd or .ply",
        });
    }
    let bytes = std::fs::read(path).map_err(|e| CloudError::io(path, e))?;
    parse_cloud(&bytes, path)
}

/// [`read_cloud`] on bytes in memory: `path` names the format (by extension) and the errors.
pub fn parse_cloud(bytes: &[u8], path: &Path) -> Result<LoadedCloud> {
    match ext_of(path).as_str() {
        "pcd" => {
            let (cloud, h) = pcd::parse_pcd(bytes, path)?;
            Ok(LoadedCloud {
                cloud,
                width: h.width,
                height: h.height,
                fields: h.fields,
            })
        }
        "ply" => {
            let c = ply::ply_contents(bytes, path)?;
            let (width, height) = c.organized.unwrap_or((c.cloud.len(), 1));
            Ok(LoadedCloud {
                cloud: c.cloud,
                width,
                height,
                fields: c.fields,
            })
        }
        _ => Err(CloudError::UnsupportedFormat {
            path: path.into(),
            what: "point cloud",
            expected: ".pcd or .ply",
        }),
    }
}

/// A cloud file's encoding, whichever the format (`.pcd` or `.ply`) the extension names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Encoding {
    /// Text.
    Ascii,
    /// Binary: PCD `binary`, PLY `binary_little_endian`.
    #[default]
    Binary,
    /// PCD's LZF-compressed `binary_compressed` (PCD only).
    BinaryCompressed,
    /// PLY's `binary_big_endian` (PLY only).
    BinaryBigEndian,
}

impl std::str::FromStr for Encoding {
    type Err = CloudError;

    /// `ascii`, `binary`, `binary_compressed` or `binary_big_endian` (`-` for `_` also).
    fn from_str(s: &str) -> Result<Encoding> {
        match s.replace('-', "_").as_str() {
            "ascii" => Ok(Encoding::Ascii),
            "binary" => Ok(Encoding::Binary),
            "binary_compressed" => Ok(Encoding::BinaryCompressed),
            "binary_big_endian" => Ok(Encoding::BinaryBigEndian),
            _ => Err(CloudError::param(
                "encoding",
                s,
                "expected ascii, binary, binary_compressed (PCD) or binary_big_endian (PLY)",
            )),
        }
    }
}

/// Writes a cloud by extension in `encoding`: an encoding the format lacks (big-endian PCD,
/// compressed PLY) is an error naming the file.
pub fn write_cloud_encoded(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    organized: Option<(usize, usize)>,
    encoding: Encoding,
) -> Result<()> {
    let path = path.as_ref();
    let lacks = |format: &str, what: &str| {
        CloudError::param(
            "encoding",
            format!("{encoding:?} for {}", path.display()),
            format!("{format} has no {what} encoding"),
        )
    };
    match (ext_of(path).as_str(), encoding) {
        ("pcd", Encoding::BinaryBigEndian) => Err(lacks("PCD", "big-endian")),
        ("pcd", e) => write_pcd(
            path,
            cloud,
            match e {
                Encoding::Ascii => PcdEncoding::Ascii,
                Encoding::BinaryCompressed => PcdEncoding::BinaryCompressed,
                _ => PcdEncoding::Binary,
            },
            organized,
        ),
        ("ply", Encoding::BinaryCompressed) => Err(lacks("PLY", "compressed")),
        ("ply", e) => write_ply(
            path,
            cloud,
            match e {
                Encoding::Ascii => PlyEncoding::Ascii,
                Encoding::BinaryBigEndian => PlyEncoding::BinaryBigEndian,
                _ => PlyEncoding::BinaryLittleEndian,
            },
            organized,
        ),
        _ => write_cloud(path, cloud, organized),
    }
}

/// Writes a cloud by extension: `.pcd` as `binary` (use [`write_pcd`] for another encoding),
/// `.ply` as binary little endian. `organized` keeps width and height.
pub fn write_cloud(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    organized: Option<(usize, usize)>,
) -> Result<()> {
    let path = path.as_ref();
    match ext_of(path).as_str() {
        "pcd" => write_pcd(path, cloud, PcdEncoding::Binary, organized),
        "ply" => write_ply(path, cloud, PlyEncoding::BinaryLittleEndian, organized),
        _ => Err(CloudError::UnsupportedFormat {
            path: path.into(),
            what: "point cloud",
            expected: ".pcd or .ply",
        }),
    }
}
