//! `dcomplete inspect`: what a checkpoint is.

use std::path::PathBuf;

use clap::Args;

use super::fatal;

/// Show what a checkpoint is: layout, configuration, parameters, kind.
///
/// Shows a checkpoint's layout (original or Hugging Face), resolved configuration, parameter
/// count, dtypes and metadata, and whether it is a 4-channel depth-completion model or a
/// 3-channel relative DAV2.
#[derive(Args)]
pub struct InspectArgs {
    /// A safetensors file, a PyTorch .pth, or a Hugging Face folder.
    #[arg(value_name = "MODEL")]
    model: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Runs the command; returns the exit status.
pub fn run(args: InspectArgs) -> i32 {
    let report = match dcomplete_checkpoint::inspect(&args.model) {
        Ok(r) => r,
        Err(e) => return fatal(e),
    };
    if args.json {
        return match serde_json::to_string(&report) {
            Ok(line) => {
                println!("{line}");
                dcomplete::EXIT_OK
            }
            Err(e) => fatal(e),
        };
    }
    println!("file        {}", report.path.display());
    println!(
        "format      {:?}, layout {:?}",
        report.format, report.layout
    );
    println!("sha256      {}", report.sha256);
    println!(
        "kind        {} ({} input channels)",
        report.kind,
        report.in_channels.map_or("?".into(), |c| c.to_string())
    );
    println!(
        "tensors     {}, parameters {}",
        report.tensors, report.parameters
    );
    let dtypes: Vec<String> = report
        .dtypes
        .iter()
        .map(|(d, n)| format!("{d:?} x{n}"))
        .collect();
    println!("dtypes      {}", dtypes.join(", "));
    match (&report.config, &report.config_error) {
        (Some(config), _) => match serde_json::to_string(config) {
            Ok(text) => println!("config      {text}"),
            Err(e) => return fatal(e),
        },
        (None, Some(error)) => println!("config      unresolved: {error}"),
        (None, None) => {}
    }
    for (key, value) in &report.metadata {
        println!("metadata    {key} = {value}");
    }
    for warning in &report.warnings {
        eprintln!("warning: {}: {warning}", args.model.display());
    }
    dcomplete::EXIT_OK
}
