//! A fuzzed Hugging Face `config.json` beside a valid small HF-layout checkpoint, through
//! `load_checkpoint` (which reads the config beside the weights).
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

/// The HF-layout weights, copied once into the scratch folder.
fn weights() -> &'static PathBuf {
    static WEIGHTS: OnceLock<PathBuf> = OnceLock::new();
    WEIGHTS.get_or_init(|| {
        let fixture = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fixtures/checkpoint/relative_hf/model.safetensors"
        );
        let bytes = std::fs::read(fixture).expect("HF fixture readable");
        dcomplete_fuzz::scratch_file("model.safetensors", &bytes)
    })
}

fuzz_target!(|data: &[u8]| {
    let weights = weights();
    dcomplete_fuzz::scratch_file("config.json", data);
    let _ = dcomplete_checkpoint::load_checkpoint(weights);
});
