//! Output helpers: progress on stderr (never stdout, so `--json` stays clean). On a
//! terminal, indicatif bars — a line per pyramid level that updates with each residual
//! iteration, and frame counters for the frame-by-frame commands; elsewhere (logs, CI,
//! `-v`) plain lines, one per event.

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use l0flow_core::pipeline::Event;

/// How chatty a command is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verbosity {
    Quiet,
    Normal,
    Verbose,
}

/// Bars are drawn only for a person watching: stderr a terminal, not `-q` or `-v`.
fn bars(v: Verbosity) -> bool {
    v == Verbosity::Normal && std::io::stderr().is_terminal()
}

static VERBOSITY: std::sync::OnceLock<Verbosity> = std::sync::OnceLock::new();

/// Records the command line's verbosity for helpers that are not handed it.
pub fn set_verbosity(v: Verbosity) {
    let _ = VERBOSITY.set(v);
}

/// A spinner with `what` while a step without a known length runs (reading a cache,
/// writing a sequence); hidden unless bars are on. Finish it with `finish_and_clear`.
pub fn spinner(what: String) -> ProgressBar {
    if !bars(*VERBOSITY.get().unwrap_or(&Verbosity::Normal)) {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new_spinner();
    b.set_style(
        ProgressStyle::with_template("{spinner} {msg}  {elapsed}").expect("a valid template"),
    );
    b.enable_steady_tick(Duration::from_millis(120));
    b.set_message(what);
    b
}

/// A bar over `len` steps (frames) labelled `what`; hidden unless stderr is a terminal
/// and the verbosity is normal.
pub fn frame_bar(len: u64, what: &str, v: Verbosity) -> ProgressBar {
    if !bars(v) {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    b.set_style(
        ProgressStyle::with_template(
            "{msg:>12} [{bar:30}] {pos}/{len} frames  {elapsed} (eta {eta})",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    b.set_message(what.to_string());
    b
}

/// Reports pipeline events on stderr.
pub fn progress(v: Verbosity) -> impl FnMut(Event<'_>) {
    let live = bars(v);
    let mut level_bar: Option<ProgressBar> = None;
    let mut level_name = String::new();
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
                level_name = format!("level {}/{} {}", index + 1, count, dims);
                if live {
                    if let Some(b) = level_bar.take() {
                        b.finish();
                    }
                    let b = ProgressBar::new_spinner();
                    b.set_style(
                        ProgressStyle::with_template("{spinner} {msg}  {elapsed}")
                            .expect("a valid template"),
                    );
                    b.enable_steady_tick(Duration::from_millis(120));
                    b.set_message(format!("{level_name}: error {error:.4} %"));
                    level_bar = Some(b);
                } else {
                    eprintln!("{level_name}: error {error:.4} %");
                }
            }
            Event::Iteration {
                iteration, report, ..
            } => {
                let line = format!(
                    "iteration {iteration}: error {:.4} % (factor {:.1}%, {} linear its, {:.2} s){}",
                    report.error,
                    100.0 * report.factor,
                    report.linear_iters,
                    report.seconds,
                    if report.accepted { "" } else { ", discarded" }
                );
                match &level_bar {
                    Some(b) => b.set_message(format!("{level_name}: {line}")),
                    None => eprintln!("  {line}"),
                }
            }
            Event::Projection { report } => {
                if let Some(b) = level_bar.take() {
                    b.finish();
                }
                eprintln!(
                    "projection: error {:.4} % -> {:.4} % ({} passes)",
                    report.error_before, report.error_after, report.passes_accepted
                )
            }
        }
    }
}
