//! Reading and writing clouds and meshes. Files are chosen by extension: `.pcd`, `.ply` for
//! clouds; `.obj`, `.ply`, `.stl` for meshes. Naming: one module per format (`pcd/`, split into
//! header, records and writing; `ply.rs`; `mesh.rs` for all mesh formats; `lzf.rs` for PCD's
//! compression).

mod lzf;
pub mod mesh;
pub mod pcd;
pub mod ply;

use std::path::Path;

pub use mesh::{MeshOptions, TriMesh, read_mesh};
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
    match ext_of(path).as_str() {
        "pcd" => {
            let (cloud, h) = read_pcd(path)?;
            Ok(LoadedCloud {
                cloud,
                width: h.width,
                height: h.height,
                fields: h.fields,
            })
        }
        "ply" => {
            let c = ply::read_ply_contents(path)?;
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
