//! The u-step's data right-hand side. Twin of `shaders/rhs.wgsl`.

use super::rows::{par_rows, rows4};
use crate::field::{Field4, VecField4};

/// The data right-hand side `b = g (ψs − ψt)` (the normal equation of `(r − g·u)²`).
pub fn data_rhs(g: &VecField4, psi_s: &Field4, psi_t: &Field4, b: &mut VecField4) {
    let d = g.dims();
    let nx = d.nx;
    par_rows(
        d,
        [b],
        || (),
        |row, [o], _| {
            let gr = rows4(g, row.range(nx));
            let (s, t) = (&psi_s.data()[row.range(nx)], &psi_t.data()[row.range(nx)]);
            for c in 0..4 {
                for j in 0..nx {
                    o[c][j] = gr[c][j] * (s[j] - t[j]);
                }
            }
            []
        },
    );
}
