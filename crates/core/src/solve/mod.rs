//! Solvers written once over [`Backend`]: the linear u-step solves ([`pcg`], [`jacobi`])
//! and the increment solves of one residual iteration ([`l2`], [`l0`]).

pub mod jacobi;
pub mod l0;
pub mod l2;
pub mod mg;
pub mod pcg;

use crate::backend::{Backend, Buffers, MemoryOps};
use crate::error::{Error, Result};
use crate::field::Dims;
use crate::kernels::ustep::OpParams;
use crate::params::{LinearSolver, Params};

/// The scratch of a level's linear solves, made on the first solve that needs it: PCG's
/// 16-bit vectors, or the f32 vectors of Jacobi and multigrid.
pub struct LinearWork<B: Buffers> {
    /// PCG's vectors.
    pub pcg: Option<PcgWork<B::HalfVector>>,
    /// Jacobi's and multigrid's vectors.
    pub f32: Option<F32Work<B::Vector>>,
    /// This grid.
    pub dims: Dims,
}

impl<B: Buffers> LinearWork<B> {
    /// The scratch of a grid (allocated on first use).
    pub fn new(dims: Dims) -> Self {
        LinearWork {
            pcg: None,
            f32: None,
            dims,
        }
    }

    /// PCG's vectors, allocated on the first call.
    pub fn pcg(&mut self, be: &B) -> Result<&mut PcgWork<B::HalfVector>>
    where
        B: MemoryOps,
    {
        if self.pcg.is_none() {
            self.pcg = Some(PcgWork::new(be, self.dims)?);
        }
        Ok(self.pcg.as_mut().expect("made above"))
    }

    /// The f32 vectors, allocated on the first call.
    pub fn f32(&mut self, be: &B) -> Result<&mut F32Work<B::Vector>>
    where
        B: MemoryOps,
    {
        if self.f32.is_none() {
            self.f32 = Some(F32Work::new(be, self.dims)?);
        }
        Ok(self.f32.as_mut().expect("made above"))
    }
}

/// PCG's vectors, in 16 bits ([`crate::kernels::half_cg`]): each holds its f32 values
/// divided by `scale`, a power of two near the right-hand side's RMS, so that values of
/// any magnitude keep f16's 11 bits of precision, far from its range's ends.
pub struct PcgWork<H> {
    /// The residual `b − A x`.
    pub r: H,
    /// The preconditioned residual `M⁻¹ r`.
    pub z: H,
    /// The search direction.
    pub d: H,
    /// `A d`.
    pub q: H,
    /// What the stored values are multiplied by to give the f32 ones.
    pub scale: f32,
}

impl<H> PcgWork<H> {
    /// Allocates the vectors of a grid (scale 1).
    pub fn new<B: MemoryOps<HalfVector = H>>(be: &B, dims: Dims) -> Result<Self> {
        Ok(PcgWork {
            r: be.half_vector(dims)?,
            z: be.half_vector(dims)?,
            d: be.half_vector(dims)?,
            q: be.half_vector(dims)?,
            scale: 1.0,
        })
    }
}

/// The f32 scratch of the Jacobi and multigrid solves.
pub struct F32Work<V> {
    /// The residual `b − A x`.
    pub r: V,
    /// The preconditioned residual `M⁻¹ r` (multigrid), or the next iterate (Jacobi).
    pub z: V,
    /// The search direction (multigrid's flexible CG).
    pub d: V,
    /// `A d` (multigrid's flexible CG).
    pub q: V,
    /// The multigrid hierarchy below this grid, made on the first multigrid solve.
    pub mg: Option<mg::Hierarchy<V>>,
    /// This grid.
    pub dims: Dims,
}

impl<V> F32Work<V> {
    /// Allocates the scratch for a grid.
    pub fn new<B: MemoryOps<Vector = V>>(be: &B, dims: Dims) -> Result<Self> {
        Ok(F32Work {
            r: be.vector(dims)?,
            z: be.vector(dims)?,
            d: be.vector(dims)?,
            q: be.vector(dims)?,
            mg: None,
            dims,
        })
    }
}

/// What a linear solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveStats {
    /// Iterations run.
    pub iterations: usize,
    /// Final relative residual `|b − A x| / |b|`.
    pub rel_residual: f64,
    /// The residual reached the tolerance within the iteration limit.
    pub converged: bool,
}

impl SolveStats {
    /// A solve with nothing to do (`b = 0`, so `x = 0`).
    pub fn solved() -> Self {
        SolveStats {
            iterations: 0,
            rel_residual: 0.0,
            converged: true,
        }
    }
}

/// `b·b` for a solve to start from; `None` when `b = 0` (then `x` is set to 0, the exact
/// solution); an error when `b` is not finite.
fn rhs_norm2<B: Backend>(be: &B, b: &B::Vector, x: &mut B::Vector) -> Result<Option<f64>> {
    let bb = be.dot(b, b);
    if bb == 0.0 {
        be.zero_vector(x);
        return Ok(None);
    }
    if !bb.is_finite() {
        return Err(Error::Numerical("the right-hand side is not finite".into()));
    }
    Ok(Some(bb))
}

/// Solves `A(p) x = b` with the solver chosen in `params`, warm-started from `x`.
pub fn linear_solve<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    work: &mut LinearWork<B>,
) -> Result<SolveStats> {
    solve_from(be, params, g, p, b, x, false, work)
}

/// [`linear_solve`] from `x = 0` (which it sets): the same solution, and one operator
/// pass fewer for PCG, which starts from the residual `b`.
pub fn linear_solve_from_zero<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    work: &mut LinearWork<B>,
) -> Result<SolveStats> {
    be.zero_vector(x);
    solve_from(be, params, g, p, b, x, true, work)
}

#[allow(clippy::too_many_arguments)]
fn solve_from<B: Backend>(
    be: &B,
    params: &Params,
    g: &B::Vector,
    p: OpParams,
    b: &B::Vector,
    x: &mut B::Vector,
    x_is_zero: bool,
    work: &mut LinearWork<B>,
) -> Result<SolveStats> {
    let stats = match params.solver {
        LinearSolver::Pcg => pcg::pcg(
            be,
            g,
            p,
            b,
            x,
            x_is_zero,
            work.pcg(be)?,
            params.tol as f64,
            params.max_linear_iters,
        )?,
        LinearSolver::Multigrid => {
            let work = work.f32(be)?;
            if work.mg.is_none() {
                work.mg = Some(mg::Hierarchy::new(be, work.dims)?);
            }
            // Take the hierarchy out for the solve (it and the vectors are disjoint).
            let mut h = work.mg.take().expect("made above");
            let s = mg::mg_pcg(
                be,
                g,
                p,
                b,
                x,
                work,
                &mut h,
                params.mg_sweeps,
                params.tol as f64,
                params.max_linear_iters,
            );
            work.mg = Some(h);
            s?
        }
        LinearSolver::Jacobi => jacobi::jacobi(
            be,
            g,
            p,
            params.jacobi_omega,
            b,
            x,
            work.f32(be)?,
            params.tol as f64,
            params.max_linear_iters,
        )?,
    };
    if !stats.rel_residual.is_finite() {
        return Err(Error::Numerical(format!(
            "the linear solve diverged (residual {}) after {} iterations",
            stats.rel_residual, stats.iterations
        )));
    }
    Ok(stats)
}
