//! Plain message access to an MCAP file, e.g. to read `--out-mcap` back in tests.

use std::path::Path;

use super::container::Container;
use super::error::Error;

/// One channel of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name.
    pub topic: String,
    /// Schema name (empty without a schema).
    pub schema_name: String,
    /// Schema encoding (`ros2msg`, `ros1msg`, ...).
    pub schema_encoding: String,
    /// Schema data (the definition text for ROS schemas).
    pub schema_data: Vec<u8>,
    /// Message encoding (`cdr`, `ros1`, ...).
    pub message_encoding: String,
    /// Messages on the channel.
    pub message_count: usize,
}

/// One message, copied out of the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogMessage {
    /// MCAP log time, ns.
    pub log_time: u64,
    /// MCAP publish time, ns.
    pub publish_time: u64,
    /// The serialized message.
    pub data: Vec<u8>,
}

/// An MCAP file opened for plain reading (same container rules as replay: indexes when
/// present, else streaming; truncated files read up to the last complete record).
pub struct McapLog {
    log: Container,
}

impl McapLog {
    /// Opens and indexes `path`.
    pub fn open(path: &Path) -> Result<McapLog, Error> {
        Ok(McapLog {
            log: Container::open(path, false)?,
        })
    }

    /// The channels, by channel id.
    pub fn topics(&self) -> Vec<TopicInfo> {
        self.log
            .channels
            .values()
            .map(|ch| TopicInfo {
                topic: ch.topic.clone(),
                schema_name: ch.schema_name.clone(),
                schema_encoding: ch.schema_encoding.clone(),
                schema_data: ch.schema_data.clone(),
                message_encoding: ch.message_encoding.clone(),
                message_count: self.log.messages_of(ch.id).count(),
            })
            .collect()
    }

    /// Messages of `topic` in log order (log time, ties in file order).
    pub fn messages(&self, topic: &str) -> Result<Vec<LogMessage>, Error> {
        let ids: Vec<u16> = self
            .log
            .channels
            .values()
            .filter(|c| c.topic == topic)
            .map(|c| c.id)
            .collect();
        self.log
            .messages
            .iter()
            .filter(|m| ids.contains(&m.channel_id))
            .map(|m| {
                self.log.with_message(m, |rec| LogMessage {
                    log_time: m.log_time,
                    publish_time: rec.publish_time,
                    data: rec.data.to_vec(),
                })
            })
            .collect()
    }

    /// Container warnings (truncation, unusable index).
    pub fn warnings(&self) -> &[String] {
        &self.log.warnings
    }

    /// Whether the summary's indexes were used.
    pub fn indexed(&self) -> bool {
        self.log.indexed
    }
}
