//! `l0flow error A B [--flow a2b.npz]`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use l0flow_core::resolution::Measures;
use l0flow_core::{io::npy, resolution, Backend, Dims, VecField4};

use super::{load_pair, LoadArgs};
use crate::backend::{with_backend, BackendChoice, Job};

#[derive(Debug, Args)]
pub struct ErrorArgs {
    /// First animation (the source when --flow is given).
    pub a: PathBuf,
    /// Second animation (the target).
    pub b: PathBuf,
    /// Measure W(A, u) against B, with u from this flow file.
    #[arg(long, value_name = "FLOW.npz")]
    pub flow: Option<PathBuf>,
    /// The most full-resolution projection passes a frame gets, for a flow solved on a
    /// coarser grid (default: what the flow file records; 0 disables); a frame stops after
    /// a pass that gains under 5 %.
    #[arg(long, value_name = "PASSES")]
    pub refine: Option<usize>,
    #[command(flatten)]
    pub load: LoadArgs,
    /// Print JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Also print the separate-pieces measure frame by frame (a lost drop shows as a dip).
    #[arg(long)]
    pub per_frame: bool,
    /// Compute backend for W(A, u).
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
}

/// The measures of `run`, on the chosen backend.
struct Measure<'x> {
    a: &'x ErrorArgs,
    flow: Option<npy::FlowFile>,
    streaming: bool,
}

/// The error of A against B before and, with a flow, after warping A, on the grid measured.
pub struct Errors {
    pub initial: Measures,
    pub after: Option<Measures>,
    pub dims: Dims,
}

impl Job for Measure<'_> {
    type Output = Errors;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<Errors> {
        if self.streaming {
            run_streaming(be, self.a, self.flow)
        } else {
            run_whole(be, self.a, self.flow)
        }
    }
}

/// The streaming path, for a flow solved on a coarser grid (`register --grid`): the errors
/// at B's full resolution, frame by frame.
fn run_streaming<B: Backend>(
    be: &B,
    a: &ErrorArgs,
    flow: Option<npy::FlowFile>,
) -> anyhow::Result<Errors> {
    let (mut ra, mut rb) = (a.load.reader(&a.a)?, a.load.reader(&a.b)?);
    resolution::check_same_domain(ra.dims(), &a.a, rb.dims(), &a.b)?;
    let identity = VecField4::zeros(Dims::new(1, 1, 1, 1));
    let blocks = resolution::Blocks::default();
    let plain = resolution::Apply::plain(&identity);
    let initial = resolution::measure_stream(be, &mut ra, &mut rb, plain, blocks)?;
    let after = match (flow, &a.flow) {
        (Some(f), Some(p)) => {
            let f = super::flows::for_source(f, p, ra.dims(), "A", a.refine)?;
            let (mut ra, mut rb) = (a.load.reader(&a.a)?, a.load.reader(&a.b)?);
            Some(resolution::measure_stream(
                be,
                &mut ra,
                &mut rb,
                f.apply(),
                blocks,
            )?)
        }
        _ => None,
    };
    Ok(Errors {
        initial,
        after,
        dims: rb.dims(),
    })
}

pub fn run(a: ErrorArgs) -> anyhow::Result<()> {
    let flow = a.flow.as_deref().map(npy::read_flow_file).transpose()?;
    let e = measure(&a, flow)?;
    print_errors(&a, e)
}

/// The errors `run` prints, with the flow file (if any) already read.
pub fn measure(a: &ErrorArgs, flow: Option<npy::FlowFile>) -> anyhow::Result<Errors> {
    // The flow file is read once. A flow solved on a coarser grid is measured at full
    // resolution, frame by frame, and so is a flow between takes of different sizes
    // (`register --grid`); without a flow, A and B must match.
    let coarse_flow = flow.as_ref().is_some_and(|f| f.full != f.u.dims());
    let sizes_differ = flow.is_some() && {
        let (ra, rb) = (a.load.reader(&a.a)?, a.load.reader(&a.b)?);
        ra.dims() != rb.dims()
    };
    let job = Measure {
        a,
        flow,
        streaming: coarse_flow || sizes_differ,
    };
    with_backend(a.backend, job)
}

/// The same-grid path: the whole animations at once.
fn run_whole<B: Backend>(
    be: &B,
    a: &ErrorArgs,
    flow: Option<npy::FlowFile>,
) -> anyhow::Result<Errors> {
    let (fa, fb) = load_pair(&a.load, &a.a, &a.b)?;
    let initial = Measures::of(&fa.field, &fb.field);
    let after = match (flow, &a.flow) {
        (Some(f), Some(p)) => {
            let u = f.u;
            if u.dims() != fa.field.dims() {
                anyhow::bail!(
                    "{}: flow is {} but the animations are {}",
                    p.display(),
                    u.dims(),
                    fa.field.dims()
                );
            }
            Some(resolution::measure_warped(be, &fa.field, &fb.field, &u)?)
        }
        _ => None,
    };
    Ok(Errors {
        initial,
        after,
        dims: fa.field.dims(),
    })
}

/// The errors as `l0flow error --json` prints them; `a`, `b` and `flow` describe the inputs
/// (paths, or what the caller held).
pub fn errors_json(
    e: &Errors,
    a: serde_json::Value,
    b: serde_json::Value,
    flow: Option<serde_json::Value>,
) -> serde_json::Value {
    let (initial, d) = (&e.initial, e.dims);
    let last = e.after.as_ref().unwrap_or(initial);
    let mut j = serde_json::json!({
        "error": last.error,
        "initial_error": initial.error,
        "unit": "percent of the 4D domain",
        "pieces": last.pieces,
        "initial_pieces": initial.pieces,
        "dims": {"x": d.nx, "y": d.ny, "z": d.nz, "t": d.nt},
        "a": a, "b": b,
    });
    if let Some(f) = flow {
        j["flow"] = f;
    }
    j
}

fn print_errors(a: &ErrorArgs, e: Errors) -> anyhow::Result<()> {
    if a.json {
        let j = errors_json(
            &e,
            serde_json::json!(a.a),
            serde_json::json!(a.b),
            a.flow.as_ref().map(|p| serde_json::json!(p)),
        );
        println!("{}", serde_json::to_string_pretty(&j).context("json")?);
        return Ok(());
    }
    let Errors { initial, after, .. } = e;
    let last = after.as_ref().unwrap_or(&initial);
    if let Some(e) = &after {
        println!(
            "{:.4} %  (W(A, u) vs B; A vs B: {:.4} %, {:.1}% of it)",
            e.error,
            initial.error,
            100.0 * e.error / initial.error.max(1e-300)
        );
        println!("B's separate pieces in W(A, u): {}", e.pieces.summary());
        println!(
            "B's separate pieces in A:       {}",
            initial.pieces.summary()
        );
    } else {
        println!("{:.4} %", initial.error);
        println!("B's separate pieces in A: {}", initial.pieces.summary());
    }
    if a.per_frame {
        println!("frame  B's pieces  cells  covered");
        for f in &last.pieces.per_frame {
            let share = if f.cells > 0 {
                format!("{:.1} %", 100.0 * f.covered_cells as f64 / f.cells as f64)
            } else {
                "-".into()
            };
            println!(
                "{:>5}  {:>10}  {:>5}  {}",
                f.frame, f.pieces, f.cells, share
            );
        }
    }
    Ok(())
}
