//! NumPy `.npy` / `.npz` files: arrays ⇄ fields, through `ndarray-npy`.
//!
//! - An animation is a float32 (or float64, converted) 4D array of shape `(T, Z, Y, X)`,
//!   in a `.npy`, or in a `.npz` under the name `phi` (or its only array).
//! - A deformation (flow file) is a `.npz` holding `u`: float32, shape `(4, T, Z, Y, X)`,
//!   components (x, y, z, t), backward convention `W(A,u)(p) = A(p − u(p))`.

use std::io::Cursor;
use std::path::Path;

use ndarray::{Array4, Dimension};
use ndarray_npy::{NpzWriter, ReadNpyError, ReadNpyExt, ViewNpyExt, WriteNpyExt};

use crate::error::{Error, Result};
use crate::field::{Dims, Field4, VecField4};

fn read_f32_array<D: Dimension>(
    bytes: &[u8],
) -> std::result::Result<ndarray::Array<f32, D>, ReadNpyError> {
    match ndarray::Array::<f32, D>::read_npy(Cursor::new(bytes)) {
        Err(ReadNpyError::WrongDescriptor(_)) => {
            ndarray::Array::<f64, D>::read_npy(Cursor::new(bytes)).map(|a| a.mapv(|v| v as f32))
        }
        r => r,
    }
}

fn npy_problem(e: ReadNpyError, want: &str) -> String {
    match e {
        ReadNpyError::WrongNdim(exp, got) => {
            format!(
                "array has {got} dimensions, expected {} ({want})",
                exp.unwrap_or(0)
            )
        }
        ReadNpyError::WrongDescriptor(d) => {
            format!("array type {d} is not float32 or float64 ({want})")
        }
        ReadNpyError::Io(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            "file is truncated".into()
        }
        e => format!("not a valid .npy array: {e}"),
    }
}

/// Reads the bytes of array `name` from a `.npz`, or its only array when `name` is absent
/// and the archive holds exactly one.
fn npz_member(path: &Path, archive: &[u8], preferred: &[&str]) -> Result<(String, Vec<u8>)> {
    let mut zip = zip::ZipArchive::new(Cursor::new(archive))
        .map_err(|e| Error::file(path, format!("not a valid .npz archive: {e}")))?;
    let names: Vec<String> = zip.file_names().map(str::to_string).collect();
    let strip = |n: &str| n.strip_suffix(".npy").unwrap_or(n).to_string();
    let chosen = preferred
        .iter()
        .find_map(|p| names.iter().find(|n| strip(n) == *p))
        .or_else(|| {
            if names.len() == 1 {
                names.first()
            } else {
                None
            }
        })
        .cloned()
        .ok_or_else(|| {
            Error::file(
                path,
                format!(
                    "no array named {} in the archive (it holds: {})",
                    preferred.join(" or "),
                    names
                        .iter()
                        .map(|n| strip(n))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })?;
    let mut member = zip
        .by_name(&chosen)
        .map_err(|e| Error::file(path, format!("corrupt .npz member {chosen}: {e}")))?;
    // A member's declared size is not trusted (a small deflate stream can expand without
    // bound): read its .npy header first, then at most the data that header declares.
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut std::io::Read::take(&mut member, 64 * 1024), &mut bytes)
        .map_err(|e| Error::file(path, format!("corrupt .npz member {chosen}: {e}")))?;
    let limit = match npy_header(&bytes) {
        Some((header, data_len)) => {
            let start = (bytes.len() - data_len) as u64;
            declared_data_bytes(&header)
                .map_or(MAX_MEMBER, |d| d.saturating_add(start).min(MAX_MEMBER))
        }
        None => MAX_MEMBER,
    };
    let already = bytes.len() as u64;
    // One allocation for the data (growing by doubling copied a 268 MB flow nine times).
    // Only address space: a lying size that cannot be had is skipped, not an abort, and
    // what is never read is never touched.
    let want = limit.min(member.size()).saturating_sub(already);
    let _ = bytes.try_reserve_exact(usize::try_from(want).unwrap_or(0));
    std::io::Read::read_to_end(
        &mut std::io::Read::take(&mut member, (limit + 1).saturating_sub(already)),
        &mut bytes,
    )
    .map_err(|e| Error::file(path, format!("corrupt .npz member {chosen}: {e}")))?;
    if bytes.len() as u64 > MAX_MEMBER {
        return Err(Error::file(
            path,
            format!(".npz member {chosen} expands past {} GiB", MAX_MEMBER >> 30),
        ));
    }
    Ok((strip(&chosen), bytes))
}

/// The largest `.npz` member accepted (16 GiB: far past anything that fits a solve).
pub const MAX_MEMBER: u64 = 16 << 30;

/// A zip archive (`.npz`) starts with a local file header (or, empty, an end record).
fn is_zip(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06")
}

/// The `.npy` bytes of the array to read: the file itself, or its member `names` when it
/// is an `.npz` (recognised by content, so a misnamed file still reads).
fn npy_bytes<'a>(
    path: &Path,
    bytes: &'a [u8],
    names: &[&str],
) -> Result<std::borrow::Cow<'a, [u8]>> {
    if is_zip(bytes) {
        Ok(npz_member(path, bytes, names)?.1.into())
    } else {
        Ok(bytes.into())
    }
}

/// Checks that the data an `.npy` header declares is present before `ndarray-npy`
/// allocates it: that crate sizes its buffer from the header's shape, so a 100-byte file
/// claiming a (10⁶)⁴ array would abort the process instead of failing. Anything this
/// does not recognise is left to `ndarray-npy`'s own, complete, parser.
///
/// It also refuses headers no NumPy writes — longer than NumPy's own 10 000-byte limit, or
/// nested deeper than a dict holding a tuple — because the Python-literal parser behind
/// `ndarray-npy` backtracks exponentially on nesting: the fuzzer found a 138-byte header
/// that took 35 s (`fuzz/regressions/npy_field/slow_nested_header.npy`).
fn check_npy_size(path: &Path, bytes: &[u8]) -> Result<()> {
    let Some((header, data_len)) = npy_header(bytes) else {
        return Ok(());
    };
    if header.len() > MAX_NPY_HEADER {
        return Err(Error::file(
            path,
            format!(
                "array header is {} bytes (NumPy writes at most {MAX_NPY_HEADER}): not an .npy",
                header.len()
            ),
        ));
    }
    let mut depth = 0usize;
    for c in header.chars() {
        match c {
            '(' | '[' | '{' => {
                depth += 1;
                if depth > 3 {
                    return Err(Error::file(
                        path,
                        "array header is nested deeper than an .npy header can be (corrupt?)",
                    ));
                }
            }
            ')' | ']' | '}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    let Some(need) = declared_data_bytes(&header) else {
        return Ok(());
    };
    if need > data_len as u64 {
        return Err(Error::file(
            path,
            format!(
                "array header declares {need} bytes of data but the file holds {data_len} (truncated?)"
            ),
        ));
    }
    Ok(())
}

/// The data bytes an `.npy` header's shape declares (at the widest element we read,
/// float64, unless it says float32), if its shape can be read.
fn declared_data_bytes(header: &str) -> Option<u64> {
    let at = header
        .find("'shape'")
        .or_else(|| header.find("\"shape\""))?;
    let rest = &header[at..];
    let (open, close) = (rest.find('(')?, rest.find(')')?);
    if close < open {
        return None;
    }
    let mut cells: u64 = 1;
    for part in rest[open + 1..close].split(',').map(str::trim) {
        if part.is_empty() {
            continue;
        }
        cells = cells.saturating_mul(part.trim_end_matches('L').parse::<u64>().ok()?);
    }
    let item = if header.contains("f4") { 4 } else { 8 };
    Some(cells.saturating_mul(item))
}

/// NumPy's limit on the header of an `.npy` it reads (`max_header_size`).
const MAX_NPY_HEADER: usize = 10_000;

/// The header text of an `.npy` and the number of bytes after it, if it has one.
fn npy_header(bytes: &[u8]) -> Option<(String, usize)> {
    if !bytes.starts_with(b"\x93NUMPY") || bytes.len() < 10 {
        return None;
    }
    let (len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes(bytes[8..12].try_into().ok()?) as usize,
            12,
        ),
        _ => return None,
    };
    let end = start.checked_add(len)?;
    let text = bytes.get(start..end)?;
    Some((
        String::from_utf8_lossy(text).into_owned(),
        bytes.len() - end,
    ))
}

/// Reads an animation `(T, Z, Y, X)` from a `.npy` or `.npz` file.
pub fn read_field(path: &Path) -> Result<Field4> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_field(path, &bytes)
}

/// Decodes an animation from the bytes of a `.npy` or `.npz`; `path` only names it in
/// errors. Any byte string gives a field or an error, never a panic (fuzzed: `fuzz/`).
pub fn decode_field(path: &Path, bytes: &[u8]) -> Result<Field4> {
    let bytes = npy_bytes(path, bytes, &["phi", "psi", "sdf"])?;
    check_npy_size(path, &bytes)?;
    let a: Array4<f32> = read_f32_array(&bytes)
        .map_err(|e| Error::file(path, npy_problem(e, "an animation is (T, Z, Y, X)")))?;
    if a.is_empty() {
        return Err(Error::file(
            path,
            format!("array shape {:?} is empty", a.shape()),
        ));
    }
    Ok(Field4::from_owned_array(a))
}

/// Writes an animation as a `.npy` of shape `(T, Z, Y, X)`, atomically.
pub fn write_field(path: &Path, f: &Field4) -> Result<()> {
    let mut bytes = Vec::new();
    f.view()
        .write_npy(&mut bytes)
        .map_err(|e| Error::file(path, format!("cannot encode .npy: {e}")))?;
    super::atomic::write_bytes(path, &bytes)
}

/// Reads a deformation `u` (shape `(4, T, Z, Y, X)`) from a flow `.npz` (or `.npy`).
pub fn read_flow(path: &Path) -> Result<VecField4> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_flow(path, &bytes)
}

/// Decodes a deformation from the bytes of a flow `.npz` (or `.npy`); `path` only names
/// it in errors. Never panics (fuzzed: `fuzz/`).
pub fn decode_flow(path: &Path, bytes: &[u8]) -> Result<VecField4> {
    decode_flow_npy(path, &npy_bytes(path, bytes, &["u"])?)
}

/// [`decode_flow`] of the `.npy` bytes of `u`.
fn decode_flow_npy(path: &Path, bytes: &[u8]) -> Result<VecField4> {
    check_npy_size(path, bytes)?;
    // The usual file (little-endian f32, C order, aligned) is viewed where it lies and
    // copied once into the components; anything else is read as before (f64, other
    // layouts, and every error message).
    let viewed = ndarray::ArrayView5::<f32>::view_npy(bytes);
    let read;
    let a = match viewed {
        Ok(v) => v,
        Err(_) => {
            read = read_f32_array::<ndarray::Ix5>(bytes)
                .map_err(|e| Error::file(path, npy_problem(e, "a flow's u is (4, T, Z, Y, X)")))?;
            read.view()
        }
    };
    if a.shape()[0] != 4 {
        return Err(Error::file(
            path,
            format!(
                "u has shape {:?}; a flow is (4, T, Z, Y, X) with components (x, y, z, t)",
                a.shape()
            ),
        ));
    }
    let u = VecField4::from_array(a).map_err(|e| Error::file(path, e.to_string()))?;
    if let Some((c, i)) = u.first_non_finite() {
        return Err(Error::file(
            path,
            format!(
                "u has a non-finite value (component {c}, cell {:?})",
                u.dims().coords(i)
            ),
        ));
    }
    Ok(u)
}

/// A flow file: the deformation and the full-resolution grid of the animation it warps.
#[derive(Clone, Debug)]
pub struct FlowFile {
    /// `u` on the grid it was solved on, in that grid's cells and frames.
    pub u: VecField4,
    /// The grid of the source animation it maps (equal to `u.dims()` unless the
    /// registration was solved on a coarser grid, `register --grid`).
    pub full: Dims,
    /// The full-resolution projection to apply with it (`refine`: passes, max step).
    pub refine: Option<crate::resolution::Refine>,
}

impl FlowFile {
    /// How to apply it at full resolution.
    pub fn apply(&self) -> crate::resolution::Apply<'_> {
        crate::resolution::Apply {
            u: &self.u,
            refine: self.refine,
        }
    }
}

/// `full_dims` of a flow file from its `.npy` bytes.
fn parse_full_dims(path: &Path, b: &[u8]) -> Result<Dims> {
    let a = ndarray::Array1::<i64>::read_npy(Cursor::new(b))
        .map_err(|e| Error::file(path, npy_problem(e, "full_dims is (X, Y, Z, T)")))?;
    let n: Vec<i64> = a.to_vec();
    if n.len() != 4 || n.iter().any(|&v| !(1..=1 << 20).contains(&v)) {
        return Err(Error::file(
            path,
            format!("full_dims {n:?} is not four positive cell counts (X, Y, Z, T)"),
        ));
    }
    Ok(Dims::new(
        n[0] as usize,
        n[1] as usize,
        n[2] as usize,
        n[3] as usize,
    ))
}

/// `refine` of a flow file from its `.npy` bytes.
fn parse_refine(path: &Path, b: &[u8]) -> Result<crate::resolution::Refine> {
    let a = ndarray::Array1::<f32>::read_npy(Cursor::new(b))
        .map_err(|e| Error::file(path, npy_problem(e, "refine is (passes, max_step)")))?;
    let r = a.to_vec();
    if r.len() != 2 || !(0.0..=100.0).contains(&r[0]) || !(r[1] > 0.0 && r[1] <= 10.0) {
        return Err(Error::file(
            path,
            format!("refine {r:?} is not (passes 0..=100, max_step in (0, 10] cells)"),
        ));
    }
    Ok(crate::resolution::Refine {
        passes: r[0] as usize,
        max_step: r[1],
    })
}

/// [`read_flow_file`]'s direct path, or `None` where it does not apply or anything fails
/// (the whole-file path then reads it, or says what is wrong): the archive is read from
/// the file, `u`'s header must be exactly a little-endian float32 C-order
/// `(4, T, Z, Y, X)`, and its data is read into the four components, one copy from the
/// page cache (reading the file, then the member, then the components was three fresh
/// buffers of the flow's size: 800 MB of pages a 64⁴ flow).
fn stream_flow_file(path: &Path) -> Option<FlowFile> {
    use std::io::Read;
    if cfg!(target_endian = "big") {
        return None;
    }
    let file = std::fs::File::open(path).ok()?;
    let mut zip = zip::ZipArchive::new(std::io::BufReader::new(file)).ok()?;
    let mut small = |name: &str| -> Option<Option<Vec<u8>>> {
        if zip.file_names().any(|n| n == name) {
            return None; // a member without its .npy suffix: the whole-file path's case
        }
        let Ok(mut m) = zip.by_name(&format!("{name}.npy")) else {
            return Some(None);
        };
        let mut b = Vec::new();
        m.by_ref().take(1 << 16).read_to_end(&mut b).ok()?;
        Some(Some(b))
    };
    let full = match small("full_dims")? {
        Some(b) => Some(parse_full_dims(path, &b).ok()?),
        None => None,
    };
    let refine = match small("refine")? {
        Some(b) => Some(parse_refine(path, &b).ok()?),
        None => None,
    };
    let mut m = zip.by_name("u.npy").ok()?;
    let mut pre = [0u8; 10];
    m.read_exact(&mut pre).ok()?;
    if !pre.starts_with(b"\x93NUMPY\x01\x00") {
        return None;
    }
    let mut header = vec![0u8; u16::from_le_bytes([pre[8], pre[9]]) as usize];
    m.read_exact(&mut header).ok()?;
    let shape = plain_f32_shape(std::str::from_utf8(&header).ok()?)?;
    let [4, nt, nz, ny, nx] = shape[..] else {
        return None;
    };
    // What the header declares must be what the member holds, before it is allocated.
    let n = [nx, ny, nz, nt]
        .iter()
        .try_fold(1usize, |p, &k| p.checked_mul(k))?;
    if (n as u64)
        .checked_mul(16)?
        .checked_add(10 + header.len() as u64)?
        != m.size()
    {
        return None;
    }
    let d = Dims::new(nx, ny, nz, nt);
    let mut comps: [Vec<f32>; 4] = Default::default();
    for c in comps.iter_mut() {
        c.try_reserve_exact(n).ok()?;
        c.resize(n, 0.0);
        // SAFETY: the slice covers exactly the `n` initialised f32 of `c` as bytes (u8
        // has alignment 1, any byte pattern is a valid f32), lives no longer than this
        // statement, and the host is little-endian (checked above), as the file is.
        let bytes = unsafe { std::slice::from_raw_parts_mut(c.as_mut_ptr().cast::<u8>(), 4 * n) };
        m.read_exact(bytes).ok()?;
    }
    // Reading to the end checks the member's CRC.
    if m.read(&mut [0u8; 1]).ok()? != 0 {
        return None;
    }
    let u = VecField4::from_components(d, comps).ok()?;
    if u.first_non_finite().is_some() {
        return None;
    }
    let full = full.unwrap_or(d);
    Some(FlowFile { u, full, refine })
}

/// The shape of an `.npy` header that declares exactly little-endian float32 in C order
/// (`{'descr': '<f4', 'fortran_order': False, 'shape': (…), }`, any spacing), else `None`.
fn plain_f32_shape(header: &str) -> Option<Vec<usize>> {
    let h: String = header.chars().filter(|c| !c.is_whitespace()).collect();
    let rest = h.strip_prefix("{'descr':'<f4','fortran_order':False,'shape':(")?;
    let rest = rest
        .strip_suffix(")}")
        .or_else(|| rest.strip_suffix("),}"))?;
    let dims: Option<Vec<usize>> = rest
        .split(',')
        .filter(|p| !p.is_empty())
        .map(|p| p.parse().ok().filter(|&v| v > 0))
        .collect();
    dims
}

/// Reads a flow file with its full-resolution grid (`full_dims`, when present).
///
/// The usual file (an `.npz` whose `u` is little-endian float32 in C order) is read
/// straight from the file into the flow's components; any other, and any file that fails
/// there, is read whole and decoded as before, which gives every error its message.
pub fn read_flow_file(path: &Path) -> Result<FlowFile> {
    if let Some(f) = stream_flow_file(path) {
        return Ok(f);
    }
    read_flow_file_whole(path)
}

/// [`read_flow_file`] from the file's bytes in memory: the path of every file and error.
fn read_flow_file_whole(path: &Path) -> Result<FlowFile> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut full = None;
    let mut refine = None;
    if is_zip(&bytes) {
        if let Some(b) = npz_exact(path, &bytes, "full_dims")? {
            full = Some(parse_full_dims(path, &b)?);
        }
        if let Some(b) = npz_exact(path, &bytes, "refine")? {
            refine = Some(parse_refine(path, &b)?);
        }
    }
    // The archive is let go before `u` is made from its member: the peak of a read is
    // two copies of the flow, not three (two flows are read side by side).
    let npy = if is_zip(&bytes) {
        let member = npz_member(path, &bytes, &["u"])?.1;
        drop(bytes);
        member
    } else {
        bytes
    };
    let u = decode_flow_npy(path, &npy)?;
    let full = full.unwrap_or(u.dims());
    Ok(FlowFile { u, full, refine })
}

/// The bytes of member `name` of an `.npz`, if it has one.
fn npz_exact(path: &Path, archive: &[u8], name: &str) -> Result<Option<Vec<u8>>> {
    let zip = zip::ZipArchive::new(Cursor::new(archive))
        .map_err(|e| Error::file(path, format!("not a valid .npz archive: {e}")))?;
    let found = zip
        .file_names()
        .any(|n| n == name || n.strip_suffix(".npy") == Some(name));
    if !found {
        return Ok(None);
    }
    Ok(Some(npz_member(path, archive, &[name])?.1))
}

/// Writes a flow `.npz` holding `u` (float32, `(4, T, Z, Y, X)`), atomically.
pub fn write_flow(path: &Path, u: &VecField4) -> Result<()> {
    write_flow_for(path, u, u.dims(), None)
}

/// Writes a flow `.npz` holding `u` and, as int64 `(X, Y, Z, T)`, `solve_dims` (u's grid)
/// and `full_dims` (the grid of the animation it warps), and the full-resolution
/// projection to apply with it as float32 `refine = (passes, max_step)`, atomically.
pub fn write_flow_for(
    path: &Path,
    u: &VecField4,
    full: Dims,
    refine: Option<crate::resolution::Refine>,
) -> Result<()> {
    let arr = u.to_array();
    let dims = |d: Dims| ndarray::Array1::from(d.as_array().map(|n| n as i64).to_vec());
    super::atomic::write_with(path, |file| {
        let mut npz = NpzWriter::new(file);
        let bad =
            |e: ndarray_npy::WriteNpzError| Error::file(path, format!("cannot write .npz: {e}"));
        npz.add_array("u", &arr).map_err(bad)?;
        npz.add_array("solve_dims", &dims(u.dims())).map_err(bad)?;
        npz.add_array("full_dims", &dims(full)).map_err(bad)?;
        if let Some(r) = refine {
            let a = ndarray::Array1::from(vec![r.passes as f32, r.max_step]);
            npz.add_array("refine", &a).map_err(bad)?;
        }
        npz.finish().map_err(bad)?;
        Ok(())
    })
}

/// True for a path ending in `.npz`.
pub fn is_npz(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npz"))
}

/// True for a path ending in `.npy`.
pub fn is_npy(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flow() -> VecField4 {
        VecField4::from_fn(Dims::new(3, 4, 2, 5), |[x, y, z, t]| {
            glam::Vec4::new(
                x as f32 * 0.5,
                y as f32 - 1.25,
                z as f32 + 0.25 * t as f32,
                -(t as f32) / 3.0,
            )
        })
    }

    fn same(a: &VecField4, b: &VecField4) {
        assert_eq!(a.dims(), b.dims());
        for c in 0..4 {
            let bits = |v: &VecField4| v.comp(c).iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a), bits(b), "component {c}");
        }
    }

    /// A fresh folder for one test's files.
    fn scratch(tag: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("l0flow-npy-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// The usual file (an f32 `.npz` as `register` writes it) reads as written, and so do
    /// `.npy` bytes viewed in place (aligned f32) or parsed (f64, data not aligned).
    #[test]
    fn every_layout_of_a_flow_reads_as_written() {
        let u = flow();
        let dir = scratch("layouts");
        let path = dir.join("u.npz");
        write_flow(&path, &u).unwrap();
        let file = read_flow_file(&path).unwrap();
        same(&file.u, &u);
        assert_eq!(file.full, u.dims());

        let mut f64_npy = Vec::new();
        u.to_array()
            .mapv(f64::from)
            .write_npy(&mut f64_npy)
            .unwrap();
        same(&decode_flow(&path, &f64_npy).unwrap(), &u);

        let mut npy = Vec::new();
        u.to_array().write_npy(&mut npy).unwrap();
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&npy);
        let at = shifted.as_ptr() as usize + 1;
        assert_ne!(at % 4, 0, "the test needs the data misaligned");
        same(&decode_flow(&path, &shifted[1..]).unwrap(), &u);
        same(&decode_flow(&path, &npy).unwrap(), &u);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A flow file as `register` writes it is read straight into the components, with its
    /// grids and refinement, as the whole-file path reads it; a file that is not the usual
    /// one, or not sound, is left to that path (and its errors).
    #[test]
    fn the_usual_flow_file_is_read_directly() {
        let u = flow();
        let dir = scratch("direct");
        let path = dir.join("u.npz");
        let full = Dims::new(6, 8, 4, 10);
        let refine = crate::resolution::Refine {
            passes: 3,
            max_step: 0.5,
        };
        write_flow_for(&path, &u, full, Some(refine)).unwrap();
        let direct = stream_flow_file(&path).expect("the usual file takes the direct path");
        let whole = read_flow_file_whole(&path).unwrap();
        same(&direct.u, &u);
        same(&whole.u, &u);
        assert_eq!((direct.full, whole.full), (full, full));
        assert_eq!(direct.refine, Some(refine));
        assert_eq!(whole.refine, Some(refine));

        // Truncated anywhere: no direct result, and the whole-file path's error.
        let bytes = std::fs::read(&path).unwrap();
        for cut in [bytes.len() - 1, bytes.len() / 2, 200] {
            let short = dir.join(format!("short{cut}.npz"));
            std::fs::write(&short, &bytes[..cut]).unwrap();
            assert!(stream_flow_file(&short).is_none(), "cut at {cut}");
            assert!(read_flow_file(&short).is_err(), "cut at {cut}");
        }
        // A flipped data byte fails the member's CRC: refused, not read.
        let mut bad = bytes.clone();
        let at = bytes.windows(6).position(|w| w == b"\x93NUMPY").unwrap() + 200;
        bad[at] ^= 0x40;
        let flipped = dir.join("flipped.npz");
        std::fs::write(&flipped, &bad).unwrap();
        assert!(stream_flow_file(&flipped).is_none());
        // A non-finite value: the whole-file path names it.
        let mut nan = u.clone();
        nan.comp_mut(2)[7] = f32::NAN;
        let nan_path = dir.join("nan.npz");
        write_flow(&nan_path, &nan).unwrap();
        assert!(stream_flow_file(&nan_path).is_none());
        let e = read_flow_file(&nan_path).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn only_a_plain_f32_header_is_read_directly() {
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 2, 3, 4, 5), }   \n";
        assert_eq!(plain_f32_shape(h), Some(vec![4, 2, 3, 4, 5]));
        let h = "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 64, 64, 64, 64)}  \n";
        assert_eq!(plain_f32_shape(h), Some(vec![4, 64, 64, 64, 64]));
        for other in [
            "{'descr': '<f8', 'fortran_order': False, 'shape': (4, 2, 3, 4, 5), }",
            "{'descr': '>f4', 'fortran_order': False, 'shape': (4, 2, 3, 4, 5), }",
            "{'descr': '<f4', 'fortran_order': True, 'shape': (4, 2, 3, 4, 5), }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 0, 3, 4, 5), }",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (4, x, 3, 4, 5), }",
        ] {
            assert_eq!(plain_f32_shape(other), None, "{other}");
        }
    }
}
