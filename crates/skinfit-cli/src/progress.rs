//! Progress on stderr: a spinner with the current phase and error, drawn only when stderr is a
//! terminal; `-q` silences it, `-v` also prints every iteration and every stage the core
//! names (its `log` messages: prunings, trades, splits, relocations, the swap stage) as a line.

use crate::pipeline::Observer;
use crate::report::phase_name;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use skinfit_core::IterationRecord;
use std::time::Duration;

pub struct Progress {
    bar: ProgressBar,
    verbose: bool,
}

impl Progress {
    pub fn new(quiet: bool, verbose: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            // indicatif draws nothing when stderr is not a terminal
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template("{spinner} [{elapsed_precise}] {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar.enable_steady_tick(Duration::from_millis(120));
            bar
        };
        let verbose = verbose && !quiet;
        if verbose {
            // the first Progress of the process takes the core's messages (there is one)
            let stages = Box::new(StageLines { bar: bar.clone() });
            if log::set_boxed_logger(stages).is_ok() {
                log::set_max_level(log::LevelFilter::Info);
            }
        }
        Self { bar, verbose }
    }

    /// Removes the spinner.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Observer for Progress {
    fn phase(&self, what: &str) {
        self.bar.set_message(what.to_string());
        if self.verbose {
            self.bar.suspend(|| eprintln!("skinfit: {what}"));
        }
    }

    fn iteration(&self, r: &IterationRecord) {
        let mut line = format!("{} iteration {}:", phase_name(r.phase), r.iteration);
        if let Some(f) = r.objective {
            line += &format!(" f {f:.6e},");
        }
        if let Some(d) = r.decrease {
            line += &format!(" decrease {d:.2e},");
        }
        line += &format!(" ERMS {:.5}", r.erms);
        self.bar.set_message(line.clone());
        if self.verbose {
            self.bar.suspend(|| eprintln!("skinfit:   {line}"));
        }
    }
}

/// The core's stage messages as `-v` lines, printed past the spinner.
struct StageLines {
    bar: ProgressBar,
}

impl log::Log for StageLines {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::Level::Info && m.target().starts_with("skinfit")
    }

    fn log(&self, r: &log::Record) {
        if self.enabled(r.metadata()) {
            self.bar.suspend(|| eprintln!("skinfit:   {}", r.args()));
        }
    }

    fn flush(&self) {}
}
