//! [`GpuBackend`]: the [`Backend`] trait over the WGSL kernels of `shaders/`.
//!
//! - Every field lives in device memory for the whole run; a vector field is four
//!   storage buffers, one per component (lavapipe binds at most 128 MiB per buffer).
//! - One compute pipeline per kernel entry point, built once; bind groups are cached by
//!   the buffers they bind and dropped at the end of each pyramid level
//!   ([`MemoryOps::end_level`]).
//! - Each kernel call writes its own uniform block and is one queue submission;
//!   reductions end with a second, single-workgroup pass (`reduce.wgsl`) and a 16-byte
//!   read-back. PCG runs its iterations in batches with α, β and the stop test on the
//!   device (`cg.wgsl`): one submission and one 32-byte read-back per batch — the only
//!   data that comes back during a solve.
//! - Workgroups are 256 invocations; past 65 535 workgroups the grid of workgroups is 2D.

use std::cell::RefCell;
use std::collections::HashMap;

use bytemuck::{Pod, Zeroable};
use l0flow_core::backend::prelude::*;
use l0flow_core::backend::{CgBatch, CgState};
use l0flow_core::kernels::ustep::OpParams;
use l0flow_core::solve::LinearWork;
use l0flow_core::{Dims, Error, Field4, Frames, Result, VecField4};
use wgpu::util::DeviceExt;

use crate::context::{AdapterPreference, GpuContext};
use crate::shaders;

mod levelset;
mod linear;
mod memory;
mod sampling;
mod vstep;

/// The uniform block of `common.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
struct Params {
    nx: u32,
    ny: u32,
    nz: u32,
    nt: u32,
    n: u32,
    mx: u32,
    my: u32,
    mz: u32,
    mt: u32,
    count: u32,
    t_src: u32,
    t_out: u32,
    a: f32,
    b: f32,
    c: f32,
    d: f32,
    t_all: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

impl Params {
    fn grid(d: Dims) -> Self {
        Params {
            nx: d.nx as u32,
            ny: d.ny as u32,
            nz: d.nz as u32,
            nt: d.nt as u32,
            n: d.len() as u32,
            ..Default::default()
        }
    }
    fn with(mut self, a: f32, b: f32, c: f32) -> Self {
        self.a = a;
        self.b = b;
        self.c = c;
        self
    }
    /// The blocks of one animation a windowed kernel reads and writes (`field::Frames`).
    fn frames(mut self, f: Frames) -> Self {
        self.t_src = f.src as u32;
        self.t_out = f.out as u32;
        self.t_all = f.nt as u32;
        self
    }
    fn second(mut self, d: Dims) -> Self {
        self.mx = d.nx as u32;
        self.my = d.ny as u32;
        self.mz = d.nz as u32;
        self.mt = d.nt as u32;
        self
    }
}

/// (file, entry point, binding numbers in the order callers pass buffers).
const KERNELS: &[(&str, &str, &[u32])] = &[
    ("band.wgsl", "clamp_band", &[1, 2]),
    ("grad.wgsl", "gradient", &[1, 2, 3, 4, 5]),
    ("warp.wgsl", "warp", &[1, 2, 3, 4, 5, 6]),
    (
        "compose.wgsl",
        "compose",
        &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
    ),
    (
        "compose.wgsl",
        "warp_composed",
        &[1, 2, 3, 4, 5, 6, 7, 8, 13, 14],
    ),
    ("metric.wgsl", "error_partials", &[1, 2, 3]),
    ("reduce.wgsl", "reduce", &[1, 2]),
    ("resample.wgsl", "restrict_level", &[1, 2]),
    ("resample.wgsl", "prolong_level", &[3, 4, 5, 6, 7, 8, 9, 10]),
    ("blend.wgsl", "blend", &[1, 2, 3]),
    ("splat.wgsl", "splat_clear", &[6, 7, 8, 9, 10, 11]),
    ("splat.wgsl", "splat_key", &[1, 2, 3, 4, 5, 6]),
    (
        "splat.wgsl",
        "splat_accumulate",
        &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11],
    ),
    (
        "splat.wgsl",
        "splat_resolve",
        &[7, 8, 9, 10, 11, 12, 13, 14, 15],
    ),
    (
        "splat.wgsl",
        "fill_holes",
        &[16, 17, 18, 19, 20, 21, 22, 23, 12, 13, 14, 15],
    ),
    ("vecops.wgsl", "mean_vector", &[1, 2, 3, 4, 5, 6, 7, 8]),
    ("vecops.wgsl", "xpay", &[1, 2, 3, 4, 5, 6, 7, 8]),
    ("vecops.wgsl", "axpy", &[1, 2, 3, 4, 5, 6, 7, 8]),
    ("dot.wgsl", "dot_partials", &[1, 2, 3, 4, 5, 6, 7, 8, 9]),
    (
        "ustep.wgsl",
        "apply",
        &[1, 2, 3, 4, 5, 6, 7, 8, 13, 14, 15, 16, 17],
    ),
    (
        "ustep.wgsl",
        "residual",
        &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17],
    ),
    (
        "ustep.wgsl",
        "precondition",
        &[1, 2, 3, 4, 9, 10, 11, 12, 13, 14, 15, 16, 17],
    ),
    (
        "ustep.wgsl",
        "jacobi_sweep",
        &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16],
    ),
    ("rhs.wgsl", "data_rhs", &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10]),
    ("vstep.wgsl", "vstep_mask", &[1, 2, 3, 4, 5, 6]),
    ("vstep.wgsl", "add_dtv", &[1, 2, 3, 4, 7, 8, 9, 10, 11]),
    ("project.wgsl", "project_step", &[1, 2, 3, 4, 5, 6]),
    ("cg.wgsl", "cg_alpha", &[1, 11]),
    ("cg.wgsl", "cg_beta", &[2, 11]),
    ("cg.wgsl", "cg_step_x", &[3, 4, 5, 6, 7, 8, 9, 10, 11]),
    ("cg.wgsl", "cg_step_r", &[3, 4, 5, 6, 7, 8, 9, 10, 11]),
    ("cg.wgsl", "cg_direction", &[3, 4, 5, 6, 7, 8, 9, 10, 11]),
];

struct Kernel {
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    bindings: &'static [u32],
    uniform: wgpu::Buffer,
}

/// A scalar field on the device.
pub struct GpuScalar {
    buf: wgpu::Buffer,
    dims: Dims,
}

/// A vector field on the device: one buffer per component.
pub struct GpuVector {
    comps: [wgpu::Buffer; 4],
    dims: Dims,
}

/// The forward splat's accumulators on the device: a key, four flow sums and a weight
/// sum per cell (u32 / i32 atomics), one buffer each.
pub struct GpuSplat {
    key: wgpu::Buffer,
    acc: [wgpu::Buffer; 4],
    weight: wgpu::Buffer,
    dims: Dims,
}

impl GpuSplat {
    fn all(&self) -> [&wgpu::Buffer; 6] {
        [
            &self.key,
            &self.acc[0],
            &self.acc[1],
            &self.acc[2],
            &self.acc[3],
            &self.weight,
        ]
    }
}

/// The v-step mask on the device (one u32 per cell).
pub struct GpuMask {
    buf: wgpu::Buffer,
}

impl GpuVector {
    fn refs(&self) -> [&wgpu::Buffer; 4] {
        [
            &self.comps[0],
            &self.comps[1],
            &self.comps[2],
            &self.comps[3],
        ]
    }
}

/// The wgpu backend.
pub struct GpuBackend {
    ctx: GpuContext,
    kernels: HashMap<&'static str, Kernel>,
    bind_groups: RefCell<HashMap<(&'static str, Vec<wgpu::Buffer>), wgpu::BindGroup>>,
    partials: RefCell<wgpu::Buffer>,
    result: wgpu::Buffer,
    /// The reductions CG's device-side scalars read: `d·Ad`, and `(r·z, r·r)`.
    dq_sum: wgpu::Buffer,
    rz_sum: wgpu::Buffer,
    /// CG's state (`cg.wgsl`): `(r·z, r·r, α, β)`, `(stop, iterations, target, d·Ad)`.
    cg_state: wgpu::Buffer,
    readback: wgpu::Buffer,
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

impl GpuBackend {
    /// Opens an adapter and builds every kernel.
    pub fn new(pref: AdapterPreference) -> Result<Self> {
        let ctx = GpuContext::new(pref)?;
        let dev = &ctx.device;
        let mut modules = HashMap::new();
        let mut kernels = HashMap::new();
        for &(file, entry, bindings) in KERNELS {
            let module = modules.entry(file).or_insert_with(|| {
                dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(file),
                    source: wgpu::ShaderSource::Wgsl(shaders::source(file).into()),
                })
            });
            let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            });
            let layout = pipeline.get_bind_group_layout(0);
            let uniform = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(entry),
                size: std::mem::size_of::<Params>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            kernels.insert(
                entry,
                Kernel {
                    pipeline,
                    layout,
                    bindings,
                    uniform,
                },
            );
        }
        let partials = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("partials"),
            size: 16 * 1024,
            usage: STORAGE,
            mapped_at_creation: false,
        });
        let small = |label, size| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: STORAGE,
                mapped_at_creation: false,
            })
        };
        let result = small("result", 16);
        let dq_sum = small("dq_sum", 16);
        let rz_sum = small("rz_sum", 16);
        let cg_state = small("cg_state", 32);
        let readback = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: 32,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        ctx.check()?;
        Ok(GpuBackend {
            ctx,
            kernels,
            bind_groups: RefCell::new(HashMap::new()),
            partials: RefCell::new(partials),
            result,
            dq_sum,
            rz_sum,
            cg_state,
            readback,
        })
    }

    /// The adapter's name and type.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.ctx.info
    }

    /// The limits the device was opened with (the adapter's own).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.ctx.limits
    }

    /// Workgroup grid for `cells` invocations: 1D up to the per-dimension limit, then 2D.
    fn groups(&self, cells: usize) -> (u32, u32) {
        let g = cells.div_ceil(256).max(1) as u64;
        let max = self.ctx.limits.max_compute_workgroups_per_dimension as u64;
        if g <= max {
            (g as u32, 1)
        } else {
            (max as u32, g.div_ceil(max) as u32)
        }
    }

    fn bind_group(&self, name: &'static str, bufs: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let key = (name, bufs.iter().map(|b| (*b).clone()).collect::<Vec<_>>());
        if let Some(bg) = self.bind_groups.borrow().get(&key) {
            return bg.clone();
        }
        let k = &self.kernels[name];
        assert_eq!(k.bindings.len(), bufs.len(), "kernel {name}: buffer count");
        let mut entries = vec![wgpu::BindGroupEntry {
            binding: 0,
            resource: k.uniform.as_entire_binding(),
        }];
        for (b, buf) in k.bindings.iter().zip(bufs) {
            entries.push(wgpu::BindGroupEntry {
                binding: *b,
                resource: buf.as_entire_binding(),
            });
        }
        let bg = self
            .ctx
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(name),
                layout: &k.layout,
                entries: &entries,
            });
        self.bind_groups.borrow_mut().insert(key, bg.clone());
        bg
    }

    /// Encodes one dispatch of `name` over `cells` invocations into `enc`.
    fn encode(
        &self,
        enc: &mut wgpu::CommandEncoder,
        name: &'static str,
        p: Params,
        bufs: &[&wgpu::Buffer],
        cells: usize,
    ) -> u32 {
        let k = &self.kernels[name];
        self.ctx
            .queue
            .write_buffer(&k.uniform, 0, bytemuck::bytes_of(&p));
        let bg = self.bind_group(name, bufs);
        let (gx, gy) = self.groups(cells);
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(name),
            timestamp_writes: None,
        });
        pass.set_pipeline(&k.pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(gx, gy, 1);
        gx * gy
    }

    fn encoder(&self) -> wgpu::CommandEncoder {
        self.ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
    }

    /// Runs one kernel (one submission).
    fn run(&self, name: &'static str, p: Params, bufs: &[&wgpu::Buffer]) {
        let mut enc = self.encoder();
        self.encode(&mut enc, name, p, bufs, p.n as usize);
        self.ctx.queue.submit([enc.finish()]);
    }

    /// A partials buffer for `groups` workgroups (grown on demand).
    fn partials(&self, groups: u32) -> wgpu::Buffer {
        let need = 16 * groups as u64;
        if self.partials.borrow().size() < need {
            let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("partials"),
                size: need.next_power_of_two(),
                usage: STORAGE,
                mapped_at_creation: false,
            });
            // Bind groups that hold the old buffer are stale now.
            self.bind_groups.borrow_mut().clear();
            *self.partials.borrow_mut() = buf;
        }
        self.partials.borrow().clone()
    }

    /// Runs a kernel whose last binding is a partials buffer, sums the partials in a
    /// second pass and reads the four sums back.
    fn run_reduce(&self, name: &'static str, p: Params, bufs: &[&wgpu::Buffer]) -> [f64; 4] {
        let mut enc = self.encoder();
        self.encode_reduce(&mut enc, name, p, bufs, &self.result);
        enc.copy_buffer_to_buffer(&self.result, 0, &self.readback, 0, 16);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = self.read_buffer(&self.readback, 16);
        let v: &[f32] = bytemuck::cast_slice(&bytes);
        [v[0] as f64, v[1] as f64, v[2] as f64, v[3] as f64]
    }

    /// Encodes a kernel whose last binding is a partials buffer, then the single-workgroup
    /// pass that sums the partials (in a fixed order) into `dest[0]`.
    fn encode_reduce(
        &self,
        enc: &mut wgpu::CommandEncoder,
        name: &'static str,
        p: Params,
        bufs: &[&wgpu::Buffer],
        dest: &wgpu::Buffer,
    ) {
        let (gx, gy) = self.groups(p.n as usize);
        let partials = self.partials(gx * gy);
        let mut all: Vec<&wgpu::Buffer> = bufs.to_vec();
        all.push(&partials);
        let groups = self.encode(enc, name, p, &all, p.n as usize);
        let rp = Params {
            count: groups,
            n: 256,
            ..Default::default()
        };
        self.encode(enc, "reduce", rp, &[&partials, dest], 1);
    }

    /// Maps a MAP_READ buffer and copies its first `len` bytes out.
    fn read_buffer(&self, buf: &wgpu::Buffer, len: u64) -> Vec<u8> {
        let slice = buf.slice(0..len);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        let _ = self.ctx.device.poll(wgpu::PollType::wait_indefinitely());
        let ok = matches!(rx.recv(), Ok(Ok(())));
        let out = if ok {
            match slice.get_mapped_range() {
                Ok(view) => view.to_vec(),
                Err(_) => vec![0xff; len as usize],
            }
        } else {
            // A failed map leaves NaNs, which the solvers report as a numerical failure.
            vec![0xff; len as usize]
        };
        if ok {
            buf.unmap();
        }
        out
    }

    fn alloc(&self, label: &str, bytes: u64, contents: Option<&[u8]>) -> Result<wgpu::Buffer> {
        let lim = &self.ctx.limits;
        if bytes > lim.max_storage_buffer_binding_size || bytes > lim.max_buffer_size {
            return Err(Error::Backend(format!(
                "{label} needs a {} MiB buffer but the GPU adapter {} binds at most {} MiB: use a coarser grid, or --backend cpu",
                bytes >> 20,
                self.ctx.info.name,
                lim.max_storage_buffer_binding_size.min(lim.max_buffer_size) >> 20
            )));
        }
        let scope = self
            .ctx
            .device
            .push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let buf = match contents {
            Some(data) => self
                .ctx
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: data,
                    usage: STORAGE,
                }),
            None => self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: bytes.max(4),
                usage: STORAGE,
                mapped_at_creation: false,
            }),
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Backend(format!(
                "GPU out of memory allocating {} MiB for {label} on {}: {e}; use a coarser grid or --backend cpu",
                bytes >> 20,
                self.ctx.info.name
            )));
        }
        Ok(buf)
    }

    /// The splat passes run over the source block (`psi`, `u`: the dispatch grid) into the
    /// accumulators of the output block (the second grid).
    fn splat_params(s: &GpuSplat, psi: &GpuScalar, u: &GpuVector, f: Frames) -> Params {
        let (ds, d) = (psi.dims, s.dims);
        assert!(
            u.dims == ds && (ds.nx, ds.ny, ds.nz) == (d.nx, d.ny, d.nz) && f.fits(ds.nt, d.nt),
            "splat: source block {ds} into {d}, {f:?}"
        );
        Params::grid(ds).second(d).frames(f)
    }

    fn check_cells(dims: Dims) -> Result<()> {
        if dims.len() >= u32::MAX as usize / 2 {
            return Err(Error::Backend(format!(
                "grid {dims} has too many cells for the GPU backend"
            )));
        }
        Ok(())
    }

    fn download(&self, buf: &wgpu::Buffer, n: usize) -> Vec<f32> {
        let bytes = 4 * n as u64;
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("download"),
            size: bytes.max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.encoder();
        enc.copy_buffer_to_buffer(buf, 0, &staging, 0, bytes);
        self.ctx.queue.submit([enc.finish()]);
        let raw = self.read_buffer(&staging, bytes);
        bytemuck::cast_slice(&raw).to_vec()
    }
}

/// The buffers of `vs`, then CG's state buffer.
fn with_state<'a>(vs: &[&'a GpuVector], state: &'a wgpu::Buffer) -> Vec<&'a wgpu::Buffer> {
    let mut b = vec_bufs(vs);
    b.push(state);
    b
}

fn vec_bufs<'a>(vs: &[&'a GpuVector]) -> Vec<&'a wgpu::Buffer> {
    vs.iter().flat_map(|v| v.refs()).collect()
}

impl Buffers for GpuBackend {
    type Scalar = GpuScalar;
    type Vector = GpuVector;
    type Mask = GpuMask;
    type Splat = GpuSplat;
}
