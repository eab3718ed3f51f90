//! The subcommands, one file each.

pub mod bench;
pub mod demo;
pub mod error;
pub mod experiment;
pub mod flows;
pub mod info;
pub mod interpolate;
pub mod mesh;
pub mod preview;
pub mod register;
pub mod resample;
pub mod results;
pub mod space;
pub mod vdb_out;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use l0flow_core::io::{self, Animation, FrameRange, LoadOptions};

use crate::output::Verbosity;

/// Register two liquid (or smoke) simulations in space-time and make in-between animations,
/// without re-simulating.
#[derive(Debug, Parser)]
#[command(name = "l0flow", version = crate::VERSION, long_about = None, propagate_version = true)]
pub struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
    /// Print nothing but errors (and the result on stdout).
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// Print more detail.
    #[arg(short, long, global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    fn verbosity(&self) -> Verbosity {
        if self.quiet {
            Verbosity::Quiet
        } else if self.verbose {
            Verbosity::Verbose
        } else {
            Verbosity::Normal
        }
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Describe an animation: size, frames, value range, format, grid type.
    Info(info::InfoArgs),
    /// The misalignment error between two animations (percent of the 4D domain).
    Error(error::ErrorArgs),
    /// Register SRC onto TGT: writes the deformation (.npz) and a report (.json).
    Register(register::RegisterArgs),
    /// Make in-between animations from two animations and their deformations.
    Interpolate(interpolate::InterpolateArgs),
    /// Kernel bandwidth against the machine's copy bandwidth.
    Bench(bench::BenchArgs),
    /// Draw a contact sheet (PNG): one row per animation, columns are frames.
    Preview(preview::PreviewArgs),
    /// Register the bundled real pair both ways and interpolate it (no arguments needed).
    Demo(demo::DemoArgs),
    /// Resample an animation onto another grid (space and time), frame by frame.
    Resample(resample::ResampleArgs),
    /// Write one closed surface mesh (OBJ or PLY) per frame.
    Mesh(mesh::MeshArgs),
    /// Parameter spaces: register many takes (build), write the take at any point
    /// between them (at), draw the grid of in-betweens (sheet).
    Space(space::SpaceArgs),
    /// Reproduce the paper's evaluation (tables, convergence plot, contact sheets).
    Experiment(experiment::ExperimentArgs),
    /// Print the command-line reference as Markdown (docs/cli.md).
    #[command(hide = true)]
    HelpMarkdown,
}

/// Options shared by every command that reads animations.
#[derive(Debug, Args, Clone, Copy, Default)]
pub struct LoadArgs {
    /// Use only frames FIRST..LAST (inclusive; frame numbers of a sequence, indices of an array).
    #[arg(long, value_name = "FIRST..LAST")]
    pub frames: Option<FrameRange>,
    /// Replace NaN/Inf values instead of refusing the input.
    #[arg(long)]
    pub sanitize: bool,
}

impl LoadArgs {
    pub fn load(&self, path: &Path) -> anyhow::Result<Animation> {
        let spin = crate::output::spinner(format!("reading {}", path.display()));
        let anim = io::load(
            path,
            LoadOptions {
                frames: self.frames,
                sanitize: self.sanitize,
            },
        );
        spin.finish_and_clear();
        let anim = anim?;
        if anim.source.sanitized > 0 {
            eprintln!(
                "l0flow: warning: {}: replaced {} non-finite values (--sanitize)",
                path.display(),
                anim.source.sanitized
            );
        }
        warn_if_not_level_set(path, &anim);
        Ok(anim)
    }
}

impl LoadArgs {
    /// Opens an animation for frame-by-frame reading (production resolution).
    pub fn reader(&self, path: &Path) -> anyhow::Result<io::FrameReader> {
        Ok(io::FrameReader::open(
            path,
            LoadOptions {
                frames: self.frames,
                sanitize: self.sanitize,
            },
        )?)
    }
}

/// A field with no sign change has no surface: registration has nothing to align.
fn warn_if_not_level_set(path: &Path, anim: &Animation) {
    let (lo, hi) = anim.field.min_max();
    if lo >= 0.0 || hi <= 0.0 {
        eprintln!(
            "l0flow: warning: {}: values never change sign ({lo} .. {hi}): this is not a level set \
             with a surface (phi < 0 inside the liquid), so there is nothing to align",
            path.display()
        );
    }
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    let v = cli.verbosity();
    crate::output::set_verbosity(v);
    match cli.command {
        Command::Info(a) => info::run(a),
        Command::Error(a) => error::run(a),
        Command::Register(a) => register::run(a, v),
        Command::Interpolate(a) => interpolate::run(a, v),
        Command::Preview(a) => preview::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Demo(a) => demo::run(a, v),
        Command::Resample(a) => resample::run(a, v),
        Command::Mesh(a) => mesh::run(a, v),
        Command::Experiment(a) => experiment::run(a, v),
        Command::Space(a) => space::run(a, v),
        Command::HelpMarkdown => {
            print!("{}", crate::reference::markdown());
            Ok(())
        }
    }
}

/// Loads A and B and checks they have the same size.
pub fn load_pair(la: &LoadArgs, a: &Path, b: &Path) -> anyhow::Result<(Animation, Animation)> {
    let (ra, rb) = rayon::join(|| la.load(a), || la.load(b));
    let (a_anim, b_anim) = (ra?, rb?);
    if a_anim.field.dims() != b_anim.field.dims() {
        anyhow::bail!(
            "{} is {} but {} is {}: the two animations must have the same size \
             (register takes of different resolutions on a common grid with --grid)",
            a.display(),
            a_anim.field.dims(),
            b.display(),
            b_anim.field.dims()
        );
    }
    Ok((a_anim, b_anim))
}

/// The report path next to a flow file: `a2b.npz` → `a2b.json`.
pub fn report_path(flow: &Path) -> PathBuf {
    flow.with_extension("json")
}

/// Creates an output folder (and parents), naming it in the error.
pub fn ensure_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create output folder", dir.display()))
}
