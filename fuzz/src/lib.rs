//! Helpers shared by the fuzz targets: a scratch folder for the readers that only take a path,
//! and a byte cursor for the targets that build structured inputs from the fuzzer's bytes.

use std::path::PathBuf;
use std::sync::OnceLock;

/// Writes `bytes` to `<scratch>/<name>` (one scratch folder per process, reused) and returns
/// the path: the path-based readers (`read_depth`, `load_checkpoint`, MCAP) are the ones the
/// CLI calls, so the targets go through them rather than through private byte decoders.
pub fn scratch_file(name: &str, bytes: &[u8]) -> PathBuf {
    let path = scratch_dir().join(name);
    std::fs::write(&path, bytes).expect("scratch folder is writable");
    path
}

/// The process's scratch folder, created on first use.
pub fn scratch_dir() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        // /dev/shm keeps the per-input write off the disk where it exists.
        let base = PathBuf::from("/dev/shm");
        let base = if base.is_dir() {
            base
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("dcomplete-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("scratch folder can be created");
        dir
    })
}

/// Reads fixed-size values off the front of the fuzzer's bytes; past the end every read
/// yields zeros, so any input maps to some structured value.
pub struct Cursor<'a> {
    bytes: &'a [u8],
}

impl<'a> Cursor<'a> {
    /// A cursor over `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Cursor { bytes }
    }

    /// The next byte (0 past the end).
    pub fn u8(&mut self) -> u8 {
        let (first, rest) = self.bytes.split_first().unwrap_or((&0, &[]));
        self.bytes = rest;
        *first
    }

    /// The next little-endian u16.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    /// The next little-endian u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }

    /// Everything not read yet.
    pub fn rest(self) -> &'a [u8] {
        self.bytes
    }
}
