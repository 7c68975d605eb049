//! The MCAP container (spec/io.md 2.1): channels, and every message as a reference to its
//! place in the file, found through the summary's indexes when the file has them, else by
//! streaming the records; chunks are decompressed (zstd, lz4, none) on demand.
//!
//! Record framing is read here (opcode u8, length u64) so that every message keeps its byte
//! location for error messages; record bodies are parsed with `mcap::parse_record`.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use mcap::records::{op, Record};

use super::error::{Error, Location};

/// A channel with its schema.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema_data: Vec<u8>,
}

/// A message: its channel, log time and place in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct MessageRef {
    pub channel_id: u16,
    pub log_time: u64,
    pub location: Location,
}

/// A message record read back from the file.
pub(crate) struct MessageRecord<'a> {
    pub publish_time: u64,
    pub data: &'a [u8],
}

/// A decompressed chunk's records, or why it could not be read.
type ChunkOutcome = Result<Arc<Vec<u8>>, String>;

/// An MCAP file held in memory with its message list.
pub(crate) struct Container {
    path: PathBuf,
    bytes: Vec<u8>,
    pub channels: BTreeMap<u16, ChannelInfo>,
    /// Every message of the file in log order: log time, ties in file order.
    pub messages: Vec<MessageRef>,
    /// Start and end log time from the summary statistics, if any.
    pub stats_span: Option<(u64, u64)>,
    /// Whether the indexed path was used (false: streaming).
    pub indexed: bool,
    /// Container-level warnings (truncation, skipped chunks, unreadable summary).
    pub warnings: Vec<String>,
    /// Chunks skipped as damaged (with `skip_bad`).
    pub skipped_chunks: usize,
    /// The most recently decompressed chunk, by file offset.
    cache: Mutex<Option<(u64, ChunkOutcome)>>,
}

const RECORD_PREFIX: usize = 9;
const MESSAGE_HEADER: usize = 2 + 4 + 8 + 8;

/// One framed record: opcode, body, and the offset just past it.
struct Framed<'a> {
    opcode: u8,
    body: &'a [u8],
    end: usize,
}

/// The record at `pos` of `buf`, or None when it does not fit (truncation).
fn frame(buf: &[u8], pos: usize) -> Option<Framed<'_>> {
    let prefix = buf.get(pos..pos.checked_add(RECORD_PREFIX)?)?;
    let mut len = [0u8; 8];
    len.copy_from_slice(&prefix[1..9]);
    let len = usize::try_from(u64::from_le_bytes(len)).ok()?;
    let start = pos + RECORD_PREFIX;
    let end = start.checked_add(len)?;
    Some(Framed {
        opcode: prefix[0],
        body: buf.get(start..end)?,
        end,
    })
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Channel id, log time and publish time of a Message record body; None if too short.
fn message_header(body: &[u8]) -> Option<(u16, u64, u64)> {
    if body.len() < MESSAGE_HEADER {
        return None;
    }
    Some((
        u16::from_le_bytes([body[0], body[1]]),
        u64_at(body, 6),
        u64_at(body, 14),
    ))
}

/// Decompresses a chunk's records; the output grows with the real data, so a huge claimed
/// size allocates nothing up front.
/// Largest decompressed chunk accepted. Writers use chunks of a few MiB; a chunk that claims
/// more is refused before decompression, so a few KB of zstd cannot demand gigabytes.
const MAX_CHUNK_SIZE: u64 = 512 << 20;

/// Largest decompressed-to-compressed ratio accepted above 16 MiB (zstd on sensor data stays
/// well below 100:1; a stream of zeros reaches 30000:1).
const MAX_CHUNK_RATIO: u64 = 1000;

fn decompress(compression: &str, data: &[u8], size: u64) -> Result<Vec<u8>, String> {
    let ratio_limit = (data.len() as u64)
        .saturating_mul(MAX_CHUNK_RATIO)
        .max(16 << 20);
    if !compression.is_empty() && (size > MAX_CHUNK_SIZE || size > ratio_limit) {
        return Err(format!(
            "uncompressed_size {size} of a {}-byte chunk exceeds the limit ({} bytes, or {MAX_CHUNK_RATIO}x the compressed size above 16 MiB)",
            data.len(),
            MAX_CHUNK_SIZE
        ));
    }
    let mut out = Vec::new();
    let read = match compression {
        "" => {
            out.extend_from_slice(data);
            Ok(data.len())
        }
        "zstd" => zstd::stream::read::Decoder::with_buffer(data)
            .and_then(|d| d.take(size).read_to_end(&mut out)),
        "lz4" => lz4::Decoder::new(data).and_then(|d| d.take(size).read_to_end(&mut out)),
        other => return Err(format!("unsupported chunk compression \"{other}\"")),
    };
    read.map_err(|e| format!("{compression} decompression failed: {e}"))?;
    if out.len() as u64 != size {
        return Err(format!(
            "decompressed to {} bytes, the header says {size}",
            out.len()
        ));
    }
    Ok(out)
}

/// Decompresses and checks the Chunk record whose body is `body`.
fn chunk_records(body: &[u8]) -> Result<Vec<u8>, String> {
    let (header, data) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data),
        Ok(_) => return Err("not a chunk record".into()),
        Err(e) => return Err(format!("bad chunk record: {e}")),
    };
    let records = decompress(&header.compression, &data, header.uncompressed_size)?;
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&records);
        if crc != header.uncompressed_crc {
            return Err(format!(
                "chunk CRC mismatch (stored {:08x}, computed {crc:08x})",
                header.uncompressed_crc
            ));
        }
    }
    Ok(records)
}

/// Schemas and channels as they are met.
#[derive(Default)]
struct Linker {
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, ChannelInfo>,
}

impl Linker {
    fn add(&mut self, opcode: u8, body: &[u8]) -> Result<(), String> {
        match mcap::parse_record(opcode, body) {
            Ok(Record::Schema { header, data }) => {
                self.schemas
                    .insert(header.id, (header.name, header.encoding, data.into_owned()));
            }
            Ok(Record::Channel(c)) => {
                let (name, encoding, data) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                self.channels.insert(
                    c.id,
                    ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                        schema_name: name,
                        schema_encoding: encoding,
                        schema_data: data,
                    },
                );
            }
            Ok(_) => {}
            Err(e) => return Err(format!("bad record (opcode {opcode:#04x}): {e}")),
        }
        Ok(())
    }
}

impl Container {
    /// Reads `path` and lists its channels and messages.
    pub fn open(path: &Path, skip_bad: bool) -> Result<Container, Error> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        Container::from_bytes(path, bytes, skip_bad)
    }

    /// As [`Container::open`], for bytes already in memory (`path` names them in messages).
    pub fn from_bytes(path: &Path, bytes: Vec<u8>, skip_bad: bool) -> Result<Container, Error> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(Error::NotMcap { path: path.into() });
        }
        let mut c = Container {
            path: path.into(),
            bytes,
            channels: BTreeMap::new(),
            messages: Vec::new(),
            stats_span: None,
            indexed: false,
            warnings: Vec::new(),
            skipped_chunks: 0,
            cache: Mutex::new(None),
        };
        match c.read_indexed() {
            Ok(true) => c.indexed = true,
            Ok(false) => c.read_streaming(skip_bad)?,
            Err(reason) => {
                c.warnings.push(format!(
                    "{}: index unusable ({reason}); reading the log from the start",
                    c.path.display()
                ));
                c.channels.clear();
                c.messages.clear();
                c.read_streaming(skip_bad)?;
            }
        }
        c.messages
            .sort_by_key(|m| (m.log_time, m.location.file_order()));
        Ok(c)
    }

    fn container_error(&self, reason: String) -> Error {
        Error::Container {
            path: self.path.clone(),
            reason,
        }
    }

    /// The indexed path: Ok(false) when the file has no usable summary with chunk and message
    /// indexes, Err when the indexes it has are inconsistent.
    fn read_indexed(&mut self) -> Result<bool, String> {
        let summary = match mcap::Summary::read(&self.bytes) {
            Ok(Some(s)) => s,
            _ => return Ok(false),
        };
        if summary.chunk_indexes.is_empty()
            || summary
                .chunk_indexes
                .iter()
                .any(|ci| ci.message_index_offsets.is_empty())
        {
            return Ok(false);
        }
        for (&id, ch) in &summary.channels {
            let (name, encoding, data) = match &ch.schema {
                Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                None => Default::default(),
            };
            self.channels.insert(
                id,
                ChannelInfo {
                    id,
                    topic: ch.topic.clone(),
                    message_encoding: ch.message_encoding.clone(),
                    schema_name: name,
                    schema_encoding: encoding,
                    schema_data: data,
                },
            );
        }
        for ci in &summary.chunk_indexes {
            let chunk = usize::try_from(ci.chunk_start_offset).ok();
            match chunk.and_then(|at| frame(&self.bytes, at)) {
                Some(f) if f.opcode == op::CHUNK => {}
                _ => return Err(format!("no chunk at byte {}", ci.chunk_start_offset)),
            }
            for (&channel_id, &offset) in &ci.message_index_offsets {
                let f = usize::try_from(offset)
                    .ok()
                    .and_then(|at| frame(&self.bytes, at))
                    .filter(|f| f.opcode == op::MESSAGE_INDEX)
                    .ok_or_else(|| format!("no message index at byte {offset}"))?;
                let index = match mcap::parse_record(f.opcode, f.body) {
                    Ok(Record::MessageIndex(i)) if i.channel_id == channel_id => i,
                    _ => return Err(format!("bad message index at byte {offset}")),
                };
                if !self.channels.contains_key(&channel_id) {
                    return Err(format!(
                        "message index at byte {offset} names unknown channel"
                    ));
                }
                self.messages
                    .extend(index.records.iter().map(|e| MessageRef {
                        channel_id,
                        log_time: e.log_time,
                        location: Location::Chunk {
                            chunk_offset: ci.chunk_start_offset,
                            record_offset: e.offset,
                        },
                    }));
            }
        }
        self.stats_span = summary
            .stats
            .map(|s| (s.message_start_time, s.message_end_time));
        Ok(true)
    }

    /// The streaming path: every record from the start, up to Data End or the last complete
    /// record of a truncated file.
    fn read_streaming(&mut self, skip_bad: bool) -> Result<(), Error> {
        let mut links = Linker::default();
        let mut messages = Vec::new();
        let mut pos = mcap::MAGIC.len();
        let mut ended = false;
        while let Some(f) = frame(&self.bytes, pos) {
            match f.opcode {
                op::SCHEMA | op::CHANNEL => {
                    links.add(f.opcode, f.body).map_err(|r| self.at(pos, r))?
                }
                op::MESSAGE => {
                    let (channel_id, log_time, _) = message_header(f.body)
                        .ok_or_else(|| self.at(pos, "message record too short".into()))?;
                    messages.push(MessageRef {
                        channel_id,
                        log_time,
                        location: Location::File { offset: pos as u64 },
                    });
                }
                op::CHUNK => match self.scan_chunk(pos, f.body, &mut links, &mut messages) {
                    Ok(()) => {}
                    Err(reason) if skip_bad => {
                        self.skipped_chunks += 1;
                        self.warnings.push(format!(
                            "{}: chunk at byte {pos} skipped: {reason}",
                            self.path.display()
                        ));
                    }
                    Err(reason) => {
                        return Err(self.container_error(format!("chunk at byte {pos}: {reason}")))
                    }
                },
                op::DATA_END | op::FOOTER => {
                    ended = true;
                    break;
                }
                _ => {}
            }
            pos = f.end;
        }
        if !ended {
            self.warnings.push(format!(
                "{}: log truncated at byte {}: read {} messages, the rest is lost",
                self.path.display(),
                self.bytes.len(),
                messages.len()
            ));
        }
        self.channels = links.channels;
        self.messages = messages;
        Ok(())
    }

    fn at(&self, pos: usize, reason: String) -> Error {
        self.container_error(format!("record at byte {pos}: {reason}"))
    }

    /// Lists the schemas, channels and messages of the chunk at file offset `pos`.
    fn scan_chunk(
        &self,
        pos: usize,
        body: &[u8],
        links: &mut Linker,
        messages: &mut Vec<MessageRef>,
    ) -> Result<(), String> {
        let records = chunk_records(body)?;
        let mut inner = 0;
        while inner < records.len() {
            let f = frame(&records, inner)
                .ok_or_else(|| format!("record at byte {inner} of the chunk is cut off"))?;
            match f.opcode {
                op::SCHEMA | op::CHANNEL => links.add(f.opcode, f.body)?,
                op::MESSAGE => {
                    let (channel_id, log_time, _) = message_header(f.body)
                        .ok_or_else(|| format!("message at byte {inner} of the chunk too short"))?;
                    messages.push(MessageRef {
                        channel_id,
                        log_time,
                        location: Location::Chunk {
                            chunk_offset: pos as u64,
                            record_offset: inner as u64,
                        },
                    });
                }
                _ => {}
            }
            inner = f.end;
        }
        Ok(())
    }

    /// The decompressed records of the chunk at `offset`. The last chunk's outcome is kept
    /// (messages are visited in roughly file order), a failure too, so the messages of a
    /// damaged chunk do not decompress it again each.
    fn chunk(&self, offset: u64) -> Result<Arc<Vec<u8>>, Error> {
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        let outcome = match cache.as_ref() {
            Some((at, outcome)) if *at == offset => outcome.clone(),
            _ => {
                let outcome = usize::try_from(offset)
                    .ok()
                    .and_then(|at| frame(&self.bytes, at))
                    .filter(|f| f.opcode == op::CHUNK)
                    .ok_or_else(|| format!("no chunk at byte {offset}"))
                    .and_then(|f| chunk_records(f.body).map(Arc::new))
                    .map_err(|r| format!("chunk at byte {offset}: {r}"));
                *cache = Some((offset, outcome.clone()));
                outcome
            }
        };
        outcome.map_err(|r| self.container_error(r))
    }

    /// Calls `f` with the record of message `m`.
    pub fn with_message<T>(
        &self,
        m: &MessageRef,
        f: impl FnOnce(MessageRecord<'_>) -> T,
    ) -> Result<T, Error> {
        let bad = |what: &str| self.container_error(format!("{what} {}", m.location));
        let chunk;
        let (buf, at) = match m.location {
            Location::File { offset } => (&self.bytes[..], offset),
            Location::Chunk {
                chunk_offset,
                record_offset,
            } => {
                chunk = self.chunk(chunk_offset)?;
                (&chunk[..], record_offset)
            }
        };
        let rec = usize::try_from(at)
            .ok()
            .and_then(|at| frame(buf, at))
            .filter(|r| r.opcode == op::MESSAGE)
            .ok_or_else(|| bad("no message record"))?;
        let (channel_id, log_time, publish_time) =
            message_header(rec.body).ok_or_else(|| bad("message record too short"))?;
        if channel_id != m.channel_id || log_time != m.log_time {
            return Err(bad("message record disagrees with the index"));
        }
        Ok(f(MessageRecord {
            publish_time,
            data: &rec.body[MESSAGE_HEADER..],
        }))
    }

    /// Messages of one channel, in log order.
    pub fn messages_of(&self, channel_id: u16) -> impl Iterator<Item = &MessageRef> + '_ {
        self.messages
            .iter()
            .filter(move |m| m.channel_id == channel_id)
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![opcode];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    }

    #[test]
    fn framing_refuses_records_past_the_end() {
        let r = record(5, &[1, 2, 3]);
        assert!(frame(&r, 0).is_some());
        assert!(frame(&r[..r.len() - 1], 0).is_none());
        let mut huge = vec![5u8];
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(frame(&huge, 0).is_none());
        assert!(frame(&r, usize::MAX).is_none());
    }

    #[test]
    fn decompress_checks_sizes_and_names() {
        assert_eq!(decompress("", b"abc", 3).unwrap(), b"abc");
        assert!(decompress("", b"abc", 4).is_err());
        let e = decompress("bz2", b"abc", 3).unwrap_err();
        assert!(e.contains("\"bz2\""), "{e}");
        let z = zstd::bulk::compress(b"hello hello hello", 3).unwrap();
        assert_eq!(decompress("zstd", &z, 17).unwrap(), b"hello hello hello");
        // a claimed size far beyond the data fails without allocating it
        assert!(decompress("zstd", &z, u64::MAX).is_err());
        // a real bomb: 64 MiB of zeros in a few KB is refused by its claimed size alone
        let bomb = zstd::bulk::compress(&vec![0u8; 64 << 20], 19).unwrap();
        let start = std::time::Instant::now();
        let e = decompress("zstd", &bomb, 64 << 20).unwrap_err();
        assert!(e.contains("exceeds the limit"), "{e}");
        assert!(start.elapsed() < std::time::Duration::from_millis(50));
        assert!(decompress("zstd", b"garbage", 10).is_err());
        assert!(decompress("lz4", b"garbage", 10).is_err());
    }

    #[test]
    fn not_mcap_and_tiny_files() {
        let e = Container::from_bytes(Path::new("x.bin"), b"hello".to_vec(), false)
            .err()
            .unwrap();
        assert_eq!(e.to_string(), "x.bin: not an MCAP file");
        // magic only: an empty, truncated log
        let c = Container::from_bytes(Path::new("m"), mcap::MAGIC.to_vec(), false).unwrap();
        assert!(c.messages.is_empty());
        assert!(
            c.warnings[0].contains("log truncated at byte 8: read 0 messages"),
            "{:?}",
            c.warnings
        );
    }

    #[test]
    fn short_message_record_is_an_error_not_a_panic() {
        let mut b = mcap::MAGIC.to_vec();
        b.extend(record(op::MESSAGE, &[1, 2, 3]));
        let e = Container::from_bytes(Path::new("m"), b, false)
            .err()
            .unwrap();
        assert!(e.to_string().contains("record at byte 8"), "{e}");
    }
}
