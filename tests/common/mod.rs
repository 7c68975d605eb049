//! Helpers shared by the CLI test binaries (each binary uses a subset).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub mod faults;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The bundled tiny random-weight model.
pub fn tiny_model() -> String {
    repo()
        .join("fixtures/tiny/model.safetensors")
        .display()
        .to_string()
}

/// Runs the dcomplete binary to completion.
pub fn dcomplete(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dcomplete"))
        .args(args)
        .output()
        .expect("run dcomplete")
}

/// The process's stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Copies a folder tree.
pub fn copy_tree(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_tree(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// The lines of OUT/frames.jsonl.
pub fn jsonl(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("frames.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Reads a single-channel f32 EXR named `Y` with the `exr` crate (independent of dcomplete's
/// reader): (width, height, values).
pub fn read_exr_y(path: &Path) -> (usize, usize, Vec<f32>) {
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .unwrap();
    let layer = &image.layer_data[0];
    assert_eq!(layer.channel_data.list.len(), 1, "one channel");
    let channel = &layer.channel_data.list[0];
    assert_eq!(channel.name, Text::from("Y"));
    let values = match &channel.sample_data {
        FlatSamples::F32(v) => v.clone(),
        other => panic!("expected f32 samples, got {other:?}"),
    };
    (layer.size.width(), layer.size.height(), values)
}
