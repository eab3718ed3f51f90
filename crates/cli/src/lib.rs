//! The `l0flow` command-line tool, usable as a library: [`main_with_args`] runs a command
//! line, and each subcommand's `run` is public for tools that drive l0flow themselves.
//! No numerics live here: every command is a thin layer over `l0flow-core` (and
//! `l0flow-gpu` for `--backend gpu`).

pub mod alloc;
pub mod backend;
pub mod cmd;
pub mod output;
pub mod reference;

use clap::Parser;

/// What `l0flow --version` prints after the name: the crate version and the git commit it
/// was built from (`unknown` when built outside a checkout without `L0FLOW_COMMIT`; see
/// `build.rs`), e.g. `0.1.0 (commit 1a2b3c4d5)`.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (commit ",
    env!("L0FLOW_COMMIT"),
    ")"
);

/// The git commit this build came from (short hash), or `unknown`.
pub const COMMIT: &str = env!("L0FLOW_COMMIT");

/// Runs `l0flow` with these arguments; returns the process exit code.
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match cmd::Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    if let Some(n) = cli.threads {
        if n == 0 || rayon_init(n).is_err() {
            eprintln!("l0flow: error: --threads must be at least 1");
            return 2;
        }
    }
    let _ = ctrlc::set_handler(|| {
        if l0flow_core::cancel::requested() {
            std::process::exit(130);
        }
        eprintln!("\nl0flow: interrupted, stopping (press Ctrl-C again to quit at once)");
        l0flow_core::cancel::request();
    });
    match cmd::run(cli) {
        Ok(()) => 0,
        Err(e) => {
            let msg = format!("{e:#}");
            eprintln!("l0flow: error: {}", msg.replace('\n', " "));
            if matches!(
                e.downcast_ref::<l0flow_core::Error>(),
                Some(l0flow_core::Error::Interrupted)
            ) {
                130
            } else {
                1
            }
        }
    }
}

fn rayon_init(n: usize) -> Result<(), String> {
    l0flow_core::rayon_threads(n).map_err(|e| e.to_string())
}
