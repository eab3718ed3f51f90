//! Blender's liquid cache in the UNI format (Cache Type *Modular* or *All*, *Is
//! Resumable*): a take's files frame by frame, and an in-between written as a whole cache,
//! so that Blender meshes it as it meshes its own takes.
//!
//! Blender's mesher does not mesh ψ alone: it rebuilds a level set from the FLIP particles
//! (`pp_####.uni`) and joins it with ψ (`min(ψ + 1, ψ_particles)`). An in-between that
//! replaces only `phi_####.uni` is meshed with the other take's particles — a ghost of it
//! fused to the in-between — and one without particle files is not meshed at all (Blender
//! takes a frame without `pp_` for a frame without data). So the in-between's frame holds:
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
use crate::field::{Dims, Field4, Frames, VecField4};
use crate::io::mantaflow::{self, flag, GridValues, Particles, RawGrid};
use crate::io::{atomic, uni};

/// A take's Blender UNI cache: its `data/` folder (and `config/` beside it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UniCache {
    /// The folder of the per-frame files.
    pub data: PathBuf,
    /// Blender's `config/` folder beside it, when there is one.
    pub config: Option<PathBuf>,
}

impl UniCache {
    /// The cache at `path` (Blender's cache folder, or its `data/` folder) when it holds
    /// FLIP particles beside ψ (`pp_####.uni` and `phi_####.uni`), as a resumable Blender
    /// liquid bake does; None for a folder of level sets alone.
    pub fn find(path: &Path) -> Option<UniCache> {
        let data = if path.join("data").is_dir() {
            path.join("data")
        } else {
            path.to_path_buf()
        };
        let has = |prefix: &str| {
            std::fs::read_dir(&data).ok().is_some_and(|rd| {
                rd.flatten().any(|e| {
                    let n = e.file_name();
                    let n = n.to_string_lossy();
                    n.starts_with(prefix) && n.ends_with(".uni")
                })
            })
        };
        if !(has("pp_") && has("phi_")) {
            return None;
        }
        let config = data
            .parent()
            .map(|p| p.join("config"))
            .filter(|c| c.is_dir());
        Some(UniCache { data, config })
    }

    /// `data/{stem}_{number:04}.uni`.
    pub fn file(&self, stem: &str, number: u32) -> PathBuf {
        self.data.join(format!("{stem}_{number:04}.uni"))
    }
}

/// The takes an in-between's whole cache is made from, and how their frames are numbered.
pub struct Takes<'a> {
    /// Take A's cache (α = 0).
    pub a: &'a UniCache,
    /// Take B's cache (α = 1).
    pub b: &'a UniCache,
    /// The frame number of A's first frame in the animation (the in-between's frames are
    /// numbered like A's).
    pub a_first: u32,
    /// The frame number of B's first frame.
    pub b_first: u32,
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
    let d = psi.dims();
    if ua.dims() != d {
        return Err(Error::invalid(format!(
            "the carried flow is {} but the in-between is {d}",
            ua.dims()
        )));
    }
    let dims3 = [d.nx, d.ny, d.nz];
    let a_num = |t: usize| takes.a_first + t as u32;
    let b_num = |t: usize| takes.b_first + t as u32;
    let out_num = a_num;
    let (near, near_num): (&UniCache, &(dyn Fn(usize) -> u32 + Sync)) = if alpha <= 0.5 {
        (takes.a, &a_num)
    } else {
        (takes.b, &b_num)
    };
    let mut report = CacheReport {
        nearer_take: if alpha <= 0.5 { "A" } else { "B" }.into(),
        ..Default::default()
    };

    // Everything is read and made before the first file is written, so that a take's
    // bad file stops the in-between before any of it is on disk.
    // Velocities, carried and blended like ψ.
    let side_b = two_way && alpha > 0.0;
    let has_vel = takes.a.file("vel", a_num(0)).is_file()
        && (!side_b || takes.b.file("vel", b_num(0)).is_file());
    let vel = if has_vel {
        let (va, gt) = read_vec3_frames(takes.a, "vel", d, &a_num)?;
        let vb = if side_b {
            read_vec3_frames(takes.b, "vel", d, &b_num)?.0
        } else {
            va.clone()
        };
        Some((carry_vectors(be, &va, &vb, ua, side_b, alpha)?, gt))
    } else {
        None
    };
    // Particles: each take's, carried to the in-between along u_α, in proportion.
    let carried = carry_takes_particles(takes, ua, two_way, alpha, d, &a_num, &b_num)?;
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
                    for (c, &v) in f.iter_mut().zip(psi.frame(t)) {
                        if *c & flag::OBSTACLE == 0 {
                            *c = (*c & !(flag::FLUID | flag::EMPTY))
                                | if v < 0.0 { flag::FLUID } else { flag::EMPTY };
                        }
                    }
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
    if let Some(cfg) = &near.config {
        let dir = out.join("config");
        let mut copied = false;
        for t in frames.clone() {
            let src = cfg.join(format!("config_{:04}.uni", near_num(t)));
            if src.is_file() {
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                copy(&src, &dir.join(format!("config_{:04}.uni", out_num(t))))?;
                copied = true;
            }
        }
        if copied {
            report.files.push("config".into());
        }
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
    cache: &UniCache,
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

/// Vector grids carried like ψ: each component sampled along `ua` from both takes and
/// blended, `(1 − α)·v_A(q − α·u_α(q)) + α·v_B(q + (1 − α)·u_α(q))` (one-way: `v_A`'s term
/// alone).
pub fn carry_vectors<B: Backend>(
    be: &B,
    va: &[Field4; 3],
    vb: &[Field4; 3],
    ua: &VecField4,
    two_way: bool,
    alpha: f32,
) -> Result<[Field4; 3]> {
    let d = ua.dims();
    let gu = be.lend_vector(ua)?;
    let f = Frames::whole(d.nt);
    let mut out = Vec::with_capacity(3);
    for k in 0..3 {
        let (ga, _) = be.lend_frames(&va[k], 0..d.nt)?;
        let (gb, _) = be.lend_frames(&vb[k], 0..d.nt)?;
        let s = crate::interpolate::sample_along(be, &*ga, &*gb, &*gu, two_way, alpha, f, f, d)?;
        out.push(be.download_scalar_owned(s)?);
    }
    Ok(out.try_into().expect("three components"))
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

/// Both takes' particles carried to the in-between's frames.
fn carry_takes_particles(
    takes: &Takes<'_>,
    ua: &VecField4,
    two_way: bool,
    alpha: f32,
    d: Dims,
    a_num: &(dyn Fn(usize) -> u32 + Sync),
    b_num: &(dyn Fn(usize) -> u32 + Sync),
) -> Result<Vec<FrameParticles>> {
    let mut out = vec![FrameParticles::default(); d.nt];
    // One-way, the in-between is A's material alone: A's particles, all of them.
    let sides: Vec<(&UniCache, &(dyn Fn(usize) -> u32 + Sync), Side)> = if two_way {
        vec![(takes.a, a_num, Side::A), (takes.b, b_num, Side::B)]
    } else {
        vec![(takes.a, a_num, Side::AOnly)]
    };
    for (cache, num, side) in sides {
        if side.share(alpha) == 0.0 {
            continue;
        }
        for t in 0..d.nt {
            let pp = cache.file("pp", num(t));
            let parts = mantaflow::read_particles(&pp)?;
            if parts.dims != [d.nx, d.ny, d.nz] {
                return Err(Error::file(
                    &pp,
                    format!(
                        "particles are in a {}x{}x{} grid but the in-between is {}x{}x{}",
                        parts.dims[0], parts.dims[1], parts.dims[2], d.nx, d.ny, d.nz
                    ),
                ));
            }
            let pv = cache.file("pVel", num(t));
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
            for m in carry_particles(&parts, vel.as_deref(), t, ua, side, alpha) {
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

/// Whose particles are carried.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Take A's in a two-way in-between: at `q` with `q − α·u_α(q) = p`, a share 1 − α.
    A,
    /// Take B's: at `q` with `q + (1 − α)·u_α(q) = p`, a share α.
    B,
    /// Take A's in a one-way in-between: all of them.
    AOnly,
}

impl Side {
    /// The share of the take's particles the in-between keeps.
    pub fn share(self, alpha: f32) -> f64 {
        match self {
            Side::A => 1.0 - alpha as f64,
            Side::B => alpha as f64,
            Side::AOnly => 1.0,
        }
    }

    /// `s` in the fixed point `q = p + s·u_α(q)`.
    fn step(self, alpha: f32) -> f32 {
        match self {
            Side::A | Side::AOnly => alpha,
            Side::B => alpha - 1.0,
        }
    }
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

/// The particles of frame `t` of one take carried to the in-between at `alpha` along `ua`
/// (on the in-between's grid). The material at the in-between's `q` (in cells and frames)
/// came from `q − α·u_α(q)` in A and from `q + (1 − α)·u_α(q)` in B, so a particle of A at
/// `p` sits where `q − α·u_α(q) = p`, found by the fixed point `q ← p + α·u_α(q)` (B's
/// with `α − 1`). The flow moves material in time too: a particle lands in the frame
/// nearest its carried time, and one carried out of the grid or the animation is dropped.
pub fn carry_particles(
    parts: &Particles,
    vel: Option<&[[f32; 3]]>,
    t: usize,
    ua: &VecField4,
    side: Side,
    alpha: f32,
) -> Vec<Carried> {
    let d = ua.dims();
    let (share, s) = (side.share(alpha), side.step(alpha));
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
            let up = (corner >> k) & 1 == 1 && n[k] > 1;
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
        let a = carry_particles(&parts, Some(&vel), 1, &ua, Side::A, 0.5);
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
        let b = carry_particles(&right, None, 2, &ua, Side::B, 0.25);
        assert!(b
            .iter()
            .all(|c| (c.pos[0] - (right.pos[0][0] - 3.0)).abs() < 0.41));
        assert!((b.len() as i64 - 25).abs() <= 2, "{}", b.len());
        // α = 0 gives A's particles as they are; B's none.
        let same = carry_particles(&parts, None, 0, &ua, Side::A, 0.0);
        assert_eq!(same.len(), 100);
        assert!(same.iter().zip(&parts.pos).all(|(c, p)| c.pos == *p));
        assert!(carry_particles(&parts, None, 0, &ua, Side::B, 0.0).is_empty());
        // Carried out of the grid: dropped.
        let far = flow(d, [40.0, 0.0, 0.0, 0.0]);
        assert!(carry_particles(&parts, None, 0, &far, Side::AOnly, 0.5).is_empty());
        // Carried in time: a whole frame later.
        let late = flow(d, [0.0, 0.0, 0.0, 2.0]);
        let l = carry_particles(&parts, None, 1, &late, Side::AOnly, 0.5);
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
            UniCache::find(&root.join("A")).unwrap(),
            UniCache::find(&root.join("B")).unwrap(),
        );
        assert_eq!(a.data, root.join("A/data"));
        assert!(UniCache::find(&root).is_none());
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
        let v = carry_vectors(&be, &va, &vb, &ua, true, 0.25).unwrap();
        for (k, want) in [1.0f32, 1.0, 3.0].iter().enumerate() {
            assert!(v[k].data().iter().all(|x| (x - want).abs() < 1e-5), "{k}");
        }
        let one = carry_vectors(&be, &va, &vb, &ua, false, 0.25).unwrap();
        assert!(one[2].data().iter().all(|x| (x - 2.0).abs() < 1e-6));
    }
}
