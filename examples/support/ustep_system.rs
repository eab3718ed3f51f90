//! The u-step system the solver measurement (`multigrid_preconditioner`) solves: the
//! finest level's first one, from two animations given as
//! the first two arguments (default: the bundled `data/droplets` pair) — band-clamped A and
//! B (band 5), `g` the gradient of A, right-hand side `g (A − B)`, `β_T = 0.01`, `β = 0.5`
//! (the defaults).

use std::path::PathBuf;

use l0flow::core::backend::prelude::*;
use l0flow::core::io::{load, LoadOptions};
use l0flow::core::kernels::ustep::OpParams;
use l0flow::core::{cpu::CpuBackend, Dims, Field4, VecField4};

/// One linear system `A x = rhs` of the u-step.
pub struct System {
    pub dims: Dims,
    pub g: VecField4,
    pub rhs: VecField4,
    pub p: OpParams,
}

/// The system of the pair named on the command line; prints its size.
pub fn from_args() -> System {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let default = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/droplets");
    let (a_dir, b_dir) = match &args[..] {
        [a, b, ..] => (PathBuf::from(a), PathBuf::from(b)),
        _ => (default.join("A"), default.join("B")),
    };
    let get = |p: &PathBuf| load(p, LoadOptions::default()).expect("loading").field;
    let (a, b) = (get(&a_dir), get(&b_dir));
    let d = a.dims();
    let be = CpuBackend;
    let (mut sa, mut sb) = (Field4::zeros(d), Field4::zeros(d));
    be.clamp_band(&a, 5.0, &mut sa);
    be.clamp_band(&b, 5.0, &mut sb);
    let mut g = VecField4::zeros(d);
    be.gradient(&sa, &mut g);
    let mut rhs = VecField4::zeros(d);
    be.data_rhs(&g, &sa, &sb, &mut rhs);
    let p = OpParams {
        beta_t: 0.01,
        beta: 0.5,
        beta_time: 0.0,
    };
    println!("system: {d}, β_T = {}, β = {}", p.beta_t, p.beta);
    System { dims: d, g, rhs, p }
}
