//! `l0flow interpolate A B --flow-ab a2b.npz [--flow-ba b2a.npz] --alpha 0.5 -o out/`.

use std::path::{Path, PathBuf};

use clap::Args;
use l0flow_core::interpolate::Scheme;
use l0flow_core::io::{anim, npy, uni};
use l0flow_core::levelset::{drops, volume};
use l0flow_core::{blender, interpolate, resolution, Backend, Dims, Field4, VecField4};

use super::flows::{for_source, same_size};
use super::results::{alpha_name, write_mesh_frame, write_result, write_vdb_sequence, Format};
use super::vdb_out::{self, VdbOutArgs};
use super::{ensure_dir, load_pair, LoadArgs};
use crate::backend::{with_backend, BackendChoice, Job};
use crate::output::Verbosity;

#[derive(Debug, Args)]
pub struct InterpolateArgs {
    /// Animation A (α = 0).
    pub a: PathBuf,
    /// Animation B (α = 1).
    pub b: PathBuf,
    /// Deformation registering A onto B (from `l0flow register A B`).
    #[arg(long, value_name = "a2b.npz")]
    pub flow_ab: PathBuf,
    /// Deformation registering B onto A: gives the two-way in-between (docs/method.md §7).
    #[arg(long, value_name = "b2a.npz")]
    pub flow_ba: Option<PathBuf>,
    /// Weights, comma-separated, each in [0, 1].
    #[arg(long, value_delimiter = ',', required = true)]
    pub alpha: Vec<f32>,
    /// Output folder.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Uni)]
    pub format: Format,
    /// Compute backend.
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// In-between scheme: `material` (the flow carried to time α, so drops travel whole)
    /// or `scaled` (the paper's scaled backward warp, for comparison).
    #[arg(long, default_value_t = Scheme::Material)]
    pub scheme: Scheme,
    /// Shift each output frame's level set so that its liquid volume matches
    /// (1 − α)·V_A + α·V_B (at most 2 cells), each drop's first where A and B have as many
    /// drops (at most a cell). The default; this flag makes it an error when
    /// A and B differ in size (their volumes are counted in cells), where the default
    /// leaves the volume as made.
    #[arg(long, overrides_with = "no_keep_volume")]
    pub keep_volume: bool,
    /// Leave each frame's volume as the scheme makes it (the in-between loses or gains
    /// 1–7 % a frame).
    #[arg(long)]
    pub no_keep_volume: bool,
    /// Work block by block of output frames (on the chosen backend), holding only the
    /// input frames each block needs (automatic when a flow was solved on a coarser grid): for long sequences at
    /// full resolution.
    #[arg(long)]
    pub stream: bool,
    /// The most full-resolution projection passes a frame gets, for flows solved on a
    /// coarser grid (default: what the flow file records, from the registration's
    /// projection settings; 0 disables); a frame stops after a pass that gains under 5 %.
    #[arg(long, value_name = "PASSES")]
    pub refine: Option<usize>,
    /// Write only these output frames (numbered as written, like A's frames; inclusive),
    /// byte-identical to the same frames of a whole run and reading only the input frames
    /// they need: one in-between fanned out over many jobs. Frame by frame; per-frame
    /// formats only. (`--frames` selects input frames.)
    #[arg(long, value_name = "FIRST..LAST")]
    pub output_frames: Option<anim::FrameRange>,
    /// Write the level set alone (phi_####.uni, or fluid_data_####.vdb holding only phi),
    /// even when A and B are whole Blender caches (by default, with --format uni for UNI
    /// caches and --format vdb for OpenVDB ones, their particles, velocities and flags are
    /// carried too, so that Blender meshes the in-between as it meshes its own takes).
    #[arg(long)]
    pub phi_only: bool,
    #[command(flatten)]
    pub vdb: VdbOutArgs,
    #[command(flatten)]
    pub load: LoadArgs,
}

impl InterpolateArgs {
    /// Whether the volume is kept for takes of these sizes: by default when they match;
    /// `--keep-volume` insists (an error when they do not), `--no-keep-volume` declines.
    fn keeps_volume(&self, a: Dims, b: Dims) -> anyhow::Result<bool> {
        if self.no_keep_volume {
            return Ok(false);
        }
        if a != b {
            anyhow::ensure!(
                !self.keep_volume,
                "--keep-volume needs A and B of one size (A is {a}, B is {b}): their volumes are counted in cells"
            );
            return Ok(false);
        }
        Ok(true)
    }
}

struct InterpJob<'a> {
    a: &'a Field4,
    b: &'a Field4,
    u12: &'a VecField4,
    u21: Option<&'a VecField4>,
    alphas: &'a [f32],
    scheme: Scheme,
    /// Keep each in-between's carried flow (material scheme), for the whole cache.
    keep_flow: bool,
}

impl Job for InterpJob<'_> {
    type Output = Vec<(Field4, Option<VecField4>)>;
    fn run<B: Backend>(self, be: &B) -> anyhow::Result<Self::Output> {
        self.alphas
            .iter()
            .map(|&al| {
                if self.keep_flow && self.scheme == Scheme::Material {
                    let (f, ua) = interpolate::interpolate_carried(
                        be, self.a, self.b, self.u12, self.u21, al,
                    )?;
                    return Ok((f, Some(ua)));
                }
                let f = interpolate::interpolate_with(
                    be,
                    self.a,
                    self.b,
                    self.u12,
                    self.u21,
                    al,
                    self.scheme,
                )?;
                Ok((f, None))
            })
            .collect()
    }
}

/// The streaming path: any resolutions of one domain, output on A's grid, block by block
/// of output frames, on the chosen backend.
fn run_streaming(
    a: &InterpolateArgs,
    v: Verbosity,
    fab: npy::FlowFile,
    fba: Option<npy::FlowFile>,
) -> anyhow::Result<()> {
    struct Streaming<'x> {
        a: &'x InterpolateArgs,
        v: Verbosity,
        fab: npy::FlowFile,
        fba: Option<npy::FlowFile>,
    }
    impl Job for Streaming<'_> {
        type Output = ();
        fn run<B: Backend>(self, be: &B) -> anyhow::Result<()> {
            stream_on(be, self.a, self.v, self.fab, self.fba)
        }
    }
    with_backend(a.backend, Streaming { a, v, fab, fba })
}

fn stream_on<B: Backend>(
    be: &B,
    a: &InterpolateArgs,
    v: Verbosity,
    fab: npy::FlowFile,
    fba: Option<npy::FlowFile>,
) -> anyhow::Result<()> {
    let (mut ra, mut rb) = (a.load.reader(&a.a)?, a.load.reader(&a.b)?);
    let out = ra.dims();
    resolution::check_same_domain(out, &a.a, rb.dims(), &a.b)?;
    let fab = for_source(fab, &a.flow_ab, out, "A", a.refine)?;
    let fba = match (fba, a.flow_ba.as_deref()) {
        (Some(f), Some(p)) => Some(for_source(f, p, rb.dims(), "B", a.refine)?),
        _ => None,
    };
    let material = a.scheme == Scheme::Material;
    let keep_volume = a.keeps_volume(out, rb.dims())?;
    // A whole Blender cache, frame by frame, when the flows map the takes' own grids (the
    // particles are carried at the takes' resolution) and the scheme carries a flow.
    let caches = whole_caches(a).filter(|_| material && rb.dims() == out);
    if caches.is_none() && whole_caches(a).is_some() && v != Verbosity::Quiet {
        eprintln!(
            "l0flow: note: writing the level set alone: Blender meshes it without particles \
             (a whole cache needs the material scheme and takes of one size)"
        );
    }
    ensure_dir(&a.output)?;
    let first = if ra.source.folder.is_some() {
        ra.source.first_frame
    } else {
        1
    };
    let b_first = if rb.source.folder.is_some() {
        rb.source.first_frame
    } else {
        1
    };
    // The output frames to make, 0-based.
    let only = match a.output_frames {
        None => 0..out.nt,
        Some(r) => {
            if a.format == Format::Npy {
                anyhow::bail!(
                    "--output-frames writes frames one file each: use --format uni, vdb, obj or ply, not npy"
                );
            }
            output_frame_range(r, first, out.nt, "A's")?
        }
    };
    // Per-frame liquid volumes of A and B for --keep-volume: one pass over the output
    // frames made (0 elsewhere), so that a run of frames reads only its own.
    // The drops' volumes too (levelset::drops), frame by frame as the frames are kept.
    let volumes = |path: &Path| -> anyhow::Result<(Vec<f64>, Vec<Vec<f64>>)> {
        let mut r = a.load.reader(path)?;
        let d = r.dims();
        let (mut v, mut drop) = (vec![0.0; d.nt], vec![Vec::new(); d.nt]);
        for t in only.clone() {
            let f = r.frame(t)?;
            r.keep(t + 1, usize::MAX);
            v[t] = volume::volume_of(&f);
            drop[t] = drops::drop_volumes(&f, d);
        }
        Ok((v, drop))
    };
    // Counted whether or not the volume is kept: the report holds them either way. Takes
    // of different sizes have no per-frame target (their volumes are counted in cells).
    let same = rb.dims() == out;
    let ((va, da), (vb, db)) = if same {
        (volumes(&a.a)?, volumes(&a.b)?)
    } else {
        Default::default()
    };
    let mut report = Vec::new();
    let vdb_opts = (a.format == Format::Vdb)
        .then(|| {
            a.vdb
                .options(ra.source.vdb.as_ref(), [out.nx, out.ny, out.nz], 1.0)
        })
        .transpose()?;
    for &al in &a.alpha {
        let want = same.then(|| volume::blended_volumes(&va, &vb, al));
        let drops_want = drops::blended_drop_volumes(&[&da, &db], &[1.0 - al, al]);
        let u21 = fba.as_ref().map(|f| f.apply());
        let bar = crate::output::frame_bar(only.len() as u64, &alpha_name(al), v);
        // Each frame goes out as soon as it is made; an .npy is assembled first.
        let dir = match (a.format, &vdb_opts) {
            (Format::Uni, _) => a.output.join(alpha_name(al)).join("data"),
            (Format::Vdb, Some(o)) => vdb_out::alpha_frames_dir(&a.output.join(alpha_name(al)), o),
            _ => a.output.join(alpha_name(al)),
        };
        if a.format != Format::Npy {
            ensure_dir(&dir)?;
        }
        let mut whole = (a.format == Format::Npy).then(|| Field4::zeros(out));
        let dims3 = [out.nx, out.ny, out.nz];
        let d3 = Dims::new(out.nx, out.ny, out.nz, 1);
        // Per frame made: (index, liquid cells before and after keeping, offset).
        let mut made: Vec<(usize, f64, f64, f32)> = Vec::with_capacity(only.len());
        let liquid = volume::volume_of;
        let cache_dir = a.output.join(alpha_name(al));
        let mut cache_report: Option<blender::CacheReport> = None;
        let two_way = fba.is_some();
        let emit = |t: usize,
                    mut f: Vec<f32>,
                    ua: Option<[&[f32]; 4]>|
         -> l0flow_core::Result<()> {
            bar.inc(1);
            let before = liquid(&f);
            let mut offset = 0.0;
            if let (true, Some(w)) = (keep_volume, &want) {
                if let Some(dw) = drops_want.get(t) {
                    drops::keep_drop_volumes_frame(&mut f, d3, dw);
                }
                let mut one = Field4::from_vec(d3, f)?;
                offset = volume::keep_volume(&mut one, &w[t..t + 1], volume::MAX_SHIFT)[0];
                f = one.into_vec();
            }
            made.push((t, before, liquid(&f), offset));
            let number = first as usize + t;
            if let Some(field) = whole.as_mut() {
                let n = out.frame_len();
                field.data_mut()[t * n..(t + 1) * n].copy_from_slice(&f);
                return Ok(());
            }
            if let (Some((ca, cb)), Some(u)) = (&caches, ua) {
                let takes = blender::Takes {
                    a: ca,
                    b: cb,
                    a_first: first,
                    b_first,
                };
                let r = blender::write_whole_frame(
                    be,
                    &cache_dir,
                    &takes,
                    t,
                    &f,
                    [u[0], u[1], u[2]],
                    dims3,
                    two_way,
                    al,
                )?;
                let c = cache_report.get_or_insert_with(|| blender::CacheReport {
                    files: r.files.clone(),
                    nearer_take: r.nearer_take.clone(),
                    ..Default::default()
                });
                c.particles.extend(r.particles);
                return Ok(());
            }
            match (a.format.mesh_ext(), &vdb_opts) {
                (Some(ext), _) => write_mesh_frame(&dir, ext, number, dims3, &f, None).map(|_| ()),
                (None, Some(o)) => vdb_out::write_frame(&dir, o, number, dims3, &f).map(|_| ()),
                (None, None) => uni::write(&dir.join(format!("phi_{number:04}.uni")), dims3, &f),
            }
        };
        resolution::interpolate_stream_frames_with_flow(
            be,
            &mut ra,
            &mut rb,
            fab.apply(),
            u21,
            al,
            a.scheme,
            out,
            resolution::Blocks::default(),
            only.clone(),
            emit,
        )?;
        let written = match whole {
            Some(field) => write_result(&a.output, a.format, al, &field, first)?,
            None => dir,
        };
        bar.finish_and_clear();
        let got: Vec<f64> = made.iter().map(|m| m.2).collect();
        let want_made: Option<Vec<f64>> =
            want.as_ref().map(|w| made.iter().map(|m| w[m.0]).collect());
        if v != Verbosity::Quiet {
            let vol = match &want_made {
                Some(w) => {
                    let (mean, worst) = volume::deviation(&got, w);
                    format!(
                        "  volume vs (1 − α)·V_A + α·V_B: mean {:+.1} %, worst frame {:.1} %{}",
                        100.0 * mean,
                        100.0 * worst,
                        if keep_volume { " (volume kept)" } else { "" }
                    )
                }
                None => String::new(),
            };
            println!(
                "alpha {al:.2} ({}, {} scheme, {out}, flow solved on {}): {}{vol}",
                if fba.is_some() { "two-way" } else { "one-way" },
                if material { "material" } else { "scaled" },
                fab.u.dims(),
                written.display(),
            );
        }
        report.push(serde_json::json!({
            "alpha": al,
            "written": written,
            "frames": made.iter().map(|m| first as usize + m.0).collect::<Vec<_>>(),
            "volume_cells": got,
            "volume_before_keep": made.iter().map(|m| m.1).collect::<Vec<_>>(),
            "volume_target": want_made,
            "level_set_offsets": keep_volume.then(|| made.iter().map(|m| m.3).collect::<Vec<_>>()),
            "blender_cache": cache_report,
        }));
    }
    // One report a run; a run of --output-frames names its frames, so that the jobs of one
    // in-between do not overwrite each other's.
    let name = match a.output_frames {
        None => "interpolate.json".to_string(),
        Some(r) => format!("interpolate_{:04}-{:04}.json", r.first, r.last),
    };
    let json = serde_json::json!({
        "l0flow_version": env!("CARGO_PKG_VERSION"),
        "scheme": a.scheme.to_string(),
        "two_way": fba.is_some(),
        "keep_volume": keep_volume,
        "frame_by_frame": true,
        "flow_solved_on": fab.u.dims().to_string(),
        "a": a.a, "b": a.b, "flow_ab": a.flow_ab, "flow_ba": a.flow_ba,
        "alphas": report,
    });
    l0flow_core::io::atomic::write_bytes(
        &a.output.join(name),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    if v == Verbosity::Verbose {
        eprintln!(
            "frames held at once: A {}, B {}",
            ra.peak_held(),
            rb.peak_held()
        );
    }
    Ok(())
}

pub fn run(a: InterpolateArgs, v: Verbosity) -> anyhow::Result<()> {
    check_alphas(&a.alpha)?;
    // Each flow file is read once, the two side by side (a 64⁴ flow is 268 MB).
    let (fab, fba) = rayon::join(
        || npy::read_flow_file(&a.flow_ab),
        || a.flow_ba.as_deref().map(npy::read_flow_file).transpose(),
    );
    run_with_flows(a, v, fab?, fba?)
}

/// Every weight in [0, 1], or an error naming the first that is not.
pub fn check_alphas(alphas: &[f32]) -> anyhow::Result<()> {
    if let Some(bad) = alphas.iter().find(|x| !(0.0..=1.0).contains(*x)) {
        anyhow::bail!("--alpha {bad} is outside [0, 1]");
    }
    Ok(())
}

/// One in-between made in memory, its volume kept (or not), with the per-frame liquid
/// volumes (cells) that `interpolate.json` reports.
pub struct InBetween {
    pub alpha: f32,
    pub field: Field4,
    /// Liquid volume per frame (cells, [`volume::volume_of`]) as the scheme made it.
    pub volume_before_keep: Vec<f64>,
    /// Liquid volume per frame as written.
    pub volume_cells: Vec<f64>,
    /// (1 − α)·V_A + α·V_B per frame.
    pub volume_target: Vec<f64>,
    /// The level-set shift of each frame, when the volume was kept.
    pub level_set_offsets: Option<Vec<f32>>,
    /// The flow at time α it was sampled along (material scheme, when asked for).
    pub carried_flow: Option<VecField4>,
}

/// The in-betweens of two same-grid animations at each α, on the chosen backend, each
/// frame's volume kept at (1 − α)·V_A + α·V_B when `keep_volume`.
#[allow(clippy::too_many_arguments)]
pub fn make_inbetweens(
    backend: BackendChoice,
    a: &Field4,
    b: &Field4,
    u12: &VecField4,
    u21: Option<&VecField4>,
    alphas: &[f32],
    scheme: Scheme,
    keep_volume: bool,
    keep_flow: bool,
) -> anyhow::Result<Vec<InBetween>> {
    check_alphas(alphas)?;
    let fields = with_backend(
        backend,
        InterpJob {
            a,
            b,
            u12,
            u21,
            alphas,
            scheme,
            keep_flow,
        },
    )?;
    let (va, vb) = (volume::frame_volumes(a), volume::frame_volumes(b));
    let (da, db) = (drops::frame_drop_volumes(a), drops::frame_drop_volumes(b));
    Ok(alphas
        .iter()
        .zip(fields)
        .map(|(&alpha, (mut field, carried_flow))| {
            let want = volume::blended_volumes(&va, &vb, alpha);
            let before = volume::frame_volumes(&field);
            let offsets = keep_volume.then(|| {
                let drops_want = drops::blended_drop_volumes(&[&da, &db], &[1.0 - alpha, alpha]);
                drops::keep_drop_volumes(&mut field, &drops_want);
                volume::keep_volume(&mut field, &want, volume::MAX_SHIFT)
            });
            InBetween {
                alpha,
                volume_cells: volume::frame_volumes(&field),
                field,
                volume_before_keep: before,
                volume_target: want,
                level_set_offsets: offsets,
                carried_flow,
            }
        })
        .collect())
}

/// A and B as whole Blender caches, when the in-between is to be written as one (`--format
/// uni` for UNI caches or `--format vdb` for OpenVDB ones, the material scheme, no
/// `--phi-only`, and both takes hold particles).
fn whole_caches(a: &InterpolateArgs) -> Option<(blender::BlenderCache, blender::BlenderCache)> {
    if a.phi_only || a.scheme != Scheme::Material {
        return None;
    }
    let want = match a.format {
        Format::Uni => blender::CacheFormat::Uni,
        Format::Vdb if a.vdb.vdb_layout == vdb_out::Layout::Dense => blender::CacheFormat::OpenVdb,
        _ => return None,
    };
    let (ca, cb) = (
        blender::BlenderCache::find(&a.a)?,
        blender::BlenderCache::find(&a.b)?,
    );
    (ca.format == want && cb.format == want).then_some((ca, cb))
}

/// `--output-frames FIRST..LAST` as 0-based output frames, for an in-between of `nt` frames
/// numbered from `first` like `numbered_like`'s; an error names the frames there are.
pub fn output_frame_range(
    r: anim::FrameRange,
    first: u32,
    nt: usize,
    numbered_like: &str,
) -> anyhow::Result<std::ops::Range<usize>> {
    let last = first as usize + nt - 1;
    if (r.first as usize) < first as usize || r.last as usize > last {
        anyhow::bail!(
            "--output-frames {}..{}: the in-between's frames are {first}..{last} (numbered like {numbered_like})",
            r.first,
            r.last
        );
    }
    Ok((r.first - first) as usize..(r.last - first) as usize + 1)
}

/// `run` with the flow files already read (the Python package hands over flows it holds).
pub fn run_with_flows(
    a: InterpolateArgs,
    v: Verbosity,
    fab: npy::FlowFile,
    fba: Option<npy::FlowFile>,
) -> anyhow::Result<()> {
    check_alphas(&a.alpha)?;
    // Flows solved on a coarser grid (which may map takes of different sizes) take the
    // streaming path; so does --stream.
    let coarse = |f: &npy::FlowFile| f.full != f.u.dims();
    let mut stream =
        a.stream || a.output_frames.is_some() || coarse(&fab) || fba.as_ref().is_some_and(coarse);
    if !stream {
        // Takes of different sizes can only come from `register --grid`: the streaming
        // path checks the flows against them.
        let (ra, rb) = (a.load.reader(&a.a)?, a.load.reader(&a.b)?);
        stream = ra.dims() != rb.dims();
    }
    if stream {
        return run_streaming(&a, v, fab, fba);
    }
    let (fa, fb) = load_pair(&a.load, &a.a, &a.b)?;
    let d = fa.field.dims();
    let keep_volume = a.keeps_volume(d, fb.field.dims())?;
    let u12 = same_size(&a.flow_ab, fab.u, d)?;
    let u21 = match (fba, a.flow_ba.as_deref()) {
        (Some(f), Some(p)) => Some(same_size(p, f.u, d)?),
        _ => None,
    };
    ensure_dir(&a.output)?;
    let caches = whole_caches(&a);
    let made = make_inbetweens(
        a.backend,
        &fa.field,
        &fb.field,
        &u12,
        u21.as_ref(),
        &a.alpha,
        a.scheme,
        keep_volume,
        caches.is_some(),
    )?;
    let first = if fa.source.folder.is_some() {
        fa.source.first_frame
    } else {
        1
    };
    let vdb_opts = (a.format == Format::Vdb)
        .then(|| {
            a.vdb
                .options(fa.source.vdb.as_ref(), [d.nx, d.ny, d.nz], 1.0)
        })
        .transpose()?;
    let mut report = Vec::new();
    let b_first = if fb.source.folder.is_some() {
        fb.source.first_frame
    } else {
        1
    };
    for m in &made {
        let al = m.alpha;
        let mut cache_report = None;
        let p = match (&vdb_opts, &caches, &m.carried_flow) {
            (_, Some((ca, cb)), Some(ua)) => {
                let dir = a.output.join(alpha_name(al));
                let takes = blender::Takes {
                    a: ca,
                    b: cb,
                    a_first: first,
                    b_first,
                };
                let spin = crate::output::spinner(format!("writing {}", alpha_name(al)));
                let r = blender::write_whole_cache(
                    &l0flow_core::cpu::CpuBackend,
                    &dir,
                    &takes,
                    &m.field,
                    ua,
                    u21.is_some(),
                    al,
                    0..d.nt,
                );
                spin.finish_and_clear();
                cache_report = Some(r?);
                dir.join("data")
            }
            (Some(o), _, _) => {
                write_vdb_sequence(&a.output.join(alpha_name(al)), &m.field, first, o)?
            }
            _ => write_result(&a.output, a.format, al, &m.field, first)?,
        };
        let (mean, worst) = volume::deviation(&m.volume_cells, &m.volume_target);
        if v != Verbosity::Quiet {
            println!(
                "alpha {al:.2} ({}, {} scheme): {}  volume vs (1 − α)·V_A + α·V_B: mean {:+.1} %, worst frame {:.1} %{}",
                if u21.is_some() { "two-way" } else { "one-way" },
                a.scheme,
                p.display(),
                100.0 * mean,
                100.0 * worst,
                if keep_volume { " (volume kept)" } else { "" }
            );
        }
        report.push(serde_json::json!({
            "alpha": al,
            "written": p,
            "frames": (0..d.nt).map(|t| first as usize + t).collect::<Vec<_>>(),
            "volume_cells": m.volume_cells,
            "volume_before_keep": m.volume_before_keep,
            "volume_target": m.volume_target,
            "level_set_offsets": m.level_set_offsets,
            "blender_cache": cache_report,
        }));
    }
    let json = serde_json::json!({
        "l0flow_version": env!("CARGO_PKG_VERSION"),
        "scheme": a.scheme.to_string(),
        "two_way": u21.is_some(),
        "keep_volume": keep_volume,
        "a": a.a, "b": a.b, "flow_ab": a.flow_ab, "flow_ba": a.flow_ba,
        "alphas": report,
    });
    l0flow_core::io::atomic::write_bytes(
        &a.output.join("interpolate.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    Ok(())
}
