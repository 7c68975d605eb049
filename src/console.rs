//! What a run prints: a progress bar on a terminal, warnings and errors on stderr, JSON lines
//! on stdout with `--json`.

use std::io::{IsTerminal, Write};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The run's output channels.
pub struct Console {
    bar: ProgressBar,
    json: bool,
}

impl Console {
    /// A console for `total` units of work (frames, or nanoseconds of log time for replay).
    pub fn new(total: u64, json: bool, unit: &str) -> Console {
        let bar = if std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            let template = format!(
                "{{bar:40}} {{pos}}/{{len}} {unit} {{elapsed_precise}} eta {{eta}} {{msg}}"
            );
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style);
            }
            bar
        } else {
            ProgressBar::hidden()
        };
        Console { bar, json }
    }

    /// Prints a line on stderr without tearing the progress bar.
    pub fn eprint(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }

    /// `warning: <file>: <id>: <detail>`.
    pub fn warn(&self, file: &str, warning: &str) {
        self.eprint(&format!("warning: {file}: {warning}"));
    }

    /// `error: <file>: <reason>`.
    pub fn error(&self, file: &str, reason: &str) {
        self.eprint(&format!("error: {file}: {reason}"));
    }

    /// With `--json`, prints one line on stdout.
    pub fn json_line(&self, line: &str) {
        if self.json {
            self.bar.suspend(|| {
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "{line}");
                let _ = out.flush();
            });
        }
    }

    /// Moves the bar to `position`.
    pub fn progress(&self, position: u64) {
        self.bar.set_position(position);
    }

    /// Clears the bar before the summary line.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
