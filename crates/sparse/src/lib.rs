//! dcomplete-sparse: everything between the decoded image and the network, and between the
//! network and the metric depth map, as pure functions (spec/pipeline.md sections 2-4).
//!
//! - [`network_input_size`]: the network input size for an image and input size S (2.2);
//! - [`preprocess`]: the normalised 3-channel image tensor, OpenCV `INTER_CUBIC` exactly (2.3-2.4);
//! - [`SparseEncoder::encode`]: the sparse-depth channel from the used points (3);
//! - [`network_input`]: the 4-channel input (2.5);
//! - [`to_metric_depth`]: the upsampled network output to metres (4).

mod encoder;
mod output;
mod preprocess;
mod resize;
mod size;
#[cfg(test)]
mod test_support;

pub use encoder::{
    focal_length, FocalReference, SparseChannel, SparseEncoder, SparsePoint, UnknownFocalReference,
};
pub use output::to_metric_depth;
pub use preprocess::{network_input, preprocess};
pub use size::{network_input_size, PATCH_SIZE};
