//! What the binaries share on the command line: flag parsers, so that the same flag says the
//! same thing everywhere, and the progress-bar style.

/// A `--seed`: a whole number from 0 to 2^64 − 1. Negative numbers reach this parser (the
/// flags allow them) so that `--seed -1` says the range instead of clap's "unexpected
/// argument '-1'".
pub fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| {
        format!(
            "{s:?} is not a seed: seeds are whole numbers from 0 to {}",
            u64::MAX
        )
    })
}

/// A progress-bar style from an indicatif template, with `{rate}`: steps per second to one
/// decimal (`21.7/s`; indicatif's own `{per_sec}` prints `21.6595/s`).
pub fn progress_style(template: &str) -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(template)
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .with_key(
            "rate",
            |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{:.1}/s", state.per_sec());
            },
        )
}

/// The exit status of a process whose reader went away (128 + SIGPIPE, as a shell reports
/// `yes | head`).
pub const BROKEN_PIPE_EXIT: i32 = 141;

/// Makes output into a closed pipe (`reg dataset info F | head`) end the process quietly with
/// [`BROKEN_PIPE_EXIT`], as Unix tools do, instead of Rust's "failed printing to stdout"
/// panic; every other panic is reported as before.
pub fn quiet_on_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to std") && message.contains("Broken pipe") {
            std::process::exit(BROKEN_PIPE_EXIT);
        }
        default(info);
    }));
}

#[cfg(test)]
mod tests {
    #[test]
    fn seeds_are_whole_numbers_in_range() {
        assert_eq!(super::parse_seed("18446744073709551615"), Ok(u64::MAX));
        for bad in ["-1", "1.5", "18446744073709551616", "x"] {
            let e = super::parse_seed(bad).unwrap_err();
            assert!(
                e.contains("whole numbers from 0 to 18446744073709551615"),
                "{e}"
            );
        }
    }
}
