//! `layermesh`: command-line tool over the library, one subcommand per stage.

mod animate;
mod args;
mod bake;
mod batch;
mod cli;
mod demo;
mod fit;
mod hull;
mod info;
mod metro;
mod option_flags;
mod param;
mod pipeline;
mod simplify;

use std::process::ExitCode;

use clap::FromArgMatches;
use clap::error::ErrorKind;

use crate::cli::{Cli, Command};

/// Rust ignores SIGPIPE, so printing to a closed pipe (`layermesh info X | head -1`) would
/// panic in println!; restore the default so the tool ends quietly like other Unix filters.
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to the default at start-up, before any thread.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn default_sigpipe() {}

/// Exit status of a usage error (clap's own default is 2; layermesh documents 1 for every
/// error). `layermesh` alone prints the help on stderr and exits with 2, as it always has.
const EXIT_USAGE: u8 = 1;
const EXIT_NO_COMMAND: u8 = 2;

/// The command line parsed, or the exit status of help, version or a usage error (printed).
fn parse() -> Result<Cli, ExitCode> {
    let parsed = command_matches().and_then(|m| Cli::from_arg_matches(&m));
    parsed.map_err(|e| {
        let code = match e.kind() {
            ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => ExitCode::SUCCESS,
            ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => ExitCode::from(EXIT_NO_COMMAND),
            _ => ExitCode::from(EXIT_USAGE),
        };
        // Help and version go to stdout, errors to stderr; a closed pipe is not an error here.
        let _ = e.print();
        code
    })
}

fn command_matches() -> Result<clap::ArgMatches, clap::Error> {
    cli::command().try_get_matches()
}

fn main() -> ExitCode {
    default_sigpipe();
    let cli = match parse() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let (name, result) = match cli.command {
        Command::Info(a) => ("info", info::info(&a).map(|()| ExitCode::SUCCESS)),
        Command::Metro(a) => ("metro", metro::metro_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Param(a) => ("param", param::param_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Simplify(a) => ("simplify", simplify::simplify_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Bake(a) => ("bake", bake::bake_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Rebuild(a) => ("rebuild", bake::rebuild_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Fit(a) => ("fit", fit::fit_cmd(&a)),
        Command::Animate(a) => ("animate", animate::animate_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Pipeline(a) => ("pipeline", pipeline::pipeline_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Batch(a) => ("batch", batch::batch_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Hull(a) => ("hull", hull::hull_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Demo(a) => ("demo", demo::demo_cmd(&a).map(|()| ExitCode::SUCCESS)),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut cli::command(), "layermesh", &mut std::io::stdout());
            return ExitCode::SUCCESS;
        }
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("layermesh {name}: error: {e}");
            ExitCode::FAILURE
        }
    }
}
