//! mantaflow `.uni` grid files: bytes ⇄ one 3D frame.
//!
//! Layout (mantaflow's own): a gzip stream holding a 4-byte magic
//! (`MNT3`, or the older `MNT2`), a 288-byte header — dimX, dimY, dimZ, gridType,
//! elementType, bytesPerElement (int32 each), a 252-byte info string (256 for `MNT2`),
//! dimT (int32, `MNT3` only) and a uint64 timestamp — then dimX·dimY·dimZ little-endian
//! values, x fastest, z up (z is our z axis). The data always starts at byte 292.

use std::io::{Read, Write};
use std::path::Path;

use flate2::read::GzDecoder;

use crate::error::{Error, Result};

/// Bytes before the data, for both `MNT3` and `MNT2`.
pub const HEADER_SIZE: usize = 292;
/// mantaflow's gridType bits.
pub const GRID_REAL: i32 = 1;
/// mantaflow's gridType bit for level sets.
pub const GRID_LEVELSET: i32 = 16;
/// Largest axis we accept: a guard against absurd headers before allocating.
pub const MAX_AXIS: usize = 8192;

/// The parsed header of a `.uni` grid.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct UniHeader {
    /// The format tag: `MNT3`, or the older `MNT2`.
    pub magic: String,
    /// Cells along x.
    pub dim_x: usize,
    /// Cells along y.
    pub dim_y: usize,
    /// Cells along z (up).
    pub dim_z: usize,
    /// mantaflow's gridType bit flags (17 = Real | Levelset for `phi`).
    pub grid_type: i32,
    /// 0 int32, 1 float32, 2 vec3 of float32; only 1 is accepted.
    pub element_type: i32,
    /// Bytes per value; 4 for the float32 grids accepted.
    pub bytes_per_element: i32,
    /// The build string before its NUL (the bytes after it are stack garbage).
    pub info: String,
    /// Frames of a 4D grid; 0 for the 3D grids accepted (and for `MNT2`, which lacks it).
    pub dim_t: i32,
    /// When mantaflow wrote the file, in milliseconds since the Unix epoch.
    pub timestamp_ms: u64,
}

impl UniHeader {
    /// Names of the gridType bits that are set.
    pub fn grid_type_names(&self) -> Vec<&'static str> {
        [
            (1, "Real"),
            (2, "Int"),
            (4, "Vec3"),
            (8, "MAC"),
            (16, "Levelset"),
            (32, "Flags"),
        ]
        .iter()
        .filter(|(b, _)| self.grid_type & b != 0)
        .map(|&(_, n)| n)
        .collect()
    }
}

/// One frame read from a `.uni` file: x fastest, then y, then z.
#[derive(Clone, Debug)]
pub struct UniGrid {
    /// The parsed header.
    pub header: UniHeader,
    /// `dim_x·dim_y·dim_z` values (for a level set: ψ in cells).
    pub data: Vec<f32>,
}

fn le_i32(b: &[u8], off: usize) -> i32 {
    i32::from_le_bytes(b[off..off + 4].try_into().unwrap())
}

/// Parses the header of a decompressed `.uni` buffer, checking it against the payload.
pub fn parse(path: &Path, buf: &[u8]) -> Result<UniGrid> {
    let bad = |p: String| Error::file(path, p);
    if buf.len() < 4 {
        return Err(bad("empty or truncated file (no mantaflow header)".into()));
    }
    let magic = &buf[..4];
    let (info_len, has_dim_t) = match magic {
        b"MNT3" => (252, true),
        b"MNT2" => (256, false),
        b"M4T3" | b"M4T2" => {
            return Err(bad(
                "4D mantaflow grid (M4T*): store one 3D frame per file".into()
            ))
        }
        b"PB02" => return Err(bad("a mantaflow particle file (PB02), not a grid".into())),
        _ => {
            return Err(bad(format!(
                "not a mantaflow .uni grid (magic {:?}, expected \"MNT3\" or \"MNT2\")",
                String::from_utf8_lossy(magic)
            )))
        }
    };
    if buf.len() < HEADER_SIZE {
        return Err(bad(format!(
            "truncated header: {} bytes, a .uni header is {HEADER_SIZE}",
            buf.len()
        )));
    }
    let dims = [le_i32(buf, 4), le_i32(buf, 8), le_i32(buf, 12)];
    let (grid_type, element_type, bpe) = (le_i32(buf, 16), le_i32(buf, 20), le_i32(buf, 24));
    let info_raw = &buf[28..28 + info_len];
    let info_end = info_raw.iter().position(|&b| b == 0).unwrap_or(info_len);
    let info = String::from_utf8_lossy(&info_raw[..info_end]).into_owned();
    let dim_t = if has_dim_t { le_i32(buf, 280) } else { 0 };
    let timestamp_ms = u64::from_le_bytes(buf[284..292].try_into().unwrap());
    if dims.iter().any(|&d| d <= 0 || d as usize > MAX_AXIS) {
        return Err(bad(format!(
            "header dimensions {}x{}x{} are not valid (each must be 1..={MAX_AXIS})",
            dims[0], dims[1], dims[2]
        )));
    }
    if dim_t != 0 {
        return Err(bad(format!(
            "header has dimT = {dim_t}: 4D .uni grids are not supported"
        )));
    }
    match (element_type, bpe) {
        (1, 4) => {}
        (0, _) => {
            return Err(bad(
                "grid holds int32 values (flags?), not a float level set".into(),
            ))
        }
        (2, _) => {
            return Err(bad(
                "grid holds vec3 values (velocity?), not a float level set".into(),
            ))
        }
        _ => {
            return Err(bad(format!(
            "unsupported element type {element_type} with {bpe} bytes per element (need float32)"
        )))
        }
    }
    let header = UniHeader {
        magic: String::from_utf8_lossy(magic).into_owned(),
        dim_x: dims[0] as usize,
        dim_y: dims[1] as usize,
        dim_z: dims[2] as usize,
        grid_type,
        element_type,
        bytes_per_element: bpe,
        info,
        dim_t,
        timestamp_ms,
    };
    let n = header.dim_x * header.dim_y * header.dim_z;
    let expect = HEADER_SIZE + 4 * n;
    if buf.len() != expect {
        return Err(bad(format!(
            "payload is {} bytes but the header ({}x{}x{} float32) needs {}{}",
            buf.len() - HEADER_SIZE,
            header.dim_x,
            header.dim_y,
            header.dim_z,
            4 * n,
            if buf.len() < expect {
                " (truncated)"
            } else {
                ""
            }
        )));
    }
    let data = buf[HEADER_SIZE..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    Ok(UniGrid { header, data })
}

/// Reads one `.uni` file (gzip, or uncompressed as mantaflow's gzopen also accepts).
pub fn read(path: &Path) -> Result<UniGrid> {
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode(path, &raw)
}

/// Decodes the bytes of a `.uni` file (gzip or plain); `path` only names it in errors.
/// Any byte string gives a grid or an error, never a panic (fuzzed: `fuzz/`).
pub fn decode(path: &Path, raw: &[u8]) -> Result<UniGrid> {
    parse(path, &inflate(path, raw)?)
}

/// The decompressed bytes of a mantaflow file (gzip, or plain as mantaflow's gzopen also
/// accepts), at most [`MAX_DECODED`] of them; `path` only names it in errors.
pub fn inflate<'a>(path: &Path, raw: &'a [u8]) -> Result<std::borrow::Cow<'a, [u8]>> {
    if !raw.starts_with(&[0x1f, 0x8b]) {
        return Ok(std::borrow::Cow::Borrowed(raw));
    }
    let mut out = Vec::with_capacity(HEADER_SIZE + 4 * 64 * 64 * 64);
    // Guard the decompressed size so a gzip bomb cannot exhaust memory: no valid grid is
    // larger than MAX_DECODED bytes, and real ones are far smaller.
    let mut decoder = GzDecoder::new(raw).take(MAX_DECODED + 1);
    decoder
        .read_to_end(&mut out)
        .map_err(|e| Error::file(path, format!("corrupt or truncated gzip stream ({e})")))?;
    if out.len() as u64 > MAX_DECODED {
        return Err(Error::file(
            path,
            format!(
                "gzip stream expands past {} GiB: not a level-set frame",
                MAX_DECODED >> 30
            ),
        ));
    }
    Ok(std::borrow::Cow::Owned(out))
}

/// The largest decompressed `.uni` accepted (a 1024³ float frame and its header).
pub const MAX_DECODED: u64 = (HEADER_SIZE + 4 * 1024 * 1024 * 1024) as u64;

/// Encodes one frame as a `.uni` file: `MNT3`, gridType Real|Levelset, float32, gzip.
/// The header fields are the ones mantaflow's `readGridUni` checks, so mantaflow and
/// Blender read the file back.
pub fn encode(dims_xyz: [usize; 3], data: &[f32]) -> Result<Vec<u8>> {
    let n = dims_xyz.iter().product::<usize>();
    if data.len() != n {
        return Err(Error::invalid(format!(
            "uni frame needs {n} values, got {}",
            data.len()
        )));
    }
    let mut raw = Vec::with_capacity(HEADER_SIZE + 4 * n);
    raw.extend_from_slice(b"MNT3");
    for d in dims_xyz {
        raw.extend_from_slice(&(d as i32).to_le_bytes());
    }
    raw.extend_from_slice(&(GRID_REAL | GRID_LEVELSET).to_le_bytes());
    raw.extend_from_slice(&1i32.to_le_bytes());
    raw.extend_from_slice(&4i32.to_le_bytes());
    raw.extend_from_slice(&info_field(252));
    raw.extend_from_slice(&0i32.to_le_bytes());
    raw.extend_from_slice(&timestamp_ms().to_le_bytes());
    for v in data {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    Ok(gzip(&raw))
}

/// The header's info string: which program wrote the file, NUL-padded to `len` bytes.
pub(crate) fn info_field(len: usize) -> Vec<u8> {
    let mut info = vec![0u8; len];
    let s = format!(
        "l0flow {} (mantaflow uni v4 writer)",
        env!("CARGO_PKG_VERSION")
    );
    info[..s.len()].copy_from_slice(s.as_bytes());
    info
}

/// The write time, as mantaflow records it; SOURCE_DATE_EPOCH (seconds, the
/// reproducible-builds convention) fixes it, so that jobs writing runs of frames
/// (`interpolate --output-frames`) give the bytes of a whole run.
pub(crate) fn timestamp_ms() -> u64 {
    std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok())
        .map(|s| s.saturating_mul(1000))
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis() as u64)
                .unwrap_or(0)
        })
}

/// gzip at the fast level, as mantaflow writes its files.
pub(crate) fn gzip(raw: &[u8]) -> Vec<u8> {
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    enc.write_all(raw).expect("writing to memory");
    enc.finish().expect("writing to memory")
}

/// Writes one frame to `path` atomically (temporary name, then rename).
pub fn write(path: &Path, dims_xyz: [usize; 3], data: &[f32]) -> Result<()> {
    let bytes = encode(dims_xyz, data)?;
    super::atomic::write_bytes(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_parse_roundtrip() {
        let data: Vec<f32> = (0..3 * 4 * 5).map(|i| i as f32 * 0.5 - 7.0).collect();
        let bytes = encode([3, 4, 5], &data).unwrap();
        let mut raw = Vec::new();
        GzDecoder::new(&bytes[..]).read_to_end(&mut raw).unwrap();
        assert_eq!(raw.len(), HEADER_SIZE + 4 * 60);
        let g = parse(Path::new("mem"), &raw).unwrap();
        assert_eq!((g.header.dim_x, g.header.dim_y, g.header.dim_z), (3, 4, 5));
        assert_eq!(g.header.grid_type, 17);
        assert_eq!(g.data, data);
    }

    #[test]
    fn rejects_bad_headers() {
        let data = vec![0.0f32; 8];
        let bytes = encode([2, 2, 2], &data).unwrap();
        let mut raw = Vec::new();
        GzDecoder::new(&bytes[..]).read_to_end(&mut raw).unwrap();
        let p = Path::new("x.uni");
        let mut m = raw.clone();
        m[..4].copy_from_slice(b"ABCD");
        assert!(parse(p, &m).unwrap_err().to_string().contains("magic"));
        let t = &raw[..raw.len() - 3];
        assert!(parse(p, t).unwrap_err().to_string().contains("truncated"));
        let mut d = raw.clone();
        d[4..8].copy_from_slice(&(-5i32).to_le_bytes());
        assert!(parse(p, &d).unwrap_err().to_string().contains("dimensions"));
        let mut e = raw.clone();
        e[20..24].copy_from_slice(&0i32.to_le_bytes());
        assert!(parse(p, &e).unwrap_err().to_string().contains("int32"));
        assert!(parse(p, &raw[..100])
            .unwrap_err()
            .to_string()
            .contains("truncated header"));
    }
}
