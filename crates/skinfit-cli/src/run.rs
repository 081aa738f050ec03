//! Wires the parsed command line to the commands and turns their results into output and an
//! exit code.

use crate::cli::{describe, Cli, Command, CompressArgs};
use crate::error::{Error, Result};
use crate::output::{self, PendingFile};
use crate::pipeline::{compress, Compressed};
use crate::progress::Progress;
use crate::report::FailureReport;
use crate::{bake, html, inspect};
use std::path::Path;

pub use crate::output::install_interrupt_handler;

/// Runs one command line; returns the process exit code.
pub fn run(cli: Cli) -> i32 {
    match cli.command {
        Command::Compress(args) => run_compress(&args),
        Command::Bake(args) => finish(
            bake::bake(
                &args.input,
                &args.output,
                &args.read.read_options(),
                args.force,
            )
            .map(|line| println!("{line}")),
        ),
        Command::Inspect(args) => finish(
            inspect::inspect(&args.input, &args.read.read_options(), args.bones)
                .map(|text| print!("{text}")),
        ),
    }
}

/// Prints an error as one line and maps it to its exit code.
fn finish(result: Result<()>) -> i32 {
    match result {
        Ok(()) => 0,
        Err(e) => fail(&e),
    }
}

/// Prints an error as one line; returns its exit code.
fn fail(e: &Error) -> i32 {
    eprintln!("skinfit: error: {}", describe(e));
    e.exit_code()
}

fn run_compress(args: &CompressArgs) -> i32 {
    if let Some(t) = args.threads {
        // Fails only if a pool exists already, which then serves as well.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    let jobs = match args.jobs() {
        Ok(j) => j,
        Err(e) => return fail(&e),
    };
    // Report files are overwritten, but their directories must take them.
    for path in args.report.iter().chain(&args.report_html) {
        if let Err(e) = output::check_writable(path) {
            return fail(&e);
        }
    }
    let several = jobs.len() > 1;
    let opts = args.options();
    let progress = Progress::new(args.quiet, args.verbose);
    let mut records = Vec::new();
    let mut worst = 0;
    for job in &jobs {
        let result = compress(&job.inputs, &job.output, &opts, &progress);
        progress.finish();
        match result {
            Ok(Compressed {
                report,
                error_detail,
            }) => {
                if let Some(path) = &args.report_html {
                    let options = format!(
                        "{}\n\n{:#?}",
                        std::env::args().collect::<Vec<_>>().join(" "),
                        opts.fit
                    );
                    let page = html::page(&report, &error_detail, &options);
                    if let Err(e) =
                        PendingFile::write(path, page.as_bytes()).and_then(|f| f.commit(true))
                    {
                        worst = worst.max(fail(&e));
                    }
                }
                if !args.quiet {
                    if several {
                        println!(
                            "ok    {} → {}: ERMS {:.4}, RMS/diag {:.4} ‰, {:.2} s",
                            report.input,
                            report.output,
                            report.error.erms,
                            report.error.erms_diag,
                            report.seconds
                        );
                    } else {
                        print!("{}", report.summary());
                    }
                }
                records.push(serde_json::to_value(&report).unwrap_or_default());
            }
            Err(e) => {
                worst = worst.max(fail(&e));
                records.push(
                    serde_json::to_value(FailureReport {
                        status: "error",
                        input: job.inputs[0].display().to_string(),
                        output: job.output.display().to_string(),
                        message: describe(&e),
                        exit_code: e.exit_code(),
                    })
                    .unwrap_or_default(),
                );
            }
        }
    }
    if let Some(path) = &args.report {
        let value = if several {
            serde_json::Value::Array(records)
        } else {
            records.remove(0)
        };
        if let Err(e) = write_json(path, &value) {
            worst = worst.max(fail(&e));
        }
    }
    worst
}

/// Writes a JSON value atomically (pretty-printed, newline-terminated).
fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let mut text =
        serde_json::to_string_pretty(value).map_err(|e| Error::Internal(e.to_string()))?;
    text.push('\n');
    PendingFile::write(path, text.as_bytes())?.commit(true)
}
