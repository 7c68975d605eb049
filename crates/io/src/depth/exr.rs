//! Depth EXR: the writer profile of spec/io.md 1.1 and the reader rules of 1.2.

use std::io::Cursor;

use exr::prelude::{
    read, AnyChannel, AnyChannels, Blocks, ChannelDescription, Compression, Encoding, FlatSamples,
    Image, Layer, LayerAttributes, LineOrder, MetaData, ReadChannels, ReadLayers,
    ReadSpecificChannel, SmallVec, Vec2, WritableImage,
};

use super::{check_len, check_size, DepthMap};
use crate::Error;

/// Encodes a W x H depth map (row-major f32 metres) as a single-part scanline EXR with one
/// FLOAT channel `Y`, ZIP compression (16 lines per block), increasing Y, data window =
/// display window = (0, 0)-(W-1, H-1).
pub fn encode_exr(width: usize, height: usize, depth: &[f32]) -> Result<Vec<u8>, Error> {
    check_len(width, height, depth).map_err(|reason| Error::depth("EXR output", reason))?;
    let channel = AnyChannel::new("Y", FlatSamples::F32(depth.to_vec()));
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let layer = Layer::new(
        (width, height),
        LayerAttributes::default(),
        encoding,
        AnyChannels::sort(SmallVec::from_vec(vec![channel])),
    );
    let mut bytes = Vec::new();
    Image::from_layer(layer)
        .write()
        .non_parallel()
        .to_buffered(Cursor::new(&mut bytes))
        .map_err(|e| Error::depth("EXR output", format!("cannot encode: {e}")))?;
    Ok(bytes)
}

/// Decodes the depth channel of an EXR file (spec/io.md 1.2).
pub(super) fn decode(bytes: &[u8], requested: Option<&str>) -> Result<DepthMap, String> {
    let meta = MetaData::read_from_buffered(Cursor::new(bytes), false)
        .map_err(|e| format!("not a readable EXR file: {e}"))?;
    let header = meta
        .headers
        .first()
        .ok_or_else(|| "EXR file has no part".to_string())?;
    if header.deep {
        return Err("EXR file holds deep data".into());
    }
    check_size(header.layer_size.x(), header.layer_size.y())?;
    let names: Vec<String> = header
        .channels
        .list
        .iter()
        .map(|c| c.name.to_string())
        .collect();
    let chosen = choose_channel(&names, requested)?;
    if let Some(c) = header.channels.list.get(chosen) {
        if c.sampling.x() != 1 || c.sampling.y() != 1 {
            return Err(format!(
                "EXR channel \"{}\" is subsampled ({}x{})",
                names[chosen],
                c.sampling.x(),
                c.sampling.y()
            ));
        }
    }
    let mut warnings = Vec::new();
    let data_window = header.data_window();
    if data_window != header.shared_attributes.display_window {
        warnings.push(format!(
            "EXR data window {:?} differs from display window {:?}; the depth map is the data window",
            data_window, header.shared_attributes.display_window
        ));
    }

    // Only the chosen channel is stored: memory stays W * H * 4 bytes whatever the file holds.
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .specific_channels()
        .required(names[chosen].as_str())
        .collect_pixels(
            |size: Vec2<usize>, _: &(ChannelDescription,)| (size.x(), vec![0f32; size.area()]),
            |(width, data): &mut (usize, Vec<f32>), at: Vec2<usize>, (value,): (f32,)| {
                if let Some(slot) = data.get_mut(at.y() * *width + at.x()) {
                    *slot = value;
                }
            },
        )
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| format!("cannot decode EXR: {e}"))?;
    let layer = image.layer_data;
    let (width, height) = (layer.size.x(), layer.size.y());
    let (_, data) = layer.channel_data.pixels;
    Ok(DepthMap {
        width,
        height,
        data,
        warnings,
    })
}

/// Index of the depth channel among `names`, by the rules of spec/io.md 1.2.
fn choose_channel(names: &[String], requested: Option<&str>) -> Result<usize, String> {
    let position = |wanted: &str| names.iter().position(|n| n == wanted);
    let listed = || {
        names
            .iter()
            .map(|n| format!("\"{n}\""))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Some(wanted) = requested {
        return position(wanted)
            .ok_or_else(|| format!("EXR has no channel \"{wanted}\" (channels: {})", listed()));
    }
    if let Some(i) = ["Y", "Z", "depth", "D"].iter().find_map(|n| position(n)) {
        return Ok(i);
    }
    let layered_z: Vec<usize> = (0..names.len())
        .filter(|&i| names[i].ends_with(".Z"))
        .collect();
    if let [only] = layered_z[..] {
        return Ok(only);
    }
    if names.len() == 1 {
        return Ok(0);
    }
    position("R").ok_or_else(|| format!("EXR has no depth channel (channels: {})", listed()))
}
