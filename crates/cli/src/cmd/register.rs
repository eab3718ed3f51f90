//! `l0flow register SRC TGT -o a2b.npz`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use std::borrow::Cow;

use l0flow_core::io::{atomic, npy};
use l0flow_core::pipeline::{self, Event, Registration};
use l0flow_core::profile::{KernelTotals, Profiled};
use l0flow_core::{
    resolution, Backend, Dims, Field4, GradientChoice, LinearSolver, Method, Params,
};

use super::{load_pair, report_path, LoadArgs};
use crate::backend::{with_backend, BackendChoice, Job};
use crate::output::{progress, Verbosity};

/// Solver parameters as flags; each one overrides `--config` and the defaults.
#[derive(Debug, Args, Clone, Default)]
pub struct ParamArgs {
    /// Regulariser: l0 (the paper's) or l2 (Thuerey's baseline).
    #[arg(long)]
    pub method: Option<Method>,
    /// Gradient of the data term: target, source or mean.
    #[arg(long)]
    pub gradient: Option<GradientChoice>,
    /// Pyramid levels (default: halve while the shortest axis stays at least 8).
    #[arg(long)]
    pub levels: Option<usize>,
    /// Narrow band half-width in cells.
    #[arg(long)]
    pub band: Option<f32>,
    /// β_S: the L2 smoothness weight (default 0.5), or the L0 count weight (default 0.05;
    /// the v-step keeps a Jacobian when Σ J² > β_S/β_A).
    #[arg(long)]
    pub beta_s: Option<f32>,
    /// Tikhonov weight β_T.
    #[arg(long)]
    pub beta_t: Option<f32>,
    /// Extra Tikhonov weight of the flow's t component (β_time ≥ 0): a displacement in
    /// time costs β_T + β_time, so takes that differ in where their material is at a frame
    /// are registered by moving it in space rather than by shifting it in time. Default 0
    /// for `register` (space and time alike), 0.3 for `space build` (docs/defaults.md §12)
    #[arg(long)]
    pub beta_time: Option<f32>,
    /// First half-quadratic weight β_A0 (L0).
    #[arg(long)]
    pub beta_a0: Option<f32>,
    /// Largest half-quadratic weight (L0).
    #[arg(long)]
    pub beta_max: Option<f32>,
    /// Growth factor κ of β_A per half-quadratic step (L0); 1 holds β_A at β_A0.
    #[arg(long)]
    pub kappa: Option<f32>,
    /// Half-quadratic steps per increment, at most (L0).
    #[arg(long)]
    pub l0_iters: Option<usize>,
    /// How many of the finest pyramid levels run the L0 steps (L0; coarser levels take
    /// the L2 increment at --beta-coarse). 1 = the finest only; 99 = every level, as in
    /// the paper.
    #[arg(long)]
    pub l0_levels: Option<usize>,
    /// Smoothness weight of the levels coarser than --l0-levels (L0; default 1, twice
    /// β_A0: the large motion found as one smooth field).
    #[arg(long)]
    pub beta_coarse: Option<f32>,
    /// Consecutive slow residual iterations (error ratio above the level's stop factor)
    /// that end a level; 1 = the paper's rule. Default 2.
    #[arg(long)]
    pub stop_patience: Option<usize>,
    /// The finest level's stop factor: an iteration there whose error ratio exceeds it is
    /// slow (its iterations cost 16× the level above's). Default 0.92; the other levels
    /// use 0.95, the paper's.
    #[arg(long)]
    pub stop_factor_finest: Option<f32>,
    /// An L0 half-quadratic step lowering the error by less than this factor on the best
    /// step so far ends the increment (1 = every step while the error falls).
    #[arg(long)]
    pub l0_step_factor: Option<f32>,
    /// An L0 half-quadratic step whose v-step keeps fewer cells than this share of the
    /// most a v-step kept on the level is not solved (0 = solve every step). Default 0.01.
    #[arg(long)]
    pub l0_min_kept: Option<f32>,
    /// Relative residual tolerance of the linear solves. Default 0.02.
    #[arg(long)]
    pub tol: Option<f32>,
    /// The loosest relative tolerance of the finest level's linear solves, which loosen
    /// from --tol as its residual iterations slow (at or below --tol: every solve at
    /// --tol). Default 0.1.
    #[arg(long)]
    pub tol_finest_max: Option<f32>,
    /// Linear solver: pcg (block-Jacobi preconditioned CG), mg (multigrid-preconditioned
    /// CG) or jacobi.
    #[arg(long)]
    pub solver: Option<LinearSolver>,
    /// Residual iterations per level, at most.
    #[arg(long)]
    pub max_residual_iters: Option<usize>,
    /// Run the projection step after the last level.
    #[arg(long, overrides_with = "no_project")]
    pub project: bool,
    /// Skip the projection step.
    #[arg(long)]
    pub no_project: bool,
    /// Re-distance the inputs on every coarse pyramid level (the default): a signed
    /// distance far beyond the narrow band a cache stores, so the coarse levels see
    /// far-moving drops (the finest level keeps the band as stored; `--config` with
    /// `redistance_finest = true` re-distances it too).
    #[arg(long, overrides_with = "no_redistance")]
    pub redistance: bool,
    /// Register the inputs as stored (narrow band), without re-distancing.
    #[arg(long)]
    pub no_redistance: bool,
    /// Parameters from a TOML file (flags override it).
    #[arg(long, value_name = "params.toml")]
    pub config: Option<PathBuf>,
}

impl ParamArgs {
    /// Defaults, then `--config`, then flags.
    pub fn resolve(&self) -> anyhow::Result<Params> {
        self.resolve_over(Params::default())
    }

    /// `defaults` (a command's own: a space's differ from `register`'s), then
    /// `--config`, then flags.
    pub fn resolve_over(&self, defaults: Params) -> anyhow::Result<Params> {
        let mut p = match &self.config {
            Some(path) => Params::load_over(path, &defaults)?,
            None => defaults,
        };
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { p.$f = v; } )* };
        }
        set!(
            method,
            gradient,
            band,
            beta_t,
            beta_time,
            beta_a0,
            beta_max,
            kappa,
            l0_iters,
            l0_levels,
            beta_coarse,
            stop_patience,
            stop_factor_finest,
            l0_step_factor,
            l0_min_kept,
            tol,
            tol_finest_max,
            solver,
            max_residual_iters
        );
        if self.beta_s.is_some() {
            p.beta_s = self.beta_s;
        }
        if self.levels.is_some() {
            p.levels = self.levels;
        }
        if self.project {
            p.project = true;
        }
        if self.no_project {
            p.project = false;
        }
        if self.redistance {
            p.redistance = true;
        }
        if self.no_redistance {
            p.redistance = false;
        }
        p.validate()?;
        Ok(p)
    }
}

#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// Source animation (folder of phi_####.uni, Blender cache folder, .npy or .npz).
    pub src: PathBuf,
    /// Target animation.
    pub tgt: PathBuf,
    /// Output flow file (.npz holding u, shape (4, T, Z, Y, X)); the report goes next to it as .json.
    #[arg(short, long, value_name = "FLOW.npz")]
    pub output: PathBuf,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    #[command(flatten)]
    pub params: ParamArgs,
    #[command(flatten)]
    pub load: LoadArgs,
    /// Solve on this 4D grid, XxYxZxT (e.g. 64x64x64x64): both inputs, at any resolution
    /// of one domain, are resampled onto it frame by frame; the flow maps back to SRC's
    /// full resolution (`interpolate` and `error` apply it there).
    #[arg(long, value_name = "XxYxZxT", value_parser = parse_grid, conflicts_with = "max_cells")]
    pub grid: Option<Dims>,
    /// Solve on the largest grid of SRC's proportions with at most N cells.
    #[arg(long, value_name = "N")]
    pub max_cells: Option<usize>,
    /// Also draw a contact sheet (PNG) of the source, the warped source W(source, u) and
    /// the target (on the solve grid).
    #[arg(long, value_name = "SHEET.png")]
    pub preview: Option<PathBuf>,
    /// Print the JSON report on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Time every kernel (each one waited for) and print calls, seconds and achieved
    /// bandwidth per kernel against the machine's copy bandwidth, on stderr.
    #[arg(long)]
    pub profile: bool,
}

fn parse_grid(s: &str) -> Result<Dims, String> {
    resolution::parse_grid(s)
}

/// Where a registration solves: on the inputs' own grid, on a given grid, or on the
/// largest grid of the source's proportions with at most so many cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SolveGrid {
    /// `--grid`.
    pub grid: Option<Dims>,
    /// `--max-cells`.
    pub max_cells: Option<usize>,
}

/// Source and target on the grid to solve on, and the source's full-resolution grid.
pub fn load_inputs(
    src_path: &Path,
    tgt_path: &Path,
    load: &LoadArgs,
    solve: SolveGrid,
    v: Verbosity,
) -> anyhow::Result<(Field4, Field4, Dims)> {
    if solve.grid.is_none() && solve.max_cells.is_none() {
        let (src, tgt) = load_pair(load, src_path, tgt_path)?;
        let full = src.field.dims();
        return Ok((src.field, tgt.field, full));
    }
    let (mut rs, mut rt) = (load.reader(src_path)?, load.reader(tgt_path)?);
    let full = rs.dims();
    resolution::check_same_domain(full, src_path, rt.dims(), tgt_path)?;
    let grid = match (solve.grid, solve.max_cells) {
        (Some(g), _) => g,
        (None, Some(n)) => resolution::grid_for_max_cells(full, n),
        (None, None) => unreachable!("checked above"),
    };
    // Refuse a solve grid that cannot fit before allocating it (the backend checks its own
    // memory again once the grid exists, with the solver chosen).
    l0flow_core::cpu::check_host_memory(
        pipeline::memory_estimate(grid, 1, l0flow_core::LinearSolver::Pcg),
        &format!("the solve grid {grid}"),
    )?;
    if v != Verbosity::Quiet {
        eprintln!(
            "resampling {} ({}) and {} ({}) onto the solve grid {grid}",
            src_path.display(),
            full,
            tgt_path.display(),
            rt.dims()
        );
    }
    let (s, t) = rayon::join(
        || resolution::downsample(&mut rs, grid),
        || resolution::downsample(&mut rt, grid),
    );
    Ok((s?, t?, full))
}

/// A registration as a backend-generic job. Owned inputs are handed to the backend as
/// they are (no copy on the CPU backend); borrowed ones are copied.
pub struct RegisterJob<'a> {
    pub source: Cow<'a, Field4>,
    pub target: Cow<'a, Field4>,
    pub params: &'a Params,
    pub verbosity: Verbosity,
    /// Time every kernel ([`l0flow_core::profile::Profiled`]) and print the totals.
    pub profile: bool,
    /// Where the solve's progress events go instead of the command line's display
    /// ([`progress`]): a caller with a display of its own (the Python package).
    pub events: Option<EventSink<'a>>,
}

/// A receiver of a registration's progress events.
pub type EventSink<'a> = Box<dyn for<'e> FnMut(Event<'e>) + Send + 'a>;

impl Job for RegisterJob<'_> {
    type Output = Registration;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<Registration> {
        if self.verbosity != Verbosity::Quiet {
            eprintln!(
                "registering on {} ({} method)",
                be.describe(),
                method_name(self.params.method)
            );
        }
        let mut on_event: EventSink<'_> = match self.events {
            Some(sink) => sink,
            None => Box::new(progress(self.verbosity)),
        };
        let (source, target) = (self.source.into_owned(), self.target.into_owned());
        if !self.profile {
            return Ok(pipeline::register_owned(
                be,
                source,
                target,
                self.params,
                &mut on_event,
            )?);
        }
        let prof = Profiled::new(be);
        let r = pipeline::register_owned(&prof, source, target, self.params, &mut on_event)?;
        print_profile(&prof.totals(), r.report.seconds);
        Ok(r)
    }
}

/// The per-kernel table of `--profile`, slowest first, on stderr.
fn print_profile(totals: &std::collections::BTreeMap<&'static str, KernelTotals>, wall: f64) {
    let copy = l0flow_core::profile::copy_bandwidth(3);
    let mut rows: Vec<_> = totals.iter().collect();
    rows.sort_by(|a, b| b.1.seconds.total_cmp(&a.1.seconds));
    let sum: f64 = rows.iter().map(|r| r.1.seconds).sum();
    eprintln!(
        "kernel profile ({:.2} s in kernels of {:.2} s; copy bandwidth {:.1} GB/s)",
        sum,
        wall,
        copy / 1e9
    );
    eprintln!(
        "{:<14} {:>8} {:>9} {:>6} {:>8} {:>7}",
        "kernel", "calls", "seconds", "share", "GB/s", "% copy"
    );
    for (name, t) in rows {
        eprintln!(
            "{:<14} {:>8} {:>9.3} {:>5.1}% {:>8.2} {:>6.0}%",
            name,
            t.calls,
            t.seconds,
            100.0 * t.seconds / wall.max(1e-12),
            t.bytes_per_second() / 1e9,
            100.0 * t.bytes_per_second() / copy
        );
    }
}

fn method_name(m: Method) -> &'static str {
    match m {
        Method::L0 => "L0",
        Method::L2 => "L2",
    }
}

/// Checks that an output file can be written before any work is done.
pub fn check_output_file(path: &Path) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(l0flow_core::Error::file(
            path,
            format!("output folder {} does not exist", dir.display()),
        )
        .into());
    }
    let probe = atomic::temp_path(&path.with_extension("probe"));
    std::fs::write(&probe, b"")
        .with_context(|| format!("{}: output folder is not writable", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Records in the report where the inputs came from (paths, when they were files) and the
/// source's full-resolution grid when the solve ran on a coarser one.
pub fn describe_inputs(reg: &mut Registration, src: Option<&Path>, tgt: Option<&Path>, full: Dims) {
    reg.report.source = src.map(|p| p.display().to_string());
    reg.report.target = tgt.map(|p| p.display().to_string());
    if full != reg.u.dims() {
        reg.report.full_dims = Some(full);
    }
}

/// Writes `u` (mapping a source of `full` cells) and its report next to each other. A
/// flow solved on a coarser grid carries the refinement to run when it is applied at full
/// resolution ([`resolution::Refine::for_registration`]).
pub fn write_registration(out: &Path, reg: &Registration, full: Dims) -> anyhow::Result<PathBuf> {
    let refine = resolution::Refine::for_registration(&reg.report.params, full, reg.u.dims());
    let json = serde_json::to_string_pretty(&reg.report)?;
    write_flow(out, &reg.u, full, refine, Some(&json))
}

/// The flow file a registration makes: `u`, the source's full grid, and the refinement
/// to run when it is applied there.
pub fn flow_file(reg: Registration, full: Dims) -> npy::FlowFile {
    npy::FlowFile {
        refine: resolution::Refine::for_registration(&reg.report.params, full, reg.u.dims()),
        u: reg.u,
        full,
    }
}

/// Writes a flow file (`u` mapping a source of `full` cells, with its refinement) and,
/// when there is one, its JSON report next to it (`a2b.json`); returns the report's path.
pub fn write_flow(
    out: &Path,
    u: &l0flow_core::VecField4,
    full: Dims,
    refine: Option<resolution::Refine>,
    report: Option<&str>,
) -> anyhow::Result<PathBuf> {
    npy::write_flow_for(out, u, full, refine)?;
    let rp = report_path(out);
    if let Some(json) = report {
        atomic::write_bytes(&rp, json.as_bytes())?;
    }
    Ok(rp)
}

pub fn run(a: RegisterArgs, v: Verbosity) -> anyhow::Result<()> {
    let params = a.params.resolve()?;
    if !npy::is_npz(&a.output) {
        anyhow::bail!("{}: the flow file must end in .npz", a.output.display());
    }
    check_output_file(&a.output)?;
    let solve = SolveGrid {
        grid: a.grid,
        max_cells: a.max_cells,
    };
    let (src, tgt, full) = load_inputs(&a.src, &a.tgt, &a.load, solve, v)?;
    // The inputs go to the solve; only a preview needs them afterwards (and then pays
    // for a copy).
    let (keep, source, target) = if a.preview.is_some() {
        (Some((src.clone(), tgt.clone())), src, tgt)
    } else {
        (None, src, tgt)
    };
    let mut reg = with_backend(
        a.backend,
        RegisterJob {
            source: Cow::Owned(source),
            target: Cow::Owned(target),
            params: &params,
            verbosity: v,
            profile: a.profile,
            events: None,
        },
    )?;
    describe_inputs(&mut reg, Some(&a.src), Some(&a.tgt), full);
    let rp = write_registration(&a.output, &reg, full)?;
    if let (Some(sheet), Some((src, tgt))) = (&a.preview, &keep) {
        let warped = reg.warped(src);
        l0flow_core::io::preview::contact_sheet(
            sheet,
            &[("source", src), ("warped source", &warped), ("target", tgt)],
            &Default::default(),
        )?;
        if v != Verbosity::Quiet {
            eprintln!("wrote {}", sheet.display());
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&reg.report)?);
    } else {
        print!("{}", reg.report.table());
        if v != Verbosity::Quiet {
            println!("wrote {} and {}", a.output.display(), rp.display());
        }
    }
    Ok(())
}
