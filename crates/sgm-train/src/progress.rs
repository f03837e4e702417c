//! Progress: indicatif bars (epochs, and batches with loss, lr and ETA) on a terminal, plain
//! log lines otherwise (CI logs, `| tee`, nohup).

use std::io::IsTerminal;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// Training progress reporter.
pub struct Progress {
    bars: Option<(MultiProgress, ProgressBar, ProgressBar)>,
    quiet: bool,
}

impl Progress {
    /// Bars when stdout is a terminal (and not `quiet`), plain lines otherwise.
    pub fn new(epochs: usize, first_epoch: usize, quiet: bool) -> Self {
        if quiet || !std::io::stdout().is_terminal() {
            return Self { bars: None, quiet };
        }
        let multi = MultiProgress::new();
        let epoch = multi.add(ProgressBar::new(epochs as u64));
        epoch.set_style(
            ProgressStyle::with_template(
                "epoch {pos}/{len} [{elapsed_precise} < {eta_precise}] {bar:30} {msg}",
            )
            .expect("valid template"),
        );
        epoch.set_position(first_epoch as u64);
        let batch = multi.add(ProgressBar::new(0));
        batch.set_style(
            ProgressStyle::with_template("  batch {pos}/{len} {bar:30} {per_sec} ETA {eta} {msg}")
                .expect("valid template"),
        );
        Self {
            bars: Some((multi, epoch, batch)),
            quiet,
        }
    }

    /// A new epoch with `batches` steps.
    pub fn start_epoch(&self, batches: usize) {
        if let Some((_, _, b)) = &self.bars {
            b.set_length(batches as u64);
            b.set_position(0);
        }
    }

    /// One step done.
    pub fn batch(&self, loss: f32, lr: f64) {
        if let Some((_, _, b)) = &self.bars {
            b.set_message(format!("loss {loss:.4} lr {lr:.2e}"));
            b.inc(1);
        }
    }

    /// An epoch summary line.
    pub fn end_epoch(&self, line: &str) {
        match &self.bars {
            Some((multi, epoch, _)) => {
                epoch.inc(1);
                epoch.set_message(line.to_string());
                let _ = multi.println(line);
            }
            None if !self.quiet => println!("{line}"),
            None => {}
        }
    }

    /// Any other message.
    pub fn note(&self, line: &str) {
        match &self.bars {
            Some((multi, _, _)) => {
                let _ = multi.println(line);
            }
            None if !self.quiet => println!("{line}"),
            None => {}
        }
    }

    /// Removes the bars.
    pub fn finish(&self) {
        if let Some((_, e, b)) = &self.bars {
            b.finish_and_clear();
            e.finish();
        }
    }
}
