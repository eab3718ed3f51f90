//! `l0flow space build|at|sheet`: parameter spaces, the take at any point between many
//! takes (docs/spaces.md).
//!
//! `SPACE/space.json` records the takes, their points, the scheme, the registration
//! parameters and grid, and every registration made (`SPACE/flows/I-J.npz`, the
//! registration of take I onto take J, numbered from 1, with its report); it is written
//! after each registration, so a killed build goes on at the registration it was doing.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use serde::{Deserialize, Serialize};

use l0flow_core::io::{atomic, npy, preview};
use l0flow_core::levelset::{drops, volume};
use l0flow_core::pipeline::{Event, Registration};
use l0flow_core::space::{self, manifest::Manifest, BuildEvent, Point, Scheme, Space, Store};
use l0flow_core::{blender, Backend, Dims, Field4, Params, VecField4};

use super::register::{self, ParamArgs, SolveGrid};
use super::results::{alpha_name, write_result, Format};
use super::{ensure_dir, LoadArgs};
use crate::backend::{with_backend, BackendChoice, Job};
use crate::output::Verbosity;

#[derive(Debug, Args)]
pub struct SpaceArgs {
    #[command(subcommand)]
    pub command: SpaceCommand,
}

#[derive(Debug, Subcommand)]
pub enum SpaceCommand {
    /// Register every take of a space onto every other: SPACE/space.json and its flows.
    Build(BuildArgs),
    /// Write the in-between at points of a built space: OUT/at_S_H/ per point.
    At(AtArgs),
    /// Draw the grid of in-betweens at one frame (PNG), the takes outlined.
    Sheet(SheetArgs),
}

#[derive(Debug, Args)]
pub struct BuildArgs {
    /// A space.toml listing the takes (instead of --take).
    pub manifest: Option<PathBuf>,
    /// A take and its point: S=TAKE (one parameter) or S,H=TAKE (two); repeat per take.
    #[arg(long = "take", value_name = "S[,H]=TAKE")]
    pub takes: Vec<String>,
    /// The space's folder.
    #[arg(short, long, value_name = "SPACE")]
    pub output: PathBuf,
    /// How points between three or more takes are made: merged, shared, nearest or
    /// tensor (docs/spaces.md).
    #[arg(long)]
    pub scheme: Option<Scheme>,
    /// Compute backend.
    #[arg(long, value_enum)]
    pub backend: Option<BackendChoice>,
    /// Register on this 4D grid, XxYxZxT (as `register --grid`).
    #[arg(long, value_name = "XxYxZxT")]
    pub grid: Option<String>,
    #[command(flatten)]
    pub params: ParamArgs,
    #[command(flatten)]
    pub load: LoadArgs,
}

#[derive(Debug, Args)]
pub struct AtArgs {
    /// A built space's folder.
    pub space: PathBuf,
    /// A point, S or S,H; repeat for more.
    #[arg(long = "at", value_name = "S[,H]", required = true)]
    pub at: Vec<String>,
    /// Output folder: OUT/at_0.30_0.70/ per point (one parameter: OUT/at_0.25/).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Uni)]
    pub format: Format,
    /// Compute backend (default: the one the space was built with).
    #[arg(long, value_enum)]
    pub backend: Option<BackendChoice>,
    /// The scheme for points between three or more takes (default: the space's).
    #[arg(long)]
    pub scheme: Option<Scheme>,
    /// Shift each frame's level set so that its liquid volume matches the weighted
    /// volume Σ w_i V_i, each drop's first where the takes have as many drops (the
    /// default).
    #[arg(long, overrides_with = "no_keep_volume")]
    pub keep_volume: bool,
    /// Leave each frame's volume as the scheme makes it.
    #[arg(long)]
    pub no_keep_volume: bool,
    /// Write only these output frames (numbered like the takes'; inclusive), the same
    /// bytes as those frames of a whole run. Per-frame formats only.
    #[arg(long, value_name = "FIRST..LAST")]
    pub output_frames: Option<l0flow_core::io::FrameRange>,
    #[command(flatten)]
    pub load: LoadArgs,
}

#[derive(Debug, Args)]
pub struct SheetArgs {
    /// A built space's folder.
    pub space: PathBuf,
    /// The frame shown (numbered like the takes').
    #[arg(long)]
    pub frame: u32,
    /// Points per axis, SxH (one parameter: S).
    #[arg(long, default_value = "3x3")]
    pub points: String,
    /// The PNG to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Pixels per cell.
    #[arg(long, default_value_t = 4)]
    pub scale: usize,
    /// Compute backend (default: the one the space was built with).
    #[arg(long, value_enum)]
    pub backend: Option<BackendChoice>,
    /// The scheme for points between three or more takes (default: the space's).
    #[arg(long)]
    pub scheme: Option<Scheme>,
    #[command(flatten)]
    pub load: LoadArgs,
}

/// One take in `space.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TakeEntry {
    /// Its point.
    pub at: Vec<f64>,
    /// Its path, absolute.
    pub path: PathBuf,
    /// Its grid.
    pub dims: String,
}

/// One registration in `space.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FlowEntry {
    /// The source take (0-based).
    pub from: usize,
    /// The target take (0-based).
    pub to: usize,
    /// The flow file, relative to the space's folder.
    pub file: String,
    /// The registration's report.
    pub report: serde_json::Value,
}

/// `space.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SpaceFile {
    pub l0flow_version: String,
    pub scheme: Scheme,
    pub layout: String,
    pub backend: String,
    pub grid: Option<String>,
    pub params: Params,
    pub takes: Vec<TakeEntry>,
    pub registrations: usize,
    pub flows: Vec<FlowEntry>,
    pub complete: bool,
    /// The takes' frames the space was built on (`--frames`), `FIRST..LAST`; the
    /// in-betweens read the same frames unless told otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<String>,
}

impl SpaceFile {
    fn points(&self) -> Vec<Point> {
        self.takes.iter().map(|t| Point(t.at.clone())).collect()
    }

    /// Reads `SPACE/space.json`.
    pub fn load(dir: &Path) -> anyhow::Result<SpaceFile> {
        let p = dir.join("space.json");
        let text = std::fs::read_to_string(&p).with_context(|| {
            format!(
                "{}: not a space (build one with `l0flow space build`)",
                p.display()
            )
        })?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a space.json", p.display()))
    }

    fn write(&self, dir: &Path) -> anyhow::Result<()> {
        atomic::write_bytes(
            &dir.join("space.json"),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )?;
        Ok(())
    }
}

/// A grid as `XxYxZxT` (what `--grid` and `parse_grid` read).
fn grid_str(d: Dims) -> String {
    format!("{}x{}x{}x{}", d.nx, d.ny, d.nz, d.nt)
}

fn flow_name(from: usize, to: usize) -> String {
    format!("flows/{}-{}.npz", from + 1, to + 1)
}

/// Takes loaded as needed, flows read from the space's folder.
pub struct FileStore {
    pub dir: PathBuf,
    pub file: SpaceFile,
    pub takes: Vec<Option<Field4>>,
    pub load: LoadArgs,
    pub solve: SolveGrid,
    pub verbosity: Verbosity,
}

impl FileStore {
    fn loaded(&self, i: usize) -> l0flow_core::Result<&Field4> {
        self.takes[i]
            .as_ref()
            .ok_or_else(|| l0flow_core::Error::invalid(format!("take {} was not loaded", i + 1)))
    }
}

impl Store for FileStore {
    fn take(&self, i: usize) -> l0flow_core::Result<Cow<'_, Field4>> {
        Ok(Cow::Borrowed(self.loaded(i)?))
    }
    fn flow(&self, from: usize, to: usize) -> l0flow_core::Result<Cow<'_, VecField4>> {
        let p = self.dir.join(flow_name(from, to));
        let f = npy::read_flow_file(&p)?;
        if f.full != f.u.dims() {
            return Err(l0flow_core::Error::file(
                &p,
                format!(
                    "solved on {} for takes of {}: in-betweens of three or more takes of a --grid space are not made yet (build it without --grid)",
                    f.u.dims(),
                    f.full
                ),
            ));
        }
        Ok(Cow::Owned(f.u))
    }
    fn flows(&self, pairs: &[(usize, usize)]) -> l0flow_core::Result<Vec<Cow<'_, VecField4>>> {
        // Side by side: a 64⁴ flow is 268 MB, mostly page faults and a checksum to read.
        use rayon::prelude::*;
        pairs
            .par_iter()
            .map(|&(from, to)| self.flow(from, to))
            .collect()
    }
    fn has_flow(&self, from: usize, to: usize) -> bool {
        self.file.flows.iter().any(|f| f.from == from && f.to == to)
            && self.dir.join(flow_name(from, to)).is_file()
    }
    fn solve_inputs(&self, from: usize, to: usize) -> l0flow_core::Result<(Field4, Field4)> {
        if self.solve.grid.is_none() {
            return Ok((self.loaded(from)?.clone(), self.loaded(to)?.clone()));
        }
        let (a, b) = (&self.file.takes[from].path, &self.file.takes[to].path);
        let (s, t, _) = register::load_inputs(a, b, &self.load, self.solve, Verbosity::Quiet)
            .map_err(|e| l0flow_core::Error::invalid(format!("{e:#}")))?;
        Ok((s, t))
    }
    fn put_flow(
        &mut self,
        from: usize,
        to: usize,
        mut reg: Registration,
    ) -> l0flow_core::Result<()> {
        let err = |e: anyhow::Error| l0flow_core::Error::invalid(format!("{e:#}"));
        let (a, b) = (&self.file.takes[from], &self.file.takes[to]);
        let full =
            l0flow_core::resolution::parse_grid(&a.dims).map_err(l0flow_core::Error::invalid)?;
        register::describe_inputs(&mut reg, Some(&a.path), Some(&b.path), full);
        let name = flow_name(from, to);
        register::write_registration(&self.dir.join(&name), &reg, full).map_err(err)?;
        self.file.flows.retain(|f| !(f.from == from && f.to == to));
        self.file.flows.push(FlowEntry {
            from,
            to,
            file: name,
            report: serde_json::to_value(&reg.report).map_err(|e| err(e.into()))?,
        });
        self.file.write(&self.dir).map_err(err)
    }
}

/// Parses `S[,H]=TAKE`.
fn parse_take(s: &str) -> anyhow::Result<(Point, PathBuf)> {
    let Some((at, path)) = s.split_once('=') else {
        anyhow::bail!("--take {s:?}: write S=TAKE or S,H=TAKE");
    };
    Ok((Point::parse(at)?, PathBuf::from(path)))
}

fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

fn parse_backend(s: &str) -> anyhow::Result<BackendChoice> {
    <BackendChoice as clap::ValueEnum>::from_str(s, true)
        .map_err(|_| anyhow::anyhow!("backend {s:?}: expected cpu, gpu or auto"))
}

pub fn run(a: SpaceArgs, v: Verbosity) -> anyhow::Result<()> {
    run_with_events(a, v, None)
}

/// [`run`], with the build's registrations' solve events also handed to `events` (a
/// library caller's progress: the Python package's callable). Other commands have none.
pub fn run_with_events(
    a: SpaceArgs,
    v: Verbosity,
    events: Option<super::register::EventSink<'_>>,
) -> anyhow::Result<()> {
    match a.command {
        SpaceCommand::Build(b) => build(b, v, events),
        SpaceCommand::At(b) => at(b, v),
        SpaceCommand::Sheet(b) => sheet(b, v),
    }
}

fn build(
    a: BuildArgs,
    v: Verbosity,
    events: Option<super::register::EventSink<'_>>,
) -> anyhow::Result<()> {
    let manifest = a.manifest.as_deref().map(Manifest::load).transpose()?;
    let mut takes: Vec<(Point, PathBuf)> = match &manifest {
        Some(m) => {
            anyhow::ensure!(
                a.takes.is_empty(),
                "give the takes in {} or as --take, not both",
                a.manifest.as_ref().unwrap().display()
            );
            m.takes.clone()
        }
        None => a
            .takes
            .iter()
            .map(|t| parse_take(t))
            .collect::<anyhow::Result<_>>()?,
    };
    anyhow::ensure!(
        !takes.is_empty(),
        "no takes: give --take S[,H]=TAKE for each, or a space.toml"
    );
    for (p, path) in &mut takes {
        if !path.exists() {
            return Err(anyhow::Error::new(l0flow_core::Error::file(
                &*path,
                "no such file or folder",
            ))
            .context(format!("take at {p}")));
        }
        *path = absolute(path);
    }
    // The manifest's [params] as a parameter file of their own, then any flags given.
    let params = match manifest.as_ref().and_then(|m| m.params_toml.clone()) {
        None => a.params.resolve_over(space::default_params())?,
        Some(text) => {
            anyhow::ensure!(
                a.params.config.is_none(),
                "give the parameters in the manifest's [params] or as --config, not both"
            );
            let tmp = std::env::temp_dir()
                .join(format!("l0flow-space-params-{}.toml", std::process::id()));
            std::fs::write(&tmp, text)?;
            let mut pa = a.params.clone();
            pa.config = Some(tmp.clone());
            let p = pa.resolve_over(space::default_params());
            let _ = std::fs::remove_file(&tmp);
            p?
        }
    };
    let scheme = a
        .scheme
        .or(manifest.as_ref().and_then(|m| m.scheme))
        .unwrap_or_default();
    let backend = match (a.backend, manifest.as_ref().and_then(|m| m.backend.clone())) {
        (Some(b), _) => b,
        (None, Some(s)) => parse_backend(&s)?,
        (None, None) => BackendChoice::Cpu,
    };
    let grid = a
        .grid
        .clone()
        .or(manifest.as_ref().and_then(|m| m.grid.clone()));
    let grid_dims = grid
        .as_deref()
        .map(l0flow_core::resolution::parse_grid)
        .transpose()
        .map_err(|e| anyhow::anyhow!(e))?;
    let points: Vec<Point> = takes.iter().map(|t| t.0.clone()).collect();
    let layout = space::Layout::of(&points)?;
    // Every take read (and checked) before anything is written.
    let mut loaded = Vec::new();
    for (p, path) in &takes {
        let anim = a.load.load(path).with_context(|| format!("take at {p}"))?;
        loaded.push(anim.field);
    }
    let d = loaded[0].dims();
    if grid_dims.is_none() {
        if let Some(k) = loaded.iter().position(|f| f.dims() != d) {
            anyhow::bail!(
                "take at {} ({}) is {} but take at {} is {d}: a space's takes share one grid (or register on one with --grid)",
                takes[k].0,
                takes[k].1.display(),
                loaded[k].dims(),
                takes[0].0
            );
        }
    }
    if v != Verbosity::Quiet {
        if let Some(note) = one_base_note(&layout, scheme, grid_dims.is_some(), &takes, &loaded) {
            eprintln!("l0flow: note: {note}");
        }
    }
    let entries: Vec<TakeEntry> = takes
        .iter()
        .zip(&loaded)
        .map(|((p, path), f)| TakeEntry {
            at: p.0.clone(),
            path: path.clone(),
            dims: grid_str(f.dims()),
        })
        .collect();
    let n = takes.len();
    let mut file = SpaceFile {
        l0flow_version: env!("CARGO_PKG_VERSION").to_string(),
        scheme,
        layout: layout.kind().to_string(),
        backend: format!("{backend:?}").to_lowercase(),
        grid: grid.clone(),
        params: params.clone(),
        takes: entries,
        registrations: n * (n - 1),
        flows: Vec::new(),
        complete: false,
        frames: a.load.frames.map(|r| format!("{}..{}", r.first, r.last)),
    };
    // A space folder already there: go on with the same space, refuse another.
    if a.output.join("space.json").is_file() {
        let old = SpaceFile::load(&a.output)?;
        let same_params = serde_json::to_value(&old.params)? == serde_json::to_value(&params)?;
        if old.takes != file.takes
            || !same_params
            || old.grid != file.grid
            || old.frames != file.frames
        {
            anyhow::bail!(
                "{} holds another space (other takes, parameters, grid or frames): pick another -o, or remove it",
                a.output.display()
            );
        }
        file.flows = old.flows;
        if v != Verbosity::Quiet && !file.flows.is_empty() {
            eprintln!(
                "resuming {}: {} of {} registrations made",
                a.output.display(),
                file.flows.len(),
                file.registrations
            );
        }
    }
    ensure_dir(&a.output.join("flows"))?;
    file.write(&a.output)?;
    let store = FileStore {
        dir: a.output.clone(),
        file,
        takes: loaded.into_iter().map(Some).collect(),
        load: a.load,
        solve: SolveGrid {
            grid: grid_dims,
            max_cells: None,
        },
        verbosity: v,
    };
    let mut sp = Space::new(points, scheme, store)?;
    struct BuildJob<'x, 'e> {
        sp: &'x mut Space<FileStore>,
        params: &'x Params,
        v: Verbosity,
        events: Option<super::register::EventSink<'e>>,
    }
    impl Job for BuildJob<'_, '_> {
        type Output = ();
        fn run<B: Backend>(mut self, be: &B) -> anyhow::Result<()> {
            let bar = build_bar(self.sp.store.file.registrations as u64, self.v);
            let t0 = Instant::now();
            let v = self.v;
            let mut current = String::new();
            let mut events = self.events.take();
            let mut on = |e: BuildEvent<'_>| match e {
                BuildEvent::Registration {
                    index,
                    count,
                    from,
                    to,
                    done,
                } => {
                    bar.set_position(index as u64);
                    current = format!("take {} onto take {}", from + 1, to + 1);
                    if done {
                        bar.inc(1);
                    }
                    if v == Verbosity::Verbose || (v == Verbosity::Normal && bar.is_hidden()) {
                        eprintln!(
                            "registration {}/{count}: {current}{} ({:.0} s)",
                            index + 1,
                            if done { " (made before)" } else { "" },
                            t0.elapsed().as_secs_f64()
                        );
                    }
                    bar.set_message(current.clone());
                }
                BuildEvent::Solve(e) => {
                    match &e {
                        Event::Level {
                            index,
                            count,
                            error,
                            ..
                        } => bar.set_message(format!(
                            "{current}: level {}/{count}, error {error:.4} %",
                            index + 1
                        )),
                        Event::Iteration { level, report, .. } => bar.set_message(format!(
                            "{current}: level {}, error {:.4} %",
                            level + 1,
                            report.error
                        )),
                        _ => {}
                    }
                    if let Some(sink) = events.as_mut() {
                        sink(e);
                    }
                }
            };
            self.sp.build(be, self.params, &mut on)?;
            bar.finish_and_clear();
            Ok(())
        }
    }
    let t0 = Instant::now();
    with_backend(
        backend,
        BuildJob {
            sp: &mut sp,
            params: &params,
            v,
            events,
        },
    )?;
    sp.store.file.complete = true;
    sp.store.file.write(&a.output)?;
    if v != Verbosity::Quiet {
        println!(
            "built {} ({} takes, {}, {} registrations, {} scheme) in {:.1} s",
            a.output.display(),
            n,
            sp.layout.kind(),
            sp.store.file.registrations,
            scheme,
            t0.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Where the nearest scheme would carry every point's liquid from a take that holds much
/// less than others ([`space::ONE_BASE_VOLUME_SPREAD`]), the schemes that carry each take's
/// own, in a sentence. Points between two takes (a line) are pair in-betweens, which carry
/// both, and a `--grid` space has no points between three, so neither needs it.
fn one_base_note(
    layout: &space::Layout,
    scheme: Scheme,
    coarse_grid: bool,
    takes: &[(Point, PathBuf)],
    fields: &[Field4],
) -> Option<String> {
    if scheme != Scheme::Nearest || coarse_grid || matches!(layout, space::Layout::Line(_)) {
        return None;
    }
    let refs: Vec<&Field4> = fields.iter().collect();
    let (spread, most, least) = space::volume_spread(&refs)?;
    (spread > space::ONE_BASE_VOLUME_SPREAD).then(|| {
        format!(
            "the take at {} holds {spread:.2}× the liquid of the take at {} (over its frames): \
             the nearest scheme carries a point's liquid from one take, so points near the \
             emptier takes lack what the fuller ones hold; `space at --scheme shared`{} \
             carries every take's own, 3 to 6 times slower",
            takes[most].0,
            takes[least].0,
            if matches!(layout, space::Layout::Grid { .. }) {
                " (or tensor)"
            } else {
                ""
            }
        )
    })
}

fn build_bar(len: u64, v: Verbosity) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if v != Verbosity::Normal || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template(
            "[{bar:30}] {pos}/{len} registrations  {elapsed} (eta {eta})  {msg}",
        )
        .expect("a valid template")
        .progress_chars("=> "),
    );
    b.enable_steady_tick(std::time::Duration::from_millis(200));
    b
}

/// A built space opened for in-betweens at `points`: the takes those points weigh loaded.
fn open(
    dir: &Path,
    points: &[Point],
    scheme: Option<Scheme>,
    load: &LoadArgs,
    v: Verbosity,
) -> anyhow::Result<(Space<FileStore>, Vec<Vec<f32>>, u32)> {
    let file = SpaceFile::load(dir)?;
    anyhow::ensure!(
        file.complete,
        "{}: the space's build did not finish ({} of {} registrations): run `l0flow space build` again to go on",
        dir.display(),
        file.flows.len(),
        file.registrations
    );
    let n = file.takes.len();
    let scheme = scheme.unwrap_or(file.scheme);
    // The frames the space was built on, unless told otherwise.
    let load =
        &LoadArgs {
            frames: match (load.frames, &file.frames) {
                (Some(r), _) => Some(r),
                (None, Some(f)) => Some(f.parse().map_err(|e| {
                    anyhow::anyhow!("{}: space.json frames {f:?}: {e}", dir.display())
                })?),
                (None, None) => None,
            },
            sanitize: load.sanitize,
        };
    let store = FileStore {
        dir: dir.to_path_buf(),
        takes: vec![None; n],
        file,
        load: *load,
        solve: SolveGrid::default(),
        verbosity: v,
    };
    let pts = store.file.points();
    let mut sp = Space::new(pts, scheme, store)?;
    let weights: Vec<Vec<f32>> = points
        .iter()
        .map(|p| sp.weights(p))
        .collect::<l0flow_core::Result<_>>()?;
    // The takes any point weighs (the tensor scheme: the whole cell).
    let mut need = vec![false; n];
    for w in &weights {
        let live = w.iter().filter(|&&x| x > 0.0).count();
        for i in 0..n {
            need[i] |= w[i] > 0.0 || (scheme == Scheme::Tensor && live > 2);
        }
    }
    let mut first = 1;
    for i in 0..n {
        if need[i] {
            let t = &sp.store.file.takes[i];
            let anim = load.load(&t.path).with_context(|| {
                format!("take {} of {} ({})", i + 1, dir.display(), t.path.display())
            })?;
            if anim.source.folder.is_some() {
                first = anim.source.first_frame;
            }
            sp.store.takes[i] = Some(anim.field);
        }
    }
    Ok((sp, weights, first))
}

struct AtJob<'x> {
    sp: &'x Space<FileStore>,
    points: &'x [Point],
    on_made: &'x mut dyn FnMut(usize, Field4, f64) -> anyhow::Result<()>,
}

impl Job for AtJob<'_> {
    type Output = ();
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<()> {
        for (k, p) in self.points.iter().enumerate() {
            let t0 = Instant::now();
            let f = self.sp.at_with(be, p, &self.sp.store.file.params)?;
            (self.on_made)(k, f, t0.elapsed().as_secs_f64())?;
        }
        Ok(())
    }
}

/// What a point's in-between was made along ([`Space::at_carried`]).
type Carrying = (Vec<VecField4>, Vec<(usize, f32, usize, f32)>);

/// Each point's in-between and what it was made along, for the whole Blender cache.
struct AtCarriedJob<'x> {
    sp: &'x Space<FileStore>,
    points: &'x [Point],
    on_made: &'x mut dyn FnMut(usize, Field4, Option<Carrying>, f64) -> anyhow::Result<()>,
}

impl Job for AtCarriedJob<'_> {
    type Output = ();
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<()> {
        for (k, p) in self.points.iter().enumerate() {
            let t0 = Instant::now();
            let (f, fields, takes) = self.sp.at_carried(be, p)?;
            (self.on_made)(k, f, Some((fields, takes)), t0.elapsed().as_secs_f64())?;
        }
        Ok(())
    }
}

/// The space's takes as whole Blender caches of the output's format, when every take is
/// one (`--format uni` for UNI caches, `vdb` for OpenVDB ones) and the scheme carries the
/// particles of every point asked for.
fn whole_caches(
    sp: &Space<FileStore>,
    format: Format,
    weights: &[Vec<f32>],
) -> Option<Vec<blender::BlenderCache>> {
    let want = match format {
        Format::Uni => blender::CacheFormat::Uni,
        Format::Vdb => blender::CacheFormat::OpenVdb,
        _ => return None,
    };
    let caches: Vec<blender::BlenderCache> = sp
        .store
        .file
        .takes
        .iter()
        .map(|t| blender::BlenderCache::find(&t.path).filter(|c| c.format == want))
        .collect::<Option<_>>()?;
    let carried = weights
        .iter()
        .all(|w| w.iter().filter(|&&x| x > 0.0).count() <= 2 || sp.scheme == Scheme::Nearest);
    carried.then_some(caches)
}

fn at(a: AtArgs, v: Verbosity) -> anyhow::Result<()> {
    let points: Vec<Point> =
        a.at.iter()
            .map(|s| Point::parse(s))
            .collect::<l0flow_core::Result<_>>()?;
    if a.format == Format::Npy && a.output_frames.is_some() {
        anyhow::bail!("--output-frames writes frames one file each: use --format uni, vdb, obj or ply, not npy");
    }
    // Every point checked (and the takes read) before anything is written.
    let (sp, weights, first) = open(&a.space, &points, a.scheme, &a.load, v)?;
    let backend = match a.backend {
        Some(b) => b,
        None => parse_backend(&sp.store.file.backend)?,
    };
    if let Some(grid) = sp.store.file.grid.clone() {
        return at_solved_on_a_grid(&a, v, &sp, &weights, &points, &grid, backend);
    }
    let n = sp.points.len();
    let d = (0..n)
        .find_map(|i| sp.store.takes[i].as_ref().map(|t| t.dims()))
        .expect("a point weighs a take");
    let same = sp.store.file.takes.iter().all(|t| t.dims == grid_str(d));
    anyhow::ensure!(
        !(a.keep_volume && !same),
        "--keep-volume needs takes of one size: their volumes are counted in cells"
    );
    let keep = !a.no_keep_volume && same;
    let only = match a.output_frames {
        None => 0..d.nt,
        Some(r) => super::interpolate::output_frame_range(r, first, d.nt, "the takes'")?,
    };
    ensure_dir(&a.output)?;
    let volumes: Vec<Option<Vec<f64>>> = sp
        .store
        .takes
        .iter()
        .map(|t| t.as_ref().map(volume::frame_volumes))
        .collect();
    let drop_volumes = take_drop_volumes(&sp.store);
    let caches = whole_caches(&sp, a.format, &weights);
    if caches.is_none() && matches!(a.format, Format::Uni | Format::Vdb) && v != Verbosity::Quiet {
        let takes_are = sp
            .store
            .file
            .takes
            .iter()
            .all(|t| blender::BlenderCache::find(&t.path).is_some());
        if takes_are {
            eprintln!(
                "l0flow: note: writing the level set alone (Blender meshes it without \
                 particles): whole caches need every take in the output's format and, between \
                 three or more takes, the nearest scheme"
            );
        }
    }
    let mut report = Vec::new();
    let mut on_made = |k: usize,
                       mut field: Field4,
                       carrying: Option<Carrying>,
                       seconds: f64|
     -> anyhow::Result<()> {
        let p = &points[k];
        let w = &weights[k];
        let live: Vec<usize> = (0..n).filter(|&i| w[i] > 0.0).collect();
        let before = volume::frame_volumes(&field);
        let vols: Vec<Vec<f64>> = volumes
            .iter()
            .map(|v| v.clone().unwrap_or_else(|| vec![0.0; d.nt]))
            .collect();
        let want = space::weighted_volumes(&vols, w);
        let offsets = (keep && live.len() > 1).then(|| {
            keep_drops(&mut field, &drop_volumes, w);
            volume::keep_volume(&mut field, &want, volume::MAX_SHIFT)
        });
        let (written, cache_report) = match (&caches, carrying) {
            (Some(caches), Some((fields, takes))) => {
                let sources: Vec<blender::Source<'_>> = takes
                    .iter()
                    .map(|&(i, weight, f, scale)| blender::Source {
                        cache: &caches[i],
                        first,
                        weight,
                        field: &fields[f],
                        scale,
                    })
                    .collect();
                let near = (0..sources.len()).fold(0, |m, k| {
                    if sources[k].weight > sources[m].weight {
                        k
                    } else {
                        m
                    }
                });
                let name = p.folder_name();
                let scratch = a.output.join(format!(".{name}.partial"));
                let _ = std::fs::remove_dir_all(&scratch);
                let be = l0flow_core::cpu::CpuBackend;
                let r = blender::write_whole_cache_of(
                    &be,
                    &scratch,
                    &sources,
                    near,
                    first,
                    &field,
                    only.clone(),
                );
                let r = match r {
                    Ok(r) => r,
                    Err(e) => {
                        let _ = std::fs::remove_dir_all(&scratch);
                        return Err(e.into());
                    }
                };
                let to = a.output.join(&name);
                if to.exists() {
                    std::fs::remove_dir_all(&to)?;
                }
                std::fs::rename(&scratch, &to)
                    .with_context(|| format!("{}: cannot write", to.display()))?;
                (to.join("data"), Some(r))
            }
            _ => (
                write_point(&a.output, a.format, p, &field, first, only.clone())?,
                None,
            ),
        };
        let made = match live.len() {
            1 => "take".to_string(),
            2 => "pair".to_string(),
            _ => sp.scheme.to_string(),
        };
        // The take the nearest scheme carried the others onto (space::nearest_base of the
        // volumes read above), by its point.
        let base = match (live.len(), sp.scheme) {
            (3.., Scheme::Nearest) => {
                let wl: Vec<f32> = live.iter().map(|&i| w[i]).collect();
                let total: Vec<f64> = live.iter().map(|&i| vols[i].iter().sum()).collect();
                Some(sp.points[live[space::nearest_base(&wl, &total)]].clone())
            }
            _ => None,
        };
        if v != Verbosity::Quiet {
            let (mean, worst) = volume::deviation(&volume::frame_volumes(&field), &want);
            let how = match &base {
                Some(b) => format!("{made} from the take at {b}"),
                None => made.clone(),
            };
            println!(
                "{p}: {} ({how}, {seconds:.2} s)  volume vs Σ w·V: mean {:+.1} %, worst frame {:.1} %{}",
                written.display(),
                100.0 * mean,
                100.0 * worst,
                if offsets.is_some() { " (volume kept)" } else { "" }
            );
        }
        report.push(serde_json::json!({
            "at": p.0,
            "weights": w,
            "made_as": made,
            "base": base.map(|b| b.0),
            "seconds": seconds,
            "written": written,
            "frames": only.clone().map(|t| first as usize + t).collect::<Vec<_>>(),
            "volume_cells": volume::frame_volumes(&field),
            "volume_before_keep": before,
            "volume_target": want,
            "level_set_offsets": offsets,
            "blender_cache": cache_report,
        }));
        Ok(())
    };
    if caches.is_some() {
        with_backend(
            backend,
            AtCarriedJob {
                sp: &sp,
                points: &points,
                on_made: &mut on_made,
            },
        )?;
    } else {
        let mut plain = |k: usize, f: Field4, seconds: f64| on_made(k, f, None, seconds);
        with_backend(
            backend,
            AtJob {
                sp: &sp,
                points: &points,
                on_made: &mut plain,
            },
        )?;
    }
    let name = match a.output_frames {
        None => "space_at.json".to_string(),
        Some(r) => format!("space_at_{:04}-{:04}.json", r.first, r.last),
    };
    let json = serde_json::json!({
        "l0flow_version": env!("CARGO_PKG_VERSION"),
        "space": absolute(&a.space),
        "scheme": sp.scheme.to_string(),
        "keep_volume": keep,
        "points": report,
    });
    atomic::write_bytes(
        &a.output.join(name),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(())
}

/// The in-between at `point` of the built space at `dir`, in memory: what `space at` writes
/// (the volume kept at the weighted volume unless `keep_volume` is false), for the Python
/// package. A space registered on a coarser grid (`--grid`) is made frame by frame at full
/// resolution by `space at` only.
pub fn at_in_memory(
    dir: &Path,
    point: &Point,
    scheme: Option<Scheme>,
    keep_volume: bool,
    backend: Option<BackendChoice>,
    load: &LoadArgs,
) -> anyhow::Result<Field4> {
    let (sp, weights, _) = open(
        dir,
        std::slice::from_ref(point),
        scheme,
        load,
        Verbosity::Quiet,
    )?;
    anyhow::ensure!(
        sp.store.file.grid.is_none(),
        "{}: the space was registered on a coarser grid ({}): its in-betweens are made frame by \
         frame at full resolution, to files (pass out=)",
        dir.display(),
        sp.store.file.grid.as_deref().unwrap_or("")
    );
    let backend = match backend {
        Some(b) => b,
        None => parse_backend(&sp.store.file.backend)?,
    };
    let mut made = None;
    let mut on_made = |_: usize, f: Field4, _: f64| -> anyhow::Result<()> {
        made = Some(f);
        Ok(())
    };
    with_backend(
        backend,
        AtJob {
            sp: &sp,
            points: std::slice::from_ref(point),
            on_made: &mut on_made,
        },
    )?;
    let mut field = made.expect("one point, one in-between");
    let w = &weights[0];
    let live = w.iter().filter(|&&x| x > 0.0).count();
    let same = sp
        .store
        .file
        .takes
        .iter()
        .all(|t| t.dims == grid_str(field.dims()));
    if keep_volume && same && live > 1 {
        let nt = field.dims().nt;
        let vols: Vec<Vec<f64>> = sp
            .store
            .takes
            .iter()
            .map(|t| {
                t.as_ref()
                    .map_or_else(|| vec![0.0; nt], volume::frame_volumes)
            })
            .collect();
        let want = space::weighted_volumes(&vols, w);
        keep_drops(&mut field, &take_drop_volumes(&sp.store), w);
        volume::keep_volume(&mut field, &want, volume::MAX_SHIFT);
    }
    Ok(field)
}

/// Each loaded take's [`drops::frame_drop_volumes`] (none for a take not loaded).
fn take_drop_volumes(store: &FileStore) -> Vec<Vec<Vec<f64>>> {
    store
        .takes
        .iter()
        .map(|t| {
            t.as_ref()
                .map(drops::frame_drop_volumes)
                .unwrap_or_default()
        })
        .collect()
}

/// Keeps a point's drops at the weighted volume of the takes' drops
/// ([`drops::blended_drop_volumes`]; takes not loaded weigh nothing at a point).
fn keep_drops(field: &mut Field4, takes: &[Vec<Vec<f64>>], w: &[f32]) {
    let per_take: Vec<&[Vec<f64>]> = takes.iter().map(Vec::as_slice).collect();
    let mut want = drops::blended_drop_volumes(&per_take, w);
    want.resize(field.dims().nt, Vec::new());
    drops::keep_drop_volumes(field, &want);
}

/// The weights the space at `dir` gives its takes at `point` (an error names the hull for
/// a point outside it).
pub fn weights_at(dir: &Path, point: &Point) -> anyhow::Result<Vec<f32>> {
    let file = SpaceFile::load(dir)?;
    let pts = file.points();
    Ok(space::Layout::of(&pts)?.weights(&pts, point)?)
}

/// `space at` for a space registered on a coarser grid (`--grid`): a take's point is the
/// take, a point between two takes is `interpolate`'s frame-by-frame in-between with the
/// pair's flows (run as `interpolate` runs it: the same bytes); points between three or
/// more takes are refused before anything is written.
fn at_solved_on_a_grid(
    a: &AtArgs,
    v: Verbosity,
    sp: &Space<FileStore>,
    weights: &[Vec<f32>],
    points: &[Point],
    grid: &str,
    backend: BackendChoice,
) -> anyhow::Result<()> {
    for (p, w) in points.iter().zip(weights) {
        let live = w.iter().filter(|&&x| x > 0.0).count();
        anyhow::ensure!(
            live <= 2,
            "point {p} lies between {live} takes of a space registered on the grid {grid} (--grid): such a space makes the takes' points and points between two takes only, for now; build it without --grid for the rest"
        );
    }
    ensure_dir(&a.output)?;
    let file = &sp.store.file;
    for (p, w) in points.iter().zip(weights) {
        let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
        let name = p.folder_name();
        if let [i] = live[..] {
            let f = sp.store.take(i)?;
            let d = f.dims();
            let written = write_point(&a.output, a.format, p, &f, 1, 0..d.nt)?;
            if v != Verbosity::Quiet {
                println!("{p}: {} (take)", written.display());
            }
            continue;
        }
        let (i, j) = (live[0], live[1]);
        let alpha = w[j] / (w[i] + w[j]);
        let scratch = a.output.join(format!(".{name}.partial"));
        let _ = std::fs::remove_dir_all(&scratch);
        let s = |p: &Path| p.to_string_lossy().into_owned();
        let mut args: Vec<String> = vec![
            "l0flow".into(),
            "interpolate".into(),
            s(&file.takes[i].path),
            s(&file.takes[j].path),
            "--flow-ab".into(),
            s(&sp.store.dir.join(flow_name(i, j))),
            "--flow-ba".into(),
            s(&sp.store.dir.join(flow_name(j, i))),
            "--alpha".into(),
            alpha.to_string(),
            "-o".into(),
            s(&scratch),
            "--format".into(),
            format!("{:?}", a.format).to_lowercase(),
            "--backend".into(),
            format!("{backend:?}").to_lowercase(),
        ];
        if a.no_keep_volume {
            args.push("--no-keep-volume".into());
        }
        if let Some(r) = a.output_frames {
            args.extend(["--output-frames".into(), format!("{}..{}", r.first, r.last)]);
        }
        // The frames the space was built on unless told otherwise (open()'s reading).
        if let Some(r) = sp.store.load.frames {
            args.extend(["--frames".into(), format!("{}..{}", r.first, r.last)]);
        }
        if a.load.sanitize {
            args.push("--sanitize".into());
        }
        if v == Verbosity::Quiet {
            args.push("-q".into());
        }
        let cli = <super::Cli as clap::Parser>::try_parse_from(&args)?;
        super::run(cli)?;
        let made = alpha_name(alpha);
        let (from, to) = if a.format == Format::Npy {
            (
                scratch.join(format!("{made}.npy")),
                a.output.join(format!("{name}.npy")),
            )
        } else {
            (scratch.join(&made), a.output.join(&name))
        };
        if to.is_dir() {
            std::fs::remove_dir_all(&to)?;
        } else if to.exists() {
            std::fs::remove_file(&to)?;
        }
        std::fs::rename(&from, &to).with_context(|| format!("{}: cannot write", to.display()))?;
        for e in std::fs::read_dir(&scratch)?.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if n.starts_with("interpolate") && n.ends_with(".json") {
                std::fs::rename(e.path(), a.output.join(format!("{name}_{n}")))?;
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
    }
    Ok(())
}

/// Writes one point's in-between (frames `only`) as `out/at_…` in `format`, through the
/// writers `interpolate` uses (written under a scratch name, then moved).
fn write_point(
    out: &Path,
    format: Format,
    p: &Point,
    field: &Field4,
    first: u32,
    only: std::ops::Range<usize>,
) -> anyhow::Result<PathBuf> {
    let name = p.folder_name();
    let scratch = out.join(format!(".{name}.partial"));
    let _ = std::fs::remove_dir_all(&scratch);
    ensure_dir(&scratch)?;
    let d = field.dims();
    let part;
    let (f, first) = if only.len() == d.nt {
        (field, first)
    } else {
        let n = d.frame_len();
        part = Field4::from_vec(
            Dims {
                nt: only.len(),
                ..d
            },
            field.data()[only.start * n..only.end * n].to_vec(),
        )?;
        (&part, first + only.start as u32)
    };
    let written = write_result(&scratch, format, 0.0, f, first)?;
    let rel = written
        .strip_prefix(&scratch)
        .unwrap_or(&written)
        .to_path_buf();
    let made = scratch.join(alpha_name(0.0));
    let (from, to) = if format == Format::Npy {
        (
            scratch.join(format!("{}.npy", alpha_name(0.0))),
            out.join(format!("{name}.npy")),
        )
    } else {
        (made, out.join(&name))
    };
    if to.exists() {
        if to.is_dir() {
            std::fs::remove_dir_all(&to)?;
        } else {
            std::fs::remove_file(&to)?;
        }
    }
    std::fs::rename(&from, &to).with_context(|| format!("{}: cannot write", to.display()))?;
    let _ = std::fs::remove_dir_all(&scratch);
    let tail: PathBuf = rel.components().skip(1).collect();
    Ok(if format == Format::Npy {
        to
    } else {
        to.join(tail)
    })
}

fn sheet(a: SheetArgs, v: Verbosity) -> anyhow::Result<()> {
    let file = SpaceFile::load(&a.space)?;
    let pts = file.points();
    let dim = pts[0].dim();
    let counts: Vec<usize> = a
        .points
        .split(['x', 'X'])
        .map(|s| s.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            anyhow::anyhow!(
                "--points {:?}: write SxH (e.g. 3x3), or S for one parameter",
                a.points
            )
        })?;
    anyhow::ensure!(
        counts.len() == dim && counts.iter().all(|&c| c >= 1),
        "--points {:?}: this space has {dim} parameter(s): write {}",
        a.points,
        if dim == 1 {
            "S (e.g. 5)"
        } else {
            "SxH (e.g. 3x3)"
        }
    );
    let range = |k: usize| {
        let lo = pts.iter().map(|p| p.0[k]).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.0[k]).fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let at = |k: usize, i: usize| {
        let (lo, hi) = range(k);
        if counts[k] == 1 {
            0.5 * (lo + hi)
        } else {
            lo + (hi - lo) * i as f64 / (counts[k] - 1) as f64
        }
    };
    let (ns, nh) = (counts[0], if dim == 2 { counts[1] } else { 1 });
    // Rows from the top: the largest h first.
    let mut grid_points = Vec::new();
    for r in 0..nh {
        for c in 0..ns {
            let mut p = vec![at(0, c)];
            if dim == 2 {
                p.push(at(1, nh - 1 - r));
            }
            grid_points.push(Point(p));
        }
    }
    // A triangulated space's sheet spans its takes' box: points outside their hull are
    // left empty.
    let layout = space::Layout::of(&pts)?;
    let inside: Vec<usize> = (0..grid_points.len())
        .filter(|&k| layout.weights(&pts, &grid_points[k]).is_ok())
        .collect();
    let made_points: Vec<Point> = inside.iter().map(|&k| grid_points[k].clone()).collect();
    let (sp, _, first) = open(&a.space, &made_points, a.scheme, &a.load, v)?;
    let backend = match a.backend {
        Some(b) => b,
        None => parse_backend(&sp.store.file.backend)?,
    };
    let d = sp
        .store
        .takes
        .iter()
        .find_map(|t| t.as_ref().map(|t| t.dims()))
        .expect("a point weighs a take");
    let last = first as usize + d.nt - 1;
    anyhow::ensure!(
        (first as usize..=last).contains(&(a.frame as usize)),
        "--frame {}: the takes' frames are {first}..{last}",
        a.frame
    );
    let t = a.frame as usize - first as usize;
    let n3 = d.frame_len();
    let d1 = Dims { nt: ns, ..d };
    // Air (a positive level set) where no in-between is drawn.
    let mut rows: Vec<Field4> = (0..nh)
        .map(|_| Field4::from_vec(d1, vec![5.0; d1.len()]))
        .collect::<l0flow_core::Result<_>>()?;
    let mut on_made = |j: usize, f: Field4, seconds: f64| -> anyhow::Result<()> {
        let k = inside[j];
        let (r, c) = (k / ns, k % ns);
        rows[r].data_mut()[c * n3..(c + 1) * n3].copy_from_slice(f.frame(t));
        if v == Verbosity::Verbose {
            eprintln!("{}: {seconds:.2} s", grid_points[k]);
        }
        Ok(())
    };
    with_backend(
        backend,
        AtJob {
            sp: &sp,
            points: &made_points,
            on_made: &mut on_made,
        },
    )?;
    let named: Vec<(String, &Field4)> = rows
        .iter()
        .enumerate()
        .map(|(r, f)| (format!("row {r}"), f))
        .collect();
    let refs: Vec<(&str, &Field4)> = named.iter().map(|(n, f)| (n.as_str(), *f)).collect();
    let opt = preview::SheetOptions {
        columns: ns,
        scale: a.scale,
        view: preview::View::Silhouette,
    };
    let (w, h, mut img) = preview::render_sheet(&refs, &opt)?;
    // The takes' own points outlined in red.
    let (s, gap) = (a.scale.max(1), 2);
    let (tw, th) = (d.nx * s, d.nz * s);
    for (k, p) in grid_points.iter().enumerate() {
        if !pts.iter().any(|q| q == p) {
            continue;
        }
        let (r, c) = (k / ns, k % ns);
        let (ox, oy) = (gap + c * (tw + gap), gap + r * (th + gap));
        for yy in oy.saturating_sub(2)..(oy + th + 2).min(h) {
            for xx in ox.saturating_sub(2)..(ox + tw + 2).min(w) {
                let inside = xx >= ox && xx < ox + tw && yy >= oy && yy < oy + th;
                if !inside {
                    img[3 * (yy * w + xx)..3 * (yy * w + xx) + 3].copy_from_slice(&[220, 30, 30]);
                }
            }
        }
    }
    preview::write_png(&a.output, w, h, &img)?;
    if v != Verbosity::Quiet {
        println!(
            "wrote {} ({}x{} points at frame {}, {} scheme; the takes outlined in red)",
            a.output.display(),
            ns,
            nh,
            a.frame,
            sp.scheme
        );
    }
    Ok(())
}
