//! Depth writers and readers (spec/io.md 1.1-1.6) against the independent files of
//! fixtures/io (OpenEXR C++, numpy, OpenCV).

mod common;

use std::io::Cursor;

use common::{compare, expected, expected_bits, io_fixture, matrix};
use dcomplete_io::camera::{Distortion, Intrinsics};
use dcomplete_io::depth::{
    encode_exr, encode_npy, encode_ply, encode_png16, encode_preview, read_depth, DepthMap,
};
use dcomplete_io::image::read_image;
use dcomplete_io::Error;

const W: usize = 7;
const H: usize = 5;

/// The fixture depth map, bit-exact from `bits`.
fn values() -> Vec<f32> {
    expected_bits().into_iter().map(f32::from_bits).collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn exr_round_trip_is_bit_exact_and_has_the_profile() {
    let depth = values();
    let bytes = encode_exr(W, H, &depth).unwrap();
    // Read back independently with the exr crate.
    use exr::prelude::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_buffered(Cursor::new(&bytes))
        .unwrap();
    assert_eq!(image.layer_data.len(), 1);
    let layer = &image.layer_data[0];
    assert_eq!(layer.channel_data.list.len(), 1);
    let channel = &layer.channel_data.list[0];
    assert_eq!(channel.name, Text::from("Y"));
    assert_eq!(channel.sampling, Vec2(1, 1));
    assert!(!channel.quantize_linearly);
    let FlatSamples::F32(samples) = &channel.sample_data else {
        panic!("not FLOAT")
    };
    assert_eq!(bits(samples), bits(&depth), "pixel bits");
    assert_eq!(layer.encoding.compression, Compression::ZIP16);
    assert_eq!(layer.encoding.blocks, Blocks::ScanLines);
    assert_eq!(layer.encoding.line_order, LineOrder::Increasing);
    assert_eq!(layer.size, Vec2(W, H));
    assert_eq!(layer.attributes.layer_position, Vec2(0, 0));
    assert_eq!(
        image.attributes.display_window,
        IntegerBounds::from_dimensions((W, H))
    );
    assert_eq!(image.attributes.pixel_aspect, 1.0);
    assert_eq!(layer.attributes.screen_window_center, Vec2(0.0, 0.0));
    assert_eq!(layer.attributes.screen_window_width, 1.0);
    // Version field 2, flags 0: single part, scanline, short names, not deep.
    assert_eq!(&bytes[..4], &[0x76, 0x2f, 0x31, 0x01]);
    assert_eq!(&bytes[4..8], &[2, 0, 0, 0]);
    // Same header profile as the OpenEXR-written reference.
    let reference = MetaData::read_from_file(io_fixture("ref_y_f32_zip.exr"), false).unwrap();
    let ours = MetaData::read_from_buffered(Cursor::new(&bytes), false).unwrap();
    let (r, o) = (&reference.headers[0], &ours.headers[0]);
    assert_eq!(o.channels.list, r.channels.list);
    assert_eq!(
        (o.compression, o.blocks, o.line_order),
        (r.compression, r.blocks, r.line_order)
    );
    assert_eq!(
        (o.layer_size, o.data_window()),
        (r.layer_size, r.data_window())
    );
    assert_eq!(
        o.shared_attributes.display_window,
        r.shared_attributes.display_window
    );
    // Our reader gets the same bits back.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.exr");
    std::fs::write(&path, &bytes).unwrap();
    let map = read_depth(&path, None).unwrap();
    assert_eq!(bits(&map.data), bits(&depth));
}

#[test]
fn exr_sizes_odd_and_larger_than_a_block() {
    // 33 rows = 3 ZIP blocks (16 lines each), odd width.
    let (w, h) = (13, 33);
    let depth: Vec<f32> = (0..w * h).map(|i| 0.5 + i as f32 * 0.37).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.EXR");
    std::fs::write(&path, encode_exr(w, h, &depth).unwrap()).unwrap();
    let map = read_depth(&path, None).unwrap();
    assert_eq!((map.width, map.height), (w, h));
    assert_eq!(bits(&map.data), bits(&depth));
    assert!(map.warnings.is_empty());
}

#[test]
fn encoders_reject_wrong_lengths() {
    assert!(matches!(
        encode_exr(3, 3, &[1.0; 8]),
        Err(Error::Depth { .. })
    ));
    assert!(matches!(
        encode_png16(3, 3, &[1.0; 10]),
        Err(Error::Depth { .. })
    ));
    assert!(matches!(
        encode_preview(0, 3, &[]),
        Err(Error::Depth { .. })
    ));
}

#[test]
fn npy_bytes_equal_numpy_save() {
    let ours = encode_npy(W, H, &values());
    let reference = std::fs::read(io_fixture("ref_7x5_f32.npy")).unwrap();
    assert_eq!(ours, reference);
    // Padding rule on other shapes: 10 + header length is a multiple of 64.
    for (w, h) in [(1, 1), (640, 480), (12345, 1)] {
        let bytes = encode_npy(w, h, &vec![0.0; w * h]);
        let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + len) % 64, 0);
        assert_eq!(bytes[9 + len], b'\n');
        assert_eq!(bytes.len(), 10 + len + 4 * w * h);
    }
}

#[test]
fn png16_samples_equal_the_reference() {
    let (bytes, saturated) = encode_png16(W, H, &values()).unwrap();
    assert_eq!(saturated, 2, "80 m and 123.456 m saturate");
    let decode = |bytes: &[u8]| {
        let image = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).unwrap();
        let image::DynamicImage::ImageLuma16(grey) = image else {
            panic!("not 16-bit grey: {:?}", image.color())
        };
        grey.into_raw()
    };
    let ours = decode(&bytes);
    let reference = decode(&std::fs::read(io_fixture("ref_7x5_mm.png")).unwrap());
    let want: Vec<u16> = matrix(&expected()["png16_mm"])
        .iter()
        .map(|&v| v as u16)
        .collect();
    assert_eq!(reference, want, "fixture consistency");
    assert_eq!(ours, want);
    // Colour type 0, bit depth 16 in IHDR.
    assert_eq!((bytes[24], bytes[25]), (16, 0));
}

#[test]
fn ply_matches_the_reference() {
    let e = expected();
    let k = &e["intrinsics"];
    let intr = Intrinsics {
        fx: k["fx"].as_f64().unwrap(),
        fy: k["fy"].as_f64().unwrap(),
        cx: k["cx"].as_f64().unwrap(),
        cy: k["cy"].as_f64().unwrap(),
        skew: 0.0,
        width: W as u32,
        height: H as u32,
        distortion: Distortion::None,
    };
    let rgb = read_image(&io_fixture("ref_7x5_rgb.png")).unwrap();
    let ours = encode_ply(W, H, &values(), &intr, &rgb.rgb8);
    let reference = std::fs::read(io_fixture("ref_7x5_cloud.ply")).unwrap();
    let header_len = |b: &[u8]| b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let (ho, hr) = (header_len(&ours), header_len(&reference));
    assert_eq!(&ours[..ho], &reference[..hr], "header bytes");
    let count = e["ply_vertex_count"].as_u64().unwrap() as usize;
    assert_eq!(ours.len(), ho + 15 * count);
    assert_eq!(reference.len(), hr + 15 * count);
    let records = |b: &[u8]| -> Vec<([f32; 3], [u8; 3])> {
        b.chunks_exact(15)
            .map(|r| {
                let f = |i: usize| f32::from_le_bytes(r[4 * i..4 * i + 4].try_into().unwrap());
                ([f(0), f(1), f(2)], [r[12], r[13], r[14]])
            })
            .collect()
    };
    let (ro, rr) = (records(&ours[ho..]), records(&reference[hr..]));
    let mut worst = 0.0f64;
    for (i, ((po, co), (pr, cr))) in ro.iter().zip(&rr).enumerate() {
        assert_eq!(co, cr, "vertex {i} colour");
        for (a, b) in po.iter().zip(pr) {
            let rel = (f64::from(*a) - f64::from(*b)).abs() / f64::from(b.abs()).max(1e-30);
            worst = worst.max(rel);
            assert!(rel <= 1e-6, "vertex {i}: {po:?} vs {pr:?}");
        }
    }
    eprintln!("ply: worst relative vertex error {worst:.2e} over {count} vertices");
}

#[test]
fn ply_scales_intrinsics_and_undistorts() {
    // Intrinsics at twice the resolution are scaled to the map; with distortion the vertex
    // reprojects to its pixel.
    let intr = Intrinsics {
        fx: 11.0,
        fy: 10.0,
        cx: 6.7,
        cy: 4.3,
        skew: 0.0,
        width: 14,
        height: 10,
        distortion: Distortion::PlumbBob([-0.2, 0.05, 0.001, -0.001, 0.0]),
    };
    let depth = vec![2.0f32; W * H];
    let ply = encode_ply(W, H, &depth, &intr, &[0; 3 * W * H]);
    let start = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let projector = dcomplete_io::camera::Projector::new(&intr.scaled_to(W as u32, H as u32));
    for (i, r) in ply[start..].chunks_exact(15).enumerate() {
        let f = |j: usize| f64::from(f32::from_le_bytes(r[4 * j..4 * j + 4].try_into().unwrap()));
        let dcomplete_io::camera::Projection::Pixel { u, v } =
            projector.project([f(0), f(1), f(2)])
        else {
            panic!()
        };
        assert!(
            (u - (i % W) as f64).abs() < 1e-5 && (v - (i / W) as f64).abs() < 1e-5,
            "{i}: ({u}, {v})"
        );
    }
}

#[test]
fn preview_within_eight_levels_of_the_reference() {
    let ours = encode_preview(W, H, &values()).unwrap();
    let decode = |bytes: &[u8]| {
        let image = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).unwrap();
        let image::DynamicImage::ImageRgb8(rgb) = image else {
            panic!("not RGB8: {:?}", image.color())
        };
        rgb
    };
    let o = decode(&ours);
    let r = decode(&std::fs::read(io_fixture("ref_7x5_preview.png")).unwrap());
    assert_eq!(o.dimensions(), (W as u32, H as u32));
    let got: Vec<f64> = o.as_raw().iter().map(|&v| f64::from(v)).collect();
    let want: Vec<f64> = r.as_raw().iter().map(|&v| f64::from(v)).collect();
    compare("preview levels", &got, &want, 8.0);
    let valid = matrix(&expected()["valid"]);
    for (i, px) in o.pixels().enumerate() {
        if valid[i] == 0.0 {
            assert_eq!(px.0, [0, 0, 0], "invalid pixel {i} must be black");
        }
    }
    // All pixels equal: t = 0.5 everywhere (Turbo[128]); nothing valid: all black.
    let flat = decode(&encode_preview(3, 2, &[4.0; 6]).unwrap());
    assert!(flat
        .pixels()
        .all(|p| p.0 == flat.get_pixel(0, 0).0 && p.0 != [0, 0, 0]));
    let none = decode(&encode_preview(2, 2, &[f32::NAN, 0.0, -1.0, f32::INFINITY]).unwrap());
    assert!(none.pixels().all(|p| p.0 == [0, 0, 0]));
}

#[test]
fn embedded_turbo_equals_the_fixture_table() {
    // Through the preview: a ramp of 256 inverse depths at exact quantiles maps to each index.
    let text = std::fs::read_to_string(io_fixture("turbo_rgb8.csv")).unwrap();
    let table: Vec<[u8; 3]> = text
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<u8> = l.split(',').skip(1).map(|x| x.parse().unwrap()).collect();
            [c[0], c[1], c[2]]
        })
        .collect();
    assert_eq!(table.len(), 256);
    // Plateaus far below the 2nd and above the 98th percentile pin lo and hi, so q in
    // between lands on t = i / 255 exactly enough for index i.
    let mut inverse: Vec<f64> = vec![0.0; 100];
    inverse.extend((0..256).map(|i| f64::from(i) / 255.0));
    inverse.extend(vec![1.0; 100]);
    let depth: Vec<f32> = inverse
        .iter()
        .map(|q| (1.0 / (q * 1000.0 + 1.0)) as f32)
        .collect();
    let png = encode_preview(depth.len(), 1, &depth).unwrap();
    let image = image::load_from_memory(&png).unwrap().into_rgb8();
    let mut seen = std::collections::BTreeSet::new();
    for px in image.pixels() {
        let i = table
            .iter()
            .position(|c| *c == px.0)
            .expect("colour from the table");
        seen.insert(i);
    }
    assert!(
        seen.contains(&0) && seen.contains(&255) && seen.len() > 200,
        "{} indices",
        seen.len()
    );
}

fn read(name: &str) -> DepthMap {
    read_depth(&io_fixture(name), None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn readers_of_every_reference_file() {
    let want = values();
    for name in [
        "ref_y_f32_zip.exr",
        "ref_depth_f32_zip_tiled.exr",
        "ref_rgb_f32_zips.exr",
        "ref_7x5_f32.npy",
        "ref_7x5_f64_fortran.npy",
    ] {
        let map = read(name);
        assert_eq!((map.width, map.height), (W, H), "{name}");
        assert_eq!(bits(&map.data), bits(&want), "{name}");
        assert!(map.warnings.is_empty(), "{name}: {:?}", map.warnings);
    }
    // HALF -> f32.
    let f16: Vec<f64> = expected()["values_f16"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter())
        .map(|v| {
            v.as_f64()
                .or_else(|| v.as_str().map(|s| s.parse().unwrap()))
                .unwrap()
        })
        .collect();
    let map = read("ref_z_f16_piz.exr");
    for (i, (g, w)) in map.data.iter().zip(&f16).enumerate() {
        assert!(
            f64::from(*g) == *w || (g.is_nan() && w.is_nan()),
            "f16 pixel {i}: {g} vs {w}"
        );
    }
    // 16-bit PNG: 0 -> NaN, else mm / 1000.
    let map = read("ref_7x5_mm.png");
    for (i, (g, mm)) in map
        .data
        .iter()
        .zip(matrix(&expected()["png16_mm"]))
        .enumerate()
    {
        if mm == 0.0 {
            assert!(g.is_nan(), "pixel {i}");
        } else {
            assert_eq!(*g, mm as f32 / 1000.0, "pixel {i}");
        }
    }
}

#[test]
fn exr_channel_rules() {
    // Explicit channel, then Y/Z/depth/D, then a single *.Z, then the only channel, then R.
    let g = read_depth(&io_fixture("ref_rgb_f32_zips.exr"), Some("G")).unwrap();
    let doubled: Vec<u32> = values().iter().map(|v| (v * 2.0).to_bits()).collect();
    assert_eq!(bits(&g.data), doubled);
    let missing = read_depth(&io_fixture("ref_rgb_f32_zips.exr"), Some("Y"))
        .unwrap_err()
        .to_string();
    assert!(
        missing.contains("no channel \"Y\"") && missing.contains("\"B\", \"G\", \"R\""),
        "{missing}"
    );

    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, channels: &[&str]| {
        use exr::prelude::*;
        let list: Vec<AnyChannel<FlatSamples>> = channels
            .iter()
            .enumerate()
            .map(|(i, n)| AnyChannel::new(*n, FlatSamples::F32(vec![i as f32 + 1.0; 6])))
            .collect();
        let layer = Layer::new(
            (3, 2),
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(list)),
        );
        let path = dir.path().join(name);
        Image::from_layer(layer).write().to_file(&path).unwrap();
        path
    };
    // Value i + 1 identifies channel i of the list given.
    let cases: &[(&[&str], f32)] = &[
        (&["A", "D", "depth"], 3.0),
        (&["D", "Z", "Y"], 3.0),
        (&["R", "D"], 2.0),
        (&["R", "G", "ViewLayer.Depth.Z"], 3.0),
        (&["custom"], 1.0),
        (&["B", "G", "R"], 3.0),
    ];
    for (i, (channels, want)) in cases.iter().enumerate() {
        let map = read_depth(&write(&format!("c{i}.exr"), channels), None).unwrap();
        assert_eq!(map.data, vec![*want; 6], "{channels:?}");
    }
    for channels in [&["A.Z", "B.Z"][..], &["G", "B"]] {
        let e = read_depth(&write("bad.exr", channels), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no depth channel"), "{channels:?}: {e}");
    }
}

#[test]
fn exr_data_window_unlike_display_window_warns() {
    use exr::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("offset.exr");
    let attributes = LayerAttributes {
        layer_position: Vec2(2, 1),
        ..Default::default()
    };
    let layer = Layer::new(
        (3, 2),
        attributes,
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(vec![AnyChannel::new(
            "Y",
            FlatSamples::F32(vec![5.0; 6]),
        )])),
    );
    let mut image = Image::from_layer(layer);
    image.attributes.display_window = IntegerBounds::from_dimensions((8, 8));
    image.write().to_file(&path).unwrap();
    let map = read_depth(&path, None).unwrap();
    assert_eq!((map.width, map.height, map.data.len()), (3, 2, 6));
    assert_eq!(map.warnings.len(), 1, "{:?}", map.warnings);
}

#[test]
fn npy_variants() {
    let dir = tempfile::tempdir().unwrap();
    let values = [1.5f64, -2.0, 3.25, 4.0, 5.0, 6.0];
    let npy = |version: u8, descr: &str, order: &str, shape: &str, big: bool, eight: bool| {
        let header =
            format!("{{'descr': '{descr}', 'fortran_order': {order}, 'shape': {shape}, }}\n");
        let mut out = b"\x93NUMPY".to_vec();
        out.extend_from_slice(&[version, 0]);
        if version == 1 {
            out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(header.as_bytes());
        for v in values {
            match (eight, big) {
                (true, true) => out.extend_from_slice(&v.to_be_bytes()),
                (true, false) => out.extend_from_slice(&v.to_le_bytes()),
                (false, true) => out.extend_from_slice(&(v as f32).to_be_bytes()),
                (false, false) => out.extend_from_slice(&(v as f32).to_le_bytes()),
            }
        }
        out
    };
    let read_bytes = |bytes: Vec<u8>| {
        let path = dir.path().join("x.npy");
        std::fs::write(&path, bytes).unwrap();
        read_depth(&path, None)
    };
    let c_order = [1.5f32, -2.0, 3.25, 4.0, 5.0, 6.0];
    for (version, descr, big, eight) in [
        (1, "<f4", false, false),
        (2, ">f4", true, false),
        (3, "<f8", false, true),
        (1, ">f8", true, true),
    ] {
        for shape in ["(2, 3)", "(2, 3, 1)", "(1, 2, 3)"] {
            let map = read_bytes(npy(version, descr, "False", shape, big, eight)).unwrap();
            assert_eq!((map.width, map.height), (3, 2), "{descr} {shape}");
            assert_eq!(map.data, c_order, "{descr} {shape}");
        }
    }
    // Fortran order: stored column by column.
    let map = read_bytes(npy(1, "<f8", "True", "(2, 3)", false, true)).unwrap();
    assert_eq!(map.data, [1.5, 3.25, 5.0, -2.0, 4.0, 6.0]);
    for (bytes, reason) in [
        (npy(1, "<i4", "False", "(2, 3)", false, false), "descr"),
        (npy(1, "<f4", "False", "(6,)", false, false), "shape"),
        (npy(1, "<f4", "False", "(2, 3, 2)", false, false), "shape"),
        (
            npy(1, "<f4", "False", "(20, 30)", false, false),
            "holds 24 bytes",
        ),
        (npy(4, "<f4", "False", "(2, 3)", false, false), "version 4"),
        (b"\x93NUMPY\x01\x00\xff\xff{".to_vec(), "exceeds the file"),
        (b"PK\x03\x04".to_vec(), "not an NPY file"),
    ] {
        let e = read_bytes(bytes).unwrap_err().to_string();
        assert!(
            e.starts_with(&dir.path().join("x.npy").display().to_string()),
            "{e}"
        );
        assert!(e.contains(reason), "{e} lacks {reason}");
    }
}

#[test]
fn reader_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let eight_bit = io_fixture("ref_7x5_rgb.png");
    let e = read_depth(&eight_bit, None).unwrap_err().to_string();
    assert!(
        e.starts_with(&eight_bit.display().to_string()) && e.contains("16-bit greyscale"),
        "{e}"
    );
    for (name, bytes) in [
        ("a.tif", &b"II*\0"[..]),
        ("b.exr", b"not exr"),
        ("c.png", b"\x89PNG\r\n\x1a\n"),
        ("d", b""),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).unwrap();
        let e = read_depth(&path, None).unwrap_err();
        assert!(matches!(e, Error::Depth { .. }), "{name}: {e:?}");
        assert!(
            e.to_string().starts_with(&path.display().to_string()),
            "{e}"
        );
    }
    let missing = dir.path().join("missing.exr");
    assert!(matches!(read_depth(&missing, None), Err(Error::Io { .. })));
    // A truncated EXR never panics.
    let full = std::fs::read(io_fixture("ref_y_f32_zip.exr")).unwrap();
    for keep in [8, 100, full.len() - 10] {
        let path = dir.path().join("t.exr");
        std::fs::write(&path, &full[..keep]).unwrap();
        assert!(read_depth(&path, None).is_err(), "kept {keep} bytes");
    }
}

#[test]
fn exr_uint_and_half_samples_convert_to_f32() {
    use exr::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("uint.exr");
    let ids = vec![0u32, 1, 7, 16_777_217, u32::MAX, 42];
    let half = vec![f16::from_f32(0.1); 6];
    let channels = SmallVec::from_vec(vec![
        AnyChannel::new("Z", FlatSamples::U32(ids.clone())),
        AnyChannel::new("A", FlatSamples::F16(half.clone())),
    ]);
    let layer = Layer::new(
        (2, 3),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels),
    );
    Image::from_layer(layer).write().to_file(&path).unwrap();
    let z = read_depth(&path, None).unwrap();
    assert_eq!(z.data, ids.iter().map(|&u| u as f32).collect::<Vec<_>>());
    let a = read_depth(&path, Some("A")).unwrap();
    assert_eq!(a.data, half.iter().map(|h| h.to_f32()).collect::<Vec<_>>());
}
