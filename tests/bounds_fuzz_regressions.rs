//! Inputs the fuzzer (fuzz/, issue 9) found crashing, replayed through the same entry point
//! as their fuzz target: each must now be an error naming the file, never a panic. The
//! inputs live in fixtures/fuzz-regressions/<target>/ (pending/ holds findings in code not
//! yet fixed and is not replayed here).

use std::path::{Path, PathBuf};

/// The call a fuzz target makes on (input bytes, file name), its error as text.
type Entry = fn(&[u8], &str) -> Result<(), String>;

/// The fuzz targets with regression inputs, and the call each target makes.
const TARGETS: &[(&str, Entry)] = &[("image_decode", |b, n| {
    dcomplete_io::image::decode_image(b, n)
        .map(|_| ())
        .map_err(|e| e.to_string())
})];

fn inputs(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/fuzz-regressions")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn every_crash_input_is_an_error_naming_the_file() {
    for (target, call) in TARGETS {
        let files = inputs(target);
        assert!(!files.is_empty(), "no regression inputs for {target}");
        for path in files {
            let bytes = std::fs::read(&path).unwrap();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            match call(&bytes, &name) {
                Ok(()) => panic!("{target}/{name}: accepted, expected an error"),
                Err(e) => assert!(
                    e.contains(&name),
                    "{target}/{name}: error {e:?} lacks the name"
                ),
            }
        }
    }
}

/// The PNG palette check names the chunk and still lets valid palette images through.
#[test]
fn png_with_a_53_byte_palette_is_rejected_and_valid_palettes_decode() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/fuzz-regressions/image_decode/plte_53_bytes.png");
    let e = dcomplete_io::image::decode_image(&std::fs::read(path).unwrap(), "p.png")
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("p.png") && e.contains("PLTE has 53 bytes"),
        "{e}"
    );
    let palette = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/eval/images/palette.png");
    let image = dcomplete_io::image::read_image(&palette).expect("a valid palette PNG decodes");
    assert!(image.width > 0 && image.height > 0);
}
