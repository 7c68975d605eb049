//! Depth files `eval` reads (EXR, 16-bit PNG, .npy; spec/io.md 1.2) through `read_depth`.
//! The first byte picks the extension, the rest is the file.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, file)) = data.split_first() else {
        return;
    };
    let name = ["depth.exr", "depth.png", "depth.npy"][usize::from(pick % 3)];
    let path = dcomplete_fuzz::scratch_file(name, file);
    let _ = dcomplete_io::depth::read_depth(&path, None);
});
