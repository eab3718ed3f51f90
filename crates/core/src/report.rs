//! The registration report (`a2b.json`) and its table (the paper's Table 2).

use serde::Serialize;

use crate::field::Dims;
use crate::levelset::PieceMeasure;
use crate::params::Params;

/// One residual iteration.
#[derive(Clone, Debug, Serialize)]
pub struct IterationReport {
    /// Error (docs/method.md §6, this level's grid) after the increment.
    pub error: f64,
    /// `error / previous error`.
    pub factor: f64,
    /// Wall time of the iteration.
    pub seconds: f64,
    /// Kept (the error fell) or discarded.
    pub accepted: bool,
    /// Linear-solver iterations, summed over the half-quadratic steps.
    pub linear_iters: usize,
    /// Half-quadratic (v/u) steps (L0), 1 for L2.
    pub l0_steps: usize,
    /// Fraction of cells whose Jacobian the last v-step kept (L0).
    pub kept_fraction: f64,
}

/// One pyramid level.
#[derive(Clone, Debug, Serialize)]
pub struct LevelReport {
    /// The level's grid.
    pub dims: Dims,
    /// Error when the level started (after prolongation).
    pub start_error: f64,
    /// The residual iterations run on this level, in order.
    pub iterations: Vec<IterationReport>,
}

/// The projection step.
#[derive(Clone, Debug, Serialize)]
pub struct ProjectionReport {
    /// Error (docs/method.md §6) before and after the projection, on the raw finest grids (as
    /// `Report::final_error`; the passes are accepted on the band-clamped level grids).
    pub error_before: f64,
    /// Error (docs/method.md §6) after the projection, percent (see `error_before`).
    pub error_after: f64,
    /// Passes kept (each pass is kept only if the error fell; the first rejected one ends
    /// the step).
    pub passes_accepted: usize,
    /// Wall time of the projection, seconds.
    pub seconds: f64,
}

/// Everything a registration did.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Version of l0flow-core that ran the registration.
    pub l0flow_version: String,
    /// The regulariser: `l0` or `l2`.
    pub method: String,
    /// The backend, as [`Backend::describe`](crate::backend::MemoryOps::describe) gives it.
    pub backend: String,
    /// The parameters used, method-dependent defaults made explicit.
    pub params: Params,
    /// The solve grid (the finest pyramid level).
    pub dims: Dims,
    /// The source's full-resolution grid, when the solve ran on a coarser one
    /// (`register --grid`); the errors below are on the solve grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub full_dims: Option<Dims>,
    /// Error (docs/method.md §6) of source vs target on the finest grid, percent.
    pub initial_error: f64,
    /// Error (docs/method.md §6) of W(source, u) vs target on the finest grid, percent.
    pub final_error: f64,
    /// The target's separate liquid pieces (docs/method.md §6) covered by the source as it is, on
    /// the finest grid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_pieces: Option<PieceMeasure>,
    /// The target's separate liquid pieces covered by W(source, u), on the finest grid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pieces: Option<PieceMeasure>,
    /// Wall time of re-distancing the inputs (`params.redistance`), seconds; part of
    /// `seconds`.
    pub redistance_seconds: f64,
    /// Wall time of the whole registration, seconds.
    pub seconds: f64,
    /// The pyramid levels, coarsest first.
    pub levels: Vec<LevelReport>,
    /// The projection step, when `params.project` ran it.
    pub projection: Option<ProjectionReport>,
    /// The source input, as the caller describes it (a path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The target input, as the caller describes it (a path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<String>,
}

impl Report {
    /// The per-level, per-iteration table, as printed at the end of `l0flow register`.
    pub fn table(&self) -> String {
        let mut s = String::new();
        s.push_str(&format!(
            "{:<18} {:>4} {:>10} {:>8} {:>8} {:>7} {:>6}  {}\n",
            "level", "iter", "error %", "factor", "seconds", "linear", "kept", "accepted"
        ));
        for lv in &self.levels {
            let name = format!(
                "{}x{}x{}x{}",
                lv.dims.nx, lv.dims.ny, lv.dims.nz, lv.dims.nt
            );
            s.push_str(&format!(
                "{:<18} {:>4} {:>10.4}\n",
                name, "-", lv.start_error
            ));
            for (k, it) in lv.iterations.iter().enumerate() {
                s.push_str(&format!(
                    "{:<18} {:>4} {:>10.4} {:>7.1}% {:>8.2} {:>7} {:>5.1}%  {}\n",
                    "",
                    k + 1,
                    it.error,
                    100.0 * it.factor,
                    it.seconds,
                    it.linear_iters,
                    100.0 * it.kept_fraction,
                    if it.accepted { "yes" } else { "no" }
                ));
            }
        }
        if let Some(p) = &self.projection {
            s.push_str(&format!(
                "projection: {:.4} -> {:.4} % ({} passes kept, {:.2} s)\n",
                p.error_before, p.error_after, p.passes_accepted, p.seconds
            ));
        }
        if let (Some(a), Some(b)) = (&self.initial_pieces, &self.pieces) {
            s.push_str(&format!(
                "target's separate pieces, source:    {}\n",
                a.summary()
            ));
            s.push_str(&format!(
                "target's separate pieces, W(src, u): {}\n",
                b.summary()
            ));
        }
        s.push_str(&format!(
            "{} {}{}: error {:.4} % -> {:.4} % ({:.1}% of initial) in {:.2} s\n",
            self.method,
            self.backend,
            if self.params.redistance {
                ", re-distanced"
            } else {
                ", as stored"
            },
            self.initial_error,
            self.final_error,
            100.0 * self.final_error / self.initial_error.max(1e-300),
            self.seconds
        ));
        s
    }
}
