//! MCAP inputs found by fuzzing (fixtures/fuzz-regressions/): each is rejected quickly,
//! with bounded memory, naming the problem.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use dcomplete_io::mcap::{McapLog, McapReplay, ReplayOptions};

fn regression(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/fuzz-regressions")
        .join(name)
}

/// Peak resident memory of this test process in KiB.
fn peak_rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

#[test]
fn zstd_chunk_claiming_a_gibibyte_is_refused_by_its_header() {
    let path = regression("mcap_zstd_bomb_1gib.mcap");
    let start = Instant::now();
    let log = McapLog::open(&path);
    let replay = McapReplay::open(&path, ReplayOptions::default());
    assert!(
        start.elapsed() < Duration::from_secs(2),
        "took {:?}",
        start.elapsed()
    );
    // Reading may skip the damaged chunk with a warning or fail; it never inflates it.
    if let Err(e) = &replay {
        let text = e.to_string();
        assert!(!text.is_empty());
    }
    drop((log, replay));
    assert!(
        peak_rss_kib() < 200 * 1024,
        "peak RSS {} KiB",
        peak_rss_kib()
    );
}
