//! Safetensors header and tensor table through the loader of dcomplete-net.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = dcomplete_net::WeightMap::from_safetensors_bytes(data, "fuzz.safetensors");
});
