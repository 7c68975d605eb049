//! Topic selection (spec/io.md 3.2).

use super::container::{ChannelInfo, Container};
use super::error::Error;
use crate::ros::{self, MessageKind, Wire};

/// What a topic is selected for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Image,
    CameraInfo,
    Points,
}

impl Role {
    fn noun(self) -> &'static str {
        match self {
            Role::Image => "image",
            Role::CameraInfo => "camera_info",
            Role::Points => "points",
        }
    }

    fn option(self) -> &'static str {
        match self {
            Role::Image => "--image-topic",
            Role::CameraInfo => "--camera-info-topic",
            Role::Points => "--points-topic",
        }
    }

    fn accepts(self, kind: MessageKind) -> bool {
        match self {
            Role::Image => matches!(kind, MessageKind::Image | MessageKind::CompressedImage),
            Role::CameraInfo => kind == MessageKind::CameraInfo,
            Role::Points => matches!(kind, MessageKind::PointCloud2 | MessageKind::PointCloud),
        }
    }
}

/// A channel of a supported type and encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Typed {
    pub channel_id: u16,
    pub kind: MessageKind,
    pub wire: Wire,
}

/// The supported type of a channel, if any.
pub(crate) fn typed(ch: &ChannelInfo) -> Option<Typed> {
    Some(Typed {
        channel_id: ch.id,
        kind: MessageKind::from_schema_name(&ch.schema_name)?,
        wire: Wire::from_message_encoding(&ch.message_encoding)?,
    })
}

/// Whether an image channel carries depth images (judged on its first message).
fn is_depth_channel(log: &Container, t: Typed) -> bool {
    let Some(first) = log.messages_of(t.channel_id).next() else {
        return false;
    };
    log.with_message(first, |m| match t.kind {
        MessageKind::Image => ros::decode_image_msg(m.data, t.wire)
            .map(|i| ros::is_depth_encoding(&i.encoding))
            .unwrap_or(false),
        MessageKind::CompressedImage => ros::decode_compressed_image_msg(m.data, t.wire)
            .map(|i| ros::is_depth_format(&i.format))
            .unwrap_or(false),
        _ => false,
    })
    .unwrap_or(false)
}

fn candidates(log: &Container, role: Role) -> Vec<(&ChannelInfo, Typed)> {
    log.channels
        .values()
        .filter(|ch| !ch.topic.starts_with("/dcomplete/"))
        .filter_map(|ch| typed(ch).map(|t| (ch, t)))
        .filter(|(_, t)| role.accepts(t.kind))
        .filter(|(_, t)| role != Role::Image || !is_depth_channel(log, *t))
        .collect()
}

fn listing(log: &Container, cands: &[(&ChannelInfo, Typed)]) -> String {
    cands
        .iter()
        .map(|(ch, _)| {
            let n = log.messages_of(ch.id).count();
            format!("\n  {}  {}  {n} messages", ch.topic, ch.schema_name)
        })
        .collect()
}

/// Namespace of a topic: without its last segment (and for images one more when the last is
/// a transport name).
fn namespace(topic: &str, image: bool) -> &str {
    fn parent(t: &str) -> (&str, &str) {
        t.rsplit_once('/').unwrap_or(("", t))
    }
    let (ns, last) = parent(topic);
    if image && matches!(last, "compressed" | "theora" | "compressedDepth") {
        parent(ns).0
    } else {
        ns
    }
}

/// Selects the channel for `role`: the explicit `topic`, or the single candidate.
pub(crate) fn select(
    log: &Container,
    role: Role,
    topic: Option<&str>,
    image_topic: Option<&str>,
) -> Result<Option<Typed>, Error> {
    let name = log.path().display();
    let cands = candidates(log, role);
    if let Some(topic) = topic {
        let chosen = log.channels.values().find(|ch| ch.topic == topic);
        return match chosen {
            Some(ch) => match typed(ch) {
                Some(t) if role.accepts(t.kind) => Ok(Some(t)),
                _ => Err(Error::Selection(format!(
                    "{option} {topic}: the topic has schema \"{}\" with encoding \"{}\", \
                     not a supported {noun} type; candidates:{}",
                    ch.schema_name,
                    ch.message_encoding,
                    listing(log, &cands),
                    option = role.option(),
                    noun = role.noun(),
                ))),
            },
            None => Err(Error::Selection(format!(
                "{name} has no topic {topic} ({}); {} candidates:{}",
                role.option(),
                role.noun(),
                listing(log, &cands)
            ))),
        };
    }
    match cands.len() {
        0 if role == Role::CameraInfo => Ok(None),
        0 => Err(Error::Selection(format!(
            "no {} topic in {name}",
            role.noun()
        ))),
        1 => Ok(Some(cands[0].1)),
        n => {
            if let (Role::CameraInfo, Some(image)) = (role, image_topic) {
                let ns = namespace(image, true);
                let same: Vec<_> = cands
                    .iter()
                    .filter(|(ch, _)| namespace(&ch.topic, false) == ns)
                    .collect();
                if let [(_, t)] = same.as_slice() {
                    return Ok(Some(*t));
                }
            }
            Err(Error::Selection(format!(
                "{name} has {n} {} topics; choose one with {}:{}",
                role.noun(),
                role.option(),
                listing(log, &cands)
            )))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces() {
        assert_eq!(
            namespace("/camera/color/image_raw/compressed", true),
            "/camera/color"
        );
        assert_eq!(namespace("/camera/color/image_raw", true), "/camera/color");
        assert_eq!(
            namespace("/camera/color/camera_info", false),
            "/camera/color"
        );
        assert_eq!(namespace("/cam/compressedDepth", true), "");
        assert_eq!(namespace("image", true), "");
        assert_eq!(namespace("/a/theora", true), "");
    }
}
