//! `dcomplete parity`: the network against stored reference stages (spec 6).

use std::path::PathBuf;

use clap::Args;
use dcomplete::model::ModelArgs;
use dcomplete::{EXIT_FRAME_FAILED, EXIT_OK};
use dcomplete_net::{parity, Tensor, WeightMap};

use super::{fatal, load, thread_pool};

/// Compare the forward pass with stored PyTorch reference stages.
///
/// Runs the network on a stored, preprocessed input tensor and compares every stage the
/// expected file holds (max abs / mean abs / relative error). Exit 0 pass, 1 final output
/// over --tol, 2 error.
#[derive(Args)]
pub struct ParityArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// safetensors file with one tensor `input` [1, C, H, W].
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// safetensors file with reference stages (encoder.embed, ..., depth, depth_upsampled).
    #[arg(long, value_name = "FILE")]
    expected: PathBuf,
    /// Max abs error allowed on the final output.
    #[arg(long, default_value_t = 1e-4)]
    tol: f64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Worker threads [all cores].
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
}

/// Runs the command; returns the exit status.
pub fn run(args: ParityArgs) -> i32 {
    let pool = match thread_pool(args.threads) {
        Ok(p) => p,
        Err(status) => return status,
    };
    let model = match load(&args.model) {
        Ok(m) => m,
        Err(status) => return status,
    };
    let input = match read_input(&args.input) {
        Ok(t) => t,
        Err(e) => return fatal(e),
    };
    let expected = match WeightMap::read_safetensors(&args.expected) {
        Ok(w) => w,
        Err(e) => return fatal(e),
    };
    let mut report = match pool.install(|| parity::run(&model, &input, &expected, args.tol)) {
        Ok(r) => r,
        Err(e) => return fatal(e),
    };
    report.model = args.model.model.clone().unwrap_or_default();
    if args.json {
        match serde_json::to_string(&report) {
            Ok(line) => println!("{line}"),
            Err(e) => return fatal(e),
        }
    } else {
        print_table(&report);
    }
    if report.pass {
        EXIT_OK
    } else {
        EXIT_FRAME_FAILED
    }
}

/// One row per stage, then the verdict on the final outputs.
fn print_table(report: &parity::ParityReport) {
    println!(
        "{:<18} {:<20} {:>11} {:>11} {:>11}",
        "stage", "shape", "max abs", "mean abs", "rel"
    );
    for stage in &report.stages {
        let judged = if report.final_stages.contains(&stage.name) {
            " *"
        } else {
            ""
        };
        println!(
            "{:<18} {:<20} {:>11.3e} {:>11.3e} {:>11.3e}{judged}",
            stage.name,
            format!("{:?}", stage.shape),
            stage.max_abs,
            stage.mean_abs,
            stage.rel
        );
    }
    let verdict = if report.pass { "PASS" } else { "FAIL" };
    println!(
        "{verdict}: final output(s) {} within max abs {:e}",
        report.final_stages.join(", "),
        report.tol
    );
}

/// The `input` tensor of a parity input file.
fn read_input(path: &std::path::Path) -> Result<Tensor, String> {
    let mut file = WeightMap::read_safetensors(path).map_err(|e| e.to_string())?;
    file.tensors
        .remove("input")
        .ok_or_else(|| format!("{}: no tensor named `input`", path.display()))
}
