//! 4D field types: [`Dims`], the scalar [`Field4`] and the 4-component [`VecField4`].
//!
//! Storage order everywhere (CPU, GPU, files we write) is docs/method.md §1's: x fastest, then y,
//! then z, t slowest, `idx = ((t*nz + z)*ny + y)*nx + x`. Seen from `ndarray` a field is a
//! C-order array of shape `(T, Z, Y, X)`.
//!
//! **Vector fields are stored SoA** — one contiguous `Vec<f32>` per component (x, y, z, t).
//! The stencil kernels (Laplacian, forward differences, restriction) act on each component
//! alike, so SoA lets them stream one plane of memory at a time; the GPU backend keeps one
//! storage buffer per component (lavapipe binds at most 128 MiB per buffer: 64⁴ × f32 is
//! 64 MiB), and the `.npz` flow file is the same four planes stacked as `(4, T, Z, Y, X)`.
//! Kernels that need all four components of one cell gather them into a `glam::Vec4`.

use glam::Vec4;
use ndarray::{Array4, ArrayView4, ArrayViewMut4, ShapeBuilder};

use crate::error::{Error, Result};

/// The size of a 4D grid: `nx × ny × nz` cells per frame, `nt` frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Dims {
    /// Cells along x (the fastest axis in storage).
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cells along z (up).
    pub nz: usize,
    /// Frames along t (the slowest axis in storage).
    pub nt: usize,
}

impl Dims {
    /// A grid of `nx × ny × nz` cells and `nt` frames.
    pub const fn new(nx: usize, ny: usize, nz: usize, nt: usize) -> Self {
        Dims { nx, ny, nz, nt }
    }

    /// The same size on all four axes.
    pub const fn cube(n: usize) -> Self {
        Dims::new(n, n, n, n)
    }

    /// Sizes in axis order (x, y, z, t).
    pub const fn as_array(&self) -> [usize; 4] {
        [self.nx, self.ny, self.nz, self.nt]
    }

    /// Builds from sizes in axis order (x, y, z, t).
    pub const fn from_array(a: [usize; 4]) -> Self {
        Dims::new(a[0], a[1], a[2], a[3])
    }

    /// The `ndarray` shape `(T, Z, Y, X)`.
    pub const fn shape_tzyx(&self) -> [usize; 4] {
        [self.nt, self.nz, self.ny, self.nx]
    }

    /// Number of cells.
    pub const fn len(&self) -> usize {
        self.nx * self.ny * self.nz * self.nt
    }

    /// True when any axis is empty.
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cells in one frame.
    pub const fn frame_len(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// Linear index stride of each axis (x, y, z, t).
    pub const fn strides(&self) -> [usize; 4] {
        [1, self.nx, self.nx * self.ny, self.nx * self.ny * self.nz]
    }

    /// Linear index of cell (x, y, z, t).
    #[inline(always)]
    pub const fn idx(&self, x: usize, y: usize, z: usize, t: usize) -> usize {
        ((t * self.nz + z) * self.ny + y) * self.nx + x
    }

    /// Cell coordinates (x, y, z, t) of a linear index.
    #[inline]
    pub const fn coords(&self, i: usize) -> [usize; 4] {
        let x = i % self.nx;
        let r = i / self.nx;
        let y = r % self.ny;
        let r = r / self.ny;
        let z = r % self.nz;
        [x, y, z, r / self.nz]
    }

    /// The grid one pyramid level down: every axis halved, odd sizes rounded up.
    pub const fn halved(&self) -> Self {
        Dims::new(
            self.nx.div_ceil(2),
            self.ny.div_ceil(2),
            self.nz.div_ceil(2),
            self.nt.div_ceil(2),
        )
    }

    /// Shortest axis.
    pub fn min_axis(&self) -> usize {
        *self.as_array().iter().min().unwrap()
    }
}

/// Where two blocks of frames of one animation lie in it: a source block holding frames
/// `src..` and an output block holding frames `out..`, of `nt` frames in all. Kernels that
/// read a source block to make an output block (the windowed warp and splat) work in the
/// animation's time — positions, clamping and interpolation weights along t are those of
/// the whole animation — so the frames of an output block are those frames of the whole,
/// bit for bit, whenever the source block holds every frame they reach.
///
/// ```
/// use l0flow_core::field::Frames;
/// let whole = Frames::whole(32);
/// assert_eq!((whole.src, whole.out, whole.nt), (0, 0, 32));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frames {
    /// The animation frame of the source block's first frame.
    pub src: usize,
    /// The animation frame of the output block's first frame.
    pub out: usize,
    /// Frames of the whole animation.
    pub nt: usize,
}

impl Frames {
    /// Both blocks are the whole animation of `nt` frames.
    pub fn whole(nt: usize) -> Self {
        Frames { src: 0, out: 0, nt }
    }

    /// `src` holds `src_nt` frames and `out` `out_nt` from their first: both inside the
    /// animation.
    pub fn fits(&self, src_nt: usize, out_nt: usize) -> bool {
        self.src + src_nt <= self.nt && self.out + out_nt <= self.nt
    }
}

impl std::fmt::Display for Dims {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{}x{} x {} frames",
            self.nx, self.ny, self.nz, self.nt
        )
    }
}

/// A scalar f32 field on a 4D grid (a level set ψ, a residual, a mask).
///
/// Invariant: `data.len() == dims.len()`.
///
/// ```
/// use l0flow_core::{Dims, Field4};
/// let f = Field4::from_fn(Dims::new(4, 3, 2, 2), |[x, y, z, t]| (x + 10 * y + 100 * z + 1000 * t) as f32);
/// assert_eq!(f.get(3, 2, 1, 1), 1123.0);
/// // The ndarray view has shape (T, Z, Y, X).
/// assert_eq!(f.view()[[1, 1, 2, 3]], 1123.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Field4 {
    dims: Dims,
    data: Vec<f32>,
}

impl Field4 {
    /// A field of zeros.
    pub fn zeros(dims: Dims) -> Self {
        Field4::filled(dims, 0.0)
    }

    /// A field with every cell equal to `v`.
    pub fn filled(dims: Dims, v: f32) -> Self {
        Field4 {
            dims,
            data: vec![v; dims.len()],
        }
    }

    /// Wraps a vector in storage order; errors when its length is not `dims.len()`.
    pub fn from_vec(dims: Dims, data: Vec<f32>) -> Result<Self> {
        if data.len() != dims.len() {
            return Err(Error::invalid(format!(
                "field of {} needs {} values, got {}",
                dims,
                dims.len(),
                data.len()
            )));
        }
        Ok(Field4 { dims, data })
    }

    /// Evaluates `f([x, y, z, t])` at every cell.
    pub fn from_fn(dims: Dims, mut f: impl FnMut([usize; 4]) -> f32) -> Self {
        let data = (0..dims.len()).map(|i| f(dims.coords(i))).collect();
        Field4 { dims, data }
    }

    /// Copies an `ndarray` of shape `(T, Z, Y, X)` (any strides).
    pub fn from_array(a: ArrayView4<'_, f32>) -> Self {
        let s = a.shape();
        let dims = Dims::new(s[3], s[2], s[1], s[0]);
        let data = a.as_standard_layout().iter().copied().collect();
        Field4 { dims, data }
    }

    /// Takes an owned `(T, Z, Y, X)` array, without copying when it is already in C order.
    pub fn from_owned_array(a: Array4<f32>) -> Self {
        let s = a.shape();
        let dims = Dims::new(s[3], s[2], s[1], s[0]);
        let a = if a.is_standard_layout() {
            a
        } else {
            a.as_standard_layout().to_owned()
        };
        let (data, off) = a.into_raw_vec_and_offset();
        debug_assert!(off.unwrap_or(0) == 0);
        Field4 { dims, data }
    }

    /// The grid size.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// The values in storage order.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// The values in storage order, mutable.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// Consumes the field, returning its values in storage order.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Value at cell (x, y, z, t).
    #[inline]
    pub fn get(&self, x: usize, y: usize, z: usize, t: usize) -> f32 {
        self.data[self.dims.idx(x, y, z, t)]
    }

    /// A zero-copy `ndarray` view of shape `(T, Z, Y, X)`.
    pub fn view(&self) -> ArrayView4<'_, f32> {
        ArrayView4::from_shape(self.dims.shape_tzyx().strides(self.c_strides()), &self.data)
            .expect("Field4 invariant: data.len() == dims.len()")
    }

    /// A zero-copy mutable `ndarray` view of shape `(T, Z, Y, X)`.
    pub fn view_mut(&mut self) -> ArrayViewMut4<'_, f32> {
        let st = self.c_strides();
        ArrayViewMut4::from_shape(self.dims.shape_tzyx().strides(st), &mut self.data)
            .expect("Field4 invariant: data.len() == dims.len()")
    }

    fn c_strides(&self) -> [usize; 4] {
        let s = self.dims.strides();
        [s[3], s[2], s[1], s[0]]
    }

    /// One frame (z, y, x order) as a slice.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.dims.frame_len();
        &self.data[t * n..(t + 1) * n]
    }

    /// Smallest and largest value (NaN-free fields).
    pub fn min_max(&self) -> (f32, f32) {
        self.data
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                (lo.min(v), hi.max(v))
            })
    }

    /// The largest value, NaN ignored (−∞ for an empty or all-NaN field): in parallel
    /// chunks, each a plain `>` fold that vectorises (where [`Field4::min_max`]'s
    /// `f32::max` does not).
    ///
    /// ```
    /// use l0flow_core::{Dims, Field4};
    /// let f = Field4::from_fn(Dims::new(4, 3, 2, 2), |[x, y, ..]| (x + y) as f32);
    /// assert_eq!(f.max_value(), 5.0);
    /// ```
    pub fn max_value(&self) -> f32 {
        max_of(&self.data)
    }

    /// The first non-finite value, as (linear index, value), if any.
    pub fn first_non_finite(&self) -> Option<(usize, f32)> {
        first_non_finite_in(&self.data).map(|i| (i, self.data[i]))
    }
}

/// A 4-component f32 field on a 4D grid — a deformation `u = (ux, uy, uz, ut)` in cells
/// and frames, or a gradient. Stored SoA, one plane per component (see the module docs).
///
/// Invariant: every component has `dims.len()` values.
///
/// ```
/// use l0flow_core::{Dims, VecField4};
/// let mut u = VecField4::zeros(Dims::cube(2));
/// u.comp_mut(0).fill(2.0); // a uniform shift of +2 cells along x
/// assert_eq!(u.at(5).x, 2.0);
/// assert_eq!(u.to_array().shape(), &[4, 2, 2, 2, 2]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct VecField4 {
    dims: Dims,
    comps: [Vec<f32>; 4],
}

impl VecField4 {
    /// A field of zero vectors.
    pub fn zeros(dims: Dims) -> Self {
        let n = dims.len();
        VecField4 {
            dims,
            comps: [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        }
    }

    /// Builds from four component planes in storage order.
    pub fn from_components(dims: Dims, comps: [Vec<f32>; 4]) -> Result<Self> {
        if comps.iter().any(|c| c.len() != dims.len()) {
            return Err(Error::invalid(format!(
                "vector field of {} needs 4 x {} values",
                dims,
                dims.len()
            )));
        }
        Ok(VecField4 { dims, comps })
    }

    /// Evaluates `f([x, y, z, t])` at every cell.
    pub fn from_fn(dims: Dims, mut f: impl FnMut([usize; 4]) -> Vec4) -> Self {
        let mut v = VecField4::zeros(dims);
        for i in 0..dims.len() {
            v.set(i, f(dims.coords(i)));
        }
        v
    }

    /// Copies an array of shape `(4, T, Z, Y, X)` (the flow-file layout).
    pub fn from_array(a: ndarray::ArrayView5<'_, f32>) -> Result<Self> {
        let s = a.shape();
        if s[0] != 4 {
            return Err(Error::invalid(format!(
                "a deformation has shape (4, T, Z, Y, X); got {:?}",
                s
            )));
        }
        let dims = Dims::new(s[4], s[3], s[2], s[1]);
        let comps = std::array::from_fn(|c| {
            a.index_axis(ndarray::Axis(0), c)
                .as_standard_layout()
                .iter()
                .copied()
                .collect()
        });
        Ok(VecField4 { dims, comps })
    }

    /// An owned `(4, T, Z, Y, X)` array (the flow-file layout).
    pub fn to_array(&self) -> ndarray::Array5<f32> {
        let n = self.dims.len();
        let mut flat = Vec::with_capacity(4 * n);
        for c in &self.comps {
            flat.extend_from_slice(c);
        }
        let [t, z, y, x] = self.dims.shape_tzyx();
        ndarray::Array5::from_shape_vec((4, t, z, y, x), flat).expect("shape matches")
    }

    /// The grid size.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Component `c` (0 = x, 1 = y, 2 = z, 3 = t) in storage order.
    pub fn comp(&self, c: usize) -> &[f32] {
        &self.comps[c]
    }

    /// Component `c`, mutable.
    pub fn comp_mut(&mut self, c: usize) -> &mut [f32] {
        &mut self.comps[c]
    }

    /// All four components.
    pub fn comps(&self) -> &[Vec<f32>; 4] {
        &self.comps
    }

    /// All four components, mutable.
    pub fn comps_mut(&mut self) -> &mut [Vec<f32>; 4] {
        &mut self.comps
    }

    /// A zero-copy view of component `c` with shape `(T, Z, Y, X)`.
    pub fn comp_view(&self, c: usize) -> ArrayView4<'_, f32> {
        ArrayView4::from_shape(self.dims.shape_tzyx(), &self.comps[c]).expect("VecField4 invariant")
    }

    /// The vector at linear index `i`.
    #[inline(always)]
    pub fn at(&self, i: usize) -> Vec4 {
        Vec4::new(
            self.comps[0][i],
            self.comps[1][i],
            self.comps[2][i],
            self.comps[3][i],
        )
    }

    /// Sets the vector at linear index `i`.
    #[inline(always)]
    pub fn set(&mut self, i: usize, v: Vec4) {
        self.comps[0][i] = v.x;
        self.comps[1][i] = v.y;
        self.comps[2][i] = v.z;
        self.comps[3][i] = v.w;
    }

    /// Sets every component of every cell to zero.
    pub fn fill_zero(&mut self) {
        for c in &mut self.comps {
            c.fill(0.0);
        }
    }

    /// Largest |component| over the field, per component (x, y, z, t).
    pub fn max_abs(&self) -> [f32; 4] {
        std::array::from_fn(|c| self.comps[c].iter().fold(0.0f32, |m, v| m.max(v.abs())))
    }

    /// The first non-finite value, as (component, linear index), if any.
    pub fn first_non_finite(&self) -> Option<(usize, usize)> {
        for (c, comp) in self.comps.iter().enumerate() {
            if let Some(i) = first_non_finite_in(comp) {
                return Some((c, i));
            }
        }
        None
    }
}

/// A 4-component field stored in 16-bit floats (IEEE binary16), one plane per component
/// in the storage order of [`VecField4`]: the vectors of the u-step's PCG
/// ([`crate::kernels::half_cg`]), which hold scaled values and are read and written
/// through f32.
///
/// ```
/// use l0flow_core::{Dims, HalfVecField4, VecField4};
/// let mut v = VecField4::zeros(Dims::cube(2));
/// v.comp_mut(1)[3] = 0.1;
/// let h = HalfVecField4::from_f32(&v);
/// assert_eq!(h.to_f32().comp(1)[3], half::f16::from_f32(0.1).to_f32());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct HalfVecField4 {
    dims: Dims,
    comps: [Vec<half::f16>; 4],
}

impl HalfVecField4 {
    /// A field of zero vectors.
    pub fn zeros(dims: Dims) -> Self {
        HalfVecField4 {
            dims,
            comps: std::array::from_fn(|_| vec![half::f16::ZERO; dims.len()]),
        }
    }

    /// Each value of `v` rounded to the nearest 16-bit float.
    pub fn from_f32(v: &VecField4) -> Self {
        HalfVecField4 {
            dims: v.dims(),
            comps: std::array::from_fn(|c| {
                v.comp(c).iter().map(|&x| half::f16::from_f32(x)).collect()
            }),
        }
    }

    /// The values as f32 (exact).
    pub fn to_f32(&self) -> VecField4 {
        VecField4 {
            dims: self.dims,
            comps: std::array::from_fn(|c| self.comps[c].iter().map(|x| x.to_f32()).collect()),
        }
    }

    /// The grid.
    pub fn dims(&self) -> Dims {
        self.dims
    }

    /// Component `c` (0 = x … 3 = t) in storage order.
    pub fn comp(&self, c: usize) -> &[half::f16] {
        &self.comps[c]
    }

    /// The four components, mutably.
    pub fn comps_mut(&mut self) -> &mut [Vec<half::f16>; 4] {
        &mut self.comps
    }
}

/// The index of the first NaN or infinity in `data`, if any: chunks tested in parallel,
/// each by a branch-free fold (a loop that stops at the first bad value tests a branch a
/// value: every loaded field and flow is checked, 1.5 % of the 64⁴ in-between), then the
/// first bad chunk searched.
pub fn first_non_finite_in(data: &[f32]) -> Option<usize> {
    use rayon::prelude::*;
    const CHUNK: usize = 1 << 14;
    let k = data
        .par_chunks(CHUNK)
        .position_first(|c| !c.iter().fold(true, |ok, v| ok & v.is_finite()))?;
    let start = k * CHUNK;
    data[start..]
        .iter()
        .position(|v| !v.is_finite())
        .map(|i| start + i)
}

/// The largest value of `data`, NaN ignored (−∞ for none): [`Field4::max_value`] of a
/// slice.
pub fn max_of(data: &[f32]) -> f32 {
    use rayon::prelude::*;
    let fold = |m: f32, v: f32| if v > m { v } else { m };
    data.par_chunks(1 << 16)
        .map(|c| c.iter().fold(f32::NEG_INFINITY, |m, &v| fold(m, v)))
        .reduce(|| f32::NEG_INFINITY, fold)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first bad value is found wherever it is — a chunk's first or last cell, behind
    /// a later one, alone — and the largest value wherever it is, NaN skipped.
    #[test]
    fn scans_find_the_first_bad_value_and_the_largest() {
        let n = 3 * (1 << 14) + 123;
        let base: Vec<f32> = (0..n).map(|i| ((i * 37) % 1001) as f32 - 500.0).collect();
        assert_eq!(first_non_finite_in(&base), None);
        assert_eq!(max_of(&base), 500.0);
        for first in [0, (1 << 14) - 1, 1 << 14, 2 * (1 << 14) + 5, n - 1] {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                let mut v = base.clone();
                v[first] = bad;
                if first + 1 < n {
                    v[n - 1] = f32::NAN; // a later bad value does not hide the first
                }
                assert_eq!(first_non_finite_in(&v), Some(first), "{bad} at {first}");
            }
            let mut v = base.clone();
            v[first] = 1e9;
            v[(first + 7) % n] = f32::NAN;
            assert_eq!(max_of(&v), 1e9, "max at {first}");
        }
        assert_eq!(first_non_finite_in(&[]), None);
        assert_eq!(max_of(&[]), f32::NEG_INFINITY);
    }

    #[test]
    fn index_roundtrip_and_order() {
        let d = Dims::new(5, 4, 3, 2);
        for i in 0..d.len() {
            let [x, y, z, t] = d.coords(i);
            assert_eq!(d.idx(x, y, z, t), i);
        }
        assert_eq!(d.idx(1, 0, 0, 0), 1);
        assert_eq!(d.idx(0, 1, 0, 0), 5);
        assert_eq!(d.idx(0, 0, 0, 1), 60);
    }

    #[test]
    fn halved_rounds_up() {
        assert_eq!(Dims::new(64, 33, 1, 7).halved(), Dims::new(32, 17, 1, 4));
    }

    #[test]
    fn ndarray_roundtrip() {
        let d = Dims::new(3, 4, 5, 6);
        let f = Field4::from_fn(d, |[x, y, z, t]| (x + 3 * y + 12 * z + 60 * t) as f32);
        let a = f.view().to_owned();
        assert_eq!(a.shape(), &[6, 5, 4, 3]);
        assert_eq!(Field4::from_owned_array(a.clone()), f);
        let ft = Field4::from_array(a.view());
        assert_eq!(ft, f);
        let u = VecField4::from_fn(d, |[x, _, _, t]| Vec4::new(x as f32, 1.0, 2.0, t as f32));
        let back = VecField4::from_array(u.to_array().view()).unwrap();
        assert_eq!(back, u);
    }

    #[test]
    fn from_vec_checks_length() {
        assert!(Field4::from_vec(Dims::cube(2), vec![0.0; 15]).is_err());
    }
}
