//! dcomplete-net: the Depth Anything V2 (DINOv2 ViT + DPT) forward pass in f32, its
//! primitive ops, safetensors weight loading, configuration resolution and the parity
//! comparison against reference stages (`spec/dav2-vits-inference.md`).
//!
//! Parallel work runs in the *current* rayon pool: callers choose the thread count with
//! `pool.install(|| model.forward(..))`; the crate never builds or relies on a global pool.

mod config;
mod decoder;
mod encoder;
mod error;
mod model;
pub mod ops;
pub mod parity;
mod tensor;
mod trace;
mod weights;

/// The GEMM kernel, exposed for `benches/gemm.rs` only; not part of the supported API.
#[doc(hidden)]
pub mod bench_support {
    pub use crate::ops::gemm::{gemm_packed, pack_a, pack_b, packed_a_len, packed_b_len, MatRef};
}

pub use config::{FocalReference, HeadActivation, ModelConfig, ModelKind, PartialConfig};
pub use error::{Error, Result};
pub use model::DepthModel;
pub use tensor::Tensor;
pub use trace::PhaseTimes;
pub use weights::WeightMap;
