//! The registry against the shaders, the backend trait, the CPU twins and the twin tests,
//! without a GPU.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::{Kernel, Slot, KERNELS};
use crate::shaders::{self, BindingKind};

impl Slot {
    /// The slot's field name in `common.wgsl`.
    fn field(self) -> char {
        ['a', 'b', 'c', 'd'][self.index()]
    }
}

/// The registry entry of `entry`.
fn kernel(entry: &str) -> &'static Kernel {
    KERNELS.iter().find(|k| k.entry == entry).unwrap()
}

/// The backend operations that run kernels: every family but memory, whose operations are
/// allocations and buffer commands (copies, clears, transfers).
fn kernel_operations() -> BTreeSet<&'static str> {
    l0flow_core::profile::OPERATIONS
        .iter()
        .filter(|(family, _)| *family != "MemoryOps")
        .flat_map(|(_, ops)| ops.iter().copied())
        .collect()
}

#[test]
fn every_backend_operation_has_a_kernel_and_every_kernel_an_operation() {
    let ops = kernel_operations();
    let covered: BTreeSet<&str> = KERNELS.iter().flat_map(|k| k.ops.iter().copied()).collect();
    let missing: Vec<_> = ops.difference(&covered).collect();
    assert!(
        missing.is_empty(),
        "backend operations without a registry entry: {missing:?}"
    );
    for k in KERNELS {
        assert!(
            !k.ops.is_empty(),
            "kernel {} implements no operation",
            k.entry
        );
        for op in k.ops {
            assert!(
                ops.contains(op),
                "kernel {}: {op} is not a backend operation of a kernel family",
                k.entry
            );
        }
    }
}

#[test]
fn every_entry_point_is_registered_once_and_every_entry_exists_and_validates() {
    let mut seen = BTreeMap::new();
    for k in KERNELS {
        assert!(
            seen.insert(k.entry, k.file).is_none(),
            "kernel {} is registered twice",
            k.entry
        );
        let r = shaders::reflect(k.file).unwrap_or_else(|e| panic!("kernel {}: {e}", k.entry));
        assert!(
            r.entry_point(k.entry).is_some(),
            "kernel {}: {} has no entry point of that name",
            k.entry,
            k.file
        );
    }
    for (file, _) in shaders::FILES {
        for e in &shaders::reflect(file).unwrap().entry_points {
            assert_eq!(
                seen.get(e.name.as_str()),
                Some(file),
                "entry point {} of {file} is not in the registry",
                e.name
            );
        }
    }
}

#[test]
fn what_the_rust_side_binds_is_what_each_shader_declares() {
    for k in KERNELS {
        let e = k.reflection().unwrap();
        let uniforms: Vec<_> = e
            .bindings
            .iter()
            .filter(|b| b.kind == BindingKind::Uniform)
            .collect();
        assert!(
            uniforms.iter().all(|b| b.binding == 0 && b.name == "P"),
            "kernel {}: the uniform block is P at binding 0",
            k.entry
        );
        let declared: Vec<(u32, BindingKind)> = e.storage().map(|b| (b.binding, b.kind)).collect();
        let bound = k.bind_kinds();
        assert_eq!(
            declared.len(),
            bound.len(),
            "kernel {}: the Rust side binds {} storage buffers, the shader uses {declared:?}",
            k.entry,
            bound.len()
        );
        for (i, ((n, d), b)) in declared.iter().zip(&bound).enumerate() {
            assert_eq!(
                d, b,
                "kernel {}: buffer {i} (binding {n}) is {d:?} in the shader, {b:?} on the Rust side",
                k.entry
            );
        }
    }
    // The adapter limit the backend asks for is the largest kernel's.
    let most = KERNELS.iter().map(|k| k.bind_kinds().len()).max().unwrap();
    assert_eq!(super::storage_buffers_needed() as usize, most);
}

/// `cell_id` (common.wgsl) numbers cells as `WG` invocations per workgroup, so a kernel
/// over cells has `@workgroup_size(WG)`; the others are one invocation (CG's scalar
/// steps). The backend sizes each dispatch by the reflected workgroup size.
#[test]
fn every_entry_point_runs_in_workgroups_of_wg_or_is_one_invocation() {
    for r in shaders::reflection() {
        let wg = r
            .workgroup_const
            .unwrap_or_else(|| panic!("{}: no const WG", r.file));
        for e in &r.entry_points {
            assert!(
                e.workgroup_size == [wg, 1, 1] || e.workgroup_size == [1, 1, 1],
                "{} {}: @workgroup_size{:?}, cell_id assumes ({wg}, 1, 1)",
                r.file,
                e.name,
                e.workgroup_size
            );
        }
    }
}

/// A named scalar accessor of a shader: `fn NAME() -> f32 { return P.SLOT; }`.
fn accessors(src: &str) -> Vec<(String, char)> {
    src.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("fn ")?;
            let (name, rest) = rest.split_once("() -> f32 { return P.")?;
            let slot = rest.strip_suffix("; }")?;
            let mut c = slot.chars();
            match (c.next(), c.next()) {
                (Some(s @ 'a'..='d'), None) => Some((name.to_string(), s)),
                _ => None,
            }
        })
        .collect()
}

#[test]
fn every_kernel_scalar_has_its_named_accessor_and_no_kernel_reads_a_slot_unnamed() {
    for (file, body) in shaders::FILES {
        let defined = accessors(body);
        let r = shaders::reflect(file).unwrap();
        for (name, slot) in &defined {
            assert!(r.functions.contains(name), "{file}: accessor {name}");
            assert!(
                KERNELS
                    .iter()
                    .any(|k| k.file == *file && k.slot(name).map(|s| s.field()) == Some(*slot)),
                "{file}: accessor {name} (P.{slot}) is no registered kernel's scalar"
            );
        }
        // Outside the accessors, no P.a … P.d.
        for (n, line) in body.lines().enumerate() {
            if accessors(line).len() == 1 || line.trim_start().starts_with("//") {
                continue;
            }
            for slot in ['a', 'b', 'c', 'd'] {
                let raw = format!("P.{slot}");
                let hit = line.match_indices(&raw).any(|(i, _)| {
                    let next = line[i + raw.len()..].chars().next();
                    !next.is_some_and(|c| c.is_alphanumeric() || c == '_')
                });
                assert!(!hit, "{file}:{}: reads {raw} without a name: {line}", n + 1);
            }
        }
    }
    for k in KERNELS {
        let body = shaders::FILES.iter().find(|(f, _)| *f == k.file).unwrap().1;
        let defined = accessors(body);
        let mut slots = BTreeSet::new();
        for &(name, slot) in k.scalars {
            assert!(
                slots.insert(slot.index()),
                "kernel {}: slot {slot:?} twice",
                k.entry
            );
            assert!(
                defined.contains(&(name.to_string(), slot.field())),
                "kernel {}: {} lacks `fn {name}() -> f32 {{ return P.{}; }}`",
                k.entry,
                k.file,
                slot.field()
            );
        }
    }
}

/// The core source file of module path `segs` (`kernels::band` → `kernels/band.rs`).
fn core_module(segs: &[&str]) -> Option<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/src");
    let rel = segs.join("/");
    [format!("{rel}.rs"), format!("{rel}/mod.rs")]
        .iter()
        .find_map(|f| std::fs::read_to_string(root.join(f)).ok())
}

#[test]
fn every_cpu_twin_is_a_function_of_core() {
    for k in KERNELS {
        let segs: Vec<&str> = k.cpu_twin.split("::").collect();
        let name = segs.last().unwrap();
        // The longest prefix that is a module (a type's associated function: one shorter).
        let src = (1..segs.len())
            .rev()
            .find_map(|n| core_module(&segs[..n]))
            .unwrap_or_else(|| panic!("kernel {}: no module for {}", k.entry, k.cpu_twin));
        assert!(
            src.contains(&format!("fn {name}(")) || src.contains(&format!("fn {name}<")),
            "kernel {}: CPU twin {} not found",
            k.entry,
            k.cpu_twin
        );
    }
}

/// The `#[test]` functions of `tests/twins.rs` and their bodies.
fn twin_tests() -> BTreeMap<String, String> {
    let src = include_str!("../../tests/twins.rs");
    let mut out = BTreeMap::new();
    let mut rest = src;
    while let Some(i) = rest.find("#[test]\nfn ") {
        let after = &rest[i + "#[test]\nfn ".len()..];
        let name = after.split('(').next().unwrap().to_string();
        let end = after.find("\n}\n").map_or(after.len(), |e| e + 3);
        out.insert(name, after[..end].to_string());
        rest = &after[end..];
    }
    out
}

#[test]
fn every_kernel_has_twin_tests_that_call_its_operations() {
    let tests = twin_tests();
    assert!(tests.len() >= 6, "twins.rs: found {:?}", tests.keys());
    for k in KERNELS {
        assert!(
            !k.twin_tests.is_empty(),
            "kernel {} has no twin test",
            k.entry
        );
        let bodies: Vec<&String> = k
            .twin_tests
            .iter()
            .map(|t| {
                tests.get(*t).unwrap_or_else(|| {
                    panic!("kernel {}: no #[test] fn {t} in tests/twins.rs", k.entry)
                })
            })
            .collect();
        for op in k.ops {
            let call = format!(".{op}(");
            assert!(
                bodies.iter().any(|b| b.contains(&call)),
                "kernel {}: none of its twin tests {:?} calls {op}",
                k.entry,
                k.twin_tests
            );
        }
    }
}

/// The checks above are meant to fail on a drifted registry; a registry entry with a
/// wrong binding, a missing accessor or a missing twin test is caught.
#[test]
fn the_checks_catch_a_drifted_entry() {
    let good = *kernel("blend");
    let e = good.reflection().unwrap();
    let kinds: Vec<BindingKind> = e.storage().map(|b| b.kind).collect();
    assert_eq!(kinds, good.bind_kinds());
    let bad = Kernel {
        binds: "r w w",
        ..good
    };
    assert_ne!(kinds, bad.bind_kinds());
    let body = shaders::FILES
        .iter()
        .find(|(f, _)| *f == "blend.wgsl")
        .unwrap()
        .1;
    assert!(accessors(body).contains(&("alpha".to_string(), 'a')));
    assert!(!accessors(body).contains(&("beta".to_string(), 'a')));
    let tests = twin_tests();
    assert!(tests.contains_key("elementwise_and_gradient_kernels"));
    assert!(!tests.contains_key("no_such_twin_test"));
    assert!(tests["elementwise_and_gradient_kernels"].contains(".blend("));
}

/// Whether `path` (`kernels::band::clamp_band`, `kernels::splat`, `field::Frames`) names a
/// module, or a function or type of a module, of `l0flow-core`.
fn resolves_in_core(path: &str) -> bool {
    let segs: Vec<&str> = path.split("::").collect();
    if core_module(&segs).is_some() {
        return true;
    }
    let name = segs.last().unwrap();
    (1..segs.len()).rev().any(|n| {
        core_module(&segs[..n]).is_some_and(|src| {
            [
                format!("fn {name}("),
                format!("fn {name}<"),
                format!("struct {name} "),
                format!("struct {name}<"),
            ]
            .iter()
            .any(|p| src.contains(p.as_str()))
        })
    })
}

/// The `kernels::…` / `solve::…` / `field::…` paths a comment names, braces expanded
/// (`kernels::ustep::{apply, residual}` → two paths).
fn core_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for root in ["kernels::", "solve::", "field::"] {
        for (i, _) in text.match_indices(root) {
            let before = text[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let rest = &text[i..];
            let end = rest
                .find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':'))
                .unwrap_or(rest.len());
            let head = rest[..end].trim_end_matches(':');
            if rest[end..].starts_with('{') && rest[..end].ends_with("::") {
                let list = &rest[end + 1..rest[end..].find('}').map_or(rest.len(), |j| end + j)];
                for item in list.split(',') {
                    let item = item.split_whitespace().next().unwrap_or("");
                    if !item.is_empty() {
                        out.push(format!("{head}::{item}"));
                    }
                }
            } else {
                out.push(head.to_string());
            }
        }
    }
    out
}

/// The twins the comments claim are real: each shader's `CPU twin` paths name functions
/// (or modules, types) of `l0flow-core`, and each CPU kernel file that names a shader
/// names one that exists, of its own name (`kernels/band.rs` ↔ `shaders/band.wgsl`).
#[test]
fn the_twins_the_comments_name_exist() {
    for (file, body) in shaders::FILES
        .iter()
        .chain([("common.wgsl", shaders::COMMON)].iter())
    {
        for line in body.lines().filter(|l| l.trim_start().starts_with("//")) {
            for p in core_paths(line) {
                assert!(resolves_in_core(&p), "{file}: `{p}` is not in l0flow-core");
            }
        }
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../core/src/kernels");
    let mut named = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
        let src = std::fs::read_to_string(&path).unwrap();
        for (i, _) in src.match_indices("shaders/") {
            let rest = &src[i + "shaders/".len()..];
            let Some(end) = rest.find(".wgsl") else {
                continue;
            };
            let shader = format!("{}.wgsl", &rest[..end]);
            if shader == "*.wgsl" {
                continue;
            }
            assert!(
                shader == "common.wgsl" || shaders::FILES.iter().any(|(f, _)| *f == shader),
                "kernels/{stem}.rs names shaders/{shader}, which does not exist"
            );
        }
        if let Some(i) = src.find("Twin of `shaders/") {
            let rest = &src[i + "Twin of `shaders/".len()..];
            let shader = &rest[..rest.find(".wgsl").unwrap()];
            assert_eq!(
                shader, stem,
                "kernels/{stem}.rs claims to be the twin of {shader}.wgsl"
            );
            named += 1;
        }
    }
    assert!(named >= 10, "only {named} kernel files name their shader");
}
