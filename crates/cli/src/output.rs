//! Output helpers: progress lines on stderr (never stdout, so `--json` stays clean).

use l0flow_core::pipeline::Event;

/// How chatty a command is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verbosity {
    Quiet,
    Normal,
    Verbose,
}

/// Prints pipeline events to stderr.
pub fn progress(v: Verbosity) -> impl FnMut(Event<'_>) {
    move |e| {
        if v == Verbosity::Quiet {
            return;
        }
        match e {
            Event::Level {
                index,
                count,
                dims,
                error,
            } => {
                eprintln!(
                    "level {}/{} {}: error {:.4} %",
                    index + 1,
                    count,
                    dims,
                    error
                )
            }
            Event::Iteration {
                iteration, report, ..
            } => eprintln!(
                "  iteration {iteration}: error {:.4} % (factor {:.1}%, {} linear its, {:.2} s){}",
                report.error,
                100.0 * report.factor,
                report.linear_iters,
                report.seconds,
                if report.accepted { "" } else { ", discarded" }
            ),
            Event::Projection { report } => eprintln!(
                "projection: error {:.4} % -> {:.4} % ({} passes)",
                report.error_before, report.error_after, report.passes_accepted
            ),
        }
    }
}
