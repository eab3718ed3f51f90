//! The kernel registry: every WGSL entry point the GPU backend runs, with its file, its
//! CPU twin in `l0flow-core`, the backend operations it implements (all or part of), the
//! names of its uniform scalars, what the Rust side binds, and the twin tests that compare
//! it with the CPU.
//!
//! The backend builds one pipeline per entry here, with the bind-group layout naga
//! reflects from the shader ([`crate::shaders::reflect`]); nothing is numbered by hand.
//! The tests below check, with no GPU, that the registry and the code agree: every
//! backend operation has a kernel ([`l0flow_core::profile::OPERATIONS`]), every entry
//! point of every shader is registered, each file validates, what the Rust side binds has
//! the count and kinds the shader declares, each scalar has its named accessor in the
//! shader, each CPU twin exists, and each kernel's twin tests exist in
//! `tests/twins.rs` and call its operations.

use crate::shaders::{self, BindingKind};

/// A slot of the uniform block's kernel scalars (`common.wgsl`'s `Params.a` … `d`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// `P.a`.
    A,
    /// `P.b`.
    B,
    /// `P.c`.
    C,
    /// `P.d`.
    D,
}

impl Slot {
    /// The slot's index in the uniform block's four scalars.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// One kernel: a WGSL entry point and what pairs it with the rest of l0flow.
#[derive(Clone, Copy, Debug)]
pub struct Kernel {
    /// The entry point, and the name the backend runs it by.
    pub entry: &'static str,
    /// Its file in `shaders/`.
    pub file: &'static str,
    /// The CPU twin: a function of `l0flow_core`, by path.
    pub cpu_twin: &'static str,
    /// The backend operations this kernel implements, alone or with others.
    pub ops: &'static [&'static str],
    /// The kernel's scalars by name, and the uniform slot each one takes; the shader
    /// reads each through `fn NAME() -> f32 { return P.SLOT; }`.
    pub scalars: &'static [(&'static str, Slot)],
    /// What the Rust side binds after the uniform block, in the order it passes buffers
    /// (which is binding order): `r` a buffer the kernel only reads, `w` one it writes;
    /// spaces group the buffers of a vector field.
    pub binds: &'static str,
    /// The tests of `crates/gpu/tests/twins.rs` that compare it with its CPU twin.
    pub twin_tests: &'static [&'static str],
}

impl Kernel {
    /// [`Kernel::binds`] as binding kinds, in order.
    pub fn bind_kinds(&self) -> Vec<BindingKind> {
        self.binds
            .chars()
            .filter(|c| !c.is_whitespace())
            .map(|c| match c {
                'r' => BindingKind::Read,
                'w' => BindingKind::ReadWrite,
                other => panic!("kernel {}: bind kind {other:?}", self.entry),
            })
            .collect()
    }

    /// The uniform slot of the scalar `name`.
    pub fn slot(&self, name: &str) -> Option<Slot> {
        self.scalars
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, s)| s)
    }

    /// The shader's reflection of this entry point.
    pub fn reflection(&self) -> Option<&'static shaders::EntryPoint> {
        shaders::entry_point(self.file, self.entry)
    }
}

use Slot::*;

const ELEMENTWISE: &str = "elementwise_and_gradient_kernels";
const INTERPOLATING: &str = "interpolating_kernels";
const USTEP_VSTEP: &str = "ustep_and_vstep_kernels";
const BLOCKS: &str = "block_kernels";
const SPLAT: &str = "splat_kernels";
const SPLAT_LIST: &str = "listed_sources_splat_as_their_frames";
const CG: &str = "cg_batches_match_the_host_loop";
const HALF: &str = "half_cg_kernels";
const SPACE: &str = "space_kernels";

/// Every kernel the GPU backend runs.
pub const KERNELS: &[Kernel] = &[
    // band.wgsl
    Kernel {
        entry: "clamp_band",
        file: "band.wgsl",
        cpu_twin: "kernels::band::clamp_band",
        ops: &["clamp_band"],
        scalars: &[("band", A)],
        binds: "r w",
        twin_tests: &[ELEMENTWISE],
    },
    // grad.wgsl
    Kernel {
        entry: "gradient",
        file: "grad.wgsl",
        cpu_twin: "kernels::grad::gradient",
        ops: &["gradient"],
        scalars: &[],
        binds: "r wwww",
        twin_tests: &[ELEMENTWISE],
    },
    // warp.wgsl
    Kernel {
        entry: "warp",
        file: "warp.wgsl",
        cpu_twin: "kernels::warp::warp_frames",
        ops: &["warp", "warp_frames"],
        scalars: &[("alpha", A)],
        binds: "r rrrr w",
        twin_tests: &[INTERPOLATING, BLOCKS],
    },
    Kernel {
        entry: "rewarp",
        file: "warp.wgsl",
        cpu_twin: "kernels::warp::rewarp_frames",
        ops: &["rewarp_frames"],
        scalars: &[("alpha", A)],
        binds: "r rrrr w rrrr",
        twin_tests: &[BLOCKS],
    },
    // compose.wgsl
    Kernel {
        entry: "compose",
        file: "compose.wgsl",
        cpu_twin: "kernels::compose::compose",
        ops: &["compose"],
        scalars: &[],
        binds: "rrrr rrrr wwww",
        twin_tests: &[INTERPOLATING],
    },
    // metric.wgsl
    Kernel {
        entry: "error_partials",
        file: "metric.wgsl",
        cpu_twin: "kernels::metric::error",
        ops: &["error"],
        scalars: &[],
        binds: "r r w",
        twin_tests: &[ELEMENTWISE],
    },
    // reduce.wgsl: the second pass of every reduction.
    Kernel {
        entry: "reduce",
        file: "reduce.wgsl",
        cpu_twin: "kernels::par_plane_sum",
        ops: &[
            "error",
            "dot",
            "apply",
            "residual",
            "precondition",
            "vstep_mask",
            "to_half",
            "apply_half",
            "residual_half",
            "precondition_half",
            "cg_update_half",
            "cg_iterations",
        ],
        scalars: &[],
        binds: "r w",
        twin_tests: &[ELEMENTWISE, USTEP_VSTEP, HALF, CG],
    },
    // resample.wgsl
    Kernel {
        entry: "restrict_level",
        file: "resample.wgsl",
        cpu_twin: "kernels::resample::restrict",
        ops: &["restrict", "restrict_vector"],
        scalars: &[("scale", A)],
        binds: "r w",
        twin_tests: &[ELEMENTWISE, INTERPOLATING],
    },
    Kernel {
        entry: "prolong_level",
        file: "resample.wgsl",
        cpu_twin: "kernels::resample::prolong",
        ops: &["prolong"],
        scalars: &[],
        binds: "rrrr wwww",
        twin_tests: &[INTERPOLATING],
    },
    // blend.wgsl
    Kernel {
        entry: "blend",
        file: "blend.wgsl",
        cpu_twin: "kernels::blend::blend",
        ops: &["blend"],
        scalars: &[("alpha", A)],
        binds: "r r w",
        twin_tests: &[ELEMENTWISE],
    },
    // splat.wgsl: key, four flow sums and the weight sum are atomics, declared read_write.
    Kernel {
        entry: "splat_clear",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::SplatBuffers::new",
        ops: &["splat", "splat_fields"],
        scalars: &[],
        binds: "w wwww w",
        twin_tests: &[SPLAT, BLOCKS, SPACE],
    },
    Kernel {
        entry: "splat_key",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_key",
        ops: &["splat_key"],
        scalars: &[("shift", A), ("ceiling", D)],
        binds: "r rrrr w",
        twin_tests: &[SPLAT, BLOCKS],
    },
    Kernel {
        entry: "splat_accumulate",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_accumulate",
        ops: &["splat_accumulate"],
        scalars: &[("shift", A), ("gain", B), ("accept", C), ("ceiling", D)],
        binds: "r rrrr w wwww w",
        twin_tests: &[SPLAT, BLOCKS],
    },
    Kernel {
        entry: "splat_key_list",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_key_list",
        ops: &["splat_key_list"],
        scalars: &[("shift", A), ("ceiling", D)],
        binds: "r rrrr w rrrr",
        twin_tests: &[SPLAT_LIST],
    },
    Kernel {
        entry: "splat_accumulate_list",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_accumulate_list",
        ops: &["splat_accumulate_list"],
        scalars: &[("shift", A), ("gain", B), ("accept", C), ("ceiling", D)],
        binds: "r rrrr w wwww w rrrr",
        twin_tests: &[SPLAT_LIST],
    },
    Kernel {
        entry: "splat_resolve",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_resolve",
        ops: &["splat_resolve", "splat_resolve_field"],
        scalars: &[],
        binds: "wwww w wwww",
        twin_tests: &[SPLAT, BLOCKS, SPACE],
    },
    Kernel {
        entry: "splat_carry",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::splat_carry",
        ops: &["splat_carry"],
        scalars: &[("shift", A), ("gain", B), ("accept", C), ("ceiling", D)],
        binds: "r rrrr w wwww w rrrr",
        twin_tests: &[SPACE],
    },
    Kernel {
        entry: "fill_holes",
        file: "splat.wgsl",
        cpu_twin: "kernels::splat::fill_holes",
        ops: &["fill_holes", "fill_holes_passes"],
        scalars: &[("last_pass", D)],
        // out, src, fallback.
        binds: "wwww rrrr rrrr",
        twin_tests: &[SPLAT],
    },
    // vecops.wgsl
    Kernel {
        entry: "mean_vector",
        file: "vecops.wgsl",
        cpu_twin: "kernels::vecops::mean_vector",
        ops: &["mean_vector"],
        scalars: &[],
        binds: "rrrr wwww",
        twin_tests: &[ELEMENTWISE],
    },
    Kernel {
        entry: "xpay",
        file: "vecops.wgsl",
        cpu_twin: "kernels::vecops::xpay",
        ops: &["xpay"],
        scalars: &[("beta", A)],
        binds: "rrrr wwww",
        twin_tests: &[ELEMENTWISE],
    },
    Kernel {
        entry: "axpy",
        file: "vecops.wgsl",
        cpu_twin: "kernels::ustep::cg_update",
        ops: &["cg_update"],
        scalars: &[("alpha", A)],
        binds: "rrrr wwww",
        twin_tests: &[USTEP_VSTEP],
    },
    Kernel {
        entry: "axpy_vector",
        file: "vecops.wgsl",
        cpu_twin: "kernels::vecops::axpy",
        ops: &["axpy_vector"],
        scalars: &[("alpha", A)],
        binds: "rrrr wwww",
        twin_tests: &[SPACE],
    },
    // dot.wgsl
    Kernel {
        entry: "dot_partials",
        file: "dot.wgsl",
        cpu_twin: "kernels::dot::dot",
        ops: &["dot", "all_finite"],
        scalars: &[],
        binds: "rrrr rrrr w",
        twin_tests: &[ELEMENTWISE],
    },
    // ustep.wgsl
    Kernel {
        entry: "apply",
        file: "ustep.wgsl",
        cpu_twin: "kernels::ustep::apply",
        ops: &["apply"],
        scalars: &[("beta_t", A), ("beta", B), ("beta_time", D)],
        // g, x, out, partials.
        binds: "rrrr rrrr wwww w",
        twin_tests: &[USTEP_VSTEP],
    },
    Kernel {
        entry: "residual",
        file: "ustep.wgsl",
        cpu_twin: "kernels::ustep::residual",
        ops: &["residual"],
        scalars: &[("beta_t", A), ("beta", B), ("beta_time", D)],
        // g, x, b, out, partials.
        binds: "rrrr rrrr rrrr wwww w",
        twin_tests: &[USTEP_VSTEP],
    },
    Kernel {
        entry: "precondition",
        file: "ustep.wgsl",
        cpu_twin: "kernels::ustep::precondition",
        ops: &["precondition", "cg_update"],
        scalars: &[("beta_t", A), ("beta", B), ("beta_time", D)],
        // g, r, z, partials.
        binds: "rrrr rrrr wwww w",
        twin_tests: &[USTEP_VSTEP],
    },
    Kernel {
        entry: "jacobi_sweep",
        file: "ustep.wgsl",
        cpu_twin: "kernels::ustep::jacobi_sweep",
        ops: &["jacobi_sweep"],
        scalars: &[("beta_t", A), ("beta", B), ("omega", C), ("beta_time", D)],
        // g, x, b, out.
        binds: "rrrr rrrr rrrr wwww",
        twin_tests: &[USTEP_VSTEP],
    },
    // rhs.wgsl
    Kernel {
        entry: "data_rhs",
        file: "rhs.wgsl",
        cpu_twin: "kernels::rhs::data_rhs",
        ops: &["data_rhs"],
        scalars: &[],
        binds: "rrrr r r wwww",
        twin_tests: &[ELEMENTWISE],
    },
    // vstep.wgsl
    Kernel {
        entry: "vstep_mask",
        file: "vstep.wgsl",
        cpu_twin: "kernels::vstep::vstep_mask",
        ops: &["vstep_mask"],
        scalars: &[("threshold", A)],
        // u, mask, partials.
        binds: "rrrr w w",
        twin_tests: &[USTEP_VSTEP],
    },
    Kernel {
        entry: "add_dtv",
        file: "vstep.wgsl",
        cpu_twin: "kernels::vstep::add_dtv",
        ops: &["add_dtv"],
        scalars: &[("beta_a", A)],
        // u, mask, b.
        binds: "rrrr r wwww",
        twin_tests: &[USTEP_VSTEP],
    },
    // project.wgsl
    Kernel {
        entry: "project_step",
        file: "project.wgsl",
        cpu_twin: "kernels::project::project_step",
        ops: &["project_step"],
        scalars: &[("band", A), ("max_step", B)],
        binds: "r r wwww",
        twin_tests: &[INTERPOLATING],
    },
    // cg.wgsl: α, β and the stop test on the device; the state buffer is the last binding.
    Kernel {
        entry: "cg_alpha",
        file: "cg.wgsl",
        cpu_twin: "solve::pcg::cg_iterations_on_host",
        ops: &["cg_iterations"],
        scalars: &[],
        binds: "r w",
        twin_tests: &[CG],
    },
    Kernel {
        entry: "cg_beta",
        file: "cg.wgsl",
        cpu_twin: "solve::pcg::cg_iterations_on_host",
        ops: &["cg_iterations"],
        scalars: &[],
        binds: "r w",
        twin_tests: &[CG],
    },
    // half_cg.wgsl: PCG's kernels on 16-bit vectors (two cells a u32 word); the cg_*
    // entries are the device-side steps of cg_iterations, with cg.wgsl's state buffer last.
    Kernel {
        entry: "to_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::to_half",
        ops: &["to_half"],
        scalars: &[("inv_scale", C)],
        // src, dst, partials.
        binds: "rrrr wwww w",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "from_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::from_half",
        ops: &["from_half"],
        scalars: &[("scale", A)],
        // src, dst.
        binds: "rrrr wwww",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "apply_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::apply",
        ops: &["apply_half", "cg_iterations"],
        scalars: &[("beta_t", A), ("beta", B), ("beta_time", D)],
        // g, d, q, partials.
        binds: "rrrr rrrr wwww w",
        twin_tests: &[HALF, CG],
    },
    Kernel {
        entry: "residual_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::residual",
        ops: &["residual_half"],
        scalars: &[
            ("beta_t", A),
            ("beta", B),
            ("inv_scale", C),
            ("beta_time", D),
        ],
        // g, x, b, r, partials.
        binds: "rrrr rrrr rrrr wwww w",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "precondition_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::precondition",
        ops: &["precondition_half", "cg_update_half", "cg_iterations"],
        scalars: &[("beta_t", A), ("beta", B), ("beta_time", D)],
        // g, r, z, partials.
        binds: "rrrr rrrr wwww w",
        twin_tests: &[HALF, CG],
    },
    Kernel {
        entry: "update_x_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::cg_update",
        ops: &["cg_update_half"],
        scalars: &[("alpha_x", A)],
        // d, x.
        binds: "rrrr wwww",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "update_r_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::cg_update",
        ops: &["cg_update_half"],
        scalars: &[("alpha", A)],
        // q, r.
        binds: "rrrr wwww",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "xpay_half",
        file: "half_cg.wgsl",
        cpu_twin: "kernels::half_cg::xpay",
        ops: &["xpay_half"],
        scalars: &[("beta_d", A)],
        // z, d.
        binds: "rrrr wwww",
        twin_tests: &[HALF],
    },
    Kernel {
        entry: "cg_step_x_half",
        file: "half_cg.wgsl",
        cpu_twin: "solve::pcg::cg_iterations_on_host",
        ops: &["cg_iterations"],
        scalars: &[("scale", A)],
        // d, x, state.
        binds: "rrrr wwww w",
        twin_tests: &[CG],
    },
    Kernel {
        entry: "cg_step_r_half",
        file: "half_cg.wgsl",
        cpu_twin: "solve::pcg::cg_iterations_on_host",
        ops: &["cg_iterations"],
        scalars: &[],
        // q, r, state.
        binds: "rrrr wwww w",
        twin_tests: &[CG],
    },
    Kernel {
        entry: "cg_direction_half",
        file: "half_cg.wgsl",
        cpu_twin: "solve::pcg::cg_iterations_on_host",
        ops: &["cg_iterations"],
        scalars: &[],
        // z, d, state.
        binds: "rrrr wwww w",
        twin_tests: &[CG],
    },
];

/// The most storage buffers one kernel binds, from the shaders' reflection: the adapter
/// limit the backend needs.
pub fn storage_buffers_needed() -> u32 {
    KERNELS
        .iter()
        .filter_map(|k| k.reflection())
        .map(|e| e.storage().count() as u32)
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests;
