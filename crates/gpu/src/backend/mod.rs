//! [`GpuBackend`]: the [`Backend`] families over the WGSL kernels
//! of `shaders/`, one file per family (`memory`, `sampling`, `linear`, `vstep`,
//! `levelset`) as in `l0flow_core::backend`.
//!
//! - Every field lives in device memory for the whole run; a vector field is four
//!   storage buffers, one per component (lavapipe binds at most 128 MiB per buffer).
//!   PCG's vectors are 16-bit ([`GpuHalfVector`]): two cells a `u32` word, and their
//!   kernels (`half_cg.wgsl`) run one invocation a word.
//! - One compute pipeline per [`registry`] entry, built once, with the bind-group layout
//!   naga reflects from its entry point ([`shaders::reflect`]): callers pass buffers in
//!   binding order and name the kernel's scalars; no binding is numbered by hand. Bind
//!   groups are cached by the buffers they bind and dropped at the end of each pyramid
//!   level ([`MemoryOps::end_level`]).
//! - Each kernel call writes its own uniform block and is one queue submission;
//!   reductions end with a second, single-workgroup pass (`reduce.wgsl`) and a 16-byte
//!   read-back. PCG runs its iterations in batches with α, β and the stop test on the
//!   device (`cg.wgsl`, `half_cg.wgsl`): one submission and one 32-byte read-back per
//!   batch — the only data that comes back during a solve.
//! - Workgroups are the reflected `@workgroup_size` (256 invocations for the kernels
//!   over cells); past 65 535 workgroups the grid of workgroups is 2D.

use std::cell::RefCell;
use std::collections::HashMap;

use bytemuck::{Pod, Zeroable};
use l0flow_core::backend::prelude::*;
use l0flow_core::backend::{CgBatch, CgState};
use l0flow_core::kernels::ustep::OpParams;
use l0flow_core::solve::PcgWork;
use l0flow_core::{Dims, Error, Field4, Frames, Result, VecField4};
use wgpu::util::DeviceExt;

use crate::context::{AdapterPreference, GpuContext};
use crate::registry;
use crate::shaders::{self, BindingKind};

mod levelset;
mod linear;
mod memory;
mod sampling;
mod vstep;

/// The uniform block of `common.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct Params {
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
    /// The kernel's scalars (`Params.a` … `d`), set by name ([`registry::Kernel::scalars`]).
    scalars: [f32; 4],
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
    /// The uniform block of `kernel` with its scalars set by name; every scalar the
    /// registry names must be given, and no other.
    fn named(mut self, kernel: &registry::Kernel, scalars: &[(&str, f32)]) -> Self {
        assert_eq!(
            scalars.len(),
            kernel.scalars.len(),
            "kernel {}: scalars {:?}, the registry names {:?}",
            kernel.entry,
            scalars,
            kernel.scalars
        );
        for &(name, v) in scalars {
            let slot = kernel
                .slot(name)
                .unwrap_or_else(|| panic!("kernel {}: no scalar {name}", kernel.entry));
            self.scalars[slot.index()] = v;
        }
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

/// One kernel's pipeline, built from its registry entry and its reflection.
struct Kernel {
    spec: &'static registry::Kernel,
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    /// The uniform block's binding, if the entry point reads it.
    uniform_binding: Option<u32>,
    /// The storage bindings, in the order callers pass buffers (binding order).
    storage: Vec<u32>,
    /// Invocations per workgroup.
    workgroup: u32,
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

/// A 16-bit vector field on the device (PCG's `r`, `z`, `d`, `q`): one buffer per
/// component, each an `array<u32>` of two IEEE binary16 cells a word — cell `2w` in the
/// low half of word `w`, `2w + 1` in the high half (WGSL's `pack2x16float` order) —
/// `⌈n/2⌉` words, at least one. The high half of an odd grid's last word is always 0.
pub struct GpuHalfVector {
    bufs: [wgpu::Buffer; 4],
    dims: Dims,
}

impl GpuHalfVector {
    fn refs(&self) -> [&wgpu::Buffer; 4] {
        [&self.bufs[0], &self.bufs[1], &self.bufs[2], &self.bufs[3]]
    }
}

/// The words of a 16-bit field of `dims`: the invocations of its kernels.
fn words(dims: Dims) -> usize {
    dims.len().div_ceil(2)
}

/// The forward splat's accumulators on the device: a key, four flow sums and a weight
/// sum per cell (u32 / i32 atomics), one buffer each, and the sources' ceiling
/// ([`l0flow_core::kernels::splat::SplatBuffers::with_ceiling`]).
pub struct GpuSplat {
    key: wgpu::Buffer,
    acc: [wgpu::Buffer; 4],
    weight: wgpu::Buffer,
    dims: Dims,
    ceiling: f32,
    /// The carried fields' sums (`splat_fields`), four buffers a field.
    extra: Vec<[wgpu::Buffer; 4]>,
    /// Where the weights of the passes after a carried field's first go (they are the
    /// first's again).
    scratch: Option<wgpu::Buffer>,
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
        for spec in registry::KERNELS {
            let (file, entry) = (spec.file, spec.entry);
            let refl = spec
                .reflection()
                .unwrap_or_else(|| panic!("kernel {entry}: no entry point in {file}"));
            let module = modules.entry(file).or_insert_with(|| {
                dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(file),
                    source: wgpu::ShaderSource::Wgsl(shaders::source(file).into()),
                })
            });
            let entries: Vec<wgpu::BindGroupLayoutEntry> = refl
                .bindings
                .iter()
                .map(|b| wgpu::BindGroupLayoutEntry {
                    binding: b.binding,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: match b.kind {
                            BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                            BindingKind::Read => {
                                wgpu::BufferBindingType::Storage { read_only: true }
                            }
                            BindingKind::ReadWrite => {
                                wgpu::BufferBindingType::Storage { read_only: false }
                            }
                        },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let layout = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(entry),
                entries: &entries,
            });
            let pipeline_layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(entry),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
            let pipeline = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            });
            let uniform = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(entry),
                size: std::mem::size_of::<Params>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            kernels.insert(
                entry,
                Kernel {
                    spec,
                    pipeline,
                    layout,
                    uniform_binding: refl
                        .bindings
                        .iter()
                        .find(|b| b.kind == BindingKind::Uniform)
                        .map(|b| b.binding),
                    storage: refl.storage().map(|b| b.binding).collect(),
                    workgroup: refl.workgroup_size[0],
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

    /// Workgroup grid for `cells` invocations in workgroups of `size`: 1D up to the
    /// per-dimension limit, then 2D.
    fn groups(&self, cells: usize, size: u32) -> (u32, u32) {
        let g = cells.div_ceil(size as usize).max(1) as u64;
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
        assert_eq!(
            k.storage.len(),
            bufs.len(),
            "kernel {name}: buffer count (the shader uses bindings {:?})",
            k.storage
        );
        let mut entries: Vec<wgpu::BindGroupEntry> = k
            .uniform_binding
            .map(|binding| wgpu::BindGroupEntry {
                binding,
                resource: k.uniform.as_entire_binding(),
            })
            .into_iter()
            .collect();
        for (b, buf) in k.storage.iter().zip(bufs) {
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

    /// Encodes one dispatch of `name` over `cells` invocations into `enc`, with the
    /// uniform block `p` and the kernel's scalars by name.
    fn encode(
        &self,
        enc: &mut wgpu::CommandEncoder,
        name: &'static str,
        p: Params,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
        cells: usize,
    ) -> u32 {
        let k = &self.kernels[name];
        let p = p.named(k.spec, scalars);
        self.ctx
            .queue
            .write_buffer(&k.uniform, 0, bytemuck::bytes_of(&p));
        let bg = self.bind_group(name, bufs);
        let (gx, gy) = self.groups(cells, k.workgroup);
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
    fn run(&self, name: &'static str, p: Params, scalars: &[(&str, f32)], bufs: &[&wgpu::Buffer]) {
        let mut enc = self.encoder();
        self.encode(&mut enc, name, p, scalars, bufs, p.n as usize);
        self.ctx.queue.submit([enc.finish()]);
    }

    /// [`Self::run`] with `cells` invocations instead of the grid's cell count.
    fn run_cells(
        &self,
        name: &'static str,
        p: Params,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
        cells: usize,
    ) {
        if cells == 0 {
            return;
        }
        let mut enc = self.encoder();
        self.encode(&mut enc, name, p, scalars, bufs, cells);
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Runs a kernel of `half_cg.wgsl` on grid `dims`: one invocation a word.
    fn run_words(
        &self,
        name: &'static str,
        dims: Dims,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
    ) {
        self.run_cells(name, Params::grid(dims), scalars, bufs, words(dims));
    }

    /// [`Self::run_reduce`] for a kernel of `half_cg.wgsl`: one invocation a word.
    fn run_reduce_words(
        &self,
        name: &'static str,
        dims: Dims,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
    ) -> [f64; 4] {
        let mut enc = self.encoder();
        let p = Params::grid(dims);
        self.encode_reduce(&mut enc, name, p, scalars, bufs, &self.result, words(dims));
        self.finish_reduce(enc)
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
    fn run_reduce(
        &self,
        name: &'static str,
        p: Params,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
    ) -> [f64; 4] {
        let mut enc = self.encoder();
        self.encode_reduce(&mut enc, name, p, scalars, bufs, &self.result, p.n as usize);
        self.finish_reduce(enc)
    }

    /// Submits `enc`, which ends with a reduction into `self.result`, and reads the four
    /// sums back.
    fn finish_reduce(&self, mut enc: wgpu::CommandEncoder) -> [f64; 4] {
        enc.copy_buffer_to_buffer(&self.result, 0, &self.readback, 0, 16);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = self.read_buffer(&self.readback, 16);
        let v: &[f32] = bytemuck::cast_slice(&bytes);
        [v[0] as f64, v[1] as f64, v[2] as f64, v[3] as f64]
    }

    /// Encodes a kernel of `invocations` invocations whose last binding is a partials
    /// buffer, then the single-workgroup pass that sums the partials (in a fixed order)
    /// into `dest[0]`.
    #[allow(clippy::too_many_arguments)]
    fn encode_reduce(
        &self,
        enc: &mut wgpu::CommandEncoder,
        name: &'static str,
        p: Params,
        scalars: &[(&str, f32)],
        bufs: &[&wgpu::Buffer],
        dest: &wgpu::Buffer,
        invocations: usize,
    ) {
        let (gx, gy) = self.groups(invocations, self.kernels[name].workgroup);
        let partials = self.partials(gx * gy);
        let mut all: Vec<&wgpu::Buffer> = bufs.to_vec();
        all.push(&partials);
        let groups = self.encode(enc, name, p, scalars, &all, invocations);
        // One workgroup of the reduction, which sums `count` partials.
        let rp = Params {
            count: groups,
            n: self.kernels["reduce"].workgroup,
            ..Default::default()
        };
        self.encode(enc, "reduce", rp, &[], &[&partials, dest], 1);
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

    /// The uniform block of a listed splat, and its invocation count (one a source): the
    /// output block's grid and frames, the list's length in `count`.
    fn splat_list_params(
        s: &GpuSplat,
        psi: &GpuScalar,
        at: &GpuVector,
        u: &GpuVector,
        f: Frames,
    ) -> (Params, usize) {
        let (dl, d) = (psi.dims, s.dims);
        assert!(
            at.dims == dl && u.dims == dl && f.out + d.nt <= f.nt,
            "splat list: {dl} sources (at {}, u {}) into {d}, {f:?}",
            at.dims,
            u.dims
        );
        let mut p = Params::grid(d).second(d).frames(f);
        p.count = dl.len() as u32;
        (p, dl.len())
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

/// The component buffers of `vs`, then CG's state buffer.
fn with_state<'a>(vs: &[[&'a wgpu::Buffer; 4]], state: &'a wgpu::Buffer) -> Vec<&'a wgpu::Buffer> {
    let mut b = comp_bufs(vs);
    b.push(state);
    b
}

fn vec_bufs<'a>(vs: &[&'a GpuVector]) -> Vec<&'a wgpu::Buffer> {
    vs.iter().flat_map(|v| v.refs()).collect()
}

/// The component buffers of fields of either kind (`refs()` of each), in order.
fn comp_bufs<'a>(vs: &[[&'a wgpu::Buffer; 4]]) -> Vec<&'a wgpu::Buffer> {
    vs.iter().flatten().copied().collect()
}

impl Buffers for GpuBackend {
    type Scalar = GpuScalar;
    type Vector = GpuVector;
    type Mask = GpuMask;
    type Splat = GpuSplat;
    type HalfVector = GpuHalfVector;
}
