//! The README's example: pick the instance closest to the sensor, crop and clean it.
//! Run: `cargo run --release -p binpick-cloud --example closest_instance`.

use binpick_cloud::filter::{self, StatisticalOutlier, VoxelGrid};
use binpick_cloud::instance::{ClosestInstance, InstanceImage, closest_instance, crop_instance};
use binpick_cloud::{io, normals};

fn main() -> Result<(), binpick_cloud::CloudError> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../fixtures/pcl/milk_cartoon_all_small_clorox.pcd"
    );
    let scan = io::read_cloud(path)?.into_organized()?;
    // A stand-in segmenter: two boxes of the image as instances 1 and 2 (0 = background).
    let (w, h) = (scan.width(), scan.height());
    let ids: Vec<u32> = (0..w * h)
        .map(|i| match (i % w, i / w) {
            (200..=300, 150..=300) => 1,
            (400..=500, 150..=300) => 2,
            _ => 0,
        })
        .collect();
    let ids = InstanceImage::new(w, h, ids)?;
    if let Some(best) = closest_instance(&scan, &ids, &ClosestInstance::default())? {
        let (crop, _pixels) = crop_instance(&scan, &ids, best.id)?;
        let crop = filter::voxel_grid(
            &crop,
            &VoxelGrid {
                leaf: 0.003,
                min_points: 1,
            },
        )?;
        let crop = filter::statistical_outlier(&crop, &StatisticalOutlier::default())?;
        let crop = normals::estimate_normals(&crop, &normals::NormalEstimation::default())?;
        println!(
            "instance {} at z = {:.3} m: {} clean points with normals",
            best.id,
            best.mean_z.unwrap_or(f32::NAN),
            crop.len()
        );
    } else {
        println!("nothing to pick");
    }
    Ok(())
}
