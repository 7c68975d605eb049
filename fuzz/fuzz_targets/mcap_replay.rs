//! MCAP logs (spec/io.md 2.1, 3): the container through `McapLog` (every topic's messages)
//! and the whole replay front end through `McapReplay` (topic selection, tf, camera_info,
//! pairing, every frame), the calls `dcomplete replay` makes. The first byte sets
//! `--skip-bad`, the rest is the file.
#![no_main]

use dcomplete_io::mcap::{McapLog, McapReplay, ReplayOptions};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, file)) = data.split_first() else {
        return;
    };
    let path = dcomplete_fuzz::scratch_file("log.mcap", file);
    if let Ok(log) = McapLog::open(&path) {
        for topic in log.topics() {
            let _ = log.messages(&topic.topic);
        }
    }
    let opts = ReplayOptions {
        skip_bad: pick & 1 == 1,
        ..ReplayOptions::default()
    };
    if let Ok(replay) = McapReplay::open(&path, opts) {
        // Every frame, also after an error: each one is decoded independently.
        replay.frames().for_each(drop);
    }
});
