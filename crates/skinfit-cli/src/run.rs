//! Wires the parsed command line to the commands and turns their results into output and an
//! exit code.

use crate::cli::{Cli, Command, CompressArgs};
use crate::compress::{compress, Compressed};
use crate::error::{Error, Result};
use crate::output::{self, PendingFile};
use crate::progress::Progress;
use crate::report::FailureReport;
use crate::{bake, html, inspect};
use std::path::{Path, PathBuf};

/// Runs one command line; returns the process exit code.
pub fn run(cli: Cli) -> i32 {
    match cli.command {
        Command::Compress(args) => run_compress(&args),
        Command::Bake(args) => finish(bake::bake(&args).map(|line| println!("{line}"))),
        Command::Inspect(args) => finish(inspect::inspect(&args).map(|text| print!("{text}"))),
    }
}

/// Prints an error as one line and maps it to its exit code.
fn finish(result: Result<()>) -> i32 {
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("skinfit: error: {e}");
            e.exit_code()
        }
    }
}

/// One input (or one OBJ frame set) and where its result goes.
struct Job {
    inputs: Vec<PathBuf>,
    output: PathBuf,
}

fn jobs(args: &CompressArgs) -> Result<Vec<Job>> {
    match &args.out_dir {
        Some(dir) => {
            if !dir.is_dir() {
                return Err(Error::Usage(format!(
                    "--out-dir {} is not a directory",
                    dir.display()
                )));
            }
            Ok(args
                .files
                .iter()
                .map(|f| {
                    let stem = f
                        .file_stem()
                        .map(|s| s.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "out".into());
                    Job {
                        inputs: vec![f.clone()],
                        output: dir.join(format!("{stem}.glb")),
                    }
                })
                .collect())
        }
        None => match args.files.as_slice() {
            [] | [_] => Err(Error::Usage(
                "compress needs INPUT OUTPUT (or several inputs with --out-dir DIR)".into(),
            )),
            [inputs @ .., output] => Ok(vec![Job {
                inputs: inputs.to_vec(),
                output: output.clone(),
            }]),
        },
    }
}

fn run_compress(args: &CompressArgs) -> i32 {
    if let Some(t) = args.threads {
        if t == 0 {
            return finish(Err(Error::Usage("--threads must be at least 1".into())));
        }
        // Fails only if a pool exists already, which then serves as well.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    let jobs = match jobs(args) {
        Ok(j) => j,
        Err(e) => return finish(Err(e)),
    };
    // Report files are overwritten, but their directories must take them.
    for path in args.report.iter().chain(&args.report_html) {
        if let Err(e) = output::check_writable(path) {
            return finish(Err(e));
        }
    }
    let several = jobs.len() > 1;
    if several && args.report_html.is_some() {
        return finish(Err(Error::Usage(
            "--report-html takes a single input".into(),
        )));
    }
    let progress = Progress::new(args.quiet, args.verbose);
    let mut records = Vec::new();
    let mut worst = 0;
    for job in &jobs {
        let result = compress(&job.inputs, &job.output, args, &progress);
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
                        args.fit_options()
                    );
                    let page = html::page(&report, &error_detail, &options);
                    if let Err(e) =
                        PendingFile::write(path, page.as_bytes()).and_then(|f| f.commit(true))
                    {
                        eprintln!("skinfit: error: {e}");
                        worst = worst.max(e.exit_code());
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
                eprintln!("skinfit: error: {e}");
                worst = worst.max(e.exit_code());
                records.push(
                    serde_json::to_value(FailureReport {
                        status: "error",
                        input: job.inputs[0].display().to_string(),
                        output: job.output.display().to_string(),
                        message: e.to_string(),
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
            eprintln!("skinfit: error: {e}");
            worst = worst.max(e.exit_code());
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
