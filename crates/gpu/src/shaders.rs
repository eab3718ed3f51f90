//! The WGSL sources: one file per kernel family in the workspace's `shaders/`, each
//! compiled with the shared prelude `common.wgsl` prepended. `validate` parses and
//! validates every module with naga, with no GPU involved.

/// The shared prelude.
pub const COMMON: &str = include_str!("../../../shaders/common.wgsl");

/// (file name, source) of every kernel file.
pub const FILES: &[(&str, &str)] = &[
    ("band.wgsl", include_str!("../../../shaders/band.wgsl")),
    ("blend.wgsl", include_str!("../../../shaders/blend.wgsl")),
    ("cg.wgsl", include_str!("../../../shaders/cg.wgsl")),
    (
        "compose.wgsl",
        include_str!("../../../shaders/compose.wgsl"),
    ),
    ("dot.wgsl", include_str!("../../../shaders/dot.wgsl")),
    ("grad.wgsl", include_str!("../../../shaders/grad.wgsl")),
    ("metric.wgsl", include_str!("../../../shaders/metric.wgsl")),
    (
        "project.wgsl",
        include_str!("../../../shaders/project.wgsl"),
    ),
    ("reduce.wgsl", include_str!("../../../shaders/reduce.wgsl")),
    (
        "resample.wgsl",
        include_str!("../../../shaders/resample.wgsl"),
    ),
    ("rhs.wgsl", include_str!("../../../shaders/rhs.wgsl")),
    ("splat.wgsl", include_str!("../../../shaders/splat.wgsl")),
    ("ustep.wgsl", include_str!("../../../shaders/ustep.wgsl")),
    ("vecops.wgsl", include_str!("../../../shaders/vecops.wgsl")),
    ("vstep.wgsl", include_str!("../../../shaders/vstep.wgsl")),
    ("warp.wgsl", include_str!("../../../shaders/warp.wgsl")),
];

/// The full source of one kernel file: the prelude, then the file.
pub fn source(file: &str) -> String {
    let body = FILES
        .iter()
        .find(|(n, _)| *n == file)
        .unwrap_or_else(|| panic!("no shader {file}"))
        .1;
    format!("{COMMON}\n// ---- {file} ----\n{body}")
}

/// Parses and validates one kernel file with naga; returns its entry point names.
pub fn validate(file: &str) -> Result<Vec<String>, String> {
    let src = source(file);
    let module = naga::front::wgsl::parse_str(&src)
        .map_err(|e| format!("{file}: {}", e.emit_to_string(&src)))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| format!("{file}: {}", e.emit_to_string(&src)))?;
    Ok(module.entry_points.iter().map(|e| e.name.clone()).collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_shader_parses_and_validates_with_naga() {
        for (file, _) in super::FILES {
            let eps = super::validate(file).unwrap_or_else(|e| panic!("{e}"));
            assert!(!eps.is_empty(), "{file} has no entry point");
        }
    }
}
