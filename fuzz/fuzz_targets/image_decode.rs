//! Camera images (PNG/JPEG, spec/pipeline.md 1.1) through the decoder `infer` uses.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dcomplete_io::image::decode_image(data, "fuzz.img");
});
