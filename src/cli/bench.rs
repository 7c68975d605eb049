//! `dcomplete bench`: how fast the network (or the whole pipeline) runs on this machine.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use dcomplete::bench::{network_flops, synthetic_input, Samples};
use dcomplete::frame::FramePipeline;
use dcomplete::model::ModelArgs;
use dcomplete_io::camera::{Distortion, Intrinsics};
use dcomplete_io::image::read_image;
use dcomplete_io::points::{PointsFile, PointsFormat};
use dcomplete_net::{PhaseTimes, Tensor};

use super::{fatal, load, thread_pool};

/// Time the network (or the whole pipeline) on this machine.
///
/// Times the network per phase (embed, attention, mlp, encoder_other, reassemble, fusion,
/// head) on a synthetic input of --size, or the whole pipeline on --image (adds read,
/// preprocess, postprocess, write). Prints min and median, GFLOP/s and peak RSS; use it to
/// choose --input-size and --threads on a robot's computer.
#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Network input size WxH (multiples of 14).
    #[arg(
        long,
        value_name = "WxH",
        default_value = "686x518",
        conflicts_with = "image"
    )]
    size: String,
    /// Time the whole pipeline on this image (with a pinhole camera fx = width and 5 points).
    #[arg(long, value_name = "FILE")]
    image: Option<PathBuf>,
    /// Timed runs.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Untimed runs first.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// Worker threads [all cores].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Print one JSON object on the last line.
    #[arg(long)]
    json: bool,
}

/// Runs the command; returns the exit status.
pub fn run(args: BenchArgs) -> i32 {
    let pool = match thread_pool(args.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    let model = match load(&args.model) {
        Ok(m) => m,
        Err(status) => return status,
    };
    let result = pool.install(|| match &args.image {
        Some(image) => bench_pipeline(&model, image, &args),
        None => bench_network(&model, &args),
    });
    let report = match result {
        Ok(r) => r,
        Err(e) => return fatal(e),
    };
    if args.json {
        match serde_json::to_string(&report) {
            Ok(line) => println!("{line}"),
            Err(e) => return fatal(e),
        }
    } else {
        println!("{report}");
    }
    dcomplete::EXIT_OK
}

fn parse_size(size: &str) -> Result<(usize, usize), String> {
    let bad = || format!("--size {size:?}: expected WxH, e.g. 686x518");
    let (w, h) = size.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ))
}

fn bench_network(
    model: &dcomplete_net::DepthModel,
    args: &BenchArgs,
) -> Result<dcomplete::bench::BenchReport, String> {
    let (w_in, h_in) = parse_size(&args.size)?;
    let config = model.config();
    let data = synthetic_input(config.in_channels, w_in, h_in, config.patch_size);
    let input =
        Tensor::new(vec![1, config.in_channels, h_in, w_in], data).map_err(|e| e.to_string())?;
    let mut samples = Samples::default();
    for run in 0..args.warmup + args.runs {
        let mut phases = PhaseTimes::default();
        let start = Instant::now();
        model
            .forward_timed(&input, &mut phases)
            .map_err(|e| e.to_string())?;
        if run >= args.warmup {
            samples.add(start.elapsed(), &phases, &[]);
        }
    }
    Ok(samples.report(
        w_in,
        h_in,
        rayon::current_num_threads(),
        network_flops(config, w_in, h_in),
    ))
}

fn bench_pipeline(
    model: &dcomplete_net::DepthModel,
    image_path: &std::path::Path,
    args: &BenchArgs,
) -> Result<dcomplete::bench::BenchReport, String> {
    let pipeline = FramePipeline::new(model);
    let out = std::env::temp_dir().join(format!("dcomplete-bench-{}", std::process::id()));
    let mut samples = Samples::default();
    let mut size = (0, 0);
    for run in 0..args.warmup + args.runs {
        let start = Instant::now();
        let image = read_image(image_path).map_err(|e| e.to_string())?;
        let read = start.elapsed();
        let (w, h) = (image.width as f64, image.height as f64);
        let intrinsics = Intrinsics {
            fx: w,
            fy: w,
            cx: w / 2.0 - 0.5,
            cy: h / 2.0 - 0.5,
            skew: 0.0,
            width: image.width as u32,
            height: image.height as u32,
            distortion: Distortion::None,
        };
        let points = PointsFile {
            format: PointsFormat::Uvd,
            rows: (1..=5)
                .map(|k| [w * k as f64 / 6.0, h * k as f64 / 6.0, 2.0 * k as f64])
                .collect(),
        };
        let mut phases = PhaseTimes::default();
        let prediction = pipeline.predict_timed(&image, &intrinsics, &points, Some(&mut phases))?;
        let write_start = Instant::now();
        let options = dcomplete::outputs::OutputOptions::new(&[], false, false)?;
        dcomplete::infer::prepare_out(&out, &[String::new()], &options.subdirs())?;
        dcomplete::outputs::write_frame(&out, "bench", &options, &prediction, &image.rgb8)?;
        let write = write_start.elapsed();
        size = (prediction.input_width, prediction.input_height);
        let ms = |x: f64| std::time::Duration::from_secs_f64(x / 1e3);
        if run >= args.warmup {
            samples.add(
                ms(prediction.phases.network),
                &phases,
                &[
                    ("read", read),
                    ("preprocess", ms(prediction.phases.preprocess)),
                    ("postprocess", ms(prediction.phases.postprocess)),
                    ("write", write),
                ],
            );
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    let flops = network_flops(model.config(), size.0, size.1);
    Ok(samples.report(size.0, size.1, rayon::current_num_threads(), flops))
}

#[cfg(test)]
mod tests {
    use super::parse_size;

    #[test]
    fn sizes_parse() {
        assert_eq!(parse_size("686x518"), Ok((686, 518)));
        assert!(parse_size("686").is_err());
        assert!(parse_size("ax5").is_err());
    }
}
