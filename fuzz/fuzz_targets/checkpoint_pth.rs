//! Any checkpoint file (torch zip + pickle, legacy torch, safetensors: detected from the bytes)
//! through `load_checkpoint`, the entry point of every command.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = dcomplete_fuzz::scratch_file("model.pth", data);
    let _ = dcomplete_checkpoint::load_checkpoint(&path);
});
