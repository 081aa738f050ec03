//! The `skinfit` binary: parse the command line, run, exit with the documented code.

use clap::Parser;

fn main() {
    skinfit_cli::run::install_interrupt_handler();
    let cli = match skinfit_cli::cli::Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print and exit 0
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            std::process::exit(0);
        }
        // usage errors: clap's message up to its first blank line (it names the argument)
        // joined into one line, exit 2
        Err(e) if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            eprintln!(
                "skinfit: error: no command given: compress, bake or inspect (see skinfit --help)"
            );
            std::process::exit(2);
        }
        Err(e) => {
            let text = e.render().to_string();
            let message: Vec<&str> = text
                .lines()
                .map(str::trim)
                .take_while(|l| !l.is_empty() && !l.starts_with("Usage:"))
                .collect();
            let message = message.join(" ");
            let problem = message.strip_prefix("error: ").unwrap_or(&message);
            eprintln!("skinfit: error: {problem} (see skinfit --help)");
            std::process::exit(2);
        }
    };
    std::process::exit(skinfit_cli::run::run(cli));
}
