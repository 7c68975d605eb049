//! Downloads against a small HTTP server on 127.0.0.1 started by each test.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use dcomplete_checkpoint::fetch::{cache_path, fetch, FetchOptions};
use dcomplete_checkpoint::{load_model, Error};
use sha2::{Digest, Sha256};

/// What the server sends for every request.
#[derive(Clone)]
enum Reply {
    /// 200 with the whole body.
    Full(Vec<u8>),
    /// 200 announcing the whole length but sending only the first `n` bytes.
    Truncated(Vec<u8>, usize),
    /// 404.
    NotFound,
}

/// Serves exactly `connections` requests, then stops. Returns the URL base, the request
/// counter and the thread (join it to be sure the server saw everything).
fn serve(reply: Reply, connections: usize) -> (String, Arc<AtomicUsize>, JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let count = Arc::new(AtomicUsize::new(0));
    let seen = count.clone();
    let handle = std::thread::spawn(move || {
        for _ in 0..connections {
            let (mut stream, _) = listener.accept().unwrap();
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut line = String::new();
            // Request line and headers, up to the blank line.
            while reader.read_line(&mut line).unwrap() > 0 && line != "\r\n" {
                line.clear();
            }
            seen.fetch_add(1, Ordering::SeqCst);
            let (status, body, sent) = match &reply {
                Reply::Full(b) => ("200 OK", b.clone(), b.len()),
                Reply::Truncated(b, n) => ("200 OK", b.clone(), *n),
                Reply::NotFound => ("404 Not Found", Vec::new(), 0),
            };
            let head = format!(
                "HTTP/1.1 {status}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                body.len()
            );
            // The client may give up early on a truncated body: ignore write errors.
            let _ = stream.write_all(head.as_bytes());
            let _ = stream.write_all(&body[..sent]);
            let _ = stream.flush();
        }
    });
    (base, count, handle)
}

fn body() -> Vec<u8> {
    // Not a multiple of the client's read buffer, and not all zeros.
    (0..200_003u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect()
}

fn sha_hex(b: &[u8]) -> String {
    Sha256::digest(b)
        .iter()
        .map(|x| format!("{x:02x}"))
        .collect()
}

fn opts(cache: &Path, sha256: Option<String>) -> FetchOptions {
    FetchOptions {
        sha256,
        cache_dir: Some(cache.to_owned()),
        quiet: true,
    }
}

/// Every file under `dir`, recursively.
fn files_under(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

#[test]
fn downloads_once_then_serves_from_cache() {
    let cache = tempfile::tempdir().unwrap();
    let data = body();
    let (base, count, server) = serve(Reply::Full(data.clone()), 1);
    let url = format!("{base}/models/weights.safetensors?download=true");
    let first = fetch(
        &url,
        &opts(cache.path(), Some(sha_hex(&data).to_uppercase())),
    )
    .unwrap();
    assert!(first.downloaded);
    assert_eq!(first.path, cache_path(cache.path(), &url));
    assert_eq!(first.path.file_name().unwrap(), "weights.safetensors");
    assert_eq!(std::fs::read(&first.path).unwrap(), data);
    server.join().unwrap();
    // The server is gone: a second request would fail, so success proves the cache was used.
    let second = fetch(&url, &opts(cache.path(), Some(sha_hex(&data)))).unwrap();
    assert_eq!(second.path, first.path);
    assert!(!second.downloaded);
    let again = fetch(&url, &opts(cache.path(), None)).unwrap();
    assert!(!again.downloaded);
    assert_eq!(count.load(Ordering::SeqCst), 1);
    assert_eq!(files_under(cache.path()), [first.path]);
}

#[test]
fn truncated_response_is_an_error_and_leaves_nothing() {
    let cache = tempfile::tempdir().unwrap();
    let data = body();
    let (base, _, server) = serve(Reply::Truncated(data.clone(), data.len() / 2), 1);
    let url = format!("{base}/m.pth");
    let err = fetch(&url, &opts(cache.path(), None)).unwrap_err();
    println!("truncated: {err}");
    assert!(matches!(err, Error::Fetch { .. }), "{err:?}");
    assert!(err.to_string().contains(&url), "{err}");
    server.join().unwrap();
    assert!(!cache_path(cache.path(), &url).exists());
    assert_eq!(files_under(cache.path()), Vec::<std::path::PathBuf>::new());
}

#[test]
fn wrong_hash_is_an_error_and_leaves_nothing() {
    let cache = tempfile::tempdir().unwrap();
    let data = body();
    let (base, _, server) = serve(Reply::Full(data.clone()), 1);
    let url = format!("{base}/m.pth");
    let wrong = sha_hex(b"something else");
    let err = fetch(&url, &opts(cache.path(), Some(wrong.clone()))).unwrap_err();
    let msg = err.to_string();
    println!("wrong hash: {msg}");
    assert!(
        msg.contains(&wrong) && msg.contains(&sha_hex(&data)),
        "{msg}"
    );
    server.join().unwrap();
    assert_eq!(files_under(cache.path()), Vec::<std::path::PathBuf>::new());
    // A malformed hash is refused before any request.
    let err = fetch(&url, &opts(cache.path(), Some("abc".into()))).unwrap_err();
    assert!(err.to_string().contains("64 hex digits"), "{err}");
}

#[test]
fn cached_file_with_another_hash_is_downloaded_again() {
    let cache = tempfile::tempdir().unwrap();
    let data = body();
    let (base, count, server) = serve(Reply::Full(data.clone()), 1);
    let url = format!("{base}/m.safetensors");
    let target = cache_path(cache.path(), &url);
    std::fs::create_dir_all(target.parent().unwrap()).unwrap();
    std::fs::write(&target, b"stale").unwrap();
    let got = fetch(&url, &opts(cache.path(), Some(sha_hex(&data)))).unwrap();
    assert!(got.downloaded);
    assert_eq!(std::fs::read(&target).unwrap(), data);
    server.join().unwrap();
    assert_eq!(count.load(Ordering::SeqCst), 1);
}

#[test]
fn http_error_status_is_reported() {
    let cache = tempfile::tempdir().unwrap();
    let (base, _, server) = serve(Reply::NotFound, 1);
    let url = format!("{base}/missing.pth");
    let msg = fetch(&url, &opts(cache.path(), None))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("404"), "{msg}");
    server.join().unwrap();
    assert_eq!(files_under(cache.path()), Vec::<std::path::PathBuf>::new());
}

#[test]
fn load_model_accepts_a_url() {
    let model = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/tiny/relative/model.safetensors"
    ));
    let data = std::fs::read(model).unwrap();
    let cache = tempfile::tempdir().unwrap();
    let (base, _, server) = serve(Reply::Full(data.clone()), 1);
    let url = format!("{base}/relative.safetensors");
    let (m, source, _) = load_model(
        &url,
        &Default::default(),
        &opts(cache.path(), Some(sha_hex(&data))),
    )
    .unwrap();
    server.join().unwrap();
    assert!(source.downloaded);
    assert_eq!(source.sha256, sha_hex(&data));
    assert_eq!(m.parameter_count(), 110_573);
}

#[test]
fn cache_names_are_safe_and_distinct() {
    let c = Path::new("/cache");
    let a = cache_path(c, "https://h/x/../../etc/passwd");
    let b = cache_path(c, "https://h/y/passwd");
    assert_ne!(a, b);
    assert_eq!(a.parent().unwrap().parent().unwrap(), c);
    assert_eq!(a.file_name().unwrap(), "passwd");
    assert_eq!(cache_path(c, "https://h/").file_name().unwrap(), "model");
    assert_eq!(cache_path(c, "https://h/..").file_name().unwrap(), "model");
    assert_eq!(
        cache_path(c, "https://h/a%20b c").file_name().unwrap(),
        "a_20b_c"
    );
}
