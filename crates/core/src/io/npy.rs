//! NumPy `.npy` / `.npz` files: arrays ⇄ fields, through `ndarray-npy`.
//!
//! - An animation is a float32 (or float64, converted) 4D array of shape `(T, Z, Y, X)`,
//!   in a `.npy`, or in a `.npz` under the name `phi` (or its only array).
//! - A deformation (flow file) is a `.npz` holding `u`: float32, shape `(4, T, Z, Y, X)`,
//!   components (x, y, z, t), backward convention `W(A,u)(p) = A(p − u(p))`.

use std::io::Cursor;
use std::path::Path;

use ndarray::{Array4, Array5, Dimension};
use ndarray_npy::{NpzWriter, ReadNpyError, ReadNpyExt, WriteNpyExt};

use crate::error::{Error, Result};
use crate::field::{Field4, VecField4};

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
fn npz_member(path: &Path, preferred: &[&str]) -> Result<(String, Vec<u8>)> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut zip = zip::ZipArchive::new(file)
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
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut member, &mut bytes)
        .map_err(|e| Error::file(path, format!("corrupt .npz member {chosen}: {e}")))?;
    Ok((strip(&chosen), bytes))
}

/// Reads an animation `(T, Z, Y, X)` from a `.npy` or `.npz` file.
pub fn read_field(path: &Path) -> Result<Field4> {
    let bytes = if is_npz(path) {
        npz_member(path, &["phi", "psi", "sdf"])?.1
    } else {
        std::fs::read(path).map_err(|e| Error::io(path, e))?
    };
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
    let bytes = if is_npz(path) {
        npz_member(path, &["u"])?.1
    } else {
        std::fs::read(path).map_err(|e| Error::io(path, e))?
    };
    let a: Array5<f32> = read_f32_array(&bytes)
        .map_err(|e| Error::file(path, npy_problem(e, "a flow's u is (4, T, Z, Y, X)")))?;
    if a.shape()[0] != 4 {
        return Err(Error::file(
            path,
            format!(
                "u has shape {:?}; a flow is (4, T, Z, Y, X) with components (x, y, z, t)",
                a.shape()
            ),
        ));
    }
    let u = VecField4::from_array(a.view()).map_err(|e| Error::file(path, e.to_string()))?;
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

/// Writes a flow `.npz` holding `u` (float32, `(4, T, Z, Y, X)`), atomically.
pub fn write_flow(path: &Path, u: &VecField4) -> Result<()> {
    let arr = u.to_array();
    super::atomic::write_with(path, |file| {
        let mut npz = NpzWriter::new(file);
        npz.add_array("u", &arr)
            .map_err(|e| Error::file(path, format!("cannot write .npz: {e}")))?;
        npz.finish()
            .map_err(|e| Error::file(path, format!("cannot write .npz: {e}")))?;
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
