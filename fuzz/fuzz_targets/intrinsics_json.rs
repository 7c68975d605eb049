//! `intrinsics.json` (spec/pipeline.md 1.2) through the parser `infer` and `replay` use.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // read_intrinsics rejects non-UTF-8 before parsing; the parser takes text.
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = dcomplete_io::intrinsics::parse_intrinsics(text, "fuzz.json");
    }
});
