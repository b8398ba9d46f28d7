//! `reg-eval`: `reg eval` as its own binary (the code is src/bin/reg/eval.rs).

#[path = "reg/eval.rs"]
mod eval;

use clap::Parser;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "reg-eval",
    version,
    about = "Evaluate a reg checkpoint in a native MuJoCo environment"
)]
struct Cli {
    #[command(flatten)]
    args: eval::Args,
}

fn main() -> ExitCode {
    reg::cli::quiet_on_broken_pipe();
    match eval::run(Cli::parse().args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
