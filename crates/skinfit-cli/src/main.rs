//! The `skinfit` binary: parse the command line, run, exit with the documented code.

use clap::Parser;

fn main() {
    skinfit_cli::output::install_interrupt_handler();
    let cli = match skinfit_cli::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version exit 0; usage errors exit 2 with clap's message
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            std::process::exit(code);
        }
    };
    std::process::exit(skinfit_cli::run::run(cli));
}
