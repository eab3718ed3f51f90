//! The flow files the subcommands apply (`interpolate`, `error`, `preview`): read, and
//! checked against the animation each one maps.

use std::path::Path;

use l0flow_core::io::npy;
use l0flow_core::{resolution, Dims, VecField4};

/// Checks a flow file read from `path` against the animation of `full` cells it is applied
/// to, and sets `refine` when given.
pub fn for_source(
    mut f: npy::FlowFile,
    path: &Path,
    full: Dims,
    what: &str,
    refine: Option<usize>,
) -> anyhow::Result<npy::FlowFile> {
    if let Some(passes) = refine {
        f.refine = Some(resolution::Refine {
            passes,
            max_step: f.refine.map_or(0.5, |r| r.max_step),
        });
    }
    if f.full != full {
        anyhow::bail!(
            "{}: flow maps a source of {} but {what} is {} (was it made from other inputs?)",
            path.display(),
            f.full,
            full
        );
    }
    Ok(f)
}

/// Loads a flow and checks it against the animations' size.
pub fn load_flow(path: &Path, dims: Dims) -> anyhow::Result<VecField4> {
    same_size(path, npy::read_flow(path)?, dims)
}

/// `u` when it has the animations' size, else an error naming its file.
pub fn same_size(path: &Path, u: VecField4, dims: Dims) -> anyhow::Result<VecField4> {
    if u.dims() != dims {
        anyhow::bail!(
            "{}: flow is {} but the animations are {} (was it made from other inputs?)",
            path.display(),
            u.dims(),
            dims
        );
    }
    Ok(u)
}
