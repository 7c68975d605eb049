//! Loads a model and runs one forward pass on a stored input, for peak-memory measurement:
//! `/usr/bin/time -v cargo run --release -p dcomplete-net --example forward_once -- MODEL INPUT [THREADS]`

use std::path::Path;
use std::time::Instant;

use dcomplete_net::{DepthModel, PartialConfig, WeightMap};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, input, rest @ ..] = args.as_slice() else {
        return Err("usage: forward_once MODEL INPUT [THREADS]".into());
    };
    let threads = rest.first().map(|t| t.parse()).transpose()?.unwrap_or(1);
    let (model, _) = DepthModel::load(Path::new(model), &PartialConfig::default())?;
    let input = WeightMap::read_safetensors(Path::new(input))?
        .tensors
        .remove("input")
        .ok_or("no tensor `input`")?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let start = Instant::now();
    let depth = pool.install(|| model.forward(&input))?;
    println!(
        "depth {:?} in {:.1} ms",
        depth.shape(),
        start.elapsed().as_secs_f64() * 1e3
    );
    Ok(())
}
