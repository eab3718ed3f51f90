//! OpenVDB level sets (`.vdb`): one frame per file, through the `vdb-rs` crate (a pure
//! Rust reader of OpenVDB's file format, blosc and zip included, float and half float).
//!
//! Two producers are handled:
//! - **Blender / mantaflow** (`fluid_data_####.vdb` in a liquid cache's `data/`, or files
//!   holding only its `phi`): the grid `phi` is stored densely (every voxel active), its
//!   values are in *cells* (mantaflow's convention), and the metadata
//!   `file_base_resolution` gives the domain; voxel (i, j, k) is cell (x, y, z), z up.
//! - **Other level sets** (Houdini's per-frame SDF VDBs, pyopenvdb, ...): a sparse narrow
//!   band in world units. Values are converted to cells by the (uniform) voxel size, the
//!   domain is the bounding box of the active voxels, and the voxels outside the band are
//!   filled with ± the band's width, the sign taken from the band around them.
//!
//! Why the sign is reconstructed: `vdb-rs` 0.6 reads inactive values as 0 (its own
//! "proper background value support" is a to-do), so the inside of a sparse level set
//! would read as "on the surface". Each connected region of inactive voxels is therefore
//! given the sign of the active voxels that bound it.

use std::collections::VecDeque;
use std::io::BufReader;
use std::path::Path;

use vdb_rs::{Map, MetadataValue, VdbLevel, VdbReader};

use crate::error::{Error, Result};

/// One frame read from a `.vdb` file: x fastest, then y, then z, values in cells.
#[derive(Clone, Debug)]
pub struct VdbFrame {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Index-space position of cell (0, 0, 0).
    pub origin: [i32; 3],
    /// The level-set values in cells, `dims[0]·dims[1]·dims[2]` of them, x fastest.
    pub data: Vec<f32>,
    /// The grid read (`phi`, `surface`, ...).
    pub grid: String,
    /// Blender/mantaflow's dense layout (values were already in cells).
    pub mantaflow: bool,
    /// Stored as half floats.
    pub half: bool,
    /// Width of the narrow band in cells (the fill value outside it).
    pub band: f32,
    /// Edge of a voxel in world units (the transform's scale along x).
    pub voxel_size: f64,
    /// World position of index (0, 0, 0) (the transform's translation; 0 for Blender).
    pub translation: [f64; 3],
}

/// The largest frame accepted (cells): 1024³.
const MAX_FRAME_CELLS: u64 = 1 << 30;

/// Reads the level set of one `.vdb` file.
pub fn read(path: &Path) -> Result<VdbFrame> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    guarded(path, || decode(path, BufReader::new(file)))
}

/// Decodes the bytes of a `.vdb` file; `path` only names it in errors (fuzzed: `fuzz/`).
pub fn decode_bytes(path: &Path, bytes: &[u8]) -> Result<VdbFrame> {
    guarded(path, || decode(path, std::io::Cursor::new(bytes)))
}

fn guarded(path: &Path, f: impl FnOnce() -> Result<VdbFrame>) -> Result<VdbFrame> {
    // vdb-rs asserts on some malformed input: a panic there is a bad file, not a crash.
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(Error::file(
            path,
            "the OpenVDB reader failed on this file (corrupt, or a layout vdb-rs does not support)",
        ))
    })
}

fn choose_grid(path: &Path, names: &[String]) -> Result<String> {
    for want in ["phi", "surface", "sdf", "density"] {
        if names.iter().any(|n| n == want) {
            return Ok(want.to_string());
        }
    }
    if names.len() == 1 {
        return Ok(names[0].clone());
    }
    let mut sorted = names.to_vec();
    sorted.sort();
    Err(Error::file(
        path,
        format!(
            "no level-set grid named phi or surface (the file holds: {})",
            sorted.join(", ")
        ),
    ))
}

fn decode<R: std::io::Read + std::io::Seek>(path: &Path, input: R) -> Result<VdbFrame> {
    let bad = |p: String| Error::file(path, p);
    let mut reader = VdbReader::new(input).map_err(|e| {
        bad(format!(
            "not a readable OpenVDB file ({e}; truncated or corrupt?)"
        ))
    })?;
    let name = choose_grid(path, &reader.available_grids())?;
    let grid = reader.read_grid::<f32>(&name).map_err(|e| {
        bad(format!(
            "cannot read grid {name} ({e}; truncated or corrupt?)"
        ))
    })?;
    let ty = &grid.descriptor.grid_type;
    if !ty.starts_with("Tree_float_") {
        return Err(bad(format!("grid {name} is a {ty}, not a float level set")));
    }
    let half = ty.ends_with("HalfFloat");
    let meta = &grid.descriptor.meta_data.0;
    let base = match meta.get("file_base_resolution") {
        Some(MetadataValue::Vec3i(v)) => Some([v.x, v.y, v.z]),
        _ => None,
    };
    // vdb-rs reads the scale maps only (and refuses files with other transforms).
    let (voxel, translation) = match &grid.transform {
        Map::UniformScaleMap { voxel_size, .. } => {
            ([voxel_size.x, voxel_size.y, voxel_size.z], [0.0; 3])
        }
        Map::ScaleTranslateMap {
            voxel_size,
            translation,
            ..
        } => (
            [voxel_size.x, voxel_size.y, voxel_size.z],
            [translation.x, translation.y, translation.z],
        ),
    };
    // Mantaflow stores phi in cells; other producers in world units.
    let scale = if base.is_some() {
        1.0
    } else {
        if (voxel[0] - voxel[1]).abs() > 1e-6 * voxel[0]
            || (voxel[0] - voxel[2]).abs() > 1e-6 * voxel[0]
        {
            return Err(bad(format!(
                "voxels are {}x{}x{}: a level set in cells needs cubic voxels",
                voxel[0], voxel[1], voxel[2]
            )));
        }
        if voxel[0].is_nan() || voxel[0] <= 0.0 {
            return Err(bad(format!("voxel size {} is not positive", voxel[0])));
        }
        (1.0 / voxel[0]) as f32
    };
    let items: Vec<([i32; 3], i32, f32)> = grid
        .iter()
        .map(|(p, v, level)| {
            let size = match level {
                VdbLevel::Voxel => 1,
                VdbLevel::Node3 => 8,
                VdbLevel::Node4 => 128,
            };
            ([p.x as i32, p.y as i32, p.z as i32], size, v * scale)
        })
        .collect();
    let (origin, dims) = match base {
        Some(b) => {
            if b.iter().any(|&n| n < 1) {
                return Err(bad(format!(
                    "file_base_resolution {b:?} is not a grid size"
                )));
            }
            ([0, 0, 0], [b[0] as usize, b[1] as usize, b[2] as usize])
        }
        None => {
            if items.is_empty() {
                return Err(bad(format!("grid {name} has no active voxels")));
            }
            let mut lo = [i32::MAX; 3];
            let mut hi = [i32::MIN; 3];
            for (p, s, _) in &items {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k] + s - 1);
                }
            }
            (lo, [0, 1, 2].map(|k| (hi[k] - lo[k] + 1) as usize))
        }
    };
    let cells = dims.iter().map(|&n| n as u64).product::<u64>();
    if cells > MAX_FRAME_CELLS {
        return Err(bad(format!(
            "grid {name} spans {}x{}x{} cells, more than l0flow reads in one frame",
            dims[0], dims[1], dims[2]
        )));
    }
    let mut data = vec![f32::NAN; cells as usize];
    let mut band = 0.0f32;
    for (p, s, v) in &items {
        band = band.max(v.abs());
        let (a, b): (Vec<i32>, Vec<i32>) = (0..3)
            .map(|k| {
                let a = (p[k] - origin[k]).max(0);
                let b = (p[k] - origin[k] + s).min(dims[k] as i32);
                (a, b)
            })
            .unzip();
        for z in a[2]..b[2] {
            for y in a[1]..b[1] {
                let row = (z as usize * dims[1] + y as usize) * dims[0];
                for x in a[0]..b[0] {
                    data[row + x as usize] = *v;
                }
            }
        }
    }
    let band = band.max(1.0);
    fill_inactive(&mut data, dims, band);
    Ok(VdbFrame {
        dims,
        origin,
        data,
        grid: name,
        mantaflow: base.is_some(),
        half,
        band,
        voxel_size: voxel[0],
        translation,
    })
}

/// Gives every connected region of unset (NaN) cells the sign of the set cells around it
/// (the majority, ties outside) and the magnitude `band`.
fn fill_inactive(data: &mut [f32], dims: [usize; 3], band: f32) {
    let (nx, ny, nz) = (dims[0], dims[1], dims[2]);
    let mut region = vec![u32::MAX; data.len()];
    let mut queue = VecDeque::new();
    let mut members = Vec::new();
    for seed in 0..data.len() {
        if !data[seed].is_nan() || region[seed] != u32::MAX {
            continue;
        }
        let (mut inside, mut outside) = (0usize, 0usize);
        region[seed] = seed as u32;
        queue.push_back(seed);
        members.clear();
        while let Some(i) = queue.pop_front() {
            members.push(i);
            let (x, y, z) = (i % nx, (i / nx) % ny, i / (nx * ny));
            let mut visit = |j: usize| {
                let v = data[j];
                if v.is_nan() {
                    if region[j] == u32::MAX {
                        region[j] = seed as u32;
                        queue.push_back(j);
                    }
                } else if v < 0.0 {
                    inside += 1;
                } else {
                    outside += 1;
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < nx {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - nx);
            }
            if y + 1 < ny {
                visit(i + nx);
            }
            if z > 0 {
                visit(i - nx * ny);
            }
            if z + 1 < nz {
                visit(i + nx * ny);
            }
        }
        let v = if inside > outside { -band } else { band };
        for &i in &members {
            data[i] = v;
        }
    }
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------
//
// No maintained Rust crate writes OpenVDB (`vdb-rs` only reads; the `openvdb` crate is a
// placeholder), so the writer follows OpenVDB's published file format directly: file
// version 224 (the one OpenVDB 6–12 and Blender write), one float grid, tree 5-4-3.
//
// File: magic, version, library version, "has grid offsets", a 36-character UUID, the
// file metadata (none), the grid count, then per grid its descriptor (name, type,
// instance parent, grid/block/end offsets) and the grid: compression flags, metadata
// (sorted by name, as OpenVDB's map keeps them), transform, topology (root background,
// tiles, then each internal node's child and value masks and its values, and each leaf's
// value mask), then the leaf buffers (mask again, then the values).
//
// Index order inside a node is x slowest, z fastest (OpenVDB's `coordToOffset`); our
// frames are x fastest, hence the index arithmetic below.

/// How a frame is laid out in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VdbLayout {
    /// Blender/mantaflow's `phi` (a liquid cache's `data/fluid_data_####.vdb`): every
    /// voxel of the domain active, values in cells, background 0, a scale-only transform
    /// and Blender's `file_base_resolution`/`file_voxel_size` metadata; uniform 8³ blocks
    /// become active tiles, as in Blender's files.
    Blender,
    /// A narrow-band level set in world units, as OpenVDB's level-set tools and Houdini
    /// make: voxels within `band` cells of the surface active, the rest inactive at
    /// ±background (background = band width in world units), and only blocks that hold
    /// active voxels stored as leaves.
    Sparse,
}

/// Compression of the value arrays (the readers of OpenVDB 10–12, Blender and `vdb-rs`
/// read all three).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VdbCompression {
    /// blosc with LZ4 and byte shuffle, as OpenVDB and Blender write by default.
    Blosc,
    /// zlib ("zip").
    Zip,
    /// Raw values.
    None,
}

/// What to write: layout, precision, compression and where the grid sits in the world.
#[derive(Clone, Debug, PartialEq)]
pub struct VdbWriteOptions {
    /// Dense Blender layout or sparse narrow band.
    pub layout: VdbLayout,
    /// The grid's name (`phi` for Blender; Houdini's SDFs are usually `surface`).
    pub grid: String,
    /// Store values as half floats (`Tree_float_5_4_3_HalfFloat`).
    pub half: bool,
    /// Compression of the value arrays.
    pub compression: VdbCompression,
    /// Edge of a voxel in world units.
    pub voxel_size: f64,
    /// World position of index (0, 0, 0).
    pub translation: [f64; 3],
    /// Index of the frame's cell (0, 0, 0). The Blender layout needs (0, 0, 0).
    pub index_origin: [i32; 3],
    /// Half width of the narrow band in cells (sparse layout): voxels with |ψ| < band are
    /// active. OpenVDB's default is 3.
    pub band: f32,
}

impl VdbWriteOptions {
    /// Blender's layout for a domain of `dims` cells in Blender's default 2 m domain (the
    /// voxel 2 m over the longest axis, as Blender's `file_voxel_size`).
    pub fn blender(dims: [usize; 3]) -> Self {
        VdbWriteOptions {
            layout: VdbLayout::Blender,
            grid: "phi".into(),
            half: false,
            compression: VdbCompression::Blosc,
            voxel_size: 2.0 / dims.iter().copied().max().unwrap_or(1).max(1) as f64,
            translation: [0.0; 3],
            index_origin: [0; 3],
            band: 3.0,
        }
    }

    /// A sparse level set of `dims` cells placed in Blender's default domain (2 m,
    /// centred at the origin, voxel centres half a voxel in from its faces).
    pub fn sparse(dims: [usize; 3]) -> Self {
        let b = Self::blender(dims);
        let vs = b.voxel_size;
        VdbWriteOptions {
            layout: VdbLayout::Sparse,
            grid: "surface".into(),
            translation: [0, 1, 2].map(|k| -0.5 * dims[k] as f64 * vs + 0.5 * vs),
            ..b
        }
    }
}

/// OpenVDB's compression flags.
const COMPRESS_ZIP: u32 = 0x1;
const COMPRESS_ACTIVE_MASK: u32 = 0x2;
const COMPRESS_BLOSC: u32 = 0x4;
/// Per-node value encodings ("metadata" bytes) used here.
const NO_MASK_OR_INACTIVE_VALS: u8 = 0;
const NO_MASK_AND_MINUS_BG: u8 = 1;
const MASK_AND_NO_INACTIVE_VALS: u8 = 3;
const NO_MASK_AND_ALL_VALS: u8 = 6;
/// The file format version written (OpenVDB's `OPENVDB_FILE_VERSION` since 6.0; Blender
/// 4.2's files carry it) and the library version recorded beside it (Blender 4.2's).
const FILE_VERSION: u32 = 224;
const LIBRARY_VERSION: (u32, u32) = (11, 0);

/// A leaf (8³ voxels): value mask and values, OpenVDB index order.
struct Leaf {
    mask: [u64; 8],
    values: Vec<f32>,
}

/// A tile or a child in an internal node's table.
enum Slot<C> {
    Tile { value: f32, active: bool },
    Child(C),
}

/// An internal node: 16³ slots of leaves (level 1) or 32³ slots of level-1 nodes (level 2).
struct Internal<C> {
    slots: Vec<Slot<C>>,
}

type Node4 = Internal<Leaf>;
type Node5 = Internal<Node4>;

/// The frame being written, in index space, and how its voxels are classified.
struct Source<'a> {
    dims: [usize; 3],
    data: &'a [f32],
    origin: [i32; 3],
    layout: VdbLayout,
    /// Cells → file units (1 for Blender, the voxel size for sparse).
    scale: f32,
    band: f32,
    background: f32,
}

impl Source<'_> {
    /// The value (in file units) and activity of index-space voxel `p`.
    fn voxel(&self, p: [i32; 3]) -> (f32, bool) {
        let local = [0, 1, 2].map(|k| p[k] as i64 - self.origin[k] as i64);
        let inside = (0..3).all(|k| local[k] >= 0 && local[k] < self.dims[k] as i64);
        let at = |l: [i64; 3]| {
            let c = [0, 1, 2].map(|k| l[k].clamp(0, self.dims[k] as i64 - 1) as usize);
            self.data[(c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]]
        };
        match self.layout {
            VdbLayout::Blender if inside => (at(local), true),
            VdbLayout::Blender => (self.background, false),
            VdbLayout::Sparse => {
                // Outside the frame the nearest cell's side continues (liquid touching a
                // domain wall stays liquid beyond it), so blocks there are uniform tiles.
                let v = at(local);
                if inside && v.abs() < self.band {
                    (v * self.scale, true)
                } else if v < 0.0 {
                    (-self.background, false)
                } else {
                    (self.background, false)
                }
            }
        }
    }

    fn leaf(&self, o: [i32; 3]) -> Slot<Leaf> {
        let mut mask = [0u64; 8];
        let mut values = vec![0.0f32; 512];
        for i in 0..512 {
            let p = [
                o[0] + (i >> 6) as i32,
                o[1] + ((i >> 3) & 7) as i32,
                o[2] + (i & 7) as i32,
            ];
            let (v, active) = self.voxel(p);
            values[i] = v;
            if active {
                mask[i / 64] |= 1 << (i % 64);
            }
        }
        let all_active = mask.iter().all(|&w| w == u64::MAX);
        let none_active = mask.iter().all(|&w| w == 0);
        let uniform = values.iter().all(|v| v.to_bits() == values[0].to_bits());
        match self.layout {
            // Blender's (pruned) trees hold uniform active blocks as tiles.
            VdbLayout::Blender if all_active && uniform => Slot::Tile {
                value: values[0],
                active: true,
            },
            VdbLayout::Blender if none_active => Slot::Tile {
                value: self.background,
                active: false,
            },
            // A block with no band voxel is inside or outside: a tile of ±background
            // (by majority, for data that jumps across the band without entering it).
            VdbLayout::Sparse if none_active => {
                let inside = values.iter().filter(|v| **v < 0.0).count();
                Slot::Tile {
                    value: if inside > 256 {
                        -self.background
                    } else {
                        self.background
                    },
                    active: false,
                }
            }
            _ => Slot::Child(Leaf { mask, values }),
        }
    }

    fn node4(&self, o: [i32; 3]) -> Slot<Node4> {
        let slots = self.children(o, 16, 8, |p| self.leaf(p));
        collapse(slots)
    }

    fn node5(&self, o: [i32; 3]) -> Slot<Node5> {
        let slots = self.children(o, 32, 128, |p| self.node4(p));
        collapse(slots)
    }

    /// The `n³` slots of a node at `o` whose children span `size` voxels, in index order;
    /// slots outside the frame (and its one-block margin) are background tiles.
    fn children<C>(
        &self,
        o: [i32; 3],
        n: i32,
        size: i32,
        mut make: impl FnMut([i32; 3]) -> Slot<C>,
    ) -> Vec<Slot<C>> {
        let mut slots = Vec::with_capacity((n * n * n) as usize);
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let p = [o[0] + i * size, o[1] + j * size, o[2] + k * size];
                    if self.overlaps(p, size) {
                        slots.push(make(p));
                    } else {
                        let (value, active) = self.voxel(p);
                        slots.push(Slot::Tile { value, active });
                    }
                }
            }
        }
        slots
    }

    /// Whether the block of `size` voxels at `p` touches the frame.
    fn overlaps(&self, p: [i32; 3], size: i32) -> bool {
        (0..3).all(|k| {
            let lo = self.origin[k] as i64;
            let hi = lo + self.dims[k] as i64;
            (p[k] as i64) < hi && p[k] as i64 + size as i64 > lo
        })
    }
}

/// A node whose slots are all one tile becomes that tile (OpenVDB's pruning).
fn collapse<C>(slots: Vec<Slot<C>>) -> Slot<Internal<C>> {
    let first = match &slots[0] {
        Slot::Tile { value, active } => Some((value.to_bits(), *active)),
        Slot::Child(_) => None,
    };
    if let Some((bits, active)) = first {
        let same = slots.iter().all(|s| match s {
            Slot::Tile { value, active: a } => value.to_bits() == bits && *a == active,
            Slot::Child(_) => false,
        });
        if same {
            return Slot::Tile {
                value: f32::from_bits(bits),
                active,
            };
        }
    }
    Slot::Child(Internal { slots })
}

/// Little-endian output with the helpers OpenVDB's writers use.
struct Out {
    buf: Vec<u8>,
    flags: u32,
    half: bool,
    background: f32,
}

impl Out {
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.buf.extend_from_slice(s.as_bytes());
    }
    fn mask(&mut self, words: &[u64]) {
        for w in words {
            self.buf.extend_from_slice(&w.to_le_bytes());
        }
    }
    fn vec3d(&mut self, v: [f64; 3]) {
        v.iter().for_each(|&x| self.f64(x));
    }
    fn vec3i(&mut self, v: [i32; 3]) {
        v.iter().for_each(|&x| self.i32(x));
    }

    /// One metadata entry: name, type name, byte size, value.
    fn meta(&mut self, name: &str, ty: &str, value: &[u8]) {
        self.str(name);
        self.str(ty);
        self.u32(value.len() as u32);
        self.buf.extend_from_slice(value);
    }

    /// A value array (OpenVDB's `writeData`, after the float → half conversion), with the
    /// stream's compression: a signed byte count then the bytes (negative: stored raw).
    fn values(&mut self, values: &[f32]) {
        let (bytes, typesize) = if self.half {
            let b: Vec<u8> = values
                .iter()
                .flat_map(|&v| half::f16::from_f32(v).to_le_bytes())
                .collect();
            (b, 2)
        } else {
            let b: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            (b, 4)
        };
        if self.flags & COMPRESS_BLOSC != 0 {
            let c = blosc_lz4(&bytes, typesize);
            self.i64(c.len() as i64);
            self.buf.extend_from_slice(&c);
        } else if self.flags & COMPRESS_ZIP != 0 {
            let c = zlib(&bytes);
            if c.len() < bytes.len() {
                self.i64(c.len() as i64);
                self.buf.extend_from_slice(&c);
            } else {
                self.i64(-(bytes.len() as i64));
                self.buf.extend_from_slice(&bytes);
            }
        } else {
            self.buf.extend_from_slice(&bytes);
        }
    }

    /// A node's values (OpenVDB's `writeCompressedValues`): the encoding byte, the mask
    /// selecting −/+background where needed, then the values written.
    fn node_values(&mut self, values: &[f32], mask: &[u64], leaf: bool) {
        // Internal nodes store every slot (their child slots hold 0): always a non-empty
        // array, which every reader agrees on (OpenVDB writes nothing for an empty half
        // array where vdb-rs expects a byte count).
        if !leaf || self.flags & COMPRESS_ACTIVE_MASK == 0 {
            self.u8(NO_MASK_AND_ALL_VALS);
            self.values(values);
            return;
        }
        let on = |i: usize| mask[i / 64] >> (i % 64) & 1 == 1;
        let (mut inside, mut outside) = (false, false);
        let mut select = vec![0u64; mask.len()];
        for (i, v) in values.iter().enumerate().filter(|(i, _)| !on(*i)) {
            if v.to_bits() == self.background.to_bits() {
                outside = true;
                select[i / 64] |= 1 << (i % 64);
            } else {
                inside = true;
            }
        }
        let code = match (inside, outside) {
            (true, true) => MASK_AND_NO_INACTIVE_VALS,
            (true, false) => NO_MASK_AND_MINUS_BG,
            _ => NO_MASK_OR_INACTIVE_VALS,
        };
        self.u8(code);
        if code == MASK_AND_NO_INACTIVE_VALS {
            self.mask(&select);
        }
        let active: Vec<f32> = (0..values.len())
            .filter(|&i| on(i))
            .map(|i| values[i])
            .collect();
        self.values(&active);
    }
}

/// zlib at its fastest level, for the large arrays of a whole cache frame.
pub(crate) fn zlib_fast(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write as _;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    // Writing into a Vec cannot fail.
    e.write_all(bytes).expect("zlib into memory");
    e.finish().expect("zlib into memory")
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write as _;
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    // Writing into a Vec cannot fail.
    e.write_all(bytes).expect("zlib into memory");
    e.finish().expect("zlib into memory")
}

/// One blosc (format version 2) chunk of LZ4-compressed, byte-shuffled data: what
/// OpenVDB's `bloscCompress` makes (typesize = value size, one block), written here
/// because blosc's C library is reachable only through `unsafe` calls. Chunks under
/// blosc's 128-byte minimum, or that do not shrink, are stored raw ("memcpyed"), as blosc
/// itself does.
pub(crate) fn blosc_lz4(src: &[u8], typesize: usize) -> Vec<u8> {
    const MIN_BUFFERSIZE: usize = 128;
    const HEADER: usize = 16;
    const LZ4: u8 = 1 << 5;
    const DOSHUFFLE: u8 = 0x1;
    const MEMCPYED: u8 = 0x2;
    let n = src.len();
    let header = |flags: u8, cbytes: usize| {
        let mut h = vec![2u8, 1, flags, typesize as u8];
        h.extend_from_slice(&(n as u32).to_le_bytes());
        h.extend_from_slice(&(n as u32).to_le_bytes()); // one block of all the bytes
        h.extend_from_slice(&(cbytes as u32).to_le_bytes());
        h
    };
    let raw = || {
        let mut out = header(MEMCPYED | LZ4, n + HEADER);
        out.extend_from_slice(src);
        out
    };
    if n < MIN_BUFFERSIZE {
        return raw();
    }
    // Byte shuffle: all first bytes, then all second bytes, ...
    let count = n / typesize;
    let mut shuffled = vec![0u8; n];
    for (i, v) in src.chunks_exact(typesize).enumerate() {
        for (j, &b) in v.iter().enumerate() {
            shuffled[j * count + i] = b;
        }
    }
    // blosc splits a block into one stream per byte of the type when each holds at least
    // MIN_BUFFERSIZE values (its decoder assumes this when the "don't split" bit is clear).
    let splits = if typesize <= 16 && count >= MIN_BUFFERSIZE {
        typesize
    } else {
        1
    };
    let mut body = Vec::with_capacity(n);
    body.extend_from_slice(&((HEADER + 4) as i32).to_le_bytes()); // the block's start
    for part in shuffled.chunks_exact(n / splits) {
        let c = lz4_flex::block::compress(part);
        if c.len() < part.len() {
            body.extend_from_slice(&(c.len() as i32).to_le_bytes());
            body.extend_from_slice(&c);
        } else {
            // A stream of the split's full size is read back as a plain copy.
            body.extend_from_slice(&(part.len() as i32).to_le_bytes());
            body.extend_from_slice(part);
        }
    }
    if HEADER + body.len() >= n + HEADER {
        return raw();
    }
    let mut out = header(DOSHUFFLE | LZ4, HEADER + body.len());
    out.extend_from_slice(&body);
    out
}

/// A 36-character UUID for the header, from the file's contents. OpenVDB writes a random
/// one per file (its readers only tell files apart by it); one from the contents tells
/// different files apart as well and makes the same frame the same bytes, whichever job
/// wrote it (`interpolate --output-frames`).
pub(crate) fn content_uuid(contents: &[u8]) -> String {
    use std::hash::Hasher;
    let mut hex = String::new();
    for i in 0..2u64 {
        // DefaultHasher::new() has fixed keys: the same contents give the same hash.
        let mut h = std::collections::hash_map::DefaultHasher::new();
        h.write_u64(i);
        h.write(contents);
        hex.push_str(&format!("{:016X}", h.finish()));
    }
    format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

/// Encodes one frame (`dims` cells, x fastest, values in cells, negative inside) as the
/// bytes of a `.vdb` file.
///
/// ```
/// use l0flow_core::io::vdb;
/// // A ball of radius 5 cells in a 16³ domain, written as Blender writes `phi`.
/// let n = 16;
/// let data: Vec<f32> = (0..n * n * n)
///     .map(|i| {
///         let (x, y, z) = ((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32);
///         ((x - 8.0).powi(2) + (y - 8.0).powi(2) + (z - 8.0).powi(2)).sqrt() - 5.0
///     })
///     .collect();
/// let bytes = vdb::encode([n, n, n], &data, &vdb::VdbWriteOptions::blender([n, n, n]))?;
/// let back = vdb::decode_bytes("ball.vdb".as_ref(), &bytes)?;
/// assert_eq!(back.data, data); // float: bit-exact
/// # Ok::<(), l0flow_core::Error>(())
/// ```
pub fn encode(dims: [usize; 3], data: &[f32], opts: &VdbWriteOptions) -> Result<Vec<u8>> {
    check_options(dims, data, opts)?;
    let sparse = opts.layout == VdbLayout::Sparse;
    let scale = if sparse { opts.voxel_size as f32 } else { 1.0 };
    // Blender's phi has background 0; a narrow band's is its half width, in its units.
    let background = if sparse { opts.band * scale } else { 0.0 };
    let background = if opts.half {
        half::f16::from_f32(background).to_f32()
    } else {
        background
    };
    let origin = if sparse { opts.index_origin } else { [0; 3] };
    let src = Source {
        dims,
        data,
        origin,
        layout: opts.layout,
        scale,
        band: opts.band,
        background,
    };
    // The root's children: the 4096³ blocks touching the frame, in (x, y, z) order.
    let key = |v: i32| v & !4095;
    let mut roots: Vec<([i32; 3], Slot<Node5>)> = Vec::new();
    let range = |k: usize| {
        let lo = key(origin[k]);
        let hi = key(origin[k] + dims[k] as i32 - 1);
        (lo..=hi).step_by(4096)
    };
    for x in range(0) {
        for y in range(1) {
            for z in range(2) {
                roots.push(([x, y, z], src.node5([x, y, z])));
            }
        }
    }
    let compression = match opts.compression {
        VdbCompression::Blosc => COMPRESS_BLOSC,
        VdbCompression::Zip => COMPRESS_ZIP,
        VdbCompression::None => 0,
    };
    // A narrow band stores only its active values (OpenVDB's default for level sets);
    // Blender's dense phi stores all of them, and says so.
    let flags = compression | if sparse { COMPRESS_ACTIVE_MASK } else { 0 };
    let mut out = Out {
        buf: Vec::new(),
        flags,
        half: opts.half,
        background,
    };

    // Header.
    out.buf.extend_from_slice(&0x5644_4220i64.to_le_bytes());
    out.u32(FILE_VERSION);
    out.u32(LIBRARY_VERSION.0);
    out.u32(LIBRARY_VERSION.1);
    out.u8(1); // grid offsets follow
               // The UUID is patched in once the rest is written (it is a hash of it).
    let uuid_at = out.buf.len();
    out.buf.extend_from_slice(&[b'0'; 36]);
    out.u32(0); // file metadata: none, as Blender
    out.u32(1); // one grid

    // Descriptor; its offsets are patched once the grid is written.
    out.str(&opts.grid);
    out.str(if opts.half {
        "Tree_float_5_4_3_HalfFloat"
    } else {
        "Tree_float_5_4_3"
    });
    out.str(""); // no instance parent
    let offsets_at = out.buf.len();
    out.buf.extend_from_slice(&[0u8; 24]);
    let grid_pos = out.buf.len();
    out.u32(flags);
    write_grid_meta(&mut out, dims, data, opts, &src, flags);
    write_transform(&mut out, opts);

    // Topology.
    out.i32(1); // buffer count
    out.f32(background);
    let tiles: Vec<_> = roots
        .iter()
        .filter_map(|(p, s)| match s {
            // Background tiles are implied by the background.
            Slot::Tile { value, active } if *active || value.to_bits() != background.to_bits() => {
                Some((*p, *value, *active))
            }
            _ => None,
        })
        .collect();
    let children: Vec<_> = roots
        .iter()
        .filter_map(|(p, s)| match s {
            Slot::Child(c) => Some((*p, c)),
            Slot::Tile { .. } => None,
        })
        .collect();
    out.u32(tiles.len() as u32);
    out.u32(children.len() as u32);
    for (p, value, active) in &tiles {
        out.vec3i(*p);
        out.f32(*value);
        out.u8(*active as u8);
    }
    let mut leaves: Vec<&Leaf> = Vec::new();
    for (p, n5) in &children {
        out.vec3i(*p);
        write_internal(&mut out, n5, 32768);
        for s in &n5.slots {
            if let Slot::Child(n4) = s {
                write_internal(&mut out, n4, 4096);
                for s in &n4.slots {
                    if let Slot::Child(leaf) = s {
                        out.mask(&leaf.mask);
                        leaves.push(leaf);
                    }
                }
            }
        }
    }
    // Buffers.
    let block_pos = out.buf.len();
    for leaf in leaves {
        out.mask(&leaf.mask);
        out.node_values(&leaf.values, &leaf.mask, true);
    }
    let end_pos = out.buf.len();
    for (i, v) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
        out.buf[offsets_at + 8 * i..offsets_at + 8 * i + 8]
            .copy_from_slice(&(v as i64).to_le_bytes());
    }
    let id = content_uuid(&out.buf[uuid_at + 36..]);
    out.buf[uuid_at..uuid_at + 36].copy_from_slice(id.as_bytes());
    Ok(out.buf)
}

fn check_options(dims: [usize; 3], data: &[f32], opts: &VdbWriteOptions) -> Result<()> {
    let bad = |m: String| Err(Error::invalid(format!("OpenVDB output: {m}")));
    if dims.iter().product::<usize>() != data.len() || dims.contains(&0) {
        return bad(format!(
            "{} values for a {}x{}x{} frame",
            data.len(),
            dims[0],
            dims[1],
            dims[2]
        ));
    }
    if dims.iter().any(|&n| n > 1 << 20) {
        return bad(format!(
            "{dims:?} cells is more than a .vdb frame holds here"
        ));
    }
    if !(opts.voxel_size.is_finite() && opts.voxel_size > 0.0) {
        return bad(format!("voxel size {} is not positive", opts.voxel_size));
    }
    if opts.translation.iter().any(|t| !t.is_finite()) {
        return bad(format!("origin {:?} is not finite", opts.translation));
    }
    if !(opts.band.is_finite() && opts.band > 0.0) {
        return bad(format!("band width {} is not positive", opts.band));
    }
    if opts.grid.is_empty() || opts.grid.len() > 256 {
        return bad(format!("grid name {:?} (1 to 256 characters)", opts.grid));
    }
    let reach = |k: usize| opts.index_origin[k] as i64 + dims[k] as i64;
    if (0..3).any(|k| reach(k) > i32::MAX as i64 - 4096 || opts.index_origin[k] < i32::MIN + 4096) {
        return bad(format!(
            "index origin {:?} is out of range",
            opts.index_origin
        ));
    }
    if let Some(v) = data.iter().find(|v| !v.is_finite()) {
        return bad(format!("value {v} is not finite"));
    }
    Ok(())
}

/// The grid's metadata, sorted by name: OpenVDB's own (class, name, half, the file
/// statistics) and, for Blender's layout, Blender's domain resolution and voxel size.
fn write_grid_meta(
    out: &mut Out,
    dims: [usize; 3],
    data: &[f32],
    opts: &VdbWriteOptions,
    src: &Source,
    flags: u32,
) {
    let blender = opts.layout == VdbLayout::Blender;
    // Active voxels: all of Blender's; the band's otherwise.
    let (count, bbox) = if blender {
        let hi = [0, 1, 2].map(|k| dims[k] as i32 - 1);
        (data.len() as i64, Some(([0; 3], hi)))
    } else {
        let mut lo = [i32::MAX; 3];
        let mut hi = [i32::MIN; 3];
        let mut count = 0i64;
        for (i, v) in data.iter().enumerate() {
            if v.abs() < src.band {
                let c = [
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                ];
                for k in 0..3 {
                    let p = src.origin[k] + c[k] as i32;
                    lo[k] = lo[k].min(p);
                    hi[k] = hi[k].max(p);
                }
                count += 1;
            }
        }
        (count, (count > 0).then_some((lo, hi)))
    };
    let vec3i = |v: [i32; 3]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let compression = {
        let mut parts = Vec::new();
        if flags & COMPRESS_ZIP != 0 {
            parts.push("zip");
        }
        if flags & COMPRESS_BLOSC != 0 {
            parts.push("blosc");
        }
        if flags & COMPRESS_ACTIVE_MASK != 0 {
            parts.push("active values");
        }
        if parts.is_empty() {
            "none".to_string()
        } else {
            parts.join(" + ")
        }
    };
    let mut entries: Vec<(&str, &str, Vec<u8>)> = vec![
        ("class", "string", b"level set".to_vec()),
        ("file_compression", "string", compression.into_bytes()),
        ("file_voxel_count", "int64", count.to_le_bytes().to_vec()),
        ("is_saved_as_half_float", "bool", vec![opts.half as u8]),
        ("name", "string", opts.grid.as_bytes().to_vec()),
    ];
    if let Some((lo, hi)) = bbox {
        entries.push(("file_bbox_min", "vec3i", vec3i(lo)));
        entries.push(("file_bbox_max", "vec3i", vec3i(hi)));
    }
    if blender {
        let d = dims.map(|n| n as i32);
        entries.push(("file_base_resolution", "vec3i", vec3i(d)));
        let vs = (opts.voxel_size as f32).to_le_bytes().to_vec();
        entries.push(("file_voxel_size", "float", vs));
    } else {
        entries.push(("creator", "string", b"l0flow".to_vec()));
    }
    entries.sort_by(|a, b| a.0.cmp(b.0));
    out.u32(entries.len() as u32);
    for (name, ty, value) in entries {
        out.meta(name, ty, &value);
    }
}

/// The index → world map: a uniform scale, with a translation when there is one (Blender
/// writes a pure scale).
fn write_transform(out: &mut Out, opts: &VdbWriteOptions) {
    let s = opts.voxel_size;
    let has_translation = opts.translation.iter().any(|&t| t != 0.0);
    out.str(if has_translation {
        "UniformScaleTranslateMap"
    } else {
        "UniformScaleMap"
    });
    if has_translation {
        out.vec3d(opts.translation);
    }
    // Scale, voxel size, inverse scale, inverse squared scale, half inverse scale.
    for v in [s, s, 1.0 / s, 1.0 / (s * s), 0.5 / s] {
        out.vec3d([v; 3]);
    }
}

/// An internal node's topology record: child mask, value mask, its `n` slot values.
fn write_internal<C>(out: &mut Out, node: &Internal<C>, n: usize) {
    let words = n / 64;
    let mut child = vec![0u64; words];
    let mut active = vec![0u64; words];
    let mut values = vec![0.0f32; n];
    for (i, s) in node.slots.iter().enumerate() {
        match s {
            Slot::Child(_) => child[i / 64] |= 1 << (i % 64),
            Slot::Tile { value, active: a } => {
                values[i] = *value;
                if *a {
                    active[i / 64] |= 1 << (i % 64);
                }
            }
        }
    }
    out.mask(&child);
    out.mask(&active);
    out.node_values(&values, &active, false);
}

/// Writes one frame as a `.vdb` file at `path`, atomically (see [`encode`]).
pub fn write(path: &Path, dims: [usize; 3], data: &[f32], opts: &VdbWriteOptions) -> Result<()> {
    let bytes = encode(dims, data, opts).map_err(|e| match e {
        Error::Invalid(m) => Error::file(path, m),
        e => e,
    })?;
    super::atomic::write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inactive_regions_take_the_sign_of_their_band() {
        // A 1D-ish shell: inside region bounded by negative values, outside by positive.
        let dims = [7, 1, 1];
        let n = f32::NAN;
        let mut d = vec![n, 0.5, -0.5, n, -0.5, 0.5, n];
        fill_inactive(&mut d, dims, 3.0);
        assert_eq!(d, vec![3.0, 0.5, -0.5, -3.0, -0.5, 0.5, 3.0]);
    }

    /// A ball of `radius` cells centred in a `dims` domain, clamped to [-7, 5] like
    /// mantaflow's phi (so whole blocks are constant).
    fn ball(dims: [usize; 3], radius: f32) -> Vec<f32> {
        let c = dims.map(|n| n as f32 / 2.0 - 0.3);
        (0..dims[0] * dims[1] * dims[2])
            .map(|i| {
                let p = [
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                ];
                let d: f32 = (0..3).map(|k| (p[k] as f32 - c[k]).powi(2)).sum();
                (d.sqrt() - radius).clamp(-7.0, 5.0)
            })
            .collect()
    }

    fn bits(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn blender_layout_round_trips_bit_exact_with_each_compression() {
        // Not a multiple of 8 on any axis: edge leaves are partly outside the domain.
        let dims = [21, 18, 27];
        let data = ball(dims, 6.5);
        for compression in [
            VdbCompression::Blosc,
            VdbCompression::Zip,
            VdbCompression::None,
        ] {
            let opts = VdbWriteOptions {
                compression,
                ..VdbWriteOptions::blender(dims)
            };
            let bytes = encode(dims, &data, &opts).unwrap();
            let back = decode_bytes(Path::new("t.vdb"), &bytes).unwrap();
            assert_eq!(back.dims, dims, "{compression:?}");
            assert_eq!(back.origin, [0; 3]);
            assert!(back.mantaflow && !back.half);
            assert_eq!(back.grid, "phi");
            assert_eq!(back.voxel_size, 2.0 / 27.0);
            assert_eq!(back.translation, [0.0; 3]);
            assert_eq!(bits(&back.data), bits(&data), "{compression:?}");
        }
    }

    #[test]
    fn incompressible_values_are_stored_raw_and_read_back() {
        // Noise: blosc and zlib cannot shrink it, so the chunks go out uncompressed.
        let dims = [16, 16, 16];
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let data: Vec<f32> = (0..4096)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                f32::from_bits((s >> 41) as u32 | 0x3f80_0000) - 1.5
            })
            .collect();
        for compression in [VdbCompression::Blosc, VdbCompression::Zip] {
            let opts = VdbWriteOptions {
                compression,
                ..VdbWriteOptions::blender(dims)
            };
            let back = decode_bytes(Path::new("n.vdb"), &encode(dims, &data, &opts).unwrap());
            assert_eq!(bits(&back.unwrap().data), bits(&data), "{compression:?}");
        }
    }

    #[test]
    fn half_floats_round_to_the_nearest_half() {
        let dims = [24, 16, 16];
        let data: Vec<f32> = ball(dims, 5.0).iter().map(|v| v * 1.0137).collect();
        for compression in [VdbCompression::Blosc, VdbCompression::Zip] {
            let opts = VdbWriteOptions {
                half: true,
                compression,
                ..VdbWriteOptions::blender(dims)
            };
            let back =
                decode_bytes(Path::new("h.vdb"), &encode(dims, &data, &opts).unwrap()).unwrap();
            assert!(back.half);
            for (b, v) in back.data.iter().zip(&data) {
                assert_eq!(*b, half::f16::from_f32(*v).to_f32());
                // Half precision: 11 significant bits.
                assert!(
                    (b - v).abs() <= v.abs() * 2f32.powi(-11) + 1e-7,
                    "{v} -> {b}"
                );
            }
        }
    }

    #[test]
    fn sparse_layout_keeps_the_band_exactly_and_the_sign_outside_it() {
        let dims = [40, 36, 44];
        let data = ball(dims, 12.0);
        let opts = VdbWriteOptions {
            // A power of two: cells -> world -> cells is exact.
            voxel_size: 0.25,
            translation: [1.5, -2.0, 0.125],
            index_origin: [-13, 5, 4090], // the z range crosses a root block
            ..VdbWriteOptions::sparse(dims)
        };
        for compression in [VdbCompression::Blosc, VdbCompression::Zip] {
            for half in [false, true] {
                let o = VdbWriteOptions {
                    compression,
                    half,
                    ..opts.clone()
                };
                let back =
                    decode_bytes(Path::new("s.vdb"), &encode(dims, &data, &o).unwrap()).unwrap();
                assert!(!back.mantaflow);
                assert_eq!(back.grid, "surface");
                assert_eq!(back.voxel_size, 0.25);
                assert_eq!(back.translation, [1.5, -2.0, 0.125]);
                // The reader's box is that of the band.
                let mut active = 0;
                for z in 0..back.dims[2] {
                    for y in 0..back.dims[1] {
                        for x in 0..back.dims[0] {
                            let p = [x, y, z]
                                .map(|c| c as i32)
                                .iter()
                                .zip(back.origin.iter().zip(&o.index_origin))
                                .map(|(c, (b, i))| (c + b - i) as usize)
                                .collect::<Vec<_>>();
                            let want = data[(p[2] * dims[1] + p[1]) * dims[0] + p[0]];
                            let got = back.data[(z * back.dims[1] + y) * back.dims[0] + x];
                            if want.abs() < o.band {
                                active += 1;
                                let want = if half {
                                    half::f16::from_f32(want * 0.25).to_f32() * 4.0
                                } else {
                                    want
                                };
                                assert_eq!(got.to_bits(), want.to_bits(), "{p:?}");
                            } else {
                                assert_eq!(got < 0.0, want < 0.0, "sign at {p:?}");
                            }
                        }
                    }
                }
                let band = data.iter().filter(|v| v.abs() < o.band).count();
                assert_eq!(active, band);
            }
        }
    }

    #[test]
    fn bad_options_and_unwritable_paths_fail_cleanly() {
        let dims = [8, 8, 8];
        let data = ball(dims, 3.0);
        let base = VdbWriteOptions::blender(dims);
        let bad = [
            VdbWriteOptions {
                voxel_size: 0.0,
                ..base.clone()
            },
            VdbWriteOptions {
                band: f32::NAN,
                ..base.clone()
            },
            VdbWriteOptions {
                grid: String::new(),
                ..base.clone()
            },
        ];
        for o in &bad {
            assert!(encode(dims, &data, o).is_err(), "{o:?}");
        }
        assert!(encode([8, 8, 7], &data, &base).is_err());
        let mut nan = data.clone();
        nan[5] = f32::NAN;
        assert!(encode(dims, &nan, &base).is_err());
        let dir = std::env::temp_dir().join(format!("l0flow-vdb-{}", std::process::id()));
        let missing = dir.join("no/such/folder/fluid_data_0001.vdb");
        let e = write(&missing, dims, &data, &base).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("fluid_data_0001.vdb");
        let e = write(&p, dims, &nan, &base).unwrap_err().to_string();
        assert!(
            e.contains("fluid_data_0001.vdb") && e.contains("not finite"),
            "{e}"
        );
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            0,
            "no partial file"
        );
        write(&p, dims, &data, &base).unwrap();
        assert_eq!(bits(&read(&p).unwrap().data), bits(&data));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
