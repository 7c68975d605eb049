//! Points CSV (spec/pipeline.md 1.3) through the parser `infer` uses.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dcomplete_io::points::parse_points_csv(data, "fuzz.csv");
});
