//! The rest of a mantaflow `.uni` cache beside the level set ([`super::uni`]): vec3 and
//! int32 grids (`vel_`, `flags_`), particle systems (`pp_`, `PB02`) and per-particle data
//! (`pVel_`, `PD01`). Blender's mesher joins ψ with a level set it builds from the
//! particles, so a cache that Blender meshes as the take it is holds both.
//!
//! Layouts (gzip, little endian, 292 header bytes, verified against Blender 4.2's files):
//! - grid `MNT3`: dimX, dimY, dimZ, gridType, elementType (0 int32, 1 float32, 2 vec3),
//!   bytesPerElement (i32 each), info (252 bytes), dimT (i32, 0), timestamp (u64), then
//!   the values, x fastest;
//! - particles `PB02`: count, dimX, dimY, dimZ, elementType 0, bytesPerElement 16 (i32
//!   each), info (256 bytes), timestamp (u64), then `count` records
//!   `{f32 x, f32 y, f32 z, i32 flag}`, positions in cells (cell `i` spans `[i, i + 1)`);
//! - particle data `PD01`: the same header with elementType 1 and the value's size
//!   (12 for vec3), then one value per particle.

use std::path::Path;

use super::uni::{self, HEADER_SIZE};
use crate::error::{Error, Result};

/// mantaflow's gridType bits.
pub mod grid_type {
    /// Real (float) values.
    pub const REAL: i32 = 1;
    /// Int values.
    pub const INT: i32 = 2;
    /// Vec3 values.
    pub const VEC3: i32 = 4;
    /// A staggered (MAC) vec3 grid: component k sits on the low face of the cell in axis k.
    pub const MAC: i32 = 8;
    /// A level set.
    pub const LEVELSET: i32 = 16;
    /// A flag grid.
    pub const FLAGS: i32 = 32;
}

/// mantaflow's cell flags ([`grid_type::FLAGS`] grids).
pub mod flag {
    /// Liquid.
    pub const FLUID: i32 = 1;
    /// An obstacle.
    pub const OBSTACLE: i32 = 2;
    /// Air.
    pub const EMPTY: i32 = 4;
}

/// A 3D grid of any element type, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct RawGrid {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// mantaflow's gridType bits ([`grid_type`]).
    pub grid_type: i32,
    /// The values, x fastest.
    pub values: GridValues,
}

/// The values of a [`RawGrid`].
#[derive(Clone, Debug, PartialEq)]
pub enum GridValues {
    /// int32 (flags).
    Int(Vec<i32>),
    /// float32 (level sets).
    Float(Vec<f32>),
    /// vec3 of float32 (velocities).
    Vec3(Vec<[f32; 3]>),
}

/// A mantaflow particle system (`pp_####.uni`): positions in cells and flags.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Particles {
    /// The grid the positions are in (cells along x, y, z).
    pub dims: [usize; 3],
    /// Positions, in cells: cell `i` spans `[i, i + 1)`.
    pub pos: Vec<[f32; 3]>,
    /// mantaflow's per-particle flags (0 for live particles).
    pub flag: Vec<i32>,
}

fn le_i32(b: &[u8], off: usize) -> i32 {
    i32::from_le_bytes(b[off..off + 4].try_into().unwrap())
}

fn le_f32(b: &[u8], off: usize) -> f32 {
    f32::from_le_bytes(b[off..off + 4].try_into().unwrap())
}

fn read_inflated(path: &Path) -> Result<Vec<u8>> {
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok(uni::inflate(path, &raw)?.into_owned())
}

fn check_dims(path: &Path, d: [i32; 3]) -> Result<[usize; 3]> {
    if d.iter().any(|&v| v <= 0 || v as usize > uni::MAX_AXIS) {
        return Err(Error::file(
            path,
            format!(
                "header dimensions {}x{}x{} are not valid (each must be 1..={})",
                d[0],
                d[1],
                d[2],
                uni::MAX_AXIS
            ),
        ));
    }
    Ok(d.map(|v| v as usize))
}

/// Reads a `MNT3` grid of any element type.
pub fn read_grid(path: &Path) -> Result<RawGrid> {
    decode_grid(path, &read_inflated(path)?)
}

/// Decodes the decompressed bytes of a `MNT3` grid; `path` only names it in errors.
pub fn decode_grid(path: &Path, b: &[u8]) -> Result<RawGrid> {
    if b.len() < HEADER_SIZE || &b[..4] != b"MNT3" {
        return Err(Error::file(path, "not a mantaflow MNT3 grid"));
    }
    let dims = check_dims(path, [le_i32(b, 4), le_i32(b, 8), le_i32(b, 12)])?;
    let (gt, et, bpe) = (le_i32(b, 16), le_i32(b, 20), le_i32(b, 24));
    let n = dims.iter().product::<usize>();
    let size = match (et, bpe) {
        (0, 4) | (1, 4) => 4,
        (2, 12) => 12,
        _ => {
            return Err(Error::file(
                path,
                format!("unsupported element type {et} with {bpe} bytes per element"),
            ))
        }
    };
    if b.len() != HEADER_SIZE + size * n {
        return Err(Error::file(
            path,
            format!(
                "payload is {} bytes but the header ({}x{}x{}, {size} bytes each) needs {}",
                b.len() - HEADER_SIZE,
                dims[0],
                dims[1],
                dims[2],
                size * n
            ),
        ));
    }
    let p = &b[HEADER_SIZE..];
    let values = match et {
        0 => GridValues::Int((0..n).map(|i| le_i32(p, 4 * i)).collect()),
        1 => GridValues::Float((0..n).map(|i| le_f32(p, 4 * i)).collect()),
        _ => GridValues::Vec3(
            (0..n)
                .map(|i| [0, 1, 2].map(|k| le_f32(p, 12 * i + 4 * k)))
                .collect(),
        ),
    };
    Ok(RawGrid {
        dims,
        grid_type: gt,
        values,
    })
}

/// Encodes a grid as mantaflow writes it (`MNT3`, gzip).
pub fn encode_grid(g: &RawGrid) -> Result<Vec<u8>> {
    let n = g.dims.iter().product::<usize>();
    let (et, bpe, len) = match &g.values {
        GridValues::Int(v) => (0, 4, v.len()),
        GridValues::Float(v) => (1, 4, v.len()),
        GridValues::Vec3(v) => (2, 12, v.len()),
    };
    if len != n {
        return Err(Error::invalid(format!(
            "a {}x{}x{} grid needs {n} values, got {len}",
            g.dims[0], g.dims[1], g.dims[2]
        )));
    }
    let mut raw = Vec::with_capacity(HEADER_SIZE + bpe as usize * n);
    raw.extend_from_slice(b"MNT3");
    for d in g.dims {
        raw.extend_from_slice(&(d as i32).to_le_bytes());
    }
    for v in [g.grid_type, et, bpe] {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    raw.extend_from_slice(&uni::info_field(252));
    raw.extend_from_slice(&0i32.to_le_bytes());
    raw.extend_from_slice(&uni::timestamp_ms().to_le_bytes());
    match &g.values {
        GridValues::Int(v) => v
            .iter()
            .for_each(|x| raw.extend_from_slice(&x.to_le_bytes())),
        GridValues::Float(v) => v
            .iter()
            .for_each(|x| raw.extend_from_slice(&x.to_le_bytes())),
        GridValues::Vec3(v) => v
            .iter()
            .flatten()
            .for_each(|x| raw.extend_from_slice(&x.to_le_bytes())),
    }
    Ok(uni::gzip(&raw))
}

/// Writes a grid atomically.
pub fn write_grid(path: &Path, g: &RawGrid) -> Result<()> {
    super::atomic::write_bytes(path, &encode_grid(g)?)
}

/// The particle-file header: magic, count, dims, element type and size.
fn particle_header(
    path: &Path,
    b: &[u8],
    magic: &[u8; 4],
) -> Result<(usize, [usize; 3], i32, usize)> {
    if b.len() < HEADER_SIZE || &b[..4] != magic {
        return Err(Error::file(
            path,
            format!("not a mantaflow {} file", String::from_utf8_lossy(magic)),
        ));
    }
    let count = le_i32(b, 4);
    if count < 0 {
        return Err(Error::file(
            path,
            format!("particle count {count} is negative"),
        ));
    }
    let dims = check_dims(path, [le_i32(b, 8), le_i32(b, 12), le_i32(b, 16)])?;
    let (et, bpe) = (le_i32(b, 20), le_i32(b, 24));
    if bpe <= 0 {
        return Err(Error::file(path, format!("{bpe} bytes per element")));
    }
    let need = HEADER_SIZE as u64 + count as u64 * bpe as u64;
    if b.len() as u64 != need {
        return Err(Error::file(
            path,
            format!(
                "payload is {} bytes but {count} particles of {bpe} bytes need {}",
                b.len() - HEADER_SIZE,
                need - HEADER_SIZE as u64
            ),
        ));
    }
    Ok((count as usize, dims, et, bpe as usize))
}

/// Reads a particle system (`pp_####.uni`, `PB02`).
pub fn read_particles(path: &Path) -> Result<Particles> {
    decode_particles(path, &read_inflated(path)?)
}

/// Decodes the decompressed bytes of a `PB02` particle system.
pub fn decode_particles(path: &Path, b: &[u8]) -> Result<Particles> {
    let (n, dims, _, bpe) = particle_header(path, b, b"PB02")?;
    if bpe != 16 {
        return Err(Error::file(
            path,
            format!("{bpe} bytes per particle (expected 16: position and flag)"),
        ));
    }
    let p = &b[HEADER_SIZE..];
    Ok(Particles {
        dims,
        pos: (0..n)
            .map(|i| [0, 1, 2].map(|k| le_f32(p, 16 * i + 4 * k)))
            .collect(),
        flag: (0..n).map(|i| le_i32(p, 16 * i + 12)).collect(),
    })
}

fn particle_bytes(magic: &[u8; 4], n: usize, dims: [usize; 3], et: i32, bpe: i32) -> Vec<u8> {
    let mut raw = Vec::with_capacity(HEADER_SIZE + n * bpe as usize);
    raw.extend_from_slice(magic);
    for v in [
        n as i32,
        dims[0] as i32,
        dims[1] as i32,
        dims[2] as i32,
        et,
        bpe,
    ] {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    raw.extend_from_slice(&uni::info_field(256));
    raw.extend_from_slice(&uni::timestamp_ms().to_le_bytes());
    raw
}

/// Encodes a particle system as mantaflow writes it (`PB02`, gzip).
pub fn encode_particles(p: &Particles) -> Result<Vec<u8>> {
    if p.flag.len() != p.pos.len() {
        return Err(Error::invalid(format!(
            "{} particle positions but {} flags",
            p.pos.len(),
            p.flag.len()
        )));
    }
    let mut raw = particle_bytes(b"PB02", p.pos.len(), p.dims, 0, 16);
    for (x, f) in p.pos.iter().zip(&p.flag) {
        for v in x {
            raw.extend_from_slice(&v.to_le_bytes());
        }
        raw.extend_from_slice(&f.to_le_bytes());
    }
    Ok(uni::gzip(&raw))
}

/// Writes a particle system atomically.
pub fn write_particles(path: &Path, p: &Particles) -> Result<()> {
    super::atomic::write_bytes(path, &encode_particles(p)?)
}

/// Reads per-particle vectors (`pVel_####.uni`, `PD01` vec3).
pub fn read_particle_vectors(path: &Path) -> Result<Vec<[f32; 3]>> {
    let b = read_inflated(path)?;
    let (n, _, _, bpe) = particle_header(path, &b, b"PD01")?;
    if bpe != 12 {
        return Err(Error::file(
            path,
            format!("{bpe} bytes per value (expected 12: a vec3 per particle)"),
        ));
    }
    let p = &b[HEADER_SIZE..];
    Ok((0..n)
        .map(|i| [0, 1, 2].map(|k| le_f32(p, 12 * i + 4 * k)))
        .collect())
}

/// Encodes per-particle vectors (`PD01` vec3, gzip).
pub fn encode_particle_vectors(dims: [usize; 3], v: &[[f32; 3]]) -> Vec<u8> {
    let mut raw = particle_bytes(b"PD01", v.len(), dims, 1, 12);
    for x in v.iter().flatten() {
        raw.extend_from_slice(&x.to_le_bytes());
    }
    uni::gzip(&raw)
}

/// Writes per-particle vectors atomically.
pub fn write_particle_vectors(path: &Path, dims: [usize; 3], v: &[[f32; 3]]) -> Result<()> {
    super::atomic::write_bytes(path, &encode_particle_vectors(dims, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inflate(b: &[u8]) -> Vec<u8> {
        uni::inflate(Path::new("mem"), b).unwrap().into_owned()
    }

    #[test]
    fn grids_of_every_element_type_round_trip() {
        let dims = [3, 2, 2];
        for values in [
            GridValues::Int((0..12).collect()),
            GridValues::Float((0..12).map(|i| i as f32 - 5.5).collect()),
            GridValues::Vec3((0..12).map(|i| [i as f32, -1.0, 0.25]).collect()),
        ] {
            let g = RawGrid {
                dims,
                grid_type: grid_type::VEC3 | grid_type::MAC,
                values,
            };
            let b = inflate(&encode_grid(&g).unwrap());
            assert_eq!(decode_grid(Path::new("g.uni"), &b).unwrap(), g);
            let cut = &b[..b.len() - 1];
            let e = decode_grid(Path::new("g.uni"), cut)
                .unwrap_err()
                .to_string();
            assert!(e.contains("g.uni") && e.contains("payload"), "{e}");
        }
        let short = RawGrid {
            dims,
            grid_type: 1,
            values: GridValues::Float(vec![0.0; 5]),
        };
        assert!(encode_grid(&short).is_err());
    }

    #[test]
    fn particles_and_their_vectors_round_trip() {
        let p = Particles {
            dims: [24, 24, 24],
            pos: vec![[1.5, 2.25, 20.0], [0.1, 23.9, 5.0]],
            flag: vec![0, 0],
        };
        let b = inflate(&encode_particles(&p).unwrap());
        assert_eq!(&b[..4], b"PB02");
        assert_eq!(b.len(), HEADER_SIZE + 2 * 16);
        assert_eq!(decode_particles(Path::new("pp.uni"), &b).unwrap(), p);
        let empty = Particles {
            dims: [8, 8, 8],
            ..Default::default()
        };
        let b = inflate(&encode_particles(&empty).unwrap());
        assert_eq!(decode_particles(Path::new("pp.uni"), &b).unwrap(), empty);
        let mut bad = inflate(&encode_particles(&p).unwrap());
        bad[4..8].copy_from_slice(&3i32.to_le_bytes());
        let e = decode_particles(Path::new("pp.uni"), &bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 particles"), "{e}");
        let dir = std::env::temp_dir().join(format!("l0flow-pvel-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("pVel_0001.uni");
        let v = vec![[1.0, 2.0, 3.0], [-0.5, 0.0, 9.0]];
        write_particle_vectors(&f, p.dims, &v).unwrap();
        assert_eq!(read_particle_vectors(&f).unwrap(), v);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
