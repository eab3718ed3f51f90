//! Every WGSL kernel against its CPU twin in `l0flow-core`, on the same random and real
//! inputs. Tolerances (absolute, on values of order 1–10):
//! - element-wise kernels without reassociation (band, blend, rhs, mean, axpy, xpay,
//!   gradient, restriction): 1e-6 relative — the same f32 operations in the same order,
//!   up to fused multiply-adds;
//! - interpolating kernels (warp, compose, prolong, projection) and stencils (apply,
//!   residual, Jacobi, Dᵀv): 1e-4 — FMA contraction and a different floor path move the
//!   last bits, and a 16-tap sum amplifies them;
//! - reductions (dot, error, kept count): 1e-4 relative — the GPU sums partials in f32 in
//!   a tree, the CPU in f64 in plane order;
//! - 16-bit outputs (half_cg.wgsl): one f16 ulp (1e-3 relative), or a small absolute
//!   amount near 0 — the f32 values before the rounding differ as above, which can round
//!   them to neighbouring f16s.
//!
//! Each kernel of `l0flow_gpu::registry` names the tests here that compare it; the
//! registry's own tests (no GPU needed) check that those tests exist and call every
//! backend operation the kernel implements, so a kernel cannot be added without one.
//!
//! Without an adapter the tests pass with a loud message, unless `L0FLOW_REQUIRE_GPU=1`
//! (CI sets it) makes that a failure.

use glam::Vec4;
use l0flow_core::backend::prelude::*;
use l0flow_core::interpolate::NO_CEILING;
use l0flow_core::kernels::ustep::OpParams;
use l0flow_core::{cpu::CpuBackend, io, Dims, Field4, Frames, HalfVecField4, VecField4};
use l0flow_gpu::{AdapterPreference, GpuBackend, GpuHalfVector};

fn gpu() -> Option<GpuBackend> {
    match GpuBackend::new(AdapterPreference::Any) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("L0FLOW_REQUIRE_GPU").is_ok_and(|v| v == "1") {
                panic!("L0FLOW_REQUIRE_GPU=1 but no GPU backend: {e}");
            }
            eprintln!("!!!!! no GPU adapter ({e}): skipping GPU twin tests !!!!!");
            None
        }
    }
}

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
}

fn rand_scalar(d: Dims, seed: u64, scale: f32) -> Field4 {
    let mut r = Rng(seed);
    Field4::from_fn(d, |_| scale * r.f())
}

fn rand_vector(d: Dims, seed: u64, scale: f32) -> VecField4 {
    let mut r = Rng(seed);
    VecField4::from_fn(d, |_| scale * Vec4::new(r.f(), r.f(), r.f(), r.f()))
}

fn close(name: &str, a: &[f32], b: &[f32], tol: f32) {
    assert_eq!(a.len(), b.len());
    let mut worst = 0.0f32;
    for (x, y) in a.iter().zip(b) {
        let e = (x - y).abs() / x.abs().max(1.0);
        worst = worst.max(e);
    }
    assert!(
        worst <= tol,
        "{name}: GPU differs from CPU by {worst} (tolerance {tol})"
    );
}

fn close_s(name: &str, a: &Field4, b: &Field4, tol: f32) {
    close(name, a.data(), b.data(), tol)
}

fn close_v(name: &str, a: &VecField4, b: &VecField4, tol: f32) {
    for c in 0..4 {
        close(&format!("{name}[{c}]"), a.comp(c), b.comp(c), tol)
    }
}

/// Two fields within `tol` in the 2-norm, relative to `b`'s: for iterates of the 16-bit
/// CG, where a value that rounds to the other neighbouring f16 on one side (see
/// [`close_h`]) moves a few cells of later iterates by much more than one ulp, while the
/// iterate as a whole stays an order of magnitude closer than to f32 storage's.
fn close_norm(name: &str, a: &VecField4, b: &VecField4, tol: f64) {
    let (mut diff, mut norm) = (0.0f64, 0.0f64);
    for c in 0..4 {
        for (x, y) in a.comp(c).iter().zip(b.comp(c)) {
            diff += ((x - y) as f64).powi(2);
            norm += (*y as f64).powi(2);
        }
    }
    let rel = (diff / norm.max(f64::MIN_POSITIVE)).sqrt();
    assert!(
        rel <= tol,
        "{name}: relative difference {rel:e} (tolerance {tol:e})"
    );
}

fn close_f(name: &str, a: f64, b: f64, tol: f64) {
    assert!(
        (a - b).abs() <= tol * a.abs().max(1e-3),
        "{name}: CPU {a} vs GPU {b}"
    );
}

/// Inputs: an odd-sized random grid, and a real 32⁴ mantaflow pair (bundled).
fn inputs() -> Vec<(Field4, Field4)> {
    let d = Dims::new(13, 9, 7, 6);
    let mut v = vec![(rand_scalar(d, 1, 4.0), rand_scalar(d, 2, 4.0))];
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/droplets");
    let a = io::load(&root.join("A"), Default::default()).unwrap().field;
    let b = io::load(&root.join("B"), Default::default()).unwrap().field;
    v.push((a, b));
    v
}

const EXACT: f32 = 1e-6;
const STENCIL: f32 = 1e-4;
const REDUCE: f64 = 1e-4;
/// CG's iterate, relative in the 2-norm ([`close_norm`]): lavapipe's is 3e-5 from the
/// CPU's after ten iterations, f16 storage's own distance from f32 storage 3.5e-4.
const CG_X: f64 = 1e-4;

#[test]
fn elementwise_and_gradient_kernels() {
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    for (a, b) in inputs() {
        let d = a.dims();
        let (ga, gb) = (g.upload_scalar(&a).unwrap(), g.upload_scalar(&b).unwrap());
        // band
        let mut co = Field4::zeros(d);
        let mut go = g.scalar(d).unwrap();
        c.clamp_band(&a, 3.0, &mut co);
        g.clamp_band(&ga, 3.0, &mut go);
        close_s("clamp_band", &co, &g.download_scalar(&go).unwrap(), EXACT);
        // blend
        c.blend(&a, &b, 0.3, &mut co);
        g.blend(&ga, &gb, 0.3, &mut go);
        close_s("blend", &co, &g.download_scalar(&go).unwrap(), EXACT);
        // gradient
        let mut cv = VecField4::zeros(d);
        let mut gv = g.vector(d).unwrap();
        c.gradient(&a, &mut cv);
        g.gradient(&ga, &mut gv);
        close_v("gradient", &cv, &g.download_vector(&gv).unwrap(), EXACT);
        // data rhs
        let (mut cb, mut gbv) = (VecField4::zeros(d), g.vector(d).unwrap());
        c.data_rhs(&cv, &a, &b, &mut cb);
        g.data_rhs(&gv, &ga, &gb, &mut gbv);
        close_v("data_rhs", &cb, &g.download_vector(&gbv).unwrap(), EXACT);
        // mean
        let (mut cm, mut gm) = (VecField4::zeros(d), g.vector(d).unwrap());
        c.mean_vector(&cv, &cb, &mut cm);
        g.mean_vector(&gv, &gbv, &mut gm);
        close_v("mean_vector", &cm, &g.download_vector(&gm).unwrap(), EXACT);
        // xpay
        c.xpay(&cv, 0.7, &mut cm);
        g.xpay(&gv, 0.7, &mut gm);
        close_v("xpay", &cm, &g.download_vector(&gm).unwrap(), EXACT);
        // error metric
        close_f("error", c.error(&a, &b), g.error(&ga, &gb), REDUCE);
        // dot
        close_f("dot", c.dot(&cv, &cb), g.dot(&gv, &gbv), REDUCE);
        // all_finite (the GPU's is a dot product), on finite data and with one NaN
        assert!(c.all_finite(&cv) && g.all_finite(&gv), "all_finite");
        let mut nan = cv.clone();
        nan.comp_mut(2)[d.len() / 2] = f32::NAN;
        let gnan = g.upload_vector(&nan).unwrap();
        assert!(
            !c.all_finite(&nan) && !g.all_finite(&gnan),
            "all_finite of a NaN"
        );
        // restriction (odd sizes round up)
        let (mut cr, mut gr) = (Field4::zeros(d.halved()), g.scalar(d.halved()).unwrap());
        c.restrict(&a, 0.5, &mut cr);
        g.restrict(&ga, 0.5, &mut gr);
        close_s("restrict", &cr, &g.download_scalar(&gr).unwrap(), EXACT);
    }
}

#[test]
fn interpolating_kernels() {
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    for (a, b) in inputs() {
        let d = a.dims();
        let u = rand_vector(d, 7, 2.5);
        let du = rand_vector(d, 8, 1.0);
        let (ga, gb, gu, gdu) = (
            g.upload_scalar(&a).unwrap(),
            g.upload_scalar(&b).unwrap(),
            g.upload_vector(&u).unwrap(),
            g.upload_vector(&du).unwrap(),
        );
        let (mut co, mut go) = (Field4::zeros(d), g.scalar(d).unwrap());
        for alpha in [1.0, 0.35] {
            c.warp(&a, &u, alpha, &mut co);
            g.warp(&ga, &gu, alpha, &mut go);
            close_s("warp", &co, &g.download_scalar(&go).unwrap(), STENCIL);
        }
        let (mut cv, mut gv) = (VecField4::zeros(d), g.vector(d).unwrap());
        c.compose(&u, &du, &mut cv);
        g.compose(&gu, &gdu, &mut gv);
        close_v("compose", &cv, &g.download_vector(&gv).unwrap(), STENCIL);
        c.project_step(&a, &b, 1.5, 0.5, &mut cv);
        g.project_step(&ga, &gb, 1.5, 0.5, &mut gv);
        close_v(
            "project_step",
            &cv,
            &g.download_vector(&gv).unwrap(),
            STENCIL,
        );
        // prolongation from the level below
        let cd = d.halved();
        let uc = rand_vector(cd, 9, 1.5);
        let guc = g.upload_vector(&uc).unwrap();
        let (mut cr, mut gr) = (VecField4::zeros(cd), g.vector(cd).unwrap());
        c.restrict_vector(&u, 0.5, &mut cr);
        g.restrict_vector(&gu, 0.5, &mut gr);
        close_v(
            "restrict_vector",
            &cr,
            &g.download_vector(&gr).unwrap(),
            STENCIL,
        );
        c.prolong(&uc, &mut cv);
        g.prolong(&guc, &mut gv);
        close_v("prolong", &cv, &g.download_vector(&gv).unwrap(), STENCIL);
    }
}

#[test]
fn ustep_and_vstep_kernels() {
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    for (a, b) in inputs() {
        let d = a.dims();
        let mut grad = VecField4::zeros(d);
        c.gradient(&b, &mut grad);
        let x = rand_vector(d, 3, 1.0);
        let rhs = rand_vector(d, 4, 1.0);
        let (gg, gx, grhs) = (
            g.upload_vector(&grad).unwrap(),
            g.upload_vector(&x).unwrap(),
            g.upload_vector(&rhs).unwrap(),
        );
        let p = OpParams {
            beta_t: 0.01,
            beta: 0.3,
            // t's own Tikhonov share, so the twins are compared off the isotropic case.
            beta_time: 0.4,
        };
        let (mut co, mut go) = (VecField4::zeros(d), g.vector(d).unwrap());
        close_f(
            "apply·",
            c.apply(&grad, p, &x, &mut co),
            g.apply(&gg, p, &gx, &mut go),
            REDUCE,
        );
        close_v("apply", &co, &g.download_vector(&go).unwrap(), STENCIL);
        close_f(
            "residual·",
            c.residual(&grad, p, &rhs, &x, &mut co),
            g.residual(&gg, p, &grhs, &gx, &mut go),
            REDUCE,
        );
        close_v("residual", &co, &g.download_vector(&go).unwrap(), STENCIL);
        let (cs, gs) = (
            c.precondition(&grad, p, &rhs, &mut co),
            g.precondition(&gg, p, &grhs, &mut go),
        );
        close_f("precondition r·z", cs[0], gs[0], REDUCE);
        close_f("precondition r·r", cs[1], gs[1], REDUCE);
        close_v(
            "precondition",
            &co,
            &g.download_vector(&go).unwrap(),
            STENCIL,
        );
        c.jacobi_sweep(&grad, p, 0.8, &rhs, &x, &mut co);
        g.jacobi_sweep(&gg, p, 0.8, &grhs, &gx, &mut go);
        close_v(
            "jacobi_sweep",
            &co,
            &g.download_vector(&go).unwrap(),
            STENCIL,
        );
        // One fused CG update.
        let (mut cx, mut cr, mut cz) = (x.clone(), rhs.clone(), VecField4::zeros(d));
        let (mut gx2, mut gr, mut gz) = (
            g.upload_vector(&x).unwrap(),
            g.upload_vector(&rhs).unwrap(),
            g.vector(d).unwrap(),
        );
        let q = rand_vector(d, 5, 1.0);
        let gq = g.upload_vector(&q).unwrap();
        let cs = c.cg_update(&grad, p, 0.37, &x, &q, &mut cx, &mut cr, &mut cz);
        let gs = g.cg_update(&gg, p, 0.37, &gx, &gq, &mut gx2, &mut gr, &mut gz);
        close_f("cg_update r·z", cs[0], gs[0], REDUCE);
        close_v(
            "cg_update x",
            &cx,
            &g.download_vector(&gx2).unwrap(),
            STENCIL,
        );
        close_v(
            "cg_update r",
            &cr,
            &g.download_vector(&gr).unwrap(),
            STENCIL,
        );
        close_v(
            "cg_update z",
            &cz,
            &g.download_vector(&gz).unwrap(),
            STENCIL,
        );
        // v-step on a smooth-ish field with a sharp step: the mask count and Dᵀv.
        let u = VecField4::from_fn(d, |[xx, yy, zz, tt]| {
            let jump = if xx > d.nx / 2 { 1.0 } else { 0.0 };
            Vec4::new(
                jump + 0.01 * yy as f32,
                0.02 * zz as f32,
                0.0,
                0.01 * tt as f32,
            )
        });
        let gu = g.upload_vector(&u).unwrap();
        let (mut cm, mut gm) = (vec![0u8; d.len()], g.mask(d).unwrap());
        let kc = c.vstep_mask(&u, 0.5, &mut cm);
        let kg = g.vstep_mask(&gu, 0.5, &mut gm);
        assert_eq!(kc, kg, "vstep_mask kept count");
        assert!(kc > 0);
        let (mut cb, mut gb2) = (rhs.clone(), g.upload_vector(&rhs).unwrap());
        c.add_dtv(&u, &cm, 0.8, &mut cb);
        g.add_dtv(&gu, &gm, 0.8, &mut gb2);
        close_v("add_dtv", &cb, &g.download_vector(&gb2).unwrap(), STENCIL);
    }
}

#[test]
fn large_grids_dispatch_in_2d() {
    // 2^24 + 1 cells need 65 537 workgroups of 256: past the 65 535 per-dimension limit.
    let Some(g) = gpu() else { return };
    let d = Dims::new(4097, 64, 64, 1);
    let a = Field4::from_fn(d, |[x, y, ..]| if (x + y) % 3 == 0 { -1.0 } else { 1.0 });
    let b = Field4::filled(d, 1.0);
    let want = CpuBackend.error(&a, &b);
    let (ga, gb) = (g.upload_scalar(&a).unwrap(), g.upload_scalar(&b).unwrap());
    close_f("error on 2D dispatch", want, g.error(&ga, &gb), REDUCE);
    let mut o = g.scalar(d).unwrap();
    g.clamp_band(&ga, 0.5, &mut o);
    let back = g.download_scalar(&o).unwrap();
    assert_eq!(
        back.data()[d.len() - 1],
        a.data()[d.len() - 1].clamp(-0.5, 0.5)
    );
}

/// The 16-bit values of CPU and GPU within one f16 ulp (relative 2⁻¹⁰ ≈ 9.8e-4: the f32
/// results before rounding may differ in their last bits, by FMA and order, and WGSL does
/// not promise round-to-nearest-even), or `abs` where the value is near 0: a stencil's
/// terms reach ~60 here, whose f32 ulp is ~4e-6, so a cancelling sum may differ by that.
/// (Lavapipe gives the CPU's bits.)
fn close_h(name: &str, gpu: &VecField4, cpu: &VecField4, abs: f32) {
    for c in 0..4 {
        let mut worst = (0.0f32, 0usize);
        for (i, (x, y)) in gpu.comp(c).iter().zip(cpu.comp(c)).enumerate() {
            let over = (x - y).abs() / (HALF_ULP * x.abs().max(y.abs()) + abs);
            if over.is_nan() || over > worst.0 {
                worst = (over, i);
            }
        }
        let i = worst.1;
        assert!(
            worst.0 <= 1.0,
            "{name}[{c}]: cell {i}: GPU {} vs CPU {}",
            gpu.comp(c)[i],
            cpu.comp(c)[i]
        );
    }
}

/// One f16 ulp at the bottom of its binade, relative (2⁻¹⁰ < 1e-3).
const HALF_ULP: f32 = 1e-3;

/// The GPU copy of a 16-bit field: its values are f16s, so `to_half` at scale 1 stores
/// them exactly, whatever the rounding (checked through `from_half`).
fn upload_half(g: &GpuBackend, h: &HalfVecField4) -> GpuHalfVector {
    let mut out = g.half_vector(h.dims()).unwrap();
    let v = h.to_f32();
    let sum = g.to_half(&g.upload_vector(&v).unwrap(), 1.0, &mut out);
    close_f("upload_half's sum", CpuBackend.dot(&v, &v), sum, REDUCE);
    assert!(download_half(g, &out) == v, "upload_half is not exact");
    out
}

/// A 16-bit field's stored values (exact: `from_half` at scale 1 only widens them).
fn download_half(g: &GpuBackend, h: &GpuHalfVector) -> VecField4 {
    let mut v = g.vector(g.half_dims(h)).unwrap();
    g.from_half(h, 1.0, &mut v);
    g.download_vector(&v).unwrap()
}

/// `half_cg.wgsl` (16-bit vectors, two cells a u32 word, one invocation a word) against
/// `kernels::half_cg` on the same inputs: grids with an odd cell count (the last word's
/// high cell is the pad) and rows that are not a multiple of eight (words straddle rows),
/// a tiny one where the pad would weigh in every sum, and the real 32⁴ pair.
#[test]
fn half_cg_kernels() {
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    let (_, real) = inputs().pop().unwrap();
    let cases = [
        rand_scalar(Dims::new(13, 9, 7, 5), 21, 4.0),
        rand_scalar(Dims::new(3, 5, 3, 1), 22, 4.0),
        real,
    ];
    let p = OpParams {
        beta_t: 0.01,
        beta: 0.3,
        beta_time: 0.4,
    };
    for psi in cases {
        let d = psi.dims();
        let mut grad = VecField4::zeros(d);
        c.gradient(&psi, &mut grad);
        let gg = g.upload_vector(&grad).unwrap();
        let half = |seed, scale| HalfVecField4::from_f32(&rand_vector(d, seed, scale));
        // to_half on values that are not f16s, and from_half.
        let src = rand_vector(d, 23, 3.0);
        let gsrc = g.upload_vector(&src).unwrap();
        let (mut ch, mut gh) = (c.half_vector(d).unwrap(), g.half_vector(d).unwrap());
        close_f(
            "to_half·",
            c.to_half(&src, 0.25, &mut ch),
            g.to_half(&gsrc, 0.25, &mut gh),
            REDUCE,
        );
        close_h("to_half", &download_half(&g, &gh), &ch.to_f32(), 1e-6);
        let (mut cv, mut gv) = (VecField4::zeros(d), g.vector(d).unwrap());
        let h = half(24, 1.5);
        c.from_half(&h, 4.0, &mut cv);
        g.from_half(&upload_half(&g, &h), 4.0, &mut gv);
        assert!(g.download_vector(&gv).unwrap() == cv, "from_half");
        // apply_half
        let dh = half(25, 1.0);
        let gd = upload_half(&g, &dh);
        let (mut cq, mut gq) = (c.half_vector(d).unwrap(), g.half_vector(d).unwrap());
        close_f(
            "apply_half·",
            c.apply_half(&grad, p, &dh, &mut cq),
            g.apply_half(&gg, p, &gd, &mut gq),
            REDUCE,
        );
        close_h("apply_half", &download_half(&g, &gq), &cq.to_f32(), 1e-5);
        // residual_half, scaled
        let (x, b) = (rand_vector(d, 26, 1.0), rand_vector(d, 27, 2.0));
        let (gx, gb) = (g.upload_vector(&x).unwrap(), g.upload_vector(&b).unwrap());
        let (mut cr, mut gr) = (c.half_vector(d).unwrap(), g.half_vector(d).unwrap());
        close_f(
            "residual_half·",
            c.residual_half(&grad, p, &b, &x, 0.5, &mut cr),
            g.residual_half(&gg, p, &gb, &gx, 0.5, &mut gr),
            REDUCE,
        );
        close_h("residual_half", &download_half(&g, &gr), &cr.to_f32(), 1e-5);
        // precondition_half, on the CPU's residual
        let gr = upload_half(&g, &cr);
        let (mut cz, mut gz) = (c.half_vector(d).unwrap(), g.half_vector(d).unwrap());
        let cs = c.precondition_half(&grad, p, &cr, &mut cz);
        let gs = g.precondition_half(&gg, p, &gr, &mut gz);
        close_f("precondition_half r·z", cs[0], gs[0], REDUCE);
        close_f("precondition_half r·r", cs[1], gs[1], REDUCE);
        close_h(
            "precondition_half",
            &download_half(&g, &gz),
            &cz.to_f32(),
            1e-6,
        );
        // cg_update_half: x += α_x d, r −= α q, z = M⁻¹ r, from the same r, d, q, x
        let mut gr = upload_half(&g, &cr);
        let gq = upload_half(&g, &cq);
        let mut gx2 = g.upload_vector(&x).unwrap();
        let mut cx = x.clone();
        let (mut cz, mut gz) = (c.half_vector(d).unwrap(), g.half_vector(d).unwrap());
        let cs = c.cg_update_half(&grad, p, 0.3, 1.2, &dh, &cq, &mut cx, &mut cr, &mut cz);
        let gs = g.cg_update_half(&gg, p, 0.3, 1.2, &gd, &gq, &mut gx2, &mut gr, &mut gz);
        close_f("cg_update_half r·z", cs[0], gs[0], REDUCE);
        close_f("cg_update_half r·r", cs[1], gs[1], REDUCE);
        close_v(
            "cg_update_half x",
            &cx,
            &g.download_vector(&gx2).unwrap(),
            EXACT,
        );
        close_h(
            "cg_update_half r",
            &download_half(&g, &gr),
            &cr.to_f32(),
            1e-6,
        );
        close_h(
            "cg_update_half z",
            &download_half(&g, &gz),
            &cz.to_f32(),
            1e-6,
        );
        // xpay_half
        let (zh, mut cdd) = (half(28, 1.0), half(29, 1.0));
        let mut gdd = upload_half(&g, &cdd);
        c.xpay_half(&zh, 0.7, &mut cdd);
        g.xpay_half(&upload_half(&g, &zh), 0.7, &mut gdd);
        close_h("xpay_half", &download_half(&g, &gdd), &cdd.to_f32(), 1e-6);
    }
}

/// The 16-bit kernels past 65 535 workgroups: an odd 33 553 935 cells are 16 776 968
/// words, 65 536 workgroups of 256, so the last word's workgroup is on the dispatch
/// grid's second row (and its high cell is the pad). An f32 component is then just under
/// 128 MiB, the most lavapipe binds.
#[test]
fn large_half_grids_dispatch_in_2d() {
    let Some(g) = gpu() else { return };
    let d = Dims::new(1077, 335, 31, 3);
    assert_eq!(d.len().div_ceil(2).div_ceil(256), 65_536);
    let bytes = 4 * d.len() as u64;
    let lim = g.limits();
    if lim.max_storage_buffer_binding_size < bytes || lim.max_buffer_size < bytes {
        eprintln!(
            "!!!!! {} binds less than 128 MiB a buffer: skipping the 2D 16-bit dispatch test !!!!!",
            g.adapter_info().name
        );
        return;
    }
    // f16s of a few values, so that the sum is exact in f64 and the round trip in bits.
    let v = VecField4::from_fn(d, |[x, y, z, t]| {
        let k = (x + 3 * y + 5 * z + 7 * t) % 7;
        Vec4::new(k as f32 - 3.0, 0.5 * k as f32, 0.25, -(k as f32)) * 0.25
    });
    let want: f64 = (0..4)
        .map(|c| {
            v.comp(c)
                .iter()
                .map(|&a| (2.0 * a as f64).powi(2))
                .sum::<f64>()
        })
        .sum();
    let gv = g.upload_vector(&v).unwrap();
    let mut h = g.half_vector(d).unwrap();
    close_f(
        "to_half· on 2D dispatch",
        want,
        g.to_half(&gv, 2.0, &mut h),
        REDUCE,
    );
    drop(gv);
    let mut back = g.vector(d).unwrap();
    g.from_half(&h, 0.5, &mut back);
    let back = g.download_vector(&back).unwrap();
    assert!(back == v, "from_half(to_half(v)) on a 2D dispatch is not v");
}

/// `cg.wgsl` and `half_cg.wgsl`'s steps (α, β and the stop test on the device) against
/// the host loop they replace, on the CPU and on the GPU's own kernels: the same
/// iteration counts, a stop in the middle of a batch, and a breakdown; the scalars are
/// of the scaled vectors (a right-hand side far from unit scale).
#[test]
fn cg_batches_match_the_host_loop() {
    use l0flow_core::backend::CgState;
    use l0flow_core::solve::pcg::{cg_iterations_on_host, scale_for};
    use l0flow_core::solve::PcgWork;
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    /// PCG's start from x = 0, as `solve::pcg::pcg` makes it: r = b / scale, z = M⁻¹ r,
    /// d = z.
    fn start<B: Backend>(
        be: &B,
        grad: &B::Vector,
        p: OpParams,
        rhs: &B::Vector,
    ) -> (B::Vector, PcgWork<B::HalfVector>, CgState) {
        let d = be.vector_dims(rhs);
        let mut w = PcgWork::new(be, d).unwrap();
        w.scale = scale_for(be.dot(rhs, rhs), d.len());
        assert_ne!(w.scale, 1.0, "the test wants a scaled right-hand side");
        let rr = be.to_half(rhs, 1.0 / w.scale, &mut w.r);
        let [rz, _] = be.precondition_half(grad, p, &w.r, &mut w.z);
        std::mem::swap(&mut w.z, &mut w.d);
        (be.vector(d).unwrap(), w, CgState { rz, rr })
    }
    for (a, b) in inputs() {
        let d = a.dims();
        let mut grad = VecField4::zeros(d);
        c.gradient(&b, &mut grad);
        let rhs = rand_vector(d, 7, 40.0);
        let p = OpParams {
            beta_t: 0.01,
            beta: 0.3,
            // t's own Tikhonov share, so the twins are compared off the isotropic case.
            beta_time: 0.4,
        };
        let gg = g.upload_vector(&grad).unwrap();
        let grhs = g.upload_vector(&rhs).unwrap();
        let start_cpu = || start(&c, &grad, p, &rhs);
        let start_gpu = || start(&g, &gg, p, &grhs);
        // Ten iterations, no stop.
        let (mut cx, mut cw, cs) = start_cpu();
        let (mut gx, mut gw, gs) = start_gpu();
        assert_eq!(cw.scale, gw.scale);
        let cb = c.cg_iterations(&grad, p, cs, 0.0, 10, &mut cx, &mut cw);
        let gb = g.cg_iterations(&gg, p, gs, 0.0, 10, &mut gx, &mut gw);
        assert_eq!((cb.iterations, gb.iterations), (10, 10));
        assert_eq!((cb.breakdown, gb.breakdown), (None, None));
        close_f("cg r·r after 10", cb.state.rr, gb.state.rr, REDUCE);
        close_f("cg r·z after 10", cb.state.rz, gb.state.rz, REDUCE);
        let gx = g.download_vector(&gx).unwrap();
        close_norm("cg x after 10", &gx, &cx, CG_X);
        // The same on the GPU with the scalars on the host.
        let (mut hx, mut hw, hs) = start_gpu();
        let hb = cg_iterations_on_host(&g, &gg, p, hs, 0.0, 10, &mut hx, &mut hw);
        assert_eq!(hb.iterations, 10);
        close_f(
            "GPU host loop r·r after 10",
            hb.state.rr,
            gb.state.rr,
            REDUCE,
        );
        close_f(
            "GPU host loop r·z after 10",
            hb.state.rz,
            gb.state.rz,
            REDUCE,
        );
        close_norm(
            "GPU host loop x after 10",
            &g.download_vector(&hx).unwrap(),
            &gx,
            CG_X,
        );
        // A target reached at the sixth iteration stops a batch of twelve there.
        let (mut cx, mut cw, cs) = start_cpu();
        let six = c.cg_iterations(&grad, p, cs, 0.0, 6, &mut cx, &mut cw);
        let target = six.state.rr * 1.05;
        let (mut cx, mut cw, cs) = start_cpu();
        let (mut gx, mut gw, gs) = start_gpu();
        let (mut hx, mut hw, hs) = start_gpu();
        let cb = c.cg_iterations(&grad, p, cs, target, 12, &mut cx, &mut cw);
        let gb = g.cg_iterations(&gg, p, gs, target, 12, &mut gx, &mut gw);
        let hb = cg_iterations_on_host(&g, &gg, p, hs, target, 12, &mut hx, &mut hw);
        assert!(cb.iterations <= 6 && cb.state.rr <= target);
        assert_eq!(cb.iterations, gb.iterations, "iterations to the target");
        assert_eq!(
            hb.iterations, gb.iterations,
            "GPU: iterations to the target"
        );
        assert!(gb.state.rr <= target);
        close_norm(
            "cg x at the stop",
            &g.download_vector(&gx).unwrap(),
            &cx,
            CG_X,
        );
        // d = 0: d·Ad = 0 is a breakdown before the first update; x is untouched.
        let (mut cx, mut cw, cs) = start_cpu();
        let (mut gx, mut gw, gs) = start_gpu();
        cw.d = c.half_vector(d).unwrap();
        gw.d = g.half_vector(d).unwrap();
        let cb = c.cg_iterations(&grad, p, cs, 0.0, 5, &mut cx, &mut cw);
        let gb = g.cg_iterations(&gg, p, gs, 0.0, 5, &mut gx, &mut gw);
        assert_eq!(cb.iterations, 0);
        assert_eq!(cb.breakdown, Some(0.0));
        assert_eq!(gb.iterations, 0);
        assert_eq!(gb.breakdown, Some(0.0));
        close_f("r·r at the breakdown", gs.rr, gb.state.rr, 0.0);
        assert!(g
            .download_vector(&gx)
            .unwrap()
            .comp(0)
            .iter()
            .all(|&v| v == 0.0));
    }
}

/// Frames `r` of a field, as a field of their own.
fn frames_of(f: &Field4, r: std::ops::Range<usize>) -> Field4 {
    let n = f.dims().frame_len();
    let d = Dims {
        nt: r.len(),
        ..f.dims()
    };
    Field4::from_vec(d, f.data()[r.start * n..r.end * n].to_vec()).unwrap()
}

/// The kernels between blocks of one animation (`Frames`: warp.wgsl and splat.wgsl with
/// a source block and an output block) against their CPU twins, on blocks whose lookups
/// and landings also fall outside them (clamped and dropped alike).
#[test]
fn block_kernels() {
    let Some(g) = gpu() else { return };
    let c = CpuBackend;
    for (a, b) in inputs() {
        let d = a.dims();
        let (out, src) = (d.nt / 4..d.nt / 2 + 1, 1..d.nt * 3 / 4 + 1);
        let f = Frames {
            src: src.start,
            out: out.start,
            nt: d.nt,
        };
        let (pa, pb) = (frames_of(&a, src.clone()), frames_of(&b, src.clone()));
        let (bo, bs) = (Dims { nt: out.len(), ..d }, pa.dims());
        let u_out = rand_vector(bo, 11, 2.5);
        let (ga, gu) = (
            g.upload_scalar(&pa).unwrap(),
            g.upload_vector(&u_out).unwrap(),
        );
        let (mut co, mut go) = (Field4::zeros(bo), g.scalar(bo).unwrap());
        for alpha in [1.0, -0.4] {
            c.warp_frames(&pa, &u_out, alpha, f, &mut co);
            g.warp_frames(&ga, &gu, alpha, f, &mut go);
            close_s(
                "warp_frames",
                &co,
                &g.download_scalar(&go).unwrap(),
                STENCIL,
            );
        }
        // Re-warped where the flow moved (a third of the cells), from the warp above.
        let moved = VecField4::from_fn(bo, |[x, y, z, t]| {
            if (x + y + z + t) % 3 == 0 {
                Vec4::new(0.3, -0.2, 0.1, 0.4)
            } else {
                Vec4::ZERO
            }
        });
        let u_moved = VecField4::from_fn(bo, |[x, y, z, t]| {
            let i = bo.idx(x, y, z, t);
            u_out.at(i) + moved.at(i)
        });
        let (gm, gum) = (
            g.upload_vector(&moved).unwrap(),
            g.upload_vector(&u_moved).unwrap(),
        );
        c.rewarp_frames(&pa, &u_moved, &moved, -0.4, f, &mut co);
        g.rewarp_frames(&ga, &gum, &gm, -0.4, f, &mut go);
        let mut whole = Field4::zeros(bo);
        c.warp_frames(&pa, &u_moved, -0.4, f, &mut whole);
        assert_eq!(co, whole, "rewarp_frames: not the warp of the moved flow");
        close_s(
            "rewarp_frames",
            &co,
            &g.download_scalar(&go).unwrap(),
            STENCIL,
        );
        // The splat of the source block's material into the output block.
        let u_src = rand_vector(bs, 12, 2.0);
        let gb = g.upload_scalar(&pb).unwrap();
        let gv = g.upload_vector(&u_src).unwrap();
        let ceiling = pb.max_value();
        let mut cs = c.splat(bo, ceiling).unwrap();
        let mut gs = g.splat(bo, ceiling).unwrap();
        c.splat_key(&mut cs, &pb, &u_src, 0.6, f);
        g.splat_key(&mut gs, &gb, &gv, 0.6, f);
        c.splat_accumulate(&mut cs, &pb, &u_src, 0.6, -1.0, 1.0, f);
        g.splat_accumulate(&mut gs, &gb, &gv, 0.6, -1.0, 1.0, f);
        let (mut rc, mut rg) = (VecField4::zeros(bo), g.vector(bo).unwrap());
        c.splat_resolve(&cs, &mut rc);
        g.splat_resolve(&gs, &mut rg);
        let rg = g.download_vector(&rg).unwrap();
        let holes = |v: &VecField4| v.comp(0).iter().map(|x| x.is_nan()).collect::<Vec<_>>();
        assert_eq!(holes(&rc), holes(&rg), "block splat: holes differ");
        assert!(
            holes(&rc).iter().any(|&h| !h),
            "block splat: nothing landed"
        );
        let finite = |v: &VecField4| {
            let k = |a: usize| {
                v.comp(a)
                    .iter()
                    .map(|&x| if x.is_nan() { 0.0 } else { x })
                    .collect::<Vec<f32>>()
            };
            VecField4::from_components(bo, [k(0), k(1), k(2), k(3)]).unwrap()
        };
        close_v("block splat", &finite(&rc), &finite(&rg), 1e-3);
    }
}

/// The listed splat (splat_key_list, splat_accumulate_list) against its CPU twin, and, on
/// each backend, against the block splat of the same sources: every cell of a source
/// block given as a list lands where the block puts it.
#[test]
fn listed_sources_splat_as_their_frames() {
    let Some(g) = gpu() else { return };
    let cpu = CpuBackend;
    let (_, b) = inputs().swap_remove(0);
    let d = b.dims();
    let u = rand_vector(d, 9, 2.5);
    // Every cell of the animation as a list.
    let n = d.len();
    let list = Dims::new(n, 1, 1, 1);
    let psi = Field4::from_vec(list, b.data().to_vec()).unwrap();
    let at = VecField4::from_fn(list, |[i, ..]| {
        let c = d.coords(i);
        Vec4::new(c[0] as f32, c[1] as f32, c[2] as f32, c[3] as f32)
    });
    let ul = VecField4::from_components(list, [0, 1, 2, 3].map(|k| u.comp(k).to_vec())).unwrap();
    // Output frames 2..5 of the animation.
    let out = Dims { nt: 3, ..d };
    let f = Frames {
        src: 0,
        out: 2,
        nt: d.nt,
    };
    let on = |be_cpu: bool| -> (VecField4, VecField4) {
        macro_rules! body {
            ($be:expr) => {{
                let be = $be;
                let resolved = |s: &_| {
                    let mut r = be.vector(out).unwrap();
                    be.splat_resolve(s, &mut r);
                    be.download_vector(&r).unwrap()
                };
                let (gp, ga, gu) = (
                    be.upload_scalar(&psi).unwrap(),
                    be.upload_vector(&at).unwrap(),
                    be.upload_vector(&ul).unwrap(),
                );
                let mut s = be.splat(out, NO_CEILING).unwrap();
                be.splat_key_list(&mut s, &gp, &ga, &gu, 0.6, f);
                be.splat_accumulate_list(&mut s, &gp, &ga, &gu, 0.6, -1.0, 0.8, f);
                let listed = resolved(&s);
                let (gb, gv) = (be.upload_scalar(&b).unwrap(), be.upload_vector(&u).unwrap());
                let mut s = be.splat(out, NO_CEILING).unwrap();
                be.splat_key(&mut s, &gb, &gv, 0.6, f);
                be.splat_accumulate(&mut s, &gb, &gv, 0.6, -1.0, 0.8, f);
                (listed, resolved(&s))
            }};
        }
        if be_cpu {
            body!(&cpu)
        } else {
            body!(&g)
        }
    };
    let (lc, bc) = on(true);
    let (lg, bg) = on(false);
    let bits = |v: &VecField4| {
        (0..4)
            .flat_map(|k| v.comp(k).iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&lc), bits(&bc), "CPU: the list is not the block");
    assert_eq!(bits(&lg), bits(&bg), "GPU: the list is not the block");
    close_carried("splat list", &lc, &lg);
}

/// Two carried flows (NaN at holes) of the CPU and the GPU: the same holes, something
/// landed, and the values within 1e-3.
fn close_carried(name: &str, c: &VecField4, g: &VecField4) {
    let holes = |v: &VecField4| v.comp(0).iter().map(|x| x.is_nan()).collect::<Vec<_>>();
    assert_eq!(holes(c), holes(g), "{name}: holes differ");
    assert!(holes(c).iter().any(|&h| !h), "{name}: nothing landed");
    let finite = |v: &VecField4| {
        let comp = |k: usize| {
            v.comp(k)
                .iter()
                .map(|&x| if x.is_nan() { 0.0 } else { x })
                .collect::<Vec<f32>>()
        };
        VecField4::from_components(v.dims(), [comp(0), comp(1), comp(2), comp(3)]).unwrap()
    };
    close_v(name, &finite(c), &finite(g), 1e-3);
}

/// The forward splat (shaders/splat.wgsl against kernels::splat): the integer sums make
/// the two agree but for the rounding of a weight product (FMA), so the carried flow
/// matches to 1e-3 and the holes are the same cells, with the sources' ceiling and without
/// (far air capped at one value, as a clamped level set's is: the same bits without, on
/// each backend); then a whole material-following in-between on the real pair.
#[test]
fn splat_kernels() {
    let Some(g) = gpu() else { return };
    let cpu = CpuBackend;
    for (k, (a, b)) in inputs().into_iter().enumerate() {
        let d = a.dims();
        let cap = |f: &Field4| {
            Field4::from_vec(d, f.data().iter().map(|v| v.min(2.0)).collect()).unwrap()
        };
        let (a, b) = (cap(&a), cap(&b));
        let scale = if k == 0 { 3.0 } else { 1.5 };
        let (u12, u21) = (rand_vector(d, 7, scale), rand_vector(d, 8, scale));
        let on = |be_cpu: bool, ceiling: f32| -> (VecField4, VecField4) {
            macro_rules! body {
                ($be:expr) => {{
                    let be = $be;
                    let (ga, gb) = (be.upload_scalar(&a).unwrap(), be.upload_scalar(&b).unwrap());
                    let (gu, gv) = (
                        be.upload_vector(&u12).unwrap(),
                        be.upload_vector(&u21).unwrap(),
                    );
                    let mut s = be.splat(d, ceiling).unwrap();
                    let f = Frames::whole(d.nt);
                    be.splat_key(&mut s, &gb, &gu, 0.6, f);
                    be.splat_key(&mut s, &ga, &gv, 0.4, f);
                    be.splat_accumulate(&mut s, &gb, &gu, 0.6, 1.0, 1.0, f);
                    be.splat_accumulate(&mut s, &ga, &gv, 0.4, -1.0, 1.0, f);
                    let mut r = be.vector(d).unwrap();
                    be.splat_resolve(&s, &mut r);
                    let mut f1 = be.vector(d).unwrap();
                    be.fill_holes(&r, None, &mut f1);
                    let mut f2 = be.vector(d).unwrap();
                    be.fill_holes(&f1, Some(&gu), &mut f2);
                    // The passes in one call (in place on the CPU) give the same field.
                    be.fill_holes_passes(&mut r, 2, &gu).unwrap();
                    let (two, f2) = (
                        be.download_vector(&r).unwrap(),
                        be.download_vector(&f2).unwrap(),
                    );
                    close_v("fill_holes_passes", &two, &f2, 0.0);
                    be.splat_resolve(&s, &mut r);
                    (be.download_vector(&r).unwrap(), f2)
                }};
            }
            if be_cpu {
                body!(&cpu)
            } else {
                body!(&g)
            }
        };
        let ceiling = a.max_value().max(b.max_value());
        let (rc, fc) = on(true, ceiling);
        let (rg, fg) = on(false, ceiling);
        for (be_cpu, (r, f)) in [(true, (&rc, &fc)), (false, (&rg, &fg))] {
            let (r0, f0) = on(be_cpu, NO_CEILING);
            let name = if be_cpu { "cpu" } else { "gpu" };
            let bits = |v: &VecField4| {
                (0..4)
                    .flat_map(|c| v.comp(c).iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                    .collect::<Vec<u32>>()
            };
            assert!(
                bits(r) == bits(&r0),
                "{name} splat: the ceiling moved a bit"
            );
            assert!(bits(f) == bits(&f0), "{name} fill: the ceiling moved a bit");
        }
        close_carried("splat_resolve", &rc, &rg);
        assert!(
            fc.first_non_finite().is_none(),
            "the last fill pass leaves no hole"
        );
        close_v("fill_holes", &fc, &fg, 1e-3);
    }
    // The whole in-between, two-way, on the real pair with smooth flows.
    let (a, b) = inputs().pop().unwrap();
    let d = a.dims();
    let smooth = |sign: f32| {
        VecField4::from_fn(d, |[x, _, z, t]| {
            sign * Vec4::new(
                3.0 * (z as f32 / 31.0),
                0.5,
                -(x as f32) / 31.0,
                0.25 * t as f32 / 31.0,
            )
        })
    };
    let (u12, u21) = (smooth(1.0), smooth(-1.0));
    use l0flow_core::interpolate::{interpolate_with, Scheme};
    for alpha in [0.0, 0.3, 1.0] {
        let c = interpolate_with(&cpu, &a, &b, &u12, Some(&u21), alpha, Scheme::Material).unwrap();
        let gg = interpolate_with(&g, &a, &b, &u12, Some(&u21), alpha, Scheme::Material).unwrap();
        close_s(&format!("material in-between α = {alpha}"), &c, &gg, 1e-3);
    }
}

/// The in-between of many takes (kernels::splat::splat_carry, splat_resolve_field and
/// kernels::vecops::axpy against their WGSL twins): a splat keyed once carries several
/// displacement fields (one pass on the CPU, one a field on the GPU), from two calls;
/// then a whole point of a three-take space on the real pair (l0flow_core::space) on both
/// backends, by every scheme that makes one in-between a point.
#[test]
fn space_kernels() {
    let Some(g) = gpu() else { return };
    let cpu = CpuBackend;
    for (a, b) in inputs() {
        let d = a.dims();
        let (v1, v2) = (rand_vector(d, 11, 2.0), rand_vector(d, 12, 2.0));
        macro_rules! body {
            ($be:expr) => {{
                let be = $be;
                let gb = be.upload_scalar(&b).unwrap();
                let (g1, g2) = (
                    be.upload_vector(&v1).unwrap(),
                    be.upload_vector(&v2).unwrap(),
                );
                let mut land = be.vector(d).unwrap();
                be.axpy_vector(0.3, &g1, &mut land);
                be.axpy_vector(0.5, &g2, &mut land);
                let mut s = be.splat_fields(d, b.max_value(), 3).unwrap();
                be.splat_key(&mut s, &gb, &land, 1.0, Frames::whole(d.nt));
                // Two calls add up (two bases' sources into one splat).
                be.splat_carry(&mut s, &gb, &land, &[Some(&g1), None, Some(&g2)], 1.0);
                be.splat_carry(&mut s, &gb, &g1, &[None, Some(&g2), Some(&g1)], 1.0);
                let mut out = Vec::new();
                for k in 0..3 {
                    let mut r = be.vector(d).unwrap();
                    be.splat_resolve_field(&s, k, &mut r);
                    out.push(be.download_vector(&r).unwrap());
                }
                (be.download_vector(&land).unwrap(), out)
            }};
        }
        let (lc, oc) = body!(&cpu);
        let (lg, og) = body!(&g);
        close_v("axpy_vector", &lc, &lg, EXACT);
        for (k, (c, g)) in oc.iter().zip(&og).enumerate() {
            close_carried(&format!("splat_carry field {k}"), c, g);
        }
    }
    // A point of a three-take space: the pair, and the pair shifted along x.
    let (a, b) = inputs().pop().unwrap();
    let d = a.dims();
    let c = Field4::from_fn(d, |[x, y, z, t]| a.get(x.saturating_sub(2), y, z, t));
    let pts: Vec<l0flow_core::space::Point> = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
        .iter()
        .map(|p| l0flow_core::space::Point(p.to_vec()))
        .collect();
    let mut flows = std::collections::BTreeMap::new();
    for (i, j) in l0flow_core::space::registrations(3) {
        let k = (i * 3 + j) as u64;
        let u = VecField4::from_fn(d, |[_, _, z, _]| {
            Vec4::new(0.5 * (k as f32 % 3.0) - 0.5, 0.1 * z as f32 / 8.0, 0.0, 0.0)
        });
        flows.insert((i, j), u);
    }
    use l0flow_core::space::Scheme;
    for scheme in [Scheme::Nearest, Scheme::Merged, Scheme::Shared] {
        let space = l0flow_core::space::Space::new(
            pts.clone(),
            scheme,
            l0flow_core::space::Memory {
                takes: vec![a.clone(), b.clone(), c.clone()],
                flows: flows.clone(),
                reports: Default::default(),
            },
        )
        .unwrap();
        let at = l0flow_core::space::Point(vec![0.3, 0.4]);
        let fc = space.at(&cpu, &at).unwrap();
        let fg = space.at(&g, &at).unwrap();
        let e = l0flow_core::kernels::metric::error(&fc, &fg);
        assert!(
            e < 0.05,
            "a three-take point by {scheme}: CPU and GPU differ by {e} % of the domain"
        );
    }
}
