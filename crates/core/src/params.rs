//! Registration parameters: one serde struct with documented defaults, loadable from TOML
//! (`--config params.toml`), overridable by CLI flags, and recorded in every report.
//!
//! Units: ψ is a signed distance in cells of the grid it lives on, so the weights below
//! are for data in cells and are the same at every pyramid level. The defaults were
//! chosen by measurement on real Blender/mantaflow bakes; `docs/defaults.md` holds the table.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The regulariser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's L0 gradient regulariser, by half-quadratic splitting (docs/method.md §4.2).
    L0,
    /// Thuerey's L2 smoothness (docs/method.md §4.1), the baseline.
    L2,
}

/// Which gradient linearises the data term (docs/method.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientChoice {
    /// ∇ψ2, the paper's choice.
    Target,
    /// ∇ of the warped source (the exact linearisation).
    Source,
    /// The mean of both (symmetric).
    Mean,
}

/// The linear solver of the u-step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinearSolver {
    /// Conjugate gradients with the block-Jacobi (Sherman–Morrison) preconditioner.
    Pcg,
    /// Damped block-Jacobi sweeps.
    Jacobi,
    /// Flexible conjugate gradients preconditioned by a geometric multigrid V-cycle
    /// ([`crate::solve::mg`]).
    #[serde(rename = "mg")]
    Multigrid,
}

macro_rules! enum_from_str {
    ($t:ty, $($s:literal => $v:expr),+) => {
        impl std::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> std::result::Result<Self, String> {
                match s.to_ascii_lowercase().as_str() {
                    $($s => Ok($v),)+
                    _ => Err(format!("unknown value {s:?} (expected one of: {})", [$($s),+].join(", "))),
                }
            }
        }
    };
}
enum_from_str!(Method, "l0" => Method::L0, "l2" => Method::L2);
enum_from_str!(GradientChoice, "target" => GradientChoice::Target, "source" => GradientChoice::Source, "mean" => GradientChoice::Mean);
enum_from_str!(LinearSolver, "pcg" => LinearSolver::Pcg, "jacobi" => LinearSolver::Jacobi, "mg" => LinearSolver::Multigrid);

/// Everything that shapes a registration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Regulariser: `l0` (default) or `l2`.
    pub method: Method,
    /// Gradient used in the data term.
    pub gradient: GradientChoice,
    /// Pyramid levels; `None` halves until the shortest axis would drop below 8.
    pub levels: Option<usize>,
    /// Narrow band half-width `b` in cells of each level (docs/method.md §1).
    pub band: f32,
    /// Re-distance the inputs (docs/method.md §1, [`levelset::redistance`](mod@crate::levelset::redistance)): a signed
    /// distance rebuilt per frame far beyond the narrow band a cache stores, on every
    /// coarse pyramid level (and the finest with `redistance_finest`), so that the coarse
    /// levels still see a band of `band` cells. `false` (`--no-redistance`) registers the
    /// inputs as stored.
    pub redistance: bool,
    /// Cells within this distance of the surface keep their stored values when
    /// re-distancing.
    pub redistance_keep: f32,
    /// With `redistance`: re-distance the finest level too (each coarser level is
    /// re-distanced from its own restriction either way). `false` (the default) solves the
    /// finest level on the inputs as stored: the coarse levels find the large motion, and
    /// the finest aligns the stored band only — measured at 64⁴ as good or better on the
    /// error and the pieces, and 2× faster (docs/defaults.md §4).
    pub redistance_finest: bool,
    /// `β_S`: for L2 the smoothness weight, for L0 the weight of the count of non-zero
    /// Jacobians (the v-step threshold is `β_S/β_A`). The two play different roles, so
    /// the default depends on the method: see [`Params::beta_s`].
    pub beta_s: Option<f32>,
    /// Tikhonov weight `β_T`.
    pub beta_t: f32,
    /// The flow's t component's extra Tikhonov weight `β_time` (its weight is
    /// `β_T + β_time`): above 0 a displacement in time costs more than one in space, so
    /// the registration explains what it can by moving material in space at the same
    /// frame (docs/defaults.md §12). 0 (the default of `register`) weighs them alike.
    pub beta_time: f32,
    /// First half-quadratic weight `β_A0` (L0).
    pub beta_a0: f32,
    /// Growth of `β_A` per half-quadratic step (L0). `κ > 1` is the paper's continuation
    /// towards the L0 energy; `κ = 1` (the default) alternates v- and u-steps at the fixed
    /// weight `β_A0`, which minimises the truncated quadratic `Σ min(β_A |J|², β_S)` — the
    /// L0 count's robust relaxation (`docs/defaults.md` §5 has the measurements).
    pub kappa: f32,
    /// Largest `β_A` (L0): the half-quadratic loop stops past it (no effect at κ = 1).
    pub beta_max: f32,
    /// Cap on half-quadratic steps per increment (L0), on the `l0_levels` finest levels;
    /// coarser levels take one.
    pub l0_iters: usize,
    /// A half-quadratic step (after an increment's first) that lowers the error by less
    /// than this factor — its error above `l0_step_factor` × the best step's so far — is
    /// the increment's last (kept when it is the best). The steps after the first cost a
    /// guard warp and a few CG iterations each and gain fractions of a percent once the
    /// kept cells settle, where a fresh residual iteration (re-linearised) gains several
    /// percent; 1 runs every step while the error falls (`docs/defaults.md` §8).
    pub l0_step_factor: f32,
    /// A half-quadratic step after an increment's first whose v-step keeps fewer cells
    /// than this share of the most any v-step kept on the level so far is not solved:
    /// the increment ends with its best step so far. Such a step differs from the
    /// increment's first (`v = 0`) on those few cells only, and so solves nearly the
    /// same system again, at the cost of a right-hand side, a residual, a few CG
    /// iterations, a composition, a warp and an error (`docs/defaults.md` §8). 0 solves
    /// every step.
    pub l0_min_kept: f32,
    /// How many of the finest pyramid levels run the L0 half-quadratic steps (L0). The
    /// coarser levels take the first step only, with `v = 0`: the L2 increment at weight
    /// `β_A0`, whose smoothness finds the large motion (`docs/defaults.md` §5). 1 = the finest
    /// level only (the default); a number ≥ the level count = every level.
    pub l0_levels: usize,
    /// The smoothness weight of the levels coarser than `l0_levels` (L0): their one step
    /// is the L2 increment at this weight instead of `β_A0`. Stiffer than the finest
    /// level's, so that the coarse levels find the large motion as one smooth field and
    /// the finest level's steps add the detail: in-betweens 19–25 % closer to the
    /// simulated half-way take on the droplets, registrations as close or closer, at
    /// about the finest level's cost (`docs/defaults.md` §6; 4 lost the droplets' drop).
    pub beta_coarse: f32,
    /// Linear solver of the u-step.
    pub solver: LinearSolver,
    /// Relative residual tolerance of the linear solve. Each increment is re-linearised
    /// by the next residual iteration, so it need not be solved tightly: at 2e-2 rather
    /// than 1e-2 the shared pairs take 23–30 % fewer CG iterations (64⁴ droplets A→B in
    /// about a fifth less time), their errors 0.96–1.10×, their separate pieces as well
    /// or better covered, their in-betweens within 3 % (`docs/defaults.md` §9).
    pub tol: f32,
    /// The loosest relative tolerance of the finest level's solves. A finest-level residual
    /// iteration after one that cut the error by the factor ρ solves to `tol·ρ/(1 − ρ)`,
    /// between `tol` and this: an inexact step of relative error η leaves the error at
    /// about `ρ + η(1 − ρ)` of what it was instead of ρ, so where the level has slowed
    /// (ρ near 1) a looser solve costs it almost nothing, and where it still gains fast
    /// (ρ ≤ 1/2) the solve stays at `tol`. On the shared pairs the finest level's late
    /// iterations take 3–7 CG iterations instead of 10–11, their factors within 0.01
    /// (`docs/defaults.md` §9). The coarse levels keep `tol` (loosened there too, the
    /// 32⁴ dam break B→A ended 1.26× higher). At or below `tol`: every solve at `tol`.
    pub tol_finest_max: f32,
    /// Iteration cap of one linear solve.
    pub max_linear_iters: usize,
    /// Damping ω of Jacobi sweeps.
    pub jacobi_omega: f32,
    /// Smoothing sweeps before and after each coarse correction of the multigrid
    /// V-cycle (`solver = "mg"`).
    pub mg_sweeps: usize,
    /// Cap on residual iterations per level.
    pub max_residual_iters: usize,
    /// An iteration whose error_new / error_old exceeds this is slow (coarsest level);
    /// `stop_patience` consecutive slow iterations end the level.
    pub stop_factor_coarsest: f32,
    /// An iteration whose error_new / error_old exceeds this is slow (the levels between
    /// the coarsest and the finest).
    pub stop_factor: f32,
    /// An iteration whose error_new / error_old exceeds this is slow (the finest level).
    /// Its iterations are what a registration costs (each one 16× the level above's), so
    /// it stops on a larger gain than the levels above it: at 0.92 rather than 0.95 the
    /// shared 64⁴ pairs register in 18 % less time, their errors 1.00–1.06×, their
    /// in-betweens the same to 0.1 % (`docs/defaults.md` §7; 0.90 saved more but stopped
    /// a 32⁴ level just before its motion unlocked).
    pub stop_factor_finest: f32,
    /// Residual iterations the coarsest level always gets (unless one is rejected).
    pub min_iters_coarsest: usize,
    /// A level ends after this many consecutive slow iterations (above its stop factor;
    /// the coarsest level's forced iterations do not count), and at once when an
    /// iteration is rejected. 1 is the paper's rule (the first slow iteration ends the
    /// level); the default, 2, lets a level go on through one slow iteration, after which
    /// the motion often unlocks again (`docs/defaults.md` §7: errors up to 7.7× lower, never
    /// higher, for both methods).
    pub stop_patience: usize,
    /// Run the projection step after the last level (docs/method.md §5).
    pub project: bool,
    /// Projection passes (each accepted only if the error falls).
    pub project_iters: usize,
    /// Largest projection correction per axis and pass, in cells.
    pub project_max_step: f32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::L0,
            gradient: GradientChoice::Source,
            levels: None,
            band: 5.0,
            redistance: true,
            redistance_keep: crate::levelset::redistance::DEFAULT_KEEP,
            redistance_finest: false,
            beta_s: None,
            beta_t: 0.01,
            beta_time: 0.0,
            beta_a0: 0.5,
            kappa: 1.0,
            beta_max: 2.0,
            l0_iters: 6,
            l0_step_factor: 0.98,
            l0_min_kept: 0.01,
            l0_levels: 1,
            beta_coarse: 1.0,
            solver: LinearSolver::Pcg,
            tol: 2e-2,
            tol_finest_max: 0.1,
            max_linear_iters: 200,
            jacobi_omega: 0.8,
            mg_sweeps: 2,
            max_residual_iters: 8,
            stop_factor_coarsest: 0.70,
            stop_factor: 0.95,
            stop_factor_finest: 0.92,
            min_iters_coarsest: 3,
            stop_patience: 2,
            project: true,
            project_iters: 3,
            project_max_step: 0.5,
        }
    }
}

/// Default `β_S` of L2 (smoothness weight), measured: `docs/defaults.md`.
pub const DEFAULT_BETA_S_L2: f32 = 0.5;
/// Default `β_S` of L0 (count weight), measured: `docs/defaults.md`.
pub const DEFAULT_BETA_S_L0: f32 = 0.05;

impl Params {
    /// `β_S` in effect: the explicit value, or the method's default.
    pub fn beta_s(&self) -> f32 {
        self.beta_s.unwrap_or(match self.method {
            Method::L0 => DEFAULT_BETA_S_L0,
            Method::L2 => DEFAULT_BETA_S_L2,
        })
    }

    /// The same parameters with every method-dependent default made explicit (what the
    /// report records).
    pub fn resolved(&self) -> Self {
        Params {
            beta_s: Some(self.beta_s()),
            ..self.clone()
        }
    }

    /// Parses TOML (every field optional; unknown keys are an error).
    pub fn from_toml(text: &str) -> std::result::Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Parses a TOML parameter file whose missing keys keep `defaults`' values (rather
    /// than [`Params::default`]'s).
    ///
    /// ```
    /// use l0flow_core::Params;
    /// let base = Params { beta_time: 0.3, ..Params::default() };
    /// let p = Params::from_toml_over("beta_t = 0.02", &base).unwrap();
    /// assert_eq!((p.beta_t, p.beta_time), (0.02, 0.3));
    /// ```
    pub fn from_toml_over(text: &str, defaults: &Params) -> std::result::Result<Self, String> {
        let given: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut merged = toml::Table::try_from(defaults).map_err(|e| e.to_string())?;
        merged.extend(given);
        merged
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string())
    }

    /// Reads a TOML parameter file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        Self::load_over(path, &Params::default())
    }

    /// Reads a TOML parameter file whose missing keys keep `defaults`' values.
    pub fn load_over(path: &std::path::Path, defaults: &Params) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let p = Self::from_toml_over(&text, defaults)
            .map_err(|e| Error::file(path, e.trim().replace('\n', " ")))?;
        p.validate().map_err(|e| Error::file(path, e.to_string()))?;
        Ok(p)
    }

    /// The relative tolerance of a finest-level solve in a residual iteration after one
    /// whose error factor (new error / old) was `last_factor` (none on the level's first):
    /// `tol·ρ/(1 − ρ)` clamped to `[tol, max(tol, tol_finest_max)]` ([`Params::tol_finest_max`]
    /// says why).
    ///
    /// ```
    /// use l0flow_core::Params;
    /// let p = Params::default(); // tol 0.02, tol_finest_max 0.1
    /// assert_eq!(p.finest_tol(None), 0.02);
    /// assert_eq!(p.finest_tol(Some(0.5)), 0.02);
    /// assert!((p.finest_tol(Some(0.75)) - 0.06).abs() < 1e-6);
    /// assert_eq!(p.finest_tol(Some(0.95)), 0.1);
    /// ```
    pub fn finest_tol(&self, last_factor: Option<f64>) -> f32 {
        let top = self.tol.max(self.tol_finest_max);
        match last_factor {
            // A factor of 1 or more (no gain, or a discarded iteration) or NaN: the
            // loosest, as the limit ρ → 1 gives.
            Some(r) if r >= 1.0 || r.is_nan() => top,
            Some(r) => ((f64::from(self.tol) * r / (1.0 - r)) as f32).clamp(self.tol, top),
            None => self.tol,
        }
    }

    /// Checks ranges; returns a message naming the first bad parameter.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(format!(
                    "parameter {name} must be a positive number, got {v}"
                )))
            }
        };
        pos("band", self.band)?;
        pos("redistance_keep", self.redistance_keep)?;
        pos("beta_s", self.beta_s())?;
        pos("beta_t", self.beta_t)?;
        if !(self.beta_time.is_finite() && self.beta_time >= 0.0) {
            return Err(Error::invalid(format!(
                "parameter beta_time must be a number at least 0, got {}",
                self.beta_time
            )));
        }
        pos("beta_a0", self.beta_a0)?;
        pos("beta_coarse", self.beta_coarse)?;
        pos("beta_max", self.beta_max)?;
        pos("tol", self.tol)?;
        pos("tol_finest_max", self.tol_finest_max)?;
        pos("project_max_step", self.project_max_step)?;
        pos("stop_factor_coarsest", self.stop_factor_coarsest)?;
        pos("stop_factor", self.stop_factor)?;
        pos("stop_factor_finest", self.stop_factor_finest)?;
        pos("l0_step_factor", self.l0_step_factor)?;
        if !(0.0..=1.0).contains(&self.l0_min_kept) {
            return Err(Error::invalid(format!(
                "parameter l0_min_kept must be in [0, 1], got {}",
                self.l0_min_kept
            )));
        }
        if !(self.kappa >= 1.0 && self.kappa.is_finite()) {
            return Err(Error::invalid(format!(
                "parameter kappa must be at least 1, got {}",
                self.kappa
            )));
        }
        if self.method == Method::L0 && self.beta_max < self.beta_a0 {
            return Err(Error::invalid(format!(
                "parameter beta_max ({}) must be at least beta_a0 ({})",
                self.beta_max, self.beta_a0
            )));
        }
        if !(self.jacobi_omega > 0.0 && self.jacobi_omega <= 1.0) {
            return Err(Error::invalid("parameter jacobi_omega must be in (0, 1]"));
        }
        if self.levels == Some(0) {
            return Err(Error::invalid("parameter levels must be at least 1"));
        }
        if self.max_linear_iters == 0
            || self.max_residual_iters == 0
            || self.l0_iters == 0
            || self.l0_levels == 0
            || self.stop_patience == 0
            || self.mg_sweeps == 0
        {
            return Err(Error::invalid("iteration caps must be at least 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_roundtrip_and_defaults() {
        let p = Params::from_toml("method = \"l2\"\nbeta_s = 0.25\n").unwrap();
        assert_eq!(p.method, Method::L2);
        assert_eq!(p.beta_s(), 0.25);
        assert_eq!(Params::default().beta_s(), DEFAULT_BETA_S_L0);
        assert_eq!(
            Params {
                method: Method::L2,
                ..Default::default()
            }
            .beta_s(),
            DEFAULT_BETA_S_L2
        );
        assert_eq!(p.kappa, Params::default().kappa);
        let text = toml::to_string(&Params::default()).unwrap();
        assert_eq!(Params::from_toml(&text).unwrap(), Params::default());
        assert!(Params::from_toml("betas = 1").is_err());
        assert!(Params {
            kappa: 0.9,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Params {
            beta_max: 0.1,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Params {
            l0_levels: 0,
            ..Default::default()
        }
        .validate()
        .is_err());
        let e = Params {
            stop_factor_finest: f32::NAN,
            ..Default::default()
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("stop_factor_finest"), "{e}");
        for bad in [0.0, -0.1, f32::NAN, f32::INFINITY] {
            let e = Params {
                tol_finest_max: bad,
                ..Default::default()
            }
            .validate()
            .unwrap_err()
            .to_string();
            assert!(e.contains("tol_finest_max"), "{e}");
        }
    }

    /// The finest level's tolerance: `tol` where the level gains fast, `tol·ρ/(1 − ρ)`
    /// between, the cap where it has stalled (or got worse); off when the cap is `tol`.
    #[test]
    fn finest_tol_follows_the_last_factor() {
        let p = Params::default();
        let (tol, top) = (p.tol, p.tol_finest_max);
        assert_eq!(p.finest_tol(None), tol);
        for r in [0.0, 0.1, 0.3, 0.5] {
            assert_eq!(p.finest_tol(Some(r)), tol, "ρ = {r}");
        }
        let mut last = tol;
        for r in [0.6, 0.7, 0.8] {
            let t = p.finest_tol(Some(r));
            let want = (f64::from(tol) * r / (1.0 - r)) as f32;
            assert!(
                (t - want).abs() <= 1e-7 && t > last && t < top,
                "ρ = {r}: {t}"
            );
            last = t;
        }
        for r in [0.9, 0.99, 1.0, 1.3, f64::NAN, f64::INFINITY] {
            assert_eq!(p.finest_tol(Some(r)), top, "ρ = {r}");
        }
        let off = Params {
            tol_finest_max: tol,
            ..Params::default()
        };
        let below = Params {
            tol_finest_max: tol / 2.0,
            ..Params::default()
        };
        for r in [None, Some(0.2), Some(0.8), Some(0.999), Some(2.0)] {
            assert_eq!(off.finest_tol(r), tol);
            assert_eq!(below.finest_tol(r), tol);
        }
    }
}
