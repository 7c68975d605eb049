//! `dcomplete bench`: timing of the network (or the whole pipeline) per phase, the
//! GFLOP/s reached and the peak resident memory.

use std::collections::BTreeMap;
use std::time::Duration;

use dcomplete_net::{ModelConfig, PhaseTimes};
use serde::Serialize;

/// Multiply-adds x 2 of one forward pass at `w_in` x `h_in`, from the layer shapes
/// (convolutions, GEMMs and attention products; element-wise work is not counted).
pub fn network_flops(c: &ModelConfig, w_in: usize, h_in: usize) -> f64 {
    let (hp, wp) = ((h_in / c.patch_size) as f64, (w_in / c.patch_size) as f64);
    let n_p = hp * wp;
    let t = n_p + 1.0;
    let d = c.embed_dim as f64;
    let m = c.mlp_dim as f64;
    let blocks = (c.intermediate_layers[3] + 1) as f64;
    let p2 = (c.patch_size * c.patch_size) as f64;
    let embed = 2.0 * n_p * d * c.in_channels as f64 * p2;
    let per_block =
        2.0 * t * d * 3.0 * d + 2.0 * 2.0 * t * t * d + 2.0 * t * d * d + 2.0 * 2.0 * t * d * m;
    let encoder = embed + blocks * per_block;

    let f = c.features as f64;
    let ch = c.out_channels.map(|x| x as f64);
    let conv = |cout: f64, cin: f64, k: f64, pixels: f64| 2.0 * cout * cin * k * k * pixels;
    let sizes = [
        (4.0 * hp) * (4.0 * wp),
        (2.0 * hp) * (2.0 * wp),
        hp * wp,
        (hp / 2.0).ceil() * (wp / 2.0).ceil(),
    ];
    let mut decoder = 0.0;
    for k in 0..4 {
        decoder += 2.0 * n_p * d * ch[k];
        decoder += conv(f, ch[k], 3.0, sizes[k]);
    }
    decoder += 2.0 * ch[0] * ch[0] * 16.0 * n_p + 2.0 * ch[1] * ch[1] * 4.0 * n_p;
    decoder += conv(ch[3], ch[3], 3.0, sizes[3]);
    // refinenet4: one RCU on R_3; 3..1: two RCUs each; out_conv after the resize.
    let rcu = |pixels: f64| 2.0 * conv(f, f, 3.0, pixels);
    let out_pixels = [sizes[2], sizes[1], sizes[0], 4.0 * sizes[0]];
    decoder += rcu(sizes[3]) + conv(f, f, 1.0, out_pixels[0]);
    for j in 0..3 {
        decoder += 2.0 * rcu(sizes[2 - j]) + conv(f, f, 1.0, out_pixels[j + 1]);
    }
    let (hh, fh) = (f / 2.0, c.head_hidden as f64);
    decoder += conv(hh, f, 3.0, out_pixels[3]);
    let full = (h_in * w_in) as f64;
    decoder += conv(fh, hh, 3.0, full) + conv(1.0, fh, 1.0, full);
    encoder + decoder
}

/// Min and median of a series, in milliseconds.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Stat {
    pub min: f64,
    pub median: f64,
}

impl Stat {
    /// Over `samples` (empty: zeros).
    pub fn of(samples: &[Duration]) -> Stat {
        let mut ms: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e3).collect();
        ms.sort_by(f64::total_cmp);
        if ms.is_empty() {
            return Stat {
                min: 0.0,
                median: 0.0,
            };
        }
        let n = ms.len();
        let median = if n % 2 == 1 {
            ms[n / 2]
        } else {
            (ms[n / 2 - 1] + ms[n / 2]) / 2.0
        };
        Stat { min: ms[0], median }
    }
}

/// Peak resident set size of this process in MB (VmHWM), when the OS tells.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ViT-S + DPT as the vits fixture.
    fn vits() -> ModelConfig {
        ModelConfig {
            embed_dim: 384,
            depth: 12,
            num_heads: 6,
            mlp_dim: 1536,
            in_channels: 4,
            patch_size: 14,
            pos_grid: 37,
            features: 64,
            out_channels: [48, 96, 192, 384],
            head_hidden: 32,
            intermediate_layers: [2, 5, 8, 11],
            kind: dcomplete_net::ModelKind::Dc,
            head: dcomplete_net::HeadActivation::Sigmoid,
            input_size: 518,
            canonical_focal: 900.0,
            d_min: 0.5,
            d_max: 80.0,
            focal_reference: dcomplete_net::FocalReference::Image,
            source_sha256: None,
        }
    }

    #[test]
    fn flops_match_the_measured_network_at_686x518() {
        // Issue 8: 167.7 GFLOP in all at 686x518.
        let total = network_flops(&vits(), 686, 518) / 1e9;
        assert!((total - 167.7).abs() < 0.5, "{total} GFLOP");
    }

    #[test]
    fn stat_min_and_median() {
        let d = |ms: u64| Duration::from_millis(ms);
        let s = Stat::of(&[d(5), d(1), d(3)]);
        assert_eq!((s.min, s.median), (1.0, 3.0));
        let s = Stat::of(&[d(4), d(1), d(3), d(2)]);
        assert_eq!((s.min, s.median), (1.0, 2.5));
    }
}

/// What `dcomplete bench --json` prints (issue 8's shape).
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// Network input as `WxH`.
    pub size: String,
    pub threads: usize,
    pub runs: usize,
    pub network_ms: Stat,
    pub phases_ms: BTreeMap<String, Stat>,
    /// Network GFLOP per second at the median network time.
    pub gflops: f64,
    pub peak_rss_mb: Option<f64>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "network {} on {} thread(s), {} runs",
            self.size, self.threads, self.runs
        )?;
        writeln!(f, "{:<14} {:>10} {:>10}", "phase", "min ms", "median ms")?;
        for (name, stat) in &self.phases_ms {
            writeln!(f, "{name:<14} {:>10.1} {:>10.1}", stat.min, stat.median)?;
        }
        writeln!(
            f,
            "{:<14} {:>10.1} {:>10.1}",
            "network", self.network_ms.min, self.network_ms.median
        )?;
        let rss = self
            .peak_rss_mb
            .map_or("unknown".to_string(), |mb| format!("{mb:.0} MB"));
        write!(
            f,
            "{:.1} GFLOP/s at the median, peak RSS {rss}",
            self.gflops
        )
    }
}

/// Collects per-run samples and turns them into a report.
#[derive(Default)]
pub struct Samples {
    network: Vec<Duration>,
    phases: BTreeMap<String, Vec<Duration>>,
}

impl Samples {
    /// Adds one run: the network's wall time, its phases and any pipeline phases.
    pub fn add(&mut self, network: Duration, phases: &PhaseTimes, pipeline: &[(&str, Duration)]) {
        self.network.push(network);
        for (name, time) in phases.entries().into_iter().chain(pipeline.iter().copied()) {
            self.phases.entry(name.to_string()).or_default().push(time);
        }
    }

    /// The report for a network of `flops` per run.
    pub fn report(&self, w_in: usize, h_in: usize, threads: usize, flops: f64) -> BenchReport {
        let network_ms = Stat::of(&self.network);
        BenchReport {
            size: format!("{w_in}x{h_in}"),
            threads,
            runs: self.network.len(),
            network_ms,
            phases_ms: self
                .phases
                .iter()
                .map(|(k, v)| (k.clone(), Stat::of(v)))
                .collect(),
            gflops: if network_ms.median > 0.0 {
                flops / 1e9 / (network_ms.median / 1e3)
            } else {
                0.0
            },
            peak_rss_mb: peak_rss_mb(),
        }
    }
}

/// A deterministic network input: image-like values in the three colour channels and, for a
/// 4-channel model, five non-zero sparse patches.
pub fn synthetic_input(channels: usize, w_in: usize, h_in: usize, patch: usize) -> Vec<f32> {
    let plane = w_in * h_in;
    let mut data = vec![0f32; channels * plane];
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    for value in data.iter_mut().take(3 * plane) {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        *value = ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0;
    }
    if channels == 4 {
        let (gw, gh) = (w_in / patch, h_in / patch);
        for k in 0..5 {
            let (row, col) = (gh * (k + 1) / 6, gw * (5 - k) / 6);
            for y in row * patch..(row + 1) * patch {
                let start = 3 * plane + y * w_in + col * patch;
                data[start..start + patch].fill(0.02 + 0.01 * k as f32);
            }
        }
    }
    data
}
