//! A frame of Blender's liquid cache in OpenVDB (`data/fluid_data_####.vdb`): every grid of
//! the frame in one file — the level sets, flags and velocities as dense grids and the FLIP
//! particles as an OpenVDB point data grid — read whole and written whole.
//!
//! Blender (mantaflow's `readObjectsVDB`) loads each of its grids from the file's grid of
//! the same name, checking the grid's `file_base_resolution` and `file_voxel_size` against
//! the domain (a mismatch drops the grid). A file of one grid is loaded into *every*
//! grid whatever its name, which is why a file holding `phi` alone is meshed without
//! particles. The particles are the grid `particles`: attributes `P` (the position inside
//! its voxel, −0.5…0.5), `U` (mantaflow's particle flag) and `particles_velocity`.
//!
//! The point grid's buffers are written in OpenVDB's multi-pass layout (sizes, descriptor
//! and attribute headers, voxel offsets, then each attribute's values across all leaves).
//! Written here without blosc, so every attribute is one plain array per leaf; read with
//! or without blosc's paged arrays (Blender writes those), with the null, truncate (half)
//! and fixed-point codecs Blender's precision settings choose.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use half::f16;
use vdb_rs::{Map, MetadataValue, VdbLevel, VdbReader};

use crate::error::{Error, Result};
use crate::io::atomic;
use crate::io::mantaflow::GridValues;
use crate::io::vdb::{blosc_lz4, content_uuid, zlib_fast};

/// One dense grid of a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseGrid {
    /// The grid's name (`phi`, `flags`, `velocity`, …).
    pub name: String,
    /// OpenVDB's grid class (`level set`, `staggered`, `unknown`, `fog volume`).
    pub class: String,
    /// The values, x fastest, `dims` of them.
    pub values: GridValues,
}

/// The FLIP particles of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointSet {
    /// Positions in cells (mantaflow's: cell `i` spans `[i, i + 1)`).
    pub pos: Vec<[f32; 3]>,
    /// mantaflow's per-particle flags (`U`).
    pub flag: Vec<i32>,
    /// Per-particle vectors by attribute name (`particles_velocity`).
    pub vectors: Vec<(String, Vec<[f32; 3]>)>,
}

/// A frame of a Blender liquid cache.
#[derive(Clone, Debug, PartialEq)]
pub struct FluidFrame {
    /// The domain in cells (`file_base_resolution`).
    pub dims: [usize; 3],
    /// Edge of a cell in world units: the transform's scale.
    pub voxel_size: f64,
    /// `file_voxel_size` as stored (Blender compares it bit for bit with its domain's).
    pub file_voxel_size: f32,
    /// The dense grids, in file order.
    pub grids: Vec<DenseGrid>,
    /// The point grid `particles`, when there is one.
    pub particles: Option<PointSet>,
}

impl FluidFrame {
    /// The dense grid `name`.
    pub fn grid(&self, name: &str) -> Option<&DenseGrid> {
        self.grids.iter().find(|g| g.name == name)
    }
}

/// The point grid's name in Blender's caches.
pub const PARTICLES: &str = "particles";
/// The particle velocity attribute's name.
pub const PARTICLE_VELOCITY: &str = "particles_velocity";

/// The largest domain read (cells).
const MAX_CELLS: u64 = 1 << 30;
/// The most particles read from one frame.
const MAX_POINTS: u64 = 1 << 31;

/// Reads a `fluid_data_####.vdb` file.
pub fn read(path: &Path) -> Result<FluidFrame> {
    read_only(path, None)
}

/// Reads the grids named in `only` (all when None) of a `fluid_data_####.vdb` file
/// (`particles` names the point grid).
pub fn read_only(path: &Path, only: Option<&[&str]>) -> Result<FluidFrame> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_only(path, &bytes, only)
}

/// The names of the grids in a `.vdb` file, without reading them.
pub fn grid_names(path: &Path) -> Result<Vec<String>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let r = std::panic::catch_unwind(move || {
        VdbReader::new(std::io::BufReader::new(file)).map(|r| r.available_grids())
    });
    match r {
        Ok(Ok(mut names)) => {
            names.sort();
            Ok(names)
        }
        _ => Err(Error::file(
            path,
            "not a readable OpenVDB file (truncated or corrupt?)",
        )),
    }
}

/// Decodes the bytes of a `fluid_data_####.vdb` file; `path` names it in errors.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<FluidFrame> {
    decode_only(path, bytes, None)
}

/// [`decode`] of the grids named in `only` (all when None).
pub fn decode_only(path: &Path, bytes: &[u8], only: Option<&[&str]>) -> Result<FluidFrame> {
    // vdb-rs asserts on some malformed input: a panic there is a bad file, not a crash.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        decode_inner(path, bytes, only)
    }))
    .unwrap_or_else(|_| {
        Err(Error::file(
            path,
            "the OpenVDB reader failed on this file (corrupt, or a layout it does not support)",
        ))
    })
}

fn decode_inner(path: &Path, bytes: &[u8], only: Option<&[&str]>) -> Result<FluidFrame> {
    let bad = |m: String| Error::file(path, m);
    let mut reader = VdbReader::new(Cursor::new(bytes)).map_err(|e| {
        bad(format!(
            "not a readable OpenVDB file ({e}; truncated or corrupt?)"
        ))
    })?;
    // The grids in file order (the descriptors' positions).
    let mut names: Vec<(u64, String, String)> = reader
        .grid_descriptors
        .values()
        .map(|g| (g.grid_pos, g.name.clone(), g.grid_type.clone()))
        .collect();
    names.sort();
    let mut dims = None;
    let mut file_voxel_size = None;
    for (_, name, _) in &names {
        let meta = &reader.grid_descriptors[name].meta_data.0;
        if let Some(MetadataValue::Vec3i(v)) = meta.get("file_base_resolution") {
            dims.get_or_insert([v.x, v.y, v.z]);
        }
        if let Some(MetadataValue::Float(v)) = meta.get("file_voxel_size") {
            file_voxel_size.get_or_insert(*v);
        }
    }
    let Some(d) = dims else {
        return Err(bad(
            "no grid has Blender's file_base_resolution: not a Blender liquid cache frame".into(),
        ));
    };
    if d.iter().any(|&n| n < 1) || d.iter().map(|&n| n as u64).product::<u64>() > MAX_CELLS {
        return Err(bad(format!(
            "file_base_resolution {d:?} is not a grid size l0flow reads"
        )));
    }
    let dims = d.map(|n| n as usize);
    let mut voxel_size = None;
    let mut grids = Vec::new();
    let mut particles = None;
    for (_, name, ty) in &names {
        if only.is_some_and(|o| !o.contains(&name.as_str())) {
            continue;
        }
        let class = match reader.grid_descriptors[name].meta_data.0.get("class") {
            Some(MetadataValue::String(s)) => s.clone(),
            _ => "unknown".into(),
        };
        let read_err = |e: vdb_rs::ParseError| bad(format!("cannot read grid {name} ({e})"));
        let base = ty.trim_end_matches("_HalfFloat");
        let values = match base {
            "Tree_float_5_4_3" => {
                let g = reader.read_grid::<f32>(name).map_err(read_err)?;
                voxel_size.get_or_insert(scale_of(&g.transform));
                GridValues::Float(dense(&g, dims, 0.0))
            }
            "Tree_int32_5_4_3" => {
                let g = reader.read_grid::<i32>(name).map_err(read_err)?;
                voxel_size.get_or_insert(scale_of(&g.transform));
                GridValues::Int(dense(&g, dims, 0))
            }
            "Tree_vec3s_5_4_3" => {
                let g = reader.read_grid::<[f32; 3]>(name).map_err(read_err)?;
                voxel_size.get_or_insert(scale_of(&g.transform));
                GridValues::Vec3(dense(&g, dims, [0.0; 3]))
            }
            "Tree_ptdataidx32_5_4_3" if name == PARTICLES => {
                let layout = reader.read_leaf_layout(name).map_err(read_err)?;
                let vs = scale_of(&layout.transform);
                voxel_size.get_or_insert(vs);
                let meta_vs = file_voxel_size.map(f64::from).unwrap_or(vs);
                particles = Some(read_points(path, bytes, &layout, vs / meta_vs)?);
                continue;
            }
            // Grids Blender does not write for liquids (or other point grids): not carried.
            _ => continue,
        };
        grids.push(DenseGrid {
            name: name.clone(),
            class,
            values,
        });
    }
    let voxel_size = voxel_size.unwrap_or(2.0 / dims.iter().copied().max().unwrap_or(1) as f64);
    if !(voxel_size.is_finite() && voxel_size > 0.0) {
        return Err(bad(format!("voxel size {voxel_size} is not positive")));
    }
    Ok(FluidFrame {
        dims,
        voxel_size,
        file_voxel_size: file_voxel_size.unwrap_or(voxel_size as f32),
        grids,
        particles,
    })
}

fn scale_of(m: &Map) -> f64 {
    match m {
        Map::UniformScaleMap { voxel_size, .. } | Map::ScaleTranslateMap { voxel_size, .. } => {
            voxel_size.x
        }
    }
}

/// A grid's values on the domain, x fastest; voxels the file leaves inactive hold the
/// background (0: Blender writes its grids with background 0 and zero values inactive).
fn dense<T: Copy + bytemuck::Pod>(g: &vdb_rs::Grid<T>, dims: [usize; 3], background: T) -> Vec<T> {
    let mut out = vec![background; dims[0] * dims[1] * dims[2]];
    for (p, v, level) in g.iter() {
        let size = match level {
            VdbLevel::Voxel => 1,
            VdbLevel::Node3 => 8,
            VdbLevel::Node4 => 128,
        };
        let p = [p.x as i64, p.y as i64, p.z as i64];
        let lo = p.map(|c| c.max(0));
        let hi = [0, 1, 2].map(|k| (p[k] + size).min(dims[k] as i64));
        for z in lo[2]..hi[2] {
            for y in lo[1]..hi[1] {
                let row = (z as usize * dims[1] + y as usize) * dims[0];
                for x in lo[0]..hi[0] {
                    out[row + x as usize] = v;
                }
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------
// Point data grids.

/// Attribute serialisation flags (OpenVDB's `AttributeArray::SerializationFlag`).
const WRITESTRIDED: u8 = 0x1;
const WRITEUNIFORM: u8 = 0x2;
const WRITEPAGED: u8 = 0x8;
/// Attribute flags: the stride does not vary (set on every array OpenVDB makes).
const CONSTANTSTRIDE: u8 = 0x8;
/// OpenVDB pads arrays of 48 to 127 bytes to 128 before blosc compresses them.
const BLOSC_PAD: usize = 128;

/// A decompressed array without OpenVDB's padding (none when it is not `want` or longer).
fn unpad(mut v: Vec<u8>, want: usize) -> Vec<u8> {
    if v.len() > want {
        v.truncate(want);
    }
    v
}

/// `PointDataIndex32` voxel buffers: a 16-bit size, this value for "stored raw".
const RAW_VOXELS: u16 = u16::MAX;

/// A little-endian cursor over the file's bytes that refuses to read past the end.
struct In<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl<'a> In<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.b.len() - self.at {
            return Err(Error::file(
                self.path,
                "the particle grid ends early (truncated or corrupt)",
            ));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(
            self.take(2)?.try_into().expect("2 bytes"),
        ))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn i32(&mut self) -> Result<i32> {
        Ok(i32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn str(&mut self) -> Result<String> {
        let n = self.u32()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
    fn bad(&self, m: impl std::fmt::Display) -> Error {
        Error::file(self.path, format!("particle grid: {m}"))
    }
}

/// An attribute's value type and codec, as the descriptor names them.
#[derive(Clone, Debug, PartialEq)]
struct AttrType {
    value: String,
    codec: String,
}

impl AttrType {
    /// Bytes of one stored value.
    fn storage(&self) -> Option<usize> {
        Some(match (self.value.as_str(), self.codec.as_str()) {
            ("vec3s", "null") => 12,
            ("vec3s", "trnc") | ("vec3s", "fxpt16") => 6,
            ("vec3s", "fxpt8") => 3,
            ("int32", "null") | ("float", "null") => 4,
            ("int32", "trnc") | ("float", "trnc") => 2,
            _ => return None,
        })
    }

    fn vec3(&self, s: &[u8]) -> [f32; 3] {
        let h = |i: usize| f16::from_le_bytes([s[2 * i], s[2 * i + 1]]).to_f32();
        match self.codec.as_str() {
            "null" => {
                [0, 1, 2].map(|i| f32::from_le_bytes(s[4 * i..4 * i + 4].try_into().expect("4")))
            }
            "trnc" => [0, 1, 2].map(h),
            "fxpt16" => [0, 1, 2].map(|i| {
                u16::from_le_bytes([s[2 * i], s[2 * i + 1]]) as f32 / u16::MAX as f32 - 0.5
            }),
            _ => [0, 1, 2].map(|i| s[i] as f32 / u8::MAX as f32 - 0.5), // fxpt8
        }
    }

    fn int(&self, s: &[u8]) -> i32 {
        match self.codec.as_str() {
            "trnc" => i16::from_le_bytes([s[0], s[1]]) as i32,
            _ => i32::from_le_bytes(s[..4].try_into().expect("4")),
        }
    }
}

/// An attribute array's header (OpenVDB's `TypedAttributeArray::readMetadata`).
#[derive(Clone, Debug)]
struct ArrayMeta {
    bytes: u64,
    uniform: bool,
    paged: bool,
    size: u32,
    stride: u32,
}

/// One blosc page of a paged attribute stream: its compressed size (negative: raw) and
/// size once decompressed; filled in the data pass.
struct Page {
    compressed: i32,
    uncompressed: usize,
    data: Vec<u8>,
}

fn read_points(
    path: &Path,
    bytes: &[u8],
    layout: &vdb_rs::LeafLayout,
    index_to_cells: f64,
) -> Result<PointSet> {
    let start = layout.block_pos as usize;
    let end = (layout.end_pos as usize).min(bytes.len());
    if start > end {
        return Err(Error::file(
            path,
            "particle grid: its buffers lie outside the file",
        ));
    }
    let mut r = In {
        b: &bytes[..end],
        at: start,
        path,
    };
    let leaves = &layout.leaves;
    let passes = r.u16()? as usize;
    if leaves.is_empty() {
        return Ok(PointSet::default());
    }
    if passes < 4 || passes % 2 != 0 {
        return Err(r.bad(format!("{passes} buffer passes is not a point grid's")));
    }
    let n_attr = (passes - 4) / 2;
    // Pass 0: voxel buffer sizes (read again before each buffer).
    for _ in leaves {
        r.u16()?;
    }
    // Pass 1: the descriptor (shared by every leaf, or one per leaf) and array headers.
    let mut shared: Option<(Vec<AttrType>, BTreeMap<String, usize>)> = None;
    let mut per_leaf: Vec<(Vec<AttrType>, BTreeMap<String, usize>, Vec<ArrayMeta>)> = Vec::new();
    for _ in leaves {
        let descr = match &shared {
            Some(d) => d.clone(),
            None => {
                let header = r.u8()?;
                if header > 3 {
                    return Err(r.bad(format!("unknown leaf header {header}")));
                }
                let d = read_descriptor(&mut r)?;
                if header & 2 != 0 {
                    let skip = r.u64()? as usize;
                    r.take(skip)?;
                }
                if header & 1 != 0 {
                    shared = Some(d.clone());
                }
                d
            }
        };
        let mut metas = Vec::with_capacity(descr.0.len());
        for _ in 0..descr.0.len() {
            let bytes = r.u64()?;
            let _flags = r.u8()?;
            let ser = r.u8()?;
            if ser >= 0x10 {
                return Err(r.bad(format!("unknown attribute serialisation flags {ser:#x}")));
            }
            let size = r.u32()?;
            let stride = if ser & WRITESTRIDED != 0 { r.u32()? } else { 1 };
            metas.push(ArrayMeta {
                bytes: bytes.saturating_sub(6),
                uniform: ser & WRITEUNIFORM != 0,
                paged: ser & WRITEPAGED != 0,
                size,
                stride,
            });
        }
        per_leaf.push((descr.0, descr.1, metas));
    }
    if per_leaf.iter().any(|(t, _, _)| t.len() != n_attr) {
        return Err(r.bad(format!(
            "{n_attr} attribute passes for a descriptor of another size"
        )));
    }
    let total: u64 = per_leaf
        .iter()
        .map(|l| l.2.first().map_or(0, |m| m.size as u64))
        .sum();
    // A point costs its file at least a couple of bytes however well it compresses: a
    // count beyond that is a corrupt header, refused before anything is allocated for it.
    if total > MAX_POINTS || total > bytes.len() as u64 / 2 {
        return Err(r.bad(format!(
            "{total} particles in a file of {} bytes (corrupt?)",
            bytes.len()
        )));
    }
    // Each paged array holds its values uncompressed in its page: its size is its count's.
    let mut attr_bytes = vec![0u64; n_attr];
    for leaf in &per_leaf {
        for (a, m) in leaf.2.iter().enumerate() {
            let t = leaf.0[a].storage().ok_or_else(|| {
                r.bad(format!(
                    "attribute type {} / {} is not supported",
                    leaf.0[a].value, leaf.0[a].codec
                ))
            })? as u64;
            let want = if m.uniform {
                t
            } else {
                m.size as u64 * m.stride as u64 * t
            };
            if m.paged && m.bytes != want {
                return Err(r.bad(format!(
                    "an attribute array of {} values holds {} bytes",
                    m.size, m.bytes
                )));
            }
            attr_bytes[a] += want;
        }
    }
    // Passes 2 … n+1: the page headers of each paged attribute stream.
    let mut pages: Vec<Vec<Page>> = (0..n_attr).map(|_| Vec::new()).collect();
    // For each attribute and leaf: (page, offset in it) of a paged array.
    let mut handles: Vec<Vec<Option<(usize, usize)>>> = vec![vec![None; leaves.len()]; n_attr];
    for a in 0..n_attr {
        let mut used = 0usize;
        for (l, leaf) in per_leaf.iter().enumerate() {
            let m = &leaf.2[a];
            if !m.paged {
                continue;
            }
            let n = m.bytes as usize;
            if pages[a].last().is_none_or(|p| used == p.uncompressed) {
                let compressed = r.i32()?;
                let uncompressed = if compressed > 0 {
                    r.i32()?
                } else {
                    compressed.checked_neg().unwrap_or(0)
                };
                if compressed == 0 || uncompressed <= 0 {
                    return Err(r.bad("an empty attribute page"));
                }
                if uncompressed as u64 > attr_bytes[a] {
                    return Err(r.bad("an attribute page larger than its arrays"));
                }
                pages[a].push(Page {
                    compressed,
                    uncompressed: uncompressed as usize,
                    data: Vec::new(),
                });
                used = 0;
            }
            handles[a][l] = Some((pages[a].len() - 1, used));
            used += n;
            if used > pages[a].last().expect("a page").uncompressed {
                return Err(r.bad("an attribute array overruns its page"));
            }
        }
    }
    // Pass n+2: voxel offsets (the end of each voxel's points in the leaf's arrays).
    let mut offsets: Vec<Vec<u32>> = Vec::with_capacity(leaves.len());
    for _ in leaves {
        r.take(64)?; // value mask, as in the topology
        let n = r.u16()?;
        let raw = if n == RAW_VOXELS {
            r.take(2048)?.to_vec()
        } else {
            let chunk = r.take(n as usize)?;
            vdb_rs::blosc_decompress(chunk, 2048).map_err(|e| r.bad(e))?
        };
        if raw.len() != 2048 {
            return Err(r.bad("a leaf's voxel offsets are not 512 values"));
        }
        offsets.push(
            raw.chunks_exact(4)
                .map(|c| u32::from_le_bytes(c.try_into().expect("4")))
                .collect(),
        );
    }
    // Passes n+3 … 2n+2: each attribute's values, leaf by leaf.
    let mut values: Vec<Vec<Vec<u8>>> = vec![Vec::with_capacity(leaves.len()); n_attr];
    for a in 0..n_attr {
        for (l, leaf) in per_leaf.iter().enumerate() {
            let m = &leaf.2[a];
            let v = if let Some((p, off)) = handles[a][l] {
                if off == 0 {
                    let page = &mut pages[a][p];
                    page.data = if page.compressed > 0 {
                        let chunk = r.take(page.compressed as usize)?;
                        unpad(
                            vdb_rs::blosc_decompress(chunk, page.uncompressed.max(BLOSC_PAD))
                                .map_err(|e| r.bad(e))?,
                            page.uncompressed,
                        )
                    } else {
                        r.take(page.uncompressed)?.to_vec()
                    };
                    if page.data.len() != page.uncompressed {
                        return Err(r.bad("a page decompresses to another size"));
                    }
                }
                pages[a][p].data[off..off + m.bytes as usize].to_vec()
            } else {
                let blosc = if m.uniform { 0 } else { r.u8()? };
                let chunk = r.take(m.bytes as usize)?;
                if blosc == 1 {
                    let t = leaf.0[a].storage().unwrap_or(1);
                    let want = m.size as usize * m.stride as usize * t;
                    unpad(
                        vdb_rs::blosc_decompress(chunk, want.max(BLOSC_PAD))
                            .map_err(|e| r.bad(e))?,
                        want,
                    )
                } else {
                    chunk.to_vec()
                }
            };
            values[a].push(v);
        }
    }
    // Points, leaf by leaf and voxel by voxel.
    let mut out = PointSet::default();
    let mut vec_attrs: Vec<(String, usize)> = Vec::new();
    let (types0, names0, _) = &per_leaf[0];
    let pos_at = *names0
        .get("P")
        .ok_or_else(|| r.bad("no position attribute P"))?;
    for (name, &i) in names0 {
        if name != "P" && types0[i].value == "vec3s" {
            vec_attrs.push((name.clone(), i));
            out.vectors.push((name.clone(), Vec::new()));
        }
    }
    let flag_at = names0.get("U").copied();
    for (l, ((origin, _mask), (types, names, metas))) in leaves.iter().zip(&per_leaf).enumerate() {
        if names != names0 || types != types0 {
            return Err(r.bad("leaves with different attributes are not supported"));
        }
        let count = metas[pos_at].size as usize;
        let offs = &offsets[l];
        if offs[511] as usize != count || offs.windows(2).any(|w| w[1] < w[0]) {
            return Err(r.bad(format!(
                "a leaf's voxel offsets end at {} for {count} points",
                offs[511]
            )));
        }
        let value = |a: usize, j: usize| -> Result<&[u8]> {
            let t = types[a].storage().ok_or_else(|| {
                r.bad(format!(
                    "attribute type {} / {} is not supported",
                    types[a].value, types[a].codec
                ))
            })?;
            let v = &values[a][l];
            let at = if metas[a].uniform { 0 } else { j * t };
            v.get(at..at + t)
                .ok_or_else(|| r.bad("an attribute array is shorter than its points"))
        };
        let mut j = 0usize;
        for (voxel, &end) in offs.iter().enumerate() {
            let ijk = [
                origin.x as f64 + (voxel >> 6) as f64,
                origin.y as f64 + ((voxel >> 3) & 7) as f64,
                origin.z as f64 + (voxel & 7) as f64,
            ];
            while j < end as usize {
                let p = types[pos_at].vec3(value(pos_at, j)?);
                out.pos
                    .push([0, 1, 2].map(|k| ((ijk[k] + p[k] as f64) * index_to_cells) as f32));
                out.flag.push(match flag_at {
                    Some(f) => types[f].int(value(f, j)?),
                    None => 0,
                });
                for (k, (_, a)) in vec_attrs.iter().enumerate() {
                    let v = types[*a].vec3(value(*a, j)?);
                    out.vectors[k].1.push(v);
                }
                j += 1;
            }
        }
    }
    Ok(out)
}

type Descriptor = (Vec<AttrType>, BTreeMap<String, usize>);

fn read_descriptor(r: &mut In<'_>) -> Result<Descriptor> {
    let n = r.u64()?;
    if n > 1024 {
        return Err(r.bad(format!("{n} attributes")));
    }
    let mut types = Vec::new();
    for _ in 0..n {
        let value = r.str()?;
        let codec = r.str()?;
        types.push(AttrType { value, codec });
    }
    let mut names = BTreeMap::new();
    for _ in 0..n {
        let name = r.str()?;
        let pos = r.u64()? as usize;
        if pos >= n as usize {
            return Err(r.bad(format!("attribute {name} at position {pos} of {n}")));
        }
        names.insert(name, pos);
    }
    let groups = r.u64()?;
    for _ in 0..groups.min(1 << 16) {
        r.str()?;
        r.u64()?;
    }
    let metas = r.u32()?;
    for _ in 0..metas.min(1 << 16) {
        r.str()?;
        r.str()?;
        let n = r.u32()? as usize;
        r.take(n)?;
    }
    Ok((types, names))
}

// ---------------------------------------------------------------------------------------
// Writing.

const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_BLOSC: u32 = 0x4;
const NO_MASK_AND_ALL_VALS: u8 = 6;
const FILE_VERSION: u32 = 224;
const LIBRARY_VERSION: (u32, u32) = (11, 0);

#[derive(Default)]
struct Out {
    buf: Vec<u8>,
}

impl Out {
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.bytes(s.as_bytes());
    }
    fn mask(&mut self, words: &[u64]) {
        for w in words {
            self.bytes(&w.to_le_bytes());
        }
    }
    fn meta(&mut self, name: &str, ty: &str, value: &[u8]) {
        self.str(name);
        self.str(ty);
        self.u32(value.len() as u32);
        self.bytes(value);
    }

    /// A node's values with the grid's compression (OpenVDB's `writeData`): blosc or zip
    /// with a signed byte count (negative: raw), or plain.
    fn values(&mut self, raw: &[u8], typesize: usize, flags: u32) {
        if flags & COMPRESS_BLOSC != 0 {
            let c = blosc_lz4(raw, typesize);
            self.i64(c.len() as i64);
            self.bytes(&c);
        } else if flags & COMPRESS_ZIP != 0 {
            let c = zlib_fast(raw);
            if c.len() < raw.len() {
                self.i64(c.len() as i64);
                self.bytes(&c);
            } else {
                self.i64(-(raw.len() as i64));
                self.bytes(raw);
            }
        } else {
            self.bytes(raw);
        }
    }
}

/// The tree's shape over a set of leaf origins: root children (4096³ blocks) → level-2
/// nodes (128³) → leaves (8³), each level in OpenVDB's order (x, then y, then z).
type Shape = BTreeMap<[i32; 3], BTreeMap<[i32; 3], Vec<[i32; 3]>>>;

fn shape(leaf_origins: impl IntoIterator<Item = [i32; 3]>) -> Shape {
    let mut s = Shape::new();
    for o in leaf_origins {
        s.entry(o.map(|c| c & !4095))
            .or_default()
            .entry(o.map(|c| c & !127))
            .or_default()
            .push(o);
    }
    for n5 in s.values_mut() {
        for leaves in n5.values_mut() {
            leaves.sort();
            leaves.dedup();
        }
    }
    s
}

/// Index of `p` inside a node of `log2` children per axis, each `child` voxels wide.
fn slot(p: [i32; 3], log2: u32, child_log2: u32) -> usize {
    let m = (1 << log2) - 1;
    let c = p.map(|v| ((v >> child_log2) & m) as usize);
    (c[0] << (2 * log2)) | (c[1] << log2) | c[2]
}

/// Writes the topology: root (background, no tiles, its children), then each internal
/// node's masks and (zero) tile values followed by its children's, each leaf's value mask.
fn write_topology(
    out: &mut Out,
    shape: &Shape,
    value_size: usize,
    flags: u32,
    leaf_mask: &dyn Fn([i32; 3]) -> [u64; 8],
) {
    out.u32(1); // buffer count
    out.bytes(&vec![0u8; value_size]); // background
    out.u32(0); // tiles
    out.u32(shape.len() as u32);
    for (o5, n5) in shape {
        out.i32(o5[0]);
        out.i32(o5[1]);
        out.i32(o5[2]);
        let mut child = vec![0u64; 32768 / 64];
        for o4 in n5.keys() {
            let i = slot(*o4, 5, 7);
            child[i / 64] |= 1 << (i % 64);
        }
        internal(out, &child, 32768, value_size, flags);
        for (_, leaves) in n5.iter() {
            let mut child = vec![0u64; 4096 / 64];
            for o in leaves {
                let i = slot(*o, 4, 3);
                child[i / 64] |= 1 << (i % 64);
            }
            internal(out, &child, 4096, value_size, flags);
            for o in leaves {
                out.mask(&leaf_mask(*o));
            }
        }
    }
}

fn internal(out: &mut Out, child: &[u64], n: usize, value_size: usize, flags: u32) {
    out.mask(child);
    out.mask(&vec![0u64; n / 64]);
    out.u8(NO_MASK_AND_ALL_VALS);
    out.values(&vec![0u8; n * value_size], value_size, flags);
}

/// Grid metadata, sorted by name as OpenVDB's map keeps it.
fn write_grid_meta(
    out: &mut Out,
    f: &FluidFrame,
    name: &str,
    class: &str,
    flags: u32,
    count: i64,
    bbox: Option<([i32; 3], [i32; 3])>,
) {
    let vec3i = |v: [i32; 3]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let compression = match flags {
        COMPRESS_BLOSC => "blosc",
        COMPRESS_ZIP => "zip",
        _ => "none",
    };
    let mut e: Vec<(&str, &str, Vec<u8>)> = vec![
        ("class", "string", class.as_bytes().to_vec()),
        (
            "file_base_resolution",
            "vec3i",
            vec3i(f.dims.map(|n| n as i32)),
        ),
        (
            "file_compression",
            "string",
            compression.as_bytes().to_vec(),
        ),
        ("file_voxel_count", "int64", count.to_le_bytes().to_vec()),
        (
            "file_voxel_size",
            "float",
            f.file_voxel_size.to_le_bytes().to_vec(),
        ),
        ("is_saved_as_half_float", "bool", vec![0]),
        ("name", "string", name.as_bytes().to_vec()),
    ];
    if let Some((lo, hi)) = bbox {
        e.push(("file_bbox_max", "vec3i", vec3i(hi)));
        e.push(("file_bbox_min", "vec3i", vec3i(lo)));
    }
    e.sort_by(|a, b| a.0.cmp(b.0));
    out.u32(e.len() as u32);
    for (n, t, v) in e {
        out.meta(n, t, &v);
    }
}

fn write_transform(out: &mut Out, s: f64) {
    out.str("UniformScaleMap");
    for v in [s, s, 1.0 / s, 1.0 / (s * s), 0.5 / s] {
        for _ in 0..3 {
            out.f64(v);
        }
    }
}

/// A dense grid over the domain: every voxel inside active, in leaves. Returns where its
/// buffers start.
fn write_dense(out: &mut Out, f: &FluidFrame, g: &DenseGrid) -> Result<usize> {
    let d = f.dims;
    let (value_size, typesize, flags) = match &g.values {
        GridValues::Float(_) | GridValues::Int(_) => (4, 4, COMPRESS_BLOSC),
        GridValues::Vec3(_) => (12, 4, COMPRESS_ZIP),
    };
    let n = match &g.values {
        GridValues::Float(v) => v.len(),
        GridValues::Int(v) => v.len(),
        GridValues::Vec3(v) => v.len(),
    };
    if n != d[0] * d[1] * d[2] {
        return Err(Error::invalid(format!(
            "grid {}: {n} values for a {}x{}x{} domain",
            g.name, d[0], d[1], d[2]
        )));
    }
    let value_bytes = |i: usize, b: &mut Vec<u8>| match &g.values {
        GridValues::Float(v) => b.extend_from_slice(&v[i].to_le_bytes()),
        GridValues::Int(v) => b.extend_from_slice(&v[i].to_le_bytes()),
        GridValues::Vec3(v) => v[i]
            .iter()
            .for_each(|c| b.extend_from_slice(&c.to_le_bytes())),
    };
    let origins: Vec<[i32; 3]> = (0..d[0].div_ceil(8))
        .flat_map(|x| {
            (0..d[1].div_ceil(8)).flat_map(move |y| {
                (0..d[2].div_ceil(8)).map(move |z| [x as i32 * 8, y as i32 * 8, z as i32 * 8])
            })
        })
        .collect();
    let inside = |p: [i32; 3]| (0..3).all(|k| p[k] >= 0 && (p[k] as usize) < d[k]);
    let mask = |o: [i32; 3]| {
        let mut m = [0u64; 8];
        for i in 0..512 {
            let p = [
                o[0] + (i >> 6) as i32,
                o[1] + ((i >> 3) & 7) as i32,
                o[2] + (i & 7) as i32,
            ];
            if inside(p) {
                m[i / 64] |= 1 << (i % 64);
            }
        }
        m
    };
    out.u32(flags);
    let hi = d.map(|n| n as i32 - 1);
    write_grid_meta(
        out,
        f,
        &g.name,
        &g.class,
        flags,
        (d[0] * d[1] * d[2]) as i64,
        Some(([0; 3], hi)),
    );
    write_transform(out, f.voxel_size);
    let sh = shape(origins.iter().copied());
    write_topology(out, &sh, value_size, flags, &mask);
    let block_pos = out.buf.len();
    for n5 in sh.values() {
        for leaves in n5.values() {
            for &o in leaves {
                out.mask(&mask(o));
                out.u8(NO_MASK_AND_ALL_VALS);
                let mut raw = Vec::with_capacity(512 * value_size);
                for i in 0..512 {
                    let p = [
                        o[0] + (i >> 6) as i32,
                        o[1] + ((i >> 3) & 7) as i32,
                        o[2] + (i & 7) as i32,
                    ];
                    if inside(p) {
                        value_bytes(
                            (p[2] as usize * d[1] + p[1] as usize) * d[0] + p[0] as usize,
                            &mut raw,
                        );
                    } else {
                        raw.extend(std::iter::repeat_n(0u8, value_size));
                    }
                }
                out.values(&raw, typesize.min(value_size), flags);
            }
        }
    }
    Ok(block_pos)
}

/// The point grid, as OpenVDB's `createPointDataGrid` lays it out: each particle in the
/// voxel nearest its position, `P` its offset from the voxel's centre; leaves in tree
/// order, points in voxel order (then input order); attributes `P`, `U`, then the
/// vectors, uncompressed. Returns where its buffers start.
fn write_points(out: &mut Out, f: &FluidFrame, p: &PointSet) -> Result<usize> {
    let n = p.pos.len();
    if p.flag.len() != n || p.vectors.iter().any(|(_, v)| v.len() != n) {
        return Err(Error::invalid(format!(
            "particles: {n} positions, {} flags and vectors of {:?} lengths",
            p.flag.len(),
            p.vectors.iter().map(|(_, v)| v.len()).collect::<Vec<_>>()
        )));
    }
    if let Some(q) = p
        .pos
        .iter()
        .find(|q| q.iter().any(|c| !c.is_finite() || c.abs() > 1e8))
    {
        return Err(Error::invalid(format!(
            "particles: position {q:?} is not a finite cell position"
        )));
    }
    // Voxel (nearest) and offset of each particle, in index space (= cells).
    let voxel: Vec<[i32; 3]> = p
        .pos
        .iter()
        .map(|q| q.map(|c| (c as f64 + 0.5).floor() as i32))
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    let leaf_of = |v: [i32; 3]| v.map(|c| c & !7);
    let off_of = |v: [i32; 3]| (((v[0] & 7) << 6) | ((v[1] & 7) << 3) | (v[2] & 7)) as usize;
    let tree_key = |v: [i32; 3]| {
        (
            v.map(|c| c & !4095),
            v.map(|c| c & !127),
            leaf_of(v),
            off_of(v),
        )
    };
    order.sort_by_key(|&i| tree_key(voxel[i])); // stable: input order within a voxel
    let sh = shape(voxel.iter().map(|&v| leaf_of(v)));
    // Per leaf: its points' indices in order, its voxel end offsets and mask.
    let mut per_leaf: BTreeMap<[i32; 3], Vec<usize>> = BTreeMap::new();
    for &i in &order {
        per_leaf.entry(leaf_of(voxel[i])).or_default().push(i);
    }
    let leaf_info = |o: [i32; 3]| -> ([u64; 8], Vec<u32>) {
        let pts = &per_leaf[&o];
        let mut counts = [0u32; 512];
        for &i in pts {
            counts[off_of(voxel[i])] += 1;
        }
        let mut mask = [0u64; 8];
        let mut ends = Vec::with_capacity(512);
        let mut acc = 0u32;
        for (v, &c) in counts.iter().enumerate() {
            acc += c;
            ends.push(acc);
            if c > 0 {
                mask[v / 64] |= 1 << (v % 64);
            }
        }
        (mask, ends)
    };
    let leaves_in_order: Vec<[i32; 3]> = sh
        .values()
        .flat_map(|n5| n5.values().flatten().copied())
        .collect();
    let flags = COMPRESS_ZIP;
    out.u32(flags);
    let bbox = (!voxel.is_empty()).then(|| {
        let lo = [0, 1, 2].map(|k| voxel.iter().map(|v| v[k]).min().expect("points"));
        let hi = [0, 1, 2].map(|k| voxel.iter().map(|v| v[k]).max().expect("points"));
        (lo, hi)
    });
    let active: i64 = leaves_in_order
        .iter()
        .map(|&o| {
            leaf_info(o)
                .0
                .iter()
                .map(|w| w.count_ones() as i64)
                .sum::<i64>()
        })
        .sum();
    write_grid_meta(out, f, PARTICLES, "unknown", flags, active, bbox);
    write_transform(out, f.voxel_size);
    write_topology(out, &sh, 4, flags, &|o| leaf_info(o).0);
    let block_pos = out.buf.len();
    // Buffers: u16 pass count, then the passes.
    let attrs: Vec<(&str, &str)> = std::iter::once(("P", "vec3s"))
        .chain(std::iter::once(("U", "int32")))
        .chain(p.vectors.iter().map(|(name, _)| (name.as_str(), "vec3s")))
        .collect();
    let n_attr = attrs.len();
    if leaves_in_order.is_empty() {
        out.u16(0);
        return Ok(block_pos);
    }
    out.u16((2 * n_attr + 4) as u16);
    // Pass 0: voxel buffer sizes (raw).
    for _ in &leaves_in_order {
        out.u16(RAW_VOXELS);
    }
    // Pass 1: the shared descriptor with the first leaf, then every leaf's array headers.
    for (l, &o) in leaves_in_order.iter().enumerate() {
        if l == 0 {
            out.u8(1);
            out.u64(n_attr as u64);
            for (_, ty) in &attrs {
                out.str(ty);
                out.str("null");
            }
            let mut by_name: Vec<(&str, usize)> = attrs
                .iter()
                .enumerate()
                .map(|(i, (n, _))| (*n, i))
                .collect();
            by_name.sort();
            for (name, i) in by_name {
                out.str(name);
                out.u64(i as u64);
            }
            out.u64(0); // groups
            out.u32(0); // descriptor metadata
        }
        let count = per_leaf[&o].len();
        for (_, ty) in &attrs {
            let size = if *ty == "vec3s" { 12 } else { 4 };
            out.u64((6 + size * count) as u64);
            out.u8(CONSTANTSTRIDE);
            out.u8(0);
            out.u32(count as u32);
        }
    }
    // Passes 2 … n+1: page sizes, none without blosc.
    // Pass n+2: value masks and voxel offsets.
    for &o in &leaves_in_order {
        let (mask, ends) = leaf_info(o);
        out.mask(&mask);
        out.u16(RAW_VOXELS);
        for e in ends {
            out.u32(e);
        }
    }
    // Passes n+3 … 2n+2: each attribute's values, leaf by leaf.
    for a in 0..n_attr {
        for &o in &leaves_in_order {
            let pts = &per_leaf[&o];
            out.u8(0); // not blosc-compressed
            for &i in pts {
                match a {
                    0 => {
                        for k in 0..3 {
                            let off = (p.pos[i][k] as f64 - voxel[i][k] as f64) as f32;
                            out.bytes(&off.to_le_bytes());
                        }
                    }
                    1 => out.i32(p.flag[i]),
                    _ => {
                        for c in p.vectors[a - 2].1[i] {
                            out.bytes(&c.to_le_bytes());
                        }
                    }
                }
            }
        }
    }
    Ok(block_pos)
}

/// Encodes a frame as the bytes of a `fluid_data_####.vdb` file: the dense grids, then
/// the particles.
pub fn encode(f: &FluidFrame) -> Result<Vec<u8>> {
    if !(f.voxel_size.is_finite() && f.voxel_size > 0.0) || f.dims.contains(&0) {
        return Err(Error::invalid(format!(
            "a {:?} domain with voxel size {}",
            f.dims, f.voxel_size
        )));
    }
    let mut out = Out::default();
    out.i64(0x5644_4220);
    out.u32(FILE_VERSION);
    out.u32(LIBRARY_VERSION.0);
    out.u32(LIBRARY_VERSION.1);
    out.u8(1); // grid offsets follow
    let uuid_at = out.buf.len();
    out.bytes(&[b'0'; 36]);
    out.u32(0); // file metadata
    let count = f.grids.len() + f.particles.is_some() as usize;
    out.u32(count as u32);
    let write_grid = |out: &mut Out,
                      name: &str,
                      ty: &str,
                      body: &dyn Fn(&mut Out) -> Result<usize>|
     -> Result<()> {
        out.str(name);
        out.str(ty);
        out.str("");
        let offsets_at = out.buf.len();
        out.bytes(&[0u8; 24]);
        let grid_pos = out.buf.len();
        let block_pos = body(out)?;
        let end_pos = out.buf.len();
        for (i, v) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
            out.buf[offsets_at + 8 * i..offsets_at + 8 * i + 8]
                .copy_from_slice(&(v as i64).to_le_bytes());
        }
        Ok(())
    };
    for g in &f.grids {
        let ty = match g.values {
            GridValues::Float(_) => "Tree_float_5_4_3",
            GridValues::Int(_) => "Tree_int32_5_4_3",
            GridValues::Vec3(_) => "Tree_vec3s_5_4_3",
        };
        write_grid(&mut out, &g.name, ty, &|o| write_dense(o, f, g))?;
    }
    if let Some(p) = &f.particles {
        write_grid(&mut out, PARTICLES, "Tree_ptdataidx32_5_4_3", &|o| {
            write_points(o, f, p)
        })?;
    }
    let id = content_uuid(&out.buf[uuid_at + 36..]);
    out.buf[uuid_at..uuid_at + 36].copy_from_slice(id.as_bytes());
    Ok(out.buf)
}

/// Writes a frame to `path`, whole or not at all ([`atomic`]).
pub fn write(path: &Path, f: &FluidFrame) -> Result<()> {
    let bytes = encode(f).map_err(|e| match e {
        Error::Invalid(m) => Error::file(path, m),
        e => e,
    })?;
    atomic::write_bytes(path, &bytes)
}
