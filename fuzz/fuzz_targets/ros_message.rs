//! Every ROS message decoder of replay in both wires (spec/io.md 2.2-2.9), then the image and
//! camera_info steps replay runs on a decoded message. The first byte picks the type and the
//! wire, the rest is the message.
#![no_main]

use dcomplete_io::ros::{self, Wire};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, msg)) = data.split_first() else {
        return;
    };
    let wire = if pick & 1 == 0 { Wire::Cdr } else { Wire::Ros1 };
    match (pick >> 1) % 7 {
        0 => {
            if let Ok(img) = ros::decode_image_msg(msg, wire) {
                let _ = ros::decode_raw_image(&img);
            }
        }
        1 => {
            if let Ok(img) = ros::decode_compressed_image_msg(msg, wire) {
                let _ = ros::decode_compressed_image(&img, "/fuzz/compressed");
            }
        }
        2 => {
            if let Ok(info) = ros::decode_camera_info(msg, wire) {
                // Both camera models, at the calibrated size and at a rescaled one.
                for rectified in [false, true] {
                    for (w, h) in [(info.width, info.height), (640, 480)] {
                        let _ = ros::intrinsics_for_image(&info, "/fuzz/info", rectified, w, h);
                    }
                }
            }
        }
        3 => {
            let _ = ros::decode_point_cloud2(msg, wire);
        }
        4 => {
            let _ = ros::decode_point_cloud(msg, wire);
        }
        5 => {
            let _ = ros::decode_tf_message(msg, wire);
        }
        _ => {
            let _ = ros::decode_header(msg, wire);
        }
    }
});
