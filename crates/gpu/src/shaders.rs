//! The WGSL sources: one file per kernel family in the workspace's `shaders/` (read
//! through the crate's `shaders` link, so that the packaged crate carries them), each
//! compiled with the shared prelude `common.wgsl` prepended, and their reflection: naga
//! parses and validates each module (no GPU involved) and reports, per entry point, its
//! workgroup size and the `@group(0) @binding(n)` buffers it uses with their address
//! space and access. The GPU backend builds its bind-group layouts and binds buffers from
//! this reflection ([`crate::registry`] says which kernel is which).

/// The shared prelude.
pub const COMMON: &str = include_str!("../shaders/common.wgsl");

/// (file name, source) of every kernel file.
pub const FILES: &[(&str, &str)] = &[
    ("band.wgsl", include_str!("../shaders/band.wgsl")),
    ("blend.wgsl", include_str!("../shaders/blend.wgsl")),
    ("cg.wgsl", include_str!("../shaders/cg.wgsl")),
    ("half_cg.wgsl", include_str!("../shaders/half_cg.wgsl")),
    ("compose.wgsl", include_str!("../shaders/compose.wgsl")),
    ("dot.wgsl", include_str!("../shaders/dot.wgsl")),
    ("grad.wgsl", include_str!("../shaders/grad.wgsl")),
    ("metric.wgsl", include_str!("../shaders/metric.wgsl")),
    ("project.wgsl", include_str!("../shaders/project.wgsl")),
    ("reduce.wgsl", include_str!("../shaders/reduce.wgsl")),
    ("resample.wgsl", include_str!("../shaders/resample.wgsl")),
    ("rhs.wgsl", include_str!("../shaders/rhs.wgsl")),
    ("splat.wgsl", include_str!("../shaders/splat.wgsl")),
    ("ustep.wgsl", include_str!("../shaders/ustep.wgsl")),
    ("vecops.wgsl", include_str!("../shaders/vecops.wgsl")),
    ("vstep.wgsl", include_str!("../shaders/vstep.wgsl")),
    ("warp.wgsl", include_str!("../shaders/warp.wgsl")),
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

/// How an entry point binds one buffer, as its declaration says.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BindingKind {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// One buffer an entry point uses.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Binding {
    /// `@binding(n)` (always in `@group(0)`).
    pub binding: u32,
    /// The variable's name.
    pub name: String,
    /// Its address space and access.
    pub kind: BindingKind,
}

/// One `@compute` entry point.
#[derive(Clone, Debug)]
pub struct EntryPoint {
    /// The function's name.
    pub name: String,
    /// `@workgroup_size(x, y, z)`.
    pub workgroup_size: [u32; 3],
    /// The buffers it uses (directly or through the functions it calls), by binding
    /// number.
    pub bindings: Vec<Binding>,
}

impl EntryPoint {
    /// The storage buffers, by binding number (the uniform block excluded).
    pub fn storage(&self) -> impl Iterator<Item = &Binding> {
        self.bindings
            .iter()
            .filter(|b| b.kind != BindingKind::Uniform)
    }
}

/// What naga says of one kernel file.
#[derive(Clone, Debug)]
pub struct Reflection {
    /// The file (in `shaders/`).
    pub file: &'static str,
    /// Its entry points, in source order.
    pub entry_points: Vec<EntryPoint>,
    /// The names of its functions that are not entry points (the prelude's included).
    pub functions: Vec<String>,
    /// The value of the prelude's `const WG: u32`, the invocations per workgroup that
    /// `cell_id` assumes.
    pub workgroup_const: Option<u32>,
}

impl Reflection {
    /// The entry point `name`, if the file has one.
    pub fn entry_point(&self, name: &str) -> Option<&EntryPoint> {
        self.entry_points.iter().find(|e| e.name == name)
    }
}

/// Parses and validates one kernel file with naga, and reflects it.
pub fn reflect(file: &'static str) -> Result<Reflection, String> {
    let src = source(file);
    let module = naga::front::wgsl::parse_str(&src)
        .map_err(|e| format!("{file}: {}", e.emit_to_string(&src)))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| format!("{file}: {}", e.emit_to_string(&src)))?;
    let mut entry_points = Vec::new();
    for (i, ep) in module.entry_points.iter().enumerate() {
        let uses = info.get_entry_point(i);
        let mut bindings = Vec::new();
        for (h, var) in module.global_variables.iter() {
            let Some(rb) = &var.binding else { continue };
            if uses[h].is_empty() {
                continue;
            }
            if rb.group != 0 {
                return Err(format!(
                    "{file}: {}: binding {} is in group {}; l0flow binds group 0 only",
                    ep.name, rb.binding, rb.group
                ));
            }
            let kind = match var.space {
                naga::AddressSpace::Uniform => BindingKind::Uniform,
                naga::AddressSpace::Storage { access } => {
                    if access.contains(naga::StorageAccess::STORE) {
                        BindingKind::ReadWrite
                    } else {
                        BindingKind::Read
                    }
                }
                other => {
                    return Err(format!(
                        "{file}: {}: binding {} is in address space {other:?}",
                        ep.name, rb.binding
                    ))
                }
            };
            bindings.push(Binding {
                binding: rb.binding,
                name: var.name.clone().unwrap_or_default(),
                kind,
            });
        }
        bindings.sort_by_key(|b| b.binding);
        entry_points.push(EntryPoint {
            name: ep.name.clone(),
            workgroup_size: ep.workgroup_size,
            bindings,
        });
    }
    let functions = module
        .functions
        .iter()
        .filter_map(|(_, f)| f.name.clone())
        .collect();
    let workgroup_const = module.constants.iter().find_map(|(_, c)| {
        if c.name.as_deref() != Some("WG") {
            return None;
        }
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => Some(v),
            _ => None,
        }
    });
    Ok(Reflection {
        file,
        entry_points,
        functions,
        workgroup_const,
    })
}

/// The reflection of every kernel file, made once. A file that does not parse or
/// validate is a build defect, which `every_shader_parses_and_validates_with_naga`
/// reports without a GPU; here it panics.
pub fn reflection() -> &'static [Reflection] {
    static ALL: std::sync::OnceLock<Vec<Reflection>> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        FILES
            .iter()
            .map(|(f, _)| reflect(f).unwrap_or_else(|e| panic!("{e}")))
            .collect()
    })
}

/// The reflection of entry point `entry` of `file`.
pub fn entry_point(file: &str, entry: &str) -> Option<&'static EntryPoint> {
    reflection()
        .iter()
        .find(|r| r.file == file)?
        .entry_point(entry)
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_shader_parses_and_validates_with_naga() {
        for (file, _) in super::FILES {
            let r = super::reflect(file).unwrap_or_else(|e| panic!("{e}"));
            assert!(!r.entry_points.is_empty(), "{file} has no entry point");
        }
    }

    /// The reflection sees through calls: `apply` reads its gradient and x buffers only
    /// inside helper functions, and writes its partial sums through `reduce_group`'s
    /// caller.
    #[test]
    fn reflection_lists_the_buffers_an_entry_point_reaches() {
        use super::BindingKind::*;
        let e = super::entry_point("ustep.wgsl", "apply").unwrap();
        let got: Vec<(u32, super::BindingKind)> =
            e.bindings.iter().map(|b| (b.binding, b.kind)).collect();
        let mut want = vec![(0, Uniform)];
        want.extend((1..=8).map(|b| (b, Read)));
        want.extend((13..=17).map(|b| (b, ReadWrite)));
        assert_eq!(got, want);
        assert_eq!(e.workgroup_size, [256, 1, 1]);
    }
}
