//! Read Depth Anything V2 checkpoints as users have them: PyTorch `.pth` archives (through a
//! pickle reader that never executes code), the Hugging Face transformers layout and
//! dcomplete's own safetensors; convert them to dcomplete's layout and metadata
//! ([`convert()`]); describe them ([`inspect()`]); download them once into a cache
//! ([`fetch`]). [`load_checkpoint`] and [`load_model`] are the entry points for every command.

#![warn(missing_docs)]

mod convert;
mod error;
pub mod fetch;
mod hf;
mod inspect;
mod load;
mod pickle;
mod pth;
mod raw;
mod safetensors_file;

pub use convert::{convert, ConvertSummary};
pub use error::Error;
pub use fetch::FetchOptions;
pub use hf::Layout;
pub use inspect::{inspect, InspectReport, ResolvedConfig};
pub use load::{load_checkpoint, load_model, FileFormat, LoadedCheckpoint, ModelSource};
pub use raw::{DType, RawTensor, RawWeights};
