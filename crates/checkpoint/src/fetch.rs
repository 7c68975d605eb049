//! Downloading a model once into a cache directory.
//!
//! HTTP client: `ureq` (rustls, no OpenSSL), because real model URLs are https and follow
//! redirects. The body is streamed into a temporary file in the cache directory, hashed on
//! the way, checked against `Content-Length` and the optional SHA-256, and only then renamed
//! to its final name: an interrupted or wrong download never leaves a file under that name.

use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use sha2::{Digest, Sha256};

use crate::load::hex;
use crate::Error;

/// Environment variable that overrides the cache directory.
pub const CACHE_ENV: &str = "DCOMPLETE_CACHE";

/// How to download.
#[derive(Clone, Debug, Default)]
pub struct FetchOptions {
    /// Expected SHA-256 of the file (64 hex digits, any case); checked on download and on
    /// every cache hit.
    pub sha256: Option<String>,
    /// Cache directory; `None` = [`default_cache_dir`].
    pub cache_dir: Option<PathBuf>,
    /// No progress bar. Without it, a bar is drawn on stderr when stderr is a terminal.
    pub quiet: bool,
}

/// A file available locally.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fetched {
    /// The cached file.
    pub path: PathBuf,
    /// `true` if this call downloaded it, `false` for a cache hit.
    pub downloaded: bool,
}

/// `true` for an `http://` or `https://` URL.
pub fn is_url(spec: &str) -> bool {
    let lower = spec.to_ascii_lowercase();
    lower.starts_with("http://") || lower.starts_with("https://")
}

/// `$DCOMPLETE_CACHE`, else `$XDG_CACHE_HOME/dcomplete`, else `$HOME/.cache/dcomplete`.
pub fn default_cache_dir() -> Result<PathBuf, Error> {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(d) = var(CACHE_ENV) {
        return Ok(d);
    }
    if let Some(d) = var("XDG_CACHE_HOME") {
        return Ok(d.join("dcomplete"));
    }
    var("HOME")
        .map(|h| h.join(".cache").join("dcomplete"))
        .ok_or_else(|| Error::Fetch {
            url: String::new(),
            reason: format!("no cache directory: set {CACHE_ENV}, XDG_CACHE_HOME or HOME"),
        })
}

/// Where `url` is cached: `<cache>/<16 hex digits of SHA-256(url)>/<last path segment>`, so
/// that different URLs never collide and the file keeps its name (and extension).
pub fn cache_path(cache: &Path, url: &str) -> PathBuf {
    let digest = hex(&Sha256::digest(url.as_bytes()));
    let path = url.split(['?', '#']).next().unwrap_or(url);
    let name: String = path
        .rsplit('/')
        .next()
        .unwrap_or("")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "._-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    let name = if name.trim_matches('.').is_empty() {
        "model".to_owned()
    } else {
        name
    };
    cache.join(&digest[..16]).join(name)
}

/// Returns the cached copy of `url`, downloading it first if it is not cached (or if the
/// cached copy does not have the expected hash).
pub fn fetch(url: &str, opts: &FetchOptions) -> Result<Fetched, Error> {
    let err = |reason: String| Error::Fetch {
        url: url.to_owned(),
        reason,
    };
    let expected = match &opts.sha256 {
        Some(h) if h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()) => {
            Some(h.to_ascii_lowercase())
        }
        Some(h) => return Err(err(format!("--sha256 `{h}` is not 64 hex digits"))),
        None => None,
    };
    let cache = match &opts.cache_dir {
        Some(d) => d.clone(),
        None => default_cache_dir()?,
    };
    let target = cache_path(&cache, url);
    if target.is_file() {
        match &expected {
            None => {
                return Ok(Fetched {
                    path: target,
                    downloaded: false,
                })
            }
            Some(want) if file_sha256(&target)? == *want => {
                return Ok(Fetched {
                    path: target,
                    downloaded: false,
                })
            }
            Some(_) => {} // stale or different file: download again
        }
    }
    let dir = target.parent().unwrap_or(&cache);
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_connect(Some(Duration::from_secs(30)))
        .timeout_recv_body(None)
        .timeout_per_read(Some(Duration::from_secs(60)))
        .build()
        .into();
    let response = agent
        .get(url)
        .call()
        .map_err(|e| err(format!("request failed: {e}")))?;
    let length = response.body().content_length();
    let mut body = response.into_body().into_reader();
    let mut tmp = tempfile::Builder::new()
        .prefix(".download-")
        .suffix(".part")
        .tempfile_in(dir)
        .map_err(|e| Error::io(dir, e))?;
    let bar = progress_bar(!opts.quiet, length);
    let mut hasher = Sha256::new();
    let mut received: u64 = 0;
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = match body.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                return Err(err(format!(
                    "download interrupted after {received} bytes{}: {e}",
                    length.map(|l| format!(" of {l}")).unwrap_or_default()
                )))
            }
        };
        hasher.update(&buf[..n]);
        tmp.write_all(&buf[..n])
            .map_err(|e| Error::io(tmp.path(), e))?;
        received += n as u64;
        if let Some(b) = &bar {
            b.set_position(received);
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if let Some(l) = length {
        if received != l {
            return Err(err(format!("truncated download: {received} of {l} bytes")));
        }
    }
    let got = hex(&hasher.finalize());
    if let Some(want) = expected {
        if got != want {
            return Err(err(format!(
                "SHA-256 mismatch: expected {want}, downloaded file has {got}"
            )));
        }
    }
    tmp.as_file()
        .sync_all()
        .map_err(|e| Error::io(tmp.path(), e))?;
    tmp.persist(&target)
        .map_err(|e| Error::io(&target, e.error))?;
    Ok(Fetched {
        path: target,
        downloaded: true,
    })
}

fn progress_bar(wanted: bool, length: Option<u64>) -> Option<indicatif::ProgressBar> {
    if !wanted || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = match length {
        Some(l) => indicatif::ProgressBar::new(l),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = indicatif::ProgressStyle::with_template(
        "{bar:40} {bytes}/{total_bytes} {bytes_per_sec} {eta}",
    )
    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
    Some(bar)
}

/// SHA-256 of a file, streamed.
pub(crate) fn file_sha256(path: &Path) -> Result<String, Error> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut f, &mut hasher).map_err(|e| Error::io(path, e))?;
    Ok(hex(&hasher.finalize()))
}
