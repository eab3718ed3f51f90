//! Blender's liquid cache (Cache Type *Modular* or *All*, *Is Resumable*; UNI or OpenVDB):
//! a take's files frame by frame, and an in-between written as a whole cache, so that
//! Blender meshes it as it meshes its own takes.
//!
//! Blender's mesher does not mesh ψ alone: it rebuilds a level set from the FLIP particles
//! (`pp_####.uni`) and joins it with ψ (`min(ψ + 1, ψ_particles)`). An in-between that
//! replaces only `phi_####.uni` is meshed with the other take's particles — a ghost of it
//! fused to the in-between — and one without particle files is not meshed at all (Blender
//! takes a frame without `pp_` for a frame without data). So the in-between's frame holds
//! (UNI file names; an OpenVDB frame holds the same as grids of one
//! `fluid_data_####.vdb`: `phi`, `particles`, `velocity`, `flags`, `phi_obstacle`,
//! `phi_inflow`, `phi_out`, see [`vdb_fluid`]):
//!
//! | file | how |
//! |---|---|
//! | `phi_` | the in-between's level set |
//! | `pp_`, `pVel_` | carried: A's particles to where the material flow puts A's material at α, B's likewise, A's thinned to a share 1 − α and B's to α |
//! | `vel_` | carried and blended: `(1 − α)·v_A(q − α·u_α) + α·v_B(q + (1 − α)·u_α)`, as ψ |
//! | `flags_` | derived: the nearer take's flags (obstacles, borders) with fluid and empty cells from the in-between's ψ |
//! | `phiObs_`, `phiIn_`, `phiOut_`, `config/` | copied from the nearer take (the scene's obstacles, inflows and outflows, and Blender's frame record) |
//!
//! Left out: `phiParts_` (the mesher rebuilds it from `pp_`), and `phiTmp_`/`velTmp_`
//! (the solver's copies of the previous step, read only to resume a simulation from the
//! frame; a simulation continued from an in-between starts from the data above).

use std::ops::Range;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Dims, Field4, VecField4};
use crate::io::mantaflow::{self, flag, GridValues, Particles, RawGrid};
use crate::io::{atomic, uni, vdb_fluid};

/// The file format of a Blender liquid cache (the domain's *Data File Format*).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum CacheFormat {
    /// One file per grid and frame, `data/{grid}_####.uni`.
    Uni,
    /// One file per frame with every grid, `data/fluid_data_####.vdb`.
    OpenVdb,
}

/// A take's Blender liquid cache: its `data/` folder (and `config/` beside it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlenderCache {
    /// The folder of the per-frame files.
    pub data: PathBuf,
    /// Blender's `config/` folder beside it, when there is one.
    pub config: Option<PathBuf>,
    /// UNI or OpenVDB.
    pub format: CacheFormat,
}

impl BlenderCache {
    /// The cache at `path` (Blender's cache folder, or its `data/` folder) when it holds
    /// FLIP particles beside ψ, as a resumable Blender liquid bake does: `pp_####.uni`
    /// and `phi_####.uni` (UNI), or `fluid_data_####.vdb` files with a `particles` grid
    /// (OpenVDB). None for a folder of level sets alone.
    pub fn find(path: &Path) -> Option<BlenderCache> {
        let data = if path.join("data").is_dir() {
            path.join("data")
        } else {
            path.to_path_buf()
        };
        let names: Vec<String> = std::fs::read_dir(&data)
            .ok()?
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        let has = |prefix: &str, ext: &str| {
            names
                .iter()
                .any(|n| n.starts_with(prefix) && n.ends_with(ext))
        };
        let format = if has("pp_", ".uni") && has("phi_", ".uni") {
            CacheFormat::Uni
        } else {
            let mut vdbs: Vec<&String> = names
                .iter()
                .filter(|n| n.starts_with("fluid_data_") && n.ends_with(".vdb"))
                .collect();
            vdbs.sort();
            let first = data.join(vdbs.first()?);
            if !vdb_fluid::grid_names(&first)
                .ok()?
                .iter()
                .any(|g| g == vdb_fluid::PARTICLES)
            {
                return None;
            }
            CacheFormat::OpenVdb
        };
        let config = data
            .parent()
            .map(|p| p.join("config"))
            .filter(|c| c.is_dir());
        Some(BlenderCache {
            data,
            config,
            format,
        })
    }

    /// `data/{stem}_{number:04}.uni`.
    pub fn file(&self, stem: &str, number: u32) -> PathBuf {
        self.data.join(format!("{stem}_{number:04}.uni"))
    }

    /// `data/fluid_data_{number:04}.vdb`.
    pub fn vdb_frame(&self, number: u32) -> PathBuf {
        self.data.join(format!("fluid_data_{number:04}.vdb"))
    }

    /// The particles of frame `number` (positions in cells, flags) and their velocities
    /// when the cache has them; `dims` is the in-between's grid, which they must match.
    pub fn particles(
        &self,
        number: u32,
        dims: [usize; 3],
    ) -> Result<(Particles, Option<Vec<[f32; 3]>>)> {
        match self.format {
            CacheFormat::Uni => {
                let pp = self.file("pp", number);
                let parts = mantaflow::read_particles(&pp)?;
                check_particle_dims(&pp, parts.dims, dims)?;
                let pv = self.file("pVel", number);
                let vel = if pv.is_file() {
                    let v = mantaflow::read_particle_vectors(&pv)?;
                    if v.len() != parts.pos.len() {
                        return Err(Error::file(
                            &pv,
                            format!(
                                "{} particle velocities for {} particles ({})",
                                v.len(),
                                parts.pos.len(),
                                pp.display()
                            ),
                        ));
                    }
                    Some(v)
                } else {
                    None
                };
                Ok((parts, vel))
            }
            CacheFormat::OpenVdb => {
                let path = self.vdb_frame(number);
                let f = vdb_fluid::read_only(&path, Some(&[vdb_fluid::PARTICLES]))?;
                check_particle_dims(&path, f.dims, dims)?;
                let p = f.particles.ok_or_else(|| {
                    Error::file(&path, "no particles grid: the take's other frames have one")
                })?;
                let vel = p
                    .vectors
                    .into_iter()
                    .find(|(n, _)| n == vdb_fluid::PARTICLE_VELOCITY)
                    .map(|(_, v)| v);
                Ok((
                    Particles {
                        dims,
                        pos: p.pos,
                        flag: p.flag,
                    },
                    vel,
                ))
            }
        }
    }
}

fn check_particle_dims(path: &Path, got: [usize; 3], want: [usize; 3]) -> Result<()> {
    if got != want {
        return Err(Error::file(
            path,
            format!(
                "particles are in a {}x{}x{} grid but the in-between is {}x{}x{}",
                got[0], got[1], got[2], want[0], want[1], want[2]
            ),
        ));
    }
    Ok(())
}

/// The takes an in-between's whole cache is made from, and how their frames are numbered.
pub struct Takes<'a> {
    /// Take A's cache (α = 0).
    pub a: &'a BlenderCache,
    /// Take B's cache (α = 1).
    pub b: &'a BlenderCache,
    /// The frame number of A's first frame in the animation (the in-between's frames are
    /// numbered like A's).
    pub a_first: u32,
    /// The frame number of B's first frame.
    pub b_first: u32,
}

/// One take of an in-between of many ([`write_whole_cache_of`]): the in-between's
/// material at `q` came from this take's `q + scale·field(q)`.
#[derive(Clone, Copy)]
pub struct Source<'a> {
    /// The take's cache.
    pub cache: &'a BlenderCache,
    /// The frame number of its first frame.
    pub first: u32,
    /// Its weight: the share of its particles the in-between keeps, and of its velocity.
    pub weight: f32,
    /// The field the displacement towards the take is a multiple of.
    pub field: &'a VecField4,
    /// The multiple.
    pub scale: f32,
}

/// What [`write_whole_cache`] wrote.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct CacheReport {
    /// The file kinds written per frame (`phi`, `pp`, `pVel`, `vel`, `flags`, …).
    pub files: Vec<String>,
    /// Particles written per frame.
    pub particles: Vec<usize>,
    /// Which take the copied and derived files came from (`"A"` or `"B"`).
    pub nearer_take: String,
}

/// Writes the in-between `psi` at `alpha` as a whole Blender cache under `out` (Blender's
/// cache folder: `out/data/`, `out/config/`), frames `frames` (0-based, numbered like
/// A's). `ua` is the flow at time α that `psi` was sampled along
/// ([`crate::interpolate::interpolate_carried`]); `two_way` says whether B's side was
/// sampled too (a one-way in-between carries A alone). Every file is written whole or not
/// at all ([`atomic`]).
#[allow(clippy::too_many_arguments)]
pub fn write_whole_cache<B: Backend>(
    be: &B,
    out: &Path,
    takes: &Takes<'_>,
    psi: &Field4,
    ua: &VecField4,
    two_way: bool,
    alpha: f32,
    frames: Range<usize>,
) -> Result<CacheReport> {
    // A's material at q came from q − α·u_α(q), B's from q + (1 − α)·u_α(q); one-way, the
    // in-between is A's material alone.
    let a = Source {
        cache: takes.a,
        first: takes.a_first,
        weight: if two_way { 1.0 - alpha } else { 1.0 },
        field: ua,
        scale: -alpha,
    };
    let b = Source {
        cache: takes.b,
        first: takes.b_first,
        weight: alpha,
        field: ua,
        scale: 1.0 - alpha,
    };
    let sources = if two_way { vec![a, b] } else { vec![a] };
    let (near, label) = if alpha <= 0.5 { (a, "A") } else { (b, "B") };
    write_sources(be, out, &sources, near, label, takes.a_first, psi, frames)
}

/// Writes the in-between `psi` of many takes as a whole Blender cache under `out`, as
/// [`write_whole_cache`] writes a pair's: each source's particles carried to where its
/// material is and kept in its weight's share, its velocities sampled along the same
/// displacement and blended by the weights, flags derived from and the scene's fixed
/// parts copied from `sources[near]`, frames numbered from `first`.
pub fn write_whole_cache_of<B: Backend>(
    be: &B,
    out: &Path,
    sources: &[Source<'_>],
    near: usize,
    first: u32,
    psi: &Field4,
    frames: Range<usize>,
) -> Result<CacheReport> {
    let Some(n) = sources.get(near).copied() else {
        return Err(Error::invalid(format!(
            "the nearer take {near} is not one of the {} sources",
            sources.len()
        )));
    };
    write_sources(
        be,
        out,
        sources,
        n,
        &format!("take {}", near + 1),
        first,
        psi,
        frames,
    )
}

#[allow(clippy::too_many_arguments)]
fn write_sources<B: Backend>(
    be: &B,
    out: &Path,
    sources: &[Source<'_>],
    near: Source<'_>,
    label: &str,
    first: u32,
    psi: &Field4,
    frames: Range<usize>,
) -> Result<CacheReport> {
    let d = psi.dims();
    if let Some(s) = sources.iter().find(|s| s.field.dims() != d) {
        return Err(Error::invalid(format!(
            "the carried flow is {} but the in-between is {d}",
            s.field.dims()
        )));
    }
    if let Some(s) = sources.iter().find(|s| s.cache.format != near.cache.format) {
        return Err(Error::invalid(format!(
            "{} is {:?} and {} {:?}: bake every take in one Data File Format",
            s.cache.data.display(),
            s.cache.format,
            near.cache.data.display(),
            near.cache.format
        )));
    }
    let sources: Vec<Source<'_>> = sources.iter().copied().filter(|s| s.weight > 0.0).collect();
    if near.cache.format == CacheFormat::OpenVdb {
        return write_whole_vdb_cache(be, out, &sources, near, label, first, psi, frames);
    }
    let dims3 = [d.nx, d.ny, d.nz];
    let out_num = |t: usize| first + t as u32;
    let near_num = |t: usize| near.first + t as u32;
    let near_num: &(dyn Fn(usize) -> u32 + Sync) = &near_num;
    let near = near.cache;
    let mut report = CacheReport {
        nearer_take: label.into(),
        ..Default::default()
    };

    // Everything is read and made before the first file is written, so that a take's
    // bad file stops the in-between before any of it is on disk.
    // Velocities, carried and blended like ψ.
    let has_vel = sources
        .iter()
        .all(|s| s.cache.file("vel", s.first).is_file());
    let vel = if has_vel {
        let mut gt = 0;
        let mut vs = Vec::with_capacity(sources.len());
        for s in &sources {
            let num = |t: usize| s.first + t as u32;
            let (v, g) = read_vec3_frames(s.cache, "vel", d, &num)?;
            gt = g;
            vs.push(v);
        }
        Some((carry_source_vectors(be, &sources, &vs)?, gt))
    } else {
        None
    };
    // Particles: each take's, carried to the in-between, in proportion.
    let carried = carry_sources_particles(&sources, d)?;
    let has_pvel = carried.iter().any(|f| f.vel.is_some());
    // Flags: the nearer take's cells, fluid and empty from the in-between's ψ.
    let flags: Option<Vec<RawGrid>> = if near.file("flags", near_num(frames.start)).is_file() {
        Some(
            frames
                .clone()
                .into_par_iter()
                .map(|t| {
                    let src = near.file("flags", near_num(t));
                    let mut g = mantaflow::read_grid(&src)?;
                    check_grid_dims(&src, g.dims, dims3)?;
                    let GridValues::Int(f) = &mut g.values else {
                        return Err(Error::file(&src, "flags are not an int grid"));
                    };
                    derive_flags(f, psi.frame(t));
                    Ok(g)
                })
                .collect::<Result<_>>()?,
        )
    } else {
        None
    };
    // The scene's fixed parts, from the nearer take, as its files are.
    let fixed: Vec<&str> = ["phiObs", "phiIn", "phiOut"]
        .into_iter()
        .filter(|stem| near.file(stem, near_num(frames.start)).is_file())
        .collect();
    for stem in &fixed {
        for t in frames.clone() {
            let src = near.file(stem, near_num(t));
            if !src.is_file() {
                return Err(Error::file(
                    &src,
                    "missing: the take's other frames have it",
                ));
            }
        }
    }

    let data = out.join("data");
    std::fs::create_dir_all(&data).map_err(|e| Error::io(&data, e))?;
    let file = |stem: &str, t: usize| data.join(format!("{stem}_{:04}.uni", out_num(t)));
    frames
        .clone()
        .into_par_iter()
        .try_for_each(|t| uni::write(&file("phi", t), dims3, psi.frame(t)))?;
    report.files.push("phi".into());
    if let Some((vel, gt)) = &vel {
        frames.clone().into_par_iter().try_for_each(|t| {
            let n = d.frame_len();
            let values = (t * n..(t + 1) * n)
                .map(|i| [vel[0].data()[i], vel[1].data()[i], vel[2].data()[i]])
                .collect();
            let g = RawGrid {
                dims: dims3,
                grid_type: *gt,
                values: GridValues::Vec3(values),
            };
            mantaflow::write_grid(&file("vel", t), &g)
        })?;
        report.files.push("vel".into());
    }
    report.particles = frames.clone().map(|t| carried[t].pos.len()).collect();
    frames.clone().into_par_iter().try_for_each(|t| {
        let c = &carried[t];
        let p = Particles {
            dims: dims3,
            pos: c.pos.clone(),
            flag: c.flag.clone(),
        };
        mantaflow::write_particles(&file("pp", t), &p)?;
        if has_pvel {
            let zero = vec![[0.0; 3]; c.pos.len()];
            let v = c.vel.as_deref().unwrap_or(&zero);
            mantaflow::write_particle_vectors(&file("pVel", t), dims3, v)?;
        }
        Ok::<(), Error>(())
    })?;
    report.files.push("pp".into());
    if has_pvel {
        report.files.push("pVel".into());
    }
    if let Some(flags) = &flags {
        frames
            .clone()
            .into_par_iter()
            .zip(flags.par_iter())
            .try_for_each(|(t, g)| mantaflow::write_grid(&file("flags", t), g))?;
        report.files.push("flags".into());
    }
    for stem in fixed {
        frames
            .clone()
            .into_par_iter()
            .try_for_each(|t| copy(&near.file(stem, near_num(t)), &file(stem, t)))?;
        report.files.push(stem.into());
    }
    // Blender's frame record, from the nearer take.
    if copy_config(near, near_num, out, &out_num, frames)? {
        report.files.push("config".into());
    }
    Ok(report)
}

/// One frame `t` (0-based, numbered like A's) of the whole cache, for the frame-by-frame
/// path: `psi` is the frame's in-between and `ua` its carried flow's x, y, z components
/// (on the in-between's grid `dims`). The frame's particles and velocities are carried
/// within the frame: the flow's motion in time, which [`write_whole_cache`] applies, is
/// not (a particle carried from frame t stays in frame t).
#[allow(clippy::too_many_arguments)]
pub fn write_whole_frame<B: Backend>(
    be: &B,
    out: &Path,
    takes: &Takes<'_>,
    t: usize,
    psi: &[f32],
    ua: [&[f32]; 3],
    dims: [usize; 3],
    two_way: bool,
    alpha: f32,
) -> Result<CacheReport> {
    let d = Dims::new(dims[0], dims[1], dims[2], 1);
    let n = d.frame_len();
    if psi.len() != n || ua.iter().any(|c| c.len() != n) {
        return Err(Error::invalid(format!(
            "frame {t}: {} level-set values and flow components of {:?} for a {d} frame",
            psi.len(),
            ua.map(<[f32]>::len)
        )));
    }
    let psi = Field4::from_vec(d, psi.to_vec())?;
    let ua = VecField4::from_components(
        d,
        [ua[0].to_vec(), ua[1].to_vec(), ua[2].to_vec(), vec![0.0; n]],
    )?;
    let at = Takes {
        a: takes.a,
        b: takes.b,
        a_first: takes.a_first + t as u32,
        b_first: takes.b_first + t as u32,
    };
    write_whole_cache(be, out, &at, &psi, &ua, two_way, alpha, 0..1)
}

/// The nearer take's flags with fluid and empty cells from the in-between's ψ (obstacle
/// cells kept as they are).
fn derive_flags(flags: &mut [i32], psi: &[f32]) {
    for (c, &v) in flags.iter_mut().zip(psi) {
        if *c & flag::OBSTACLE == 0 {
            *c = (*c & !(flag::FLUID | flag::EMPTY))
                | if v < 0.0 { flag::FLUID } else { flag::EMPTY };
        }
    }
}

/// Copies the nearer take's `config/config_####.uni` (Blender's frame record) for the
/// in-between's frames; whether there was any.
fn copy_config(
    near: &BlenderCache,
    near_num: &(dyn Fn(usize) -> u32 + Sync),
    out: &Path,
    out_num: &dyn Fn(usize) -> u32,
    frames: Range<usize>,
) -> Result<bool> {
    let mut copied = false;
    if let Some(cfg) = &near.config {
        let dir = out.join("config");
        for t in frames {
            let src = cfg.join(format!("config_{:04}.uni", near_num(t)));
            if src.is_file() {
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                copy(&src, &dir.join(format!("config_{:04}.uni", out_num(t))))?;
                copied = true;
            }
        }
    }
    Ok(copied)
}

/// The grids of Blender's OpenVDB frame that are copied from the nearer take.
const VDB_FIXED: [&str; 3] = ["phi_obstacle", "phi_inflow", "phi_out"];

/// [`write_whole_cache`] for OpenVDB caches: one `data/fluid_data_####.vdb` a frame with
/// `phi`, `particles` (carried, `P`/`U`/`particles_velocity`), `velocity` (carried and
/// blended), `flags` (derived) and the nearer take's `phi_obstacle`/`phi_inflow`/`phi_out`.
#[allow(clippy::too_many_arguments)]
fn write_whole_vdb_cache<B: Backend>(
    be: &B,
    out: &Path,
    sources: &[Source<'_>],
    near: Source<'_>,
    label: &str,
    first: u32,
    psi: &Field4,
    frames: Range<usize>,
) -> Result<CacheReport> {
    let d = psi.dims();
    let dims3 = [d.nx, d.ny, d.nz];
    let out_num = |t: usize| first + t as u32;
    let near_num = |t: usize| near.first + t as u32;
    let near_num: &(dyn Fn(usize) -> u32 + Sync) = &near_num;
    let near = near.cache;
    let mut report = CacheReport {
        nearer_take: label.into(),
        ..Default::default()
    };
    let check = |path: &Path, f: &vdb_fluid::FluidFrame| check_grid_dims(path, f.dims, dims3);
    // Velocities of every frame, carried and blended like ψ.
    let read_velocity = |cache: &BlenderCache,
                         num: &(dyn Fn(usize) -> u32 + Sync)|
     -> Result<Option<[Field4; 3]>> {
        let frames: Vec<Option<Vec<[f32; 3]>>> = (0..d.nt)
            .into_par_iter()
            .map(|t| {
                let path = cache.vdb_frame(num(t));
                let f = vdb_fluid::read_only(&path, Some(&["velocity"]))?;
                check(&path, &f)?;
                Ok(f.grid("velocity").and_then(|g| match &g.values {
                    GridValues::Vec3(v) => Some(v.clone()),
                    _ => None,
                }))
            })
            .collect::<Result<_>>()?;
        if frames.iter().any(Option::is_none) {
            return Ok(None);
        }
        let comp = |k: usize| {
            let data = frames
                .iter()
                .flat_map(|v| v.as_ref().expect("checked").iter().map(move |x| x[k]))
                .collect();
            Field4::from_vec(d, data)
        };
        Ok(Some([comp(0)?, comp(1)?, comp(2)?]))
    };
    let mut vs = Vec::with_capacity(sources.len());
    for s in sources {
        let num = |t: usize| s.first + t as u32;
        vs.push(read_velocity(s.cache, &num)?);
    }
    let vel = if vs.iter().all(Option::is_some) {
        let vs: Vec<[Field4; 3]> = vs.into_iter().flatten().collect();
        Some(carry_source_vectors(be, sources, &vs)?)
    } else {
        None
    };
    // Particles: each take's, carried to the in-between, in proportion.
    let carried = carry_sources_particles(sources, d)?;
    // The nearer take's frames: its voxel size (Blender checks it), flags and fixed grids.
    let mut wanted = vec!["flags"];
    wanted.extend(VDB_FIXED);
    let near_frames: Vec<vdb_fluid::FluidFrame> = frames
        .clone()
        .into_par_iter()
        .map(|t| {
            let path = near.vdb_frame(near_num(t));
            let f = vdb_fluid::read_only(&path, Some(&wanted))?;
            check(&path, &f)?;
            Ok(f)
        })
        .collect::<Result<_>>()?;

    let data = out.join("data");
    std::fs::create_dir_all(&data).map_err(|e| Error::io(&data, e))?;
    let n = d.frame_len();
    frames
        .clone()
        .into_par_iter()
        .zip(near_frames.par_iter())
        .try_for_each(|(t, nf)| {
            let mut grids = vec![vdb_fluid::DenseGrid {
                name: "phi".into(),
                class: "level set".into(),
                values: GridValues::Float(psi.frame(t).to_vec()),
            }];
            if let Some(g) = nf.grid("flags") {
                if let GridValues::Int(f) = &g.values {
                    let mut f = f.clone();
                    derive_flags(&mut f, psi.frame(t));
                    grids.push(vdb_fluid::DenseGrid {
                        values: GridValues::Int(f),
                        ..g.clone()
                    });
                }
            }
            if let Some(vel) = &vel {
                let values = (t * n..(t + 1) * n)
                    .map(|i| [vel[0].data()[i], vel[1].data()[i], vel[2].data()[i]])
                    .collect();
                grids.push(vdb_fluid::DenseGrid {
                    name: "velocity".into(),
                    class: "staggered".into(),
                    values: GridValues::Vec3(values),
                });
            }
            for name in VDB_FIXED {
                if let Some(g) = nf.grid(name) {
                    grids.push(g.clone());
                }
            }
            let c = &carried[t];
            // Blender's reader needs the velocity attribute on every particle grid (a
            // grid without it meshes as empty): zero when the takes had none.
            let pvel = c.vel.clone().unwrap_or_else(|| vec![[0.0; 3]; c.pos.len()]);
            let frame = vdb_fluid::FluidFrame {
                dims: dims3,
                voxel_size: nf.voxel_size,
                file_voxel_size: nf.file_voxel_size,
                grids,
                particles: Some(vdb_fluid::PointSet {
                    pos: c.pos.clone(),
                    flag: c.flag.clone(),
                    vectors: vec![(vdb_fluid::PARTICLE_VELOCITY.into(), pvel)],
                }),
            };
            vdb_fluid::write(
                &data.join(format!("fluid_data_{:04}.vdb", out_num(t))),
                &frame,
            )
        })?;
    report.files.push("phi".into());
    report.files.push(vdb_fluid::PARTICLES.into());
    if near_frames.iter().any(|f| f.grid("flags").is_some()) {
        report.files.push("flags".into());
    }
    if vel.is_some() {
        report.files.push("velocity".into());
    }
    for name in VDB_FIXED {
        if near_frames.iter().any(|f| f.grid(name).is_some()) {
            report.files.push(name.into());
        }
    }
    report.particles = frames.clone().map(|t| carried[t].pos.len()).collect();
    if copy_config(near, near_num, out, &out_num, frames)? {
        report.files.push("config".into());
    }
    Ok(report)
}

fn copy(src: &Path, dst: &Path) -> Result<()> {
    let bytes = std::fs::read(src).map_err(|e| Error::io(src, e))?;
    atomic::write_bytes(dst, &bytes)
}

fn check_grid_dims(path: &Path, got: [usize; 3], want: [usize; 3]) -> Result<()> {
    if got != want {
        return Err(Error::file(
            path,
            format!(
                "grid is {}x{}x{} but the in-between is {}x{}x{}",
                got[0], got[1], got[2], want[0], want[1], want[2]
            ),
        ));
    }
    Ok(())
}

/// A take's vec3 grids `stem_####.uni` over the animation's frames, one field per
/// component, and the files' gridType.
fn read_vec3_frames(
    cache: &BlenderCache,
    stem: &str,
    d: Dims,
    num: &(dyn Fn(usize) -> u32 + Sync),
) -> Result<([Field4; 3], i32)> {
    let frames: Vec<(Vec<[f32; 3]>, i32)> = (0..d.nt)
        .into_par_iter()
        .map(|t| {
            let p = cache.file(stem, num(t));
            let g = mantaflow::read_grid(&p)?;
            check_grid_dims(&p, g.dims, [d.nx, d.ny, d.nz])?;
            match g.values {
                GridValues::Vec3(v) => Ok((v, g.grid_type)),
                _ => Err(Error::file(&p, "not a vec3 grid")),
            }
        })
        .collect::<Result<_>>()?;
    let gt = frames[0].1;
    let comp = |k: usize| {
        let data = frames
            .iter()
            .flat_map(|(v, _)| v.iter().map(move |x| x[k]))
            .collect();
        Field4::from_vec(d, data)
    };
    Ok(([comp(0)?, comp(1)?, comp(2)?], gt))
}

/// The particles of one in-between frame.
#[derive(Clone, Debug, Default)]
pub struct FrameParticles {
    /// Positions, in cells.
    pub pos: Vec<[f32; 3]>,
    /// mantaflow's flags.
    pub flag: Vec<i32>,
    /// Velocities (`pVel_`), when the takes have them.
    pub vel: Option<Vec<[f32; 3]>>,
}

/// Each source's particles carried to the in-between's frames, in its weight's share.
fn carry_sources_particles(sources: &[Source<'_>], d: Dims) -> Result<Vec<FrameParticles>> {
    let mut out = vec![FrameParticles::default(); d.nt];
    for src in sources {
        if src.weight <= 0.0 {
            continue;
        }
        for t in 0..d.nt {
            let (parts, vel) = src
                .cache
                .particles(src.first + t as u32, [d.nx, d.ny, d.nz])?;
            let carried = carry_particles(
                &parts,
                vel.as_deref(),
                t,
                src.field,
                -src.scale,
                src.weight as f64,
            );
            for m in carried {
                let o = &mut out[m.frame];
                o.pos.push(m.pos);
                o.flag.push(m.flag);
                match (&mut o.vel, m.vel) {
                    (Some(v), Some(x)) => v.push(x),
                    (None, Some(x)) => {
                        // Earlier particles of this frame had no velocity: zero.
                        let mut v = vec![[0.0; 3]; o.pos.len() - 1];
                        v.push(x);
                        o.vel = Some(v);
                    }
                    (Some(v), None) => v.push([0.0; 3]),
                    (None, None) => {}
                }
            }
        }
    }
    Ok(out)
}

/// Vector grids carried like ψ from many takes: each component of source `k`'s `vs[k]`
/// sampled where its material came from, `v_k(q + scale_k·field_k(q))`, and blended by the
/// weights: for a pair, `(1 − α)·v_A(q − α·u_α(q)) + α·v_B(q + (1 − α)·u_α(q))`, as ψ.
fn carry_source_vectors<B: Backend>(
    be: &B,
    sources: &[Source<'_>],
    vs: &[[Field4; 3]],
) -> Result<[Field4; 3]> {
    let d = vs[0][0].dims();
    let fields: Vec<_> = sources
        .iter()
        .map(|s| be.lend_vector(s.field))
        .collect::<Result<_>>()?;
    let mut out = Vec::with_capacity(3);
    for k in 0..3 {
        let mut acc: Option<(B::Scalar, f32)> = None;
        for ((src, v), gu) in sources.iter().zip(vs).zip(&fields) {
            let (gv, _) = be.lend_frames(&v[k], 0..d.nt)?;
            let mut w = be.scalar(d)?;
            be.warp(&gv, &gu, -src.scale, &mut w);
            acc = Some(match acc {
                None => (w, src.weight),
                Some((a, sum)) => {
                    let total = sum + src.weight;
                    let mut o = be.scalar(d)?;
                    be.blend(&a, &w, src.weight / total, &mut o);
                    (o, total)
                }
            });
        }
        let (made, _) = acc.ok_or_else(|| Error::invalid("no take with weight"))?;
        out.push(be.download_scalar_owned(made)?);
    }
    Ok(out.try_into().expect("three components"))
}

/// One carried particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Carried {
    /// The in-between frame it lands in (0-based).
    pub frame: usize,
    /// Position, in cells.
    pub pos: [f32; 3],
    /// mantaflow's flag.
    pub flag: i32,
    /// Velocity, when the take had one.
    pub vel: Option<[f32; 3]>,
}

/// The golden ratio's fractional part: particle `i` is kept when `frac((i + ½)·φ)` is
/// below the share, which thins a take's particles evenly whatever their order.
const GOLDEN: f64 = 0.618_033_988_749_894_8;

/// Fixed-point iterations that place a particle; a step under this many cells stops early.
const PLACE_ITERS: usize = 8;
const PLACE_TOL: f32 = 1e-3;

/// The particles of frame `t` of one take carried to the in-between along `ua` (on the
/// in-between's grid): a particle at `p` lands at the `q` with `q = p + s·ua(q)`, found by
/// that fixed point, and a `share` of them is kept (evenly). For a pair, the material at
/// the in-between's `q` (in cells and frames) came from `q − α·u_α(q)` in A and from
/// `q + (1 − α)·u_α(q)` in B: A's particles take `s = α` and a share 1 − α (all of them
/// one-way), B's `s = α − 1` and a share α. The flow moves material in time too: a
/// particle lands in the frame nearest its carried time, and one carried out of the grid
/// or the animation is dropped.
pub fn carry_particles(
    parts: &Particles,
    vel: Option<&[[f32; 3]]>,
    t: usize,
    ua: &VecField4,
    s: f32,
    share: f64,
) -> Vec<Carried> {
    let d = ua.dims();
    parts
        .pos
        .par_iter()
        .enumerate()
        .filter(|(i, _)| share >= 1.0 || ((*i as f64 + 0.5) * GOLDEN).fract() < share)
        .filter_map(|(i, p)| {
            // Positions are in cells with cell i's centre at i + ½; the flow is indexed
            // at cell centres.
            let p0 = [p[0] - 0.5, p[1] - 0.5, p[2] - 0.5, t as f32];
            let mut q = p0;
            for _ in 0..PLACE_ITERS {
                let u = sample4(ua, q);
                let next = [0, 1, 2, 3].map(|k| p0[k] + s * u[k]);
                let step = (0..4).map(|k| (next[k] - q[k]).abs()).fold(0.0, f32::max);
                q = next;
                if step < PLACE_TOL {
                    break;
                }
            }
            let frame = q[3].round();
            let pos = [q[0] + 0.5, q[1] + 0.5, q[2] + 0.5];
            let inside = frame >= 0.0
                && (frame as usize) < d.nt
                && pos[0] >= 0.0
                && pos[1] >= 0.0
                && pos[2] >= 0.0
                && pos[0] < d.nx as f32
                && pos[1] < d.ny as f32
                && pos[2] < d.nz as f32;
            inside.then(|| Carried {
                frame: frame as usize,
                pos,
                flag: parts.flag[i],
                vel: vel.map(|v| v[i]),
            })
        })
        .collect()
}

/// `u` at a point in cells and frames (x, y, z, t), quadrilinear, clamped to the grid as
/// the warp clamps its lookups.
pub fn sample4(u: &VecField4, p: [f32; 4]) -> [f32; 4] {
    let d = u.dims();
    let n = [d.nx, d.ny, d.nz, d.nt];
    let mut lo = [0usize; 4];
    let mut w = [0f32; 4];
    for k in 0..4 {
        let x = p[k].clamp(0.0, (n[k] - 1) as f32);
        let f = x.floor();
        lo[k] = (f as usize).min(n[k].saturating_sub(2));
        w[k] = if n[k] > 1 { x - lo[k] as f32 } else { 0.0 };
    }
    let mut out = [0f32; 4];
    for corner in 0..16usize {
        let mut idx = 0usize;
        let mut weight = 1f32;
        let mut stride = 1usize;
        for k in 0..4 {
            let up = (corner >> k) & 1 == 1;
            if up && n[k] == 1 {
                // An axis of one cell has no upper corner (it would count the lower twice).
                weight = 0.0;
                break;
            }
            let i = lo[k] + up as usize;
            weight *= if up { w[k] } else { 1.0 - w[k] };
            idx += i * stride;
            stride *= n[k];
        }
        if weight == 0.0 {
            continue;
        }
        for (c, o) in out.iter_mut().enumerate() {
            *o += weight * u.comp(c)[idx];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flow(d: Dims, v: [f32; 4]) -> VecField4 {
        VecField4::from_fn(d, |_| glam::Vec4::from_array(v))
    }

    #[test]
    fn sample4_is_exact_on_linear_fields_and_clamps() {
        let d = Dims::new(4, 3, 5, 2);
        let u = VecField4::from_fn(d, |[x, y, z, t]| {
            glam::Vec4::new(x as f32 + 2.0 * y as f32, z as f32, t as f32, 1.0)
        });
        let s = sample4(&u, [1.25, 0.5, 3.75, 0.5]);
        assert!(
            (s[0] - 2.25).abs() < 1e-5 && (s[1] - 3.75).abs() < 1e-5,
            "{s:?}"
        );
        assert!((s[2] - 0.5).abs() < 1e-5 && (s[3] - 1.0).abs() < 1e-5);
        let c = sample4(&u, [-3.0, 9.0, 9.0, 7.0]);
        assert_eq!(c, [4.0, 4.0, 1.0, 1.0]);
    }

    #[test]
    fn sample4_on_an_axis_of_one_cell_counts_it_once() {
        // One frame (the frame-by-frame path's flows), and one cell along y.
        let d = Dims::new(4, 1, 3, 1);
        let u = VecField4::from_fn(d, |[x, _, z, _]| {
            glam::Vec4::new(x as f32, z as f32, 2.0, 0.0)
        });
        let s = sample4(&u, [1.5, 0.0, 0.25, 0.0]);
        assert!(
            (s[0] - 1.5).abs() < 1e-6 && (s[1] - 0.25).abs() < 1e-6,
            "{s:?}"
        );
        assert_eq!(s[2], 2.0);
    }

    /// Two small takes in `format` (A's particles at x ≈ 3, B's at x ≈ 11, in 16 × 8 × 8
    /// cells, 2 frames) under `root`.
    fn two_takes(root: &Path, format: CacheFormat) -> (BlenderCache, BlenderCache) {
        let dims = [16, 8, 8];
        for (take, x) in [("A", 3.0f32), ("B", 11.0)] {
            let data = root.join(take).join("data");
            std::fs::create_dir_all(&data).unwrap();
            let psi: Vec<f32> = (0..16 * 8 * 8)
                .map(|i| ((i % 16) as f32 + 0.5 - x).abs() - 1.5)
                .collect();
            let pos: Vec<[f32; 3]> = (0..40)
                .map(|i| [x - 0.4 + 0.02 * i as f32, 4.0, 4.0])
                .collect();
            for t in 1..=2u32 {
                match format {
                    CacheFormat::Uni => {
                        uni::write(&data.join(format!("phi_{t:04}.uni")), dims, &psi).unwrap();
                        let p = Particles {
                            dims,
                            pos: pos.clone(),
                            flag: vec![0; 40],
                        };
                        mantaflow::write_particles(&data.join(format!("pp_{t:04}.uni")), &p)
                            .unwrap();
                    }
                    CacheFormat::OpenVdb => {
                        let f = vdb_fluid::FluidFrame {
                            dims,
                            voxel_size: 0.125,
                            file_voxel_size: 0.125,
                            grids: vec![vdb_fluid::DenseGrid {
                                name: "phi".into(),
                                class: "level set".into(),
                                values: GridValues::Float(psi.clone()),
                            }],
                            particles: Some(vdb_fluid::PointSet {
                                pos: pos.clone(),
                                flag: vec![0; 40],
                                vectors: vec![(
                                    vdb_fluid::PARTICLE_VELOCITY.into(),
                                    vec![[0.0; 3]; 40],
                                )],
                            }),
                        };
                        vdb_fluid::write(&data.join(format!("fluid_data_{t:04}.vdb")), &f).unwrap();
                    }
                }
            }
        }
        let a = BlenderCache::find(&root.join("A")).unwrap();
        let b = BlenderCache::find(&root.join("B")).unwrap();
        assert_eq!((a.format, b.format), (format, format));
        (a, b)
    }

    #[test]
    fn a_frame_of_the_whole_cache_carries_both_takes_particles_half_way() {
        for format in [CacheFormat::Uni, CacheFormat::OpenVdb] {
            let root = std::env::temp_dir()
                .join(format!("l0flow-frame-{}-{format:?}", std::process::id()));
            let (a, b) = two_takes(&root, format);
            let takes = Takes {
                a: &a,
                b: &b,
                a_first: 1,
                b_first: 1,
            };
            // The in-between at α = 0.5 is at x ≈ 7; u_α = +8 cells (A → B).
            let n = 16 * 8 * 8;
            let psi: Vec<f32> = (0..n)
                .map(|i| ((i % 16) as f32 + 0.5 - 7.0).abs() - 1.5)
                .collect();
            let (ux, zero) = (vec![8.0f32; n], vec![0.0f32; n]);
            let out = root.join("out");
            let be = crate::cpu::CpuBackend;
            let r = write_whole_frame(
                &be,
                &out,
                &takes,
                1,
                &psi,
                [&ux, &zero, &zero],
                [16, 8, 8],
                true,
                0.5,
            )
            .unwrap();
            assert_eq!(r.particles, [40], "{format:?}"); // half of each take's 40
            let pos = match format {
                CacheFormat::Uni => {
                    mantaflow::read_particles(&out.join("data/pp_0002.uni"))
                        .unwrap()
                        .pos
                }
                CacheFormat::OpenVdb => {
                    vdb_fluid::read(&out.join("data/fluid_data_0002.vdb"))
                        .unwrap()
                        .particles
                        .unwrap()
                        .pos
                }
            };
            assert_eq!(pos.len(), 40);
            // Every particle in the in-between's liquid, none left at A's or B's place.
            assert!(
                pos.iter().all(|p| (p[0] - 7.0).abs() < 0.5),
                "{format:?}: {pos:?}"
            );
            // The whole-animation path, both frames at once, places them alike.
            let d = Dims::new(16, 8, 8, 2);
            let psi2 = Field4::from_vec(d, [psi.clone(), psi.clone()].concat()).unwrap();
            let ua2 = flow(d, [8.0, 0.0, 0.0, 0.0]);
            let whole = root.join("whole");
            let r = write_whole_cache(&be, &whole, &takes, &psi2, &ua2, true, 0.5, 0..2).unwrap();
            assert_eq!(r.particles, [40, 40], "{format:?}");
            if format == CacheFormat::OpenVdb {
                let f = vdb_fluid::read(&whole.join("data/fluid_data_0001.vdb")).unwrap();
                let p = f.particles.as_ref().unwrap();
                assert!(p.pos.iter().all(|p| (p[0] - 7.0).abs() < 0.5));
                assert_eq!(p.vectors[0].0, vdb_fluid::PARTICLE_VELOCITY);
                assert!(f.grid("phi").is_some() && f.voxel_size == 0.125);
            }
            std::fs::remove_dir_all(&root).ok();
        }
    }

    #[test]
    fn particles_go_where_the_material_goes() {
        // B is A moved +4 cells in x: u12 = +4 everywhere, and so is u_α.
        let d = Dims::new(16, 8, 8, 4);
        let ua = flow(d, [4.0, 0.0, 0.0, 0.0]);
        let parts = Particles {
            dims: [16, 8, 8],
            pos: (0..100)
                .map(|i| [2.5 + (i % 5) as f32 * 0.1, 3.5, 4.5])
                .collect(),
            flag: vec![0; 100],
        };
        let vel: Vec<[f32; 3]> = vec![[1.0, 2.0, 3.0]; 100];
        // A's particles move α·4 forward; B's come back (1 − α)·4.
        let a = carry_particles(&parts, Some(&vel), 1, &ua, 0.5, 0.5);
        assert!(a
            .iter()
            .all(|c| (c.pos[0] - (parts.pos[0][0] + 2.0)).abs() < 0.41));
        assert!(a
            .iter()
            .all(|c| c.frame == 1 && c.vel == Some([1.0, 2.0, 3.0])));
        // Kept in proportion: half of them, evenly.
        assert!((a.len() as i64 - 50).abs() <= 2, "{}", a.len());
        let mut right = parts.clone();
        right.pos.iter_mut().for_each(|p| p[0] += 8.0);
        let b = carry_particles(&right, None, 2, &ua, -0.75, 0.25);
        assert!(b
            .iter()
            .all(|c| (c.pos[0] - (right.pos[0][0] - 3.0)).abs() < 0.41));
        assert!((b.len() as i64 - 25).abs() <= 2, "{}", b.len());
        // α = 0 gives A's particles as they are; B's none.
        let same = carry_particles(&parts, None, 0, &ua, 0.0, 1.0);
        assert_eq!(same.len(), 100);
        assert!(same.iter().zip(&parts.pos).all(|(c, p)| c.pos == *p));
        assert!(carry_particles(&parts, None, 0, &ua, -1.0, 0.0).is_empty());
        // Carried out of the grid: dropped.
        let far = flow(d, [40.0, 0.0, 0.0, 0.0]);
        assert!(carry_particles(&parts, None, 0, &far, 0.5, 1.0).is_empty());
        // Carried in time: a whole frame later.
        let late = flow(d, [0.0, 0.0, 0.0, 2.0]);
        let l = carry_particles(&parts, None, 1, &late, 0.5, 1.0);
        assert!(l.len() == 100 && l.iter().all(|c| c.frame == 2));
    }

    #[test]
    fn a_bad_file_of_a_take_writes_nothing() {
        let root = std::env::temp_dir().join(format!("l0flow-whole-{}", std::process::id()));
        let d = Dims::new(8, 8, 8, 3);
        let psi = Field4::from_fn(d, |[_, _, z, _]| z as f32 - 3.5);
        for take in ["A", "B"] {
            let data = root.join(take).join("data");
            std::fs::create_dir_all(&data).unwrap();
            for t in 0..3 {
                uni::write(
                    &data.join(format!("phi_{:04}.uni", t + 1)),
                    [8; 3],
                    psi.frame(t),
                )
                .unwrap();
                let p = Particles {
                    dims: [8; 3],
                    pos: vec![[4.0, 4.0, 1.0], [2.0, 6.0, 2.5]],
                    flag: vec![0, 0],
                };
                mantaflow::write_particles(&data.join(format!("pp_{:04}.uni", t + 1)), &p).unwrap();
            }
        }
        let (a, b) = (
            BlenderCache::find(&root.join("A")).unwrap(),
            BlenderCache::find(&root.join("B")).unwrap(),
        );
        assert_eq!(a.data, root.join("A/data"));
        assert!(BlenderCache::find(&root).is_none());
        let takes = Takes {
            a: &a,
            b: &b,
            a_first: 1,
            b_first: 1,
        };
        let ua = flow(d, [0.0; 4]);
        let be = crate::cpu::CpuBackend;
        let out = root.join("out");
        let r = write_whole_cache(&be, &out, &takes, &psi, &ua, true, 0.5, 0..3).unwrap();
        assert_eq!(r.files, ["phi", "pp"]);
        assert_eq!(r.particles, [2, 2, 2]); // half of A's two, half of B's
        let back = mantaflow::read_particles(&out.join("data/pp_0002.uni")).unwrap();
        assert_eq!(back.pos.len(), 2);
        // B's frame 2 cut short: an error naming it, and no file of the in-between.
        std::fs::write(root.join("B/data/pp_0002.uni"), b"PB02").unwrap();
        let bad = root.join("bad");
        let e = write_whole_cache(&be, &bad, &takes, &psi, &ua, true, 0.5, 0..3).unwrap_err();
        assert!(e.to_string().contains("pp_0002.uni"), "{e}");
        assert!(!bad.exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn vectors_are_carried_like_the_level_set() {
        // A uniform velocity in each take: the blend is their weighted mean everywhere.
        let d = Dims::new(8, 8, 8, 2);
        let ua = flow(d, [1.0, 0.0, 0.0, 0.0]);
        let va = [0.0, 1.0, 2.0].map(|v| Field4::filled(d, v));
        let vb = [4.0, 1.0, 6.0].map(|v| Field4::filled(d, v));
        let be = crate::cpu::CpuBackend;
        let (ca, cb) = (
            BlenderCache {
                data: PathBuf::new(),
                config: None,
                format: CacheFormat::Uni,
            },
            BlenderCache {
                data: PathBuf::new(),
                config: None,
                format: CacheFormat::Uni,
            },
        );
        let src = |cache, weight, scale| Source {
            cache,
            first: 1,
            weight,
            field: &ua,
            scale,
        };
        let pair = [src(&ca, 0.75, -0.25), src(&cb, 0.25, 0.75)];
        let v = carry_source_vectors(&be, &pair, &[va.clone(), vb.clone()]).unwrap();
        for (k, want) in [1.0f32, 1.0, 3.0].iter().enumerate() {
            assert!(v[k].data().iter().all(|x| (x - want).abs() < 1e-5), "{k}");
        }
        let one = carry_source_vectors(&be, &[src(&ca, 1.0, -0.25)], &[va]).unwrap();
        assert!(one[2].data().iter().all(|x| (x - 2.0).abs() < 1e-6));
    }
}
