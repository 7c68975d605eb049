//! Allocation bounds (issue 9): crafted files whose headers claim huge sizes are rejected
//! within milliseconds, with an error naming the file and the field, and without allocating
//! what they claim. A counting global allocator measures the peak heap of each case; the
//! cases run one at a time (a lock) so that the peak is theirs.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use dcomplete_io::ros::{decode_point_cloud2, Wire};

/// Counts live heap bytes and their high-water mark.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout);
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Heap a rejected file may use above what was live before (the file's own bytes included).
const HEAP_BUDGET: usize = 8 << 20;
/// Time a rejection may take (generous for a loaded CI machine).
const TIME_BUDGET: Duration = Duration::from_millis(500);

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Runs `f`, asserting it stays within [`HEAP_BUDGET`] and [`TIME_BUDGET`]; returns its value.
fn bounded<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let _serial = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let start = Instant::now();
    let out = f();
    let elapsed = start.elapsed();
    let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
    assert!(
        peak <= HEAP_BUDGET,
        "{what}: peak heap {peak} bytes above the {HEAP_BUDGET} budget"
    );
    assert!(elapsed <= TIME_BUDGET, "{what}: took {elapsed:?}");
    out
}

/// The measurement itself: an allocation over the budget inside [`bounded`] is caught.
#[test]
#[should_panic(expected = "peak heap")]
fn the_heap_budget_catches_a_large_allocation() {
    bounded("self-check", || {
        std::hint::black_box(vec![1u8; 2 * HEAP_BUDGET]).len()
    });
}

/// Asserts `message` names every one of `parts` (file, field, reason).
fn assert_names(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(
            message.contains(part),
            "error {message:?} does not name {part:?}"
        );
    }
}

/// Writes `bytes` as `name` in a fresh folder (kept alive by the returned guard).
fn crafted_file(name: &str, bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    (dir, path)
}

/// Safetensors file: 8-byte little-endian header length, then the JSON header, then data.
fn safetensors_bytes(header_len: u64, header: &str, data: &[u8]) -> Vec<u8> {
    let mut b = header_len.to_le_bytes().to_vec();
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(data);
    b
}

fn safetensors_error(bytes: &[u8]) -> String {
    bounded("safetensors", || {
        dcomplete_net::WeightMap::from_safetensors_bytes(bytes, "crafted.safetensors")
            .map(|_| ())
            .expect_err("crafted safetensors must be rejected")
            .to_string()
    })
}

#[test]
fn safetensors_header_length_of_a_terabyte() {
    let e = safetensors_error(&safetensors_bytes(1 << 40, "{}", &[]));
    assert_names(&e, &["crafted.safetensors", "header"]);
}

#[test]
fn safetensors_shape_of_10_to_the_12_elements() {
    let header = r#"{"w":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,16]}}"#;
    let e = safetensors_error(&safetensors_bytes(header.len() as u64, header, &[0; 16]));
    assert_names(&e, &["crafted.safetensors", "`w`", "shape", "data_offsets"]);
}

#[test]
fn safetensors_shape_through_the_model_loader_names_the_tensor() {
    // `--model` goes through dcomplete-checkpoint, which must give the same named error.
    let header = r#"{"w":{"dtype":"F32","shape":[1000000,1000000],"data_offsets":[0,16]}}"#;
    let (_dir, path) = crafted_file(
        "crafted.safetensors",
        &safetensors_bytes(header.len() as u64, header, &[0; 16]),
    );
    let e = bounded("checkpoint safetensors", || {
        dcomplete_checkpoint::load_checkpoint(&path)
            .map(|_| ())
            .expect_err("crafted safetensors must be rejected")
            .to_string()
    });
    assert_names(&e, &["crafted.safetensors", "`w`", "shape", "data_offsets"]);
}

#[test]
fn safetensors_offsets_past_the_end_of_the_file() {
    let header = r#"{"w":{"dtype":"F32","shape":[250000000000],"data_offsets":[0,1000000000000]}}"#;
    let e = safetensors_error(&safetensors_bytes(header.len() as u64, header, &[0; 16]));
    assert_names(&e, &["crafted.safetensors", "`w`", "data_offsets"]);
}

/// A `.npy` v1.0 file with the given header dictionary and `data`.
fn npy_bytes(dict: &str, data: &[u8]) -> Vec<u8> {
    let mut header = dict.to_string();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(data);
    b
}

fn depth_error(name: &str, bytes: &[u8]) -> String {
    let (_dir, path) = crafted_file(name, bytes);
    bounded(name, || {
        dcomplete_io::depth::read_depth(&path, None)
            .map(|_| ())
            .expect_err("crafted depth file must be rejected")
            .to_string()
    })
}

#[test]
fn npy_shape_of_10_to_the_12_elements() {
    let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000, 1000000), }";
    let e = depth_error("huge.npy", &npy_bytes(dict, &[0; 16]));
    assert_names(&e, &["huge.npy", "1000000"]);
}

#[test]
fn npy_shape_that_overflows_usize() {
    let dict =
        "{'descr': '<f4', 'fortran_order': False, 'shape': (18446744073709551615, 4294967296), }";
    let e = depth_error("overflow.npy", &npy_bytes(dict, &[0; 16]));
    assert_names(&e, &["overflow.npy"]);
}

/// CRC-32 (IEEE) of PNG chunks, bitwise: independent of any PNG library.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut typed = kind.to_vec();
    typed.extend_from_slice(data);
    out.extend_from_slice(&typed);
    out.extend_from_slice(&crc32(&typed).to_be_bytes());
}

/// A PNG whose IHDR claims `width` x `height` (bit depth, colour type as given), with one
/// tiny zlib stream of IDAT and IEND: a decompression bomb's header.
fn png_claiming(width: u32, height: u32, bit_depth: u8, colour: u8) -> Vec<u8> {
    let mut b = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[bit_depth, colour, 0, 0, 0]);
    png_chunk(&mut b, b"IHDR", &ihdr);
    // zlib stream of a single empty stored block.
    png_chunk(
        &mut b,
        b"IDAT",
        &[0x78, 0x01, 0x01, 0x00, 0x00, 0xff, 0xff, 0, 0, 0, 1],
    );
    png_chunk(&mut b, b"IEND", &[]);
    b
}

#[test]
fn png16_depth_of_10_to_the_12_pixels() {
    let e = depth_error("huge.png", &png_claiming(1_000_000, 1_000_000, 16, 0));
    assert_names(&e, &["huge.png", "1000000"]);
}

fn image_error(name: &str, bytes: &[u8]) -> String {
    bounded(name, || {
        dcomplete_io::image::decode_image(bytes, name)
            .map(|_| ())
            .expect_err("crafted image must be rejected")
            .to_string()
    })
}

#[test]
fn png_image_of_10_to_the_10_pixels() {
    let e = image_error("bomb.png", &png_claiming(100_000, 100_000, 8, 2));
    assert_names(&e, &["bomb.png", "100000"]);
}

#[test]
fn jpeg_image_of_65500_squared_pixels() {
    // A real 8x8 baseline JPEG (tools/make_bounds_fixtures.py) whose SOF0 claims 65500 x 65500.
    let bytes = std::fs::read(bounds_fixture("jpeg_65500x65500.jpg")).unwrap();
    let e = image_error("bomb.jpg", &bytes);
    assert_names(&e, &["bomb.jpg", "65500x65500"]);
}

/// A valid 2x2 single-channel f32 EXR with its data and display windows rewritten to
/// claim `(0,0)-(max,max)`.
fn exr_claiming(max: i32) -> Vec<u8> {
    let bytes = dcomplete_io::depth::encode_exr(2, 2, &[1.0; 4]).unwrap();
    let mut patched = bytes.clone();
    let mut hits = 0;
    for attr in [&b"dataWindow\0box2i\0"[..], &b"displayWindow\0box2i\0"[..]] {
        let at = bytes
            .windows(attr.len())
            .position(|w| w == attr)
            .expect("attribute present")
            + attr.len()
            + 4; // attribute size
        for (k, v) in [0, 0, max, max].into_iter().enumerate() {
            patched[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
        }
        hits += 1;
    }
    assert_eq!(hits, 2);
    patched
}

#[test]
fn exr_data_window_of_10_to_the_12_pixels() {
    let e = depth_error("huge.exr", &exr_claiming(999_999));
    assert_names(&e, &["huge.exr"]);
}

#[test]
fn exr_data_window_at_the_i32_limit() {
    let e = depth_error("limit.exr", &exr_claiming(i32::MAX - 1));
    assert_names(&e, &["limit.exr"]);
}

/// MCAP records (spec/io.md 2.1): opcode, u64 length, body.
fn mcap_record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn mcap_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Magic and a Header record.
fn mcap_start() -> Vec<u8> {
    let mut b = MCAP_MAGIC.to_vec();
    let mut header = Vec::new();
    mcap_string(&mut header, "ros2");
    mcap_string(&mut header, "crafted");
    mcap_record(&mut b, 0x01, &header);
    b
}

/// Opens a crafted log the way `replay` and `McapLog` do: it must fail or warn, bounded.
fn mcap_outcome(name: &str, bytes: &[u8]) -> String {
    let (_dir, path) = crafted_file(name, bytes);
    bounded(name, || {
        let log = dcomplete_io::mcap::McapLog::open(&path);
        let replay = dcomplete_io::mcap::McapReplay::open(&path, Default::default());
        let replay = replay.map(|_| ()).expect_err("nothing to replay");
        match log {
            Err(e) => format!("{e} / {replay}"),
            Ok(log) => format!("{} / {replay}", log.warnings().join("; ")),
        }
    })
}

#[test]
fn mcap_record_length_of_2_to_the_62() {
    let mut b = mcap_start();
    b.push(0x06); // Chunk
    b.extend_from_slice(&(1u64 << 62).to_le_bytes());
    b.extend_from_slice(&[0; 64]);
    let e = mcap_outcome("huge_record.mcap", &b);
    assert_names(&e, &["huge_record.mcap"]);
}

#[test]
fn mcap_chunk_claiming_a_terabyte_uncompressed() {
    let mut b = mcap_start();
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message_start_time
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message_end_time
    chunk.extend_from_slice(&(1u64 << 40).to_le_bytes()); // uncompressed_size
    chunk.extend_from_slice(&0u32.to_le_bytes()); // uncompressed_crc
    mcap_string(&mut chunk, "zstd");
    // A zstd frame header claiming 2^40 bytes is not needed: the declared size is checked.
    let records = [0x28, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0];
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(&records);
    mcap_record(&mut b, 0x06, &chunk);
    let mut footer = vec![0; 20];
    footer[16..].copy_from_slice(&0u32.to_le_bytes());
    mcap_record(&mut b, 0x02, &footer);
    b.extend_from_slice(MCAP_MAGIC);
    let e = mcap_outcome("huge_chunk.mcap", &b);
    assert_names(&e, &["huge_chunk.mcap", "chunk"]);
}

/// A CDR PointCloud2 with x, y, z f32 fields and the given dimensions and `data`.
fn point_cloud2(height: u32, width: u32, point_step: u32, row_step: u32, data: &[u8]) -> Vec<u8> {
    fn pad(b: &mut Vec<u8>) {
        while !(b.len() - 4).is_multiple_of(4) {
            b.push(0);
        }
    }
    fn u32le(b: &mut Vec<u8>, v: u32) {
        pad(b);
        b.extend_from_slice(&v.to_le_bytes());
    }
    fn string(b: &mut Vec<u8>, s: &str) {
        u32le(b, s.len() as u32 + 1);
        b.extend_from_slice(s.as_bytes());
        b.push(0);
    }
    let mut b = vec![0, 1, 0, 0];
    u32le(&mut b, 1_700_000_000);
    u32le(&mut b, 0);
    string(&mut b, "lidar");
    u32le(&mut b, height);
    u32le(&mut b, width);
    u32le(&mut b, 3);
    for (k, name) in ["x", "y", "z"].into_iter().enumerate() {
        string(&mut b, name);
        u32le(&mut b, 4 * k as u32);
        b.push(7); // FLOAT32
        u32le(&mut b, 1);
    }
    b.push(0); // is_bigendian
    u32le(&mut b, point_step);
    u32le(&mut b, row_step);
    u32le(&mut b, data.len() as u32);
    b.extend_from_slice(data);
    b.push(1); // is_dense
    b
}

fn point_cloud2_error(msg: &[u8]) -> String {
    bounded("PointCloud2", || {
        decode_point_cloud2(msg, Wire::Cdr)
            .map(|_| ())
            .expect_err("crafted cloud must be rejected")
            .to_string()
    })
}

#[test]
fn point_cloud2_of_2_to_the_40_points() {
    let msg = point_cloud2(1 << 20, 1 << 20, 16, 1 << 24, &[0; 16]);
    let e = point_cloud2_error(&msg);
    assert_names(&e, &["1048576"]);
}

#[test]
fn point_cloud2_width_times_point_step_overflowing_u32() {
    let msg = point_cloud2(1, 1 << 31, 1 << 31, 0, &[0; 16]);
    point_cloud2_error(&msg);
    let msg = point_cloud2(u32::MAX, u32::MAX, u32::MAX, u32::MAX, &[0; 16]);
    point_cloud2_error(&msg);
}

/// Checkpoints made by tools/make_bounds_fixtures.py, under fixtures/fuzz-regressions/bounds.
fn bounds_fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures/fuzz-regressions/bounds")
        .join(name)
}

fn checkpoint_error(name: &str) -> String {
    let path = bounds_fixture(name);
    assert!(path.is_file(), "{} missing", path.display());
    bounded(name, || {
        dcomplete_checkpoint::load_checkpoint(&path)
            .map(|_| ())
            .expect_err("crafted checkpoint must be rejected")
            .to_string()
    })
}

#[test]
fn pth_storage_claiming_10_to_the_12_elements() {
    let e = checkpoint_error("storage_1e12.pth");
    assert_names(&e, &["storage_1e12.pth"]);
}

#[test]
fn pth_tensor_size_past_its_storage() {
    let e = checkpoint_error("size_past_storage.pth");
    assert_names(&e, &["size_past_storage.pth"]);
}

#[test]
fn pth_zip_entry_declaring_4_gib() {
    let e = checkpoint_error("zip_entry_4gib.pth");
    assert_names(&e, &["zip_entry_4gib.pth"]);
}
