//! Full forward pass at 686x518 with the vits fixture weights, on 1 and 2 threads, each in
//! its own rayon pool. Prints median and min of the runs and the encoder/decoder split.
//!
//! `cargo bench -p dcomplete-net --bench forward [-- RUNS [WxH ...]]` (default 5 runs after
//! 1 warm-up, size 686x518 with the fixture input; other sizes use a synthetic input).

use std::path::Path;
use std::time::{Duration, Instant};

use dcomplete_net::{DepthModel, PartialConfig, PhaseTimes, Tensor, WeightMap};

/// User + system CPU seconds of the whole process so far.
fn process_cpu_seconds() -> f64 {
    // SAFETY: plain syscall writing into `usage`.
    let usage = unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        usage
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    let dir = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/fixtures/vits"
    ));
    if !dir.is_dir() {
        println!("skipped: {} is absent", dir.display());
        return;
    }
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let runs: usize = args.iter().find_map(|a| a.parse().ok()).unwrap_or(5);
    let mut sizes: Vec<(usize, usize)> = args
        .iter()
        .filter_map(|a| a.split_once('x'))
        .filter_map(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .collect();
    if sizes.is_empty() {
        sizes.push((686, 518));
    }
    let (model, _) = DepthModel::load(&dir.join("model.safetensors"), &PartialConfig::default())
        .expect("vits model");
    let input = WeightMap::read_safetensors(&dir.join("input.safetensors"))
        .expect("vits input")
        .tensors
        .remove("input")
        .expect("tensor `input`");
    assert_eq!(input.shape(), &[1, 4, 518, 686]);
    for (w, h) in sizes {
        let input = if (w, h) == (686, 518) {
            input.clone()
        } else {
            // A smooth synthetic input of the requested network size.
            let data = (0..4 * h * w)
                .map(|i| ((i % 977) as f32 * 0.013).sin())
                .collect();
            Tensor::new(vec![1, 4, h, w], data).expect("synthetic input")
        };
        run_size(&model, &input, runs);
    }
}

fn run_size(model: &DepthModel, input: &Tensor, runs: usize) {
    let (h, w) = (input.shape()[2], input.shape()[3]);
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("rayon pool");
        let cpu_start = process_cpu_seconds();
        let (totals, phases) = pool.install(|| measure(model, input, runs));
        // On a shared machine wall time includes waiting; CPU time per run is what the
        // forward pass itself costs (summed over threads).
        let cpu_per_run = (process_cpu_seconds() - cpu_start) / (runs + 1) as f64;
        let enc: Vec<Duration> = phases.iter().map(PhaseTimes::encoder).collect();
        let dec: Vec<Duration> = phases.iter().map(PhaseTimes::decoder).collect();
        print!(
            "{w}x{h} threads={threads} runs={runs}: median {:.1} ms, min {:.1} ms (encoder {:.1} ms, decoder {:.1} ms;",
            ms(median(totals.clone())),
            ms(*totals.iter().min().unwrap()),
            ms(median(enc)),
            ms(median(dec)),
        );
        for (i, (name, _)) in PhaseTimes::default().entries().iter().enumerate() {
            let v: Vec<Duration> = phases.iter().map(|p| p.entries()[i].1).collect();
            print!(" {name} {:.1}", ms(median(v)));
        }
        println!(") cpu {:.1} ms/run", cpu_per_run * 1e3);
    }
}

fn measure(model: &DepthModel, input: &Tensor, runs: usize) -> (Vec<Duration>, Vec<PhaseTimes>) {
    model.forward(input).expect("warm-up forward");
    let mut totals = Vec::new();
    let mut phases = Vec::new();
    for _ in 0..runs {
        let mut times = PhaseTimes::default();
        let start = Instant::now();
        model.forward_timed(input, &mut times).expect("forward");
        totals.push(start.elapsed());
        phases.push(times);
    }
    (totals, phases)
}
