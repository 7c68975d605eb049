//! Binary little-endian PLY point clouds (spec/io.md 1.5).

use super::is_valid;
use crate::camera::{Intrinsics, Projector};

/// Encodes one vertex per valid depth pixel (row-major): the pixel unprojected with `intr`
/// (scaled to W x H when given at another resolution, undistorted when it has distortion),
/// times its depth, in the camera optical frame (f64, stored as f32), coloured with the
/// pixel's `rgb8` (H * W * 3 interleaved).
///
/// # Panics
/// If `depth` does not hold `width * height` values or `rgb8` three times that (caller bugs).
pub fn encode_ply(
    width: usize,
    height: usize,
    depth: &[f32],
    intr: &Intrinsics,
    rgb8: &[u8],
) -> Vec<u8> {
    assert_eq!(depth.len(), width * height, "encode_ply: depth length");
    assert_eq!(rgb8.len(), 3 * depth.len(), "encode_ply: colour length");
    // Sizes beyond u32 cannot come from a decoded image; scaling is then skipped.
    let intr = match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => intr.scaled_to(w, h),
        _ => *intr,
    };
    let projector = Projector::new(&intr);
    let count = depth.iter().filter(|&&d| is_valid(d)).count();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment dcomplete depth point cloud\n\
         element vertex {count}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    );
    let mut out = Vec::with_capacity(header.len() + 15 * count);
    out.extend_from_slice(header.as_bytes());
    for (i, (&d, colour)) in depth.iter().zip(rgb8.chunks_exact(3)).enumerate() {
        if !is_valid(d) {
            continue;
        }
        let (u, v) = ((i % width) as f64, (i / width) as f64);
        let (xn, yn) = projector.unproject_normalised(u, v);
        let z = f64::from(d);
        for coordinate in [xn * z, yn * z, z] {
            out.extend_from_slice(&(coordinate as f32).to_le_bytes());
        }
        out.extend_from_slice(colour);
    }
    out
}
