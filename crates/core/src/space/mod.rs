//! Parameter spaces: the take at any point between many takes of one scene (a wedge of
//! takes along one parameter, or over two), without re-simulating. The method is the
//! material-following in-between of [`crate::interpolate`] (docs/method.md §7) for N takes
//! (docs/spaces.md states it and compares the schemes: why [`Scheme::Nearest`]
//! ships).
//!
//! A point has weights `w` over the takes ([`weights::Layout`]: linear on a line,
//! bilinear on a grid, barycentric in a triangulation). Pick a base take `b`. Every other
//! take `i` is registered onto it: `v_bi` (the registration of take `i` onto take `b`,
//! on `b`'s grid, `W(ψ_i, v_bi) ≈ ψ_b`) says that the material of ψ_b at `x` came from
//! `x − v_bi(x)` in take `i`. At weights `w` that material sits at `q = x − L_b(x)`,
//! `L_b = Σ_i w_i v_bi` (`v_bb = 0`), and its displacement from there towards take `i`
//! is `e_i = L_b − v_bi`. The base's cells are splatted forward to `q` (the splat of
//! [`crate::kernels::splat`]: collisions resolved by the material, liquid first), which
//! carries `ẽ_b`, the displacement from `q` back to the base's cell `x = q + ẽ_b(q)`;
//! holes are filled, each take's displacement is looked up from there,
//! `ẽ_i(q) = ẽ_b(q) − v_bi(q + ẽ_b(q))` (one composition a take), and every take is
//! sampled along its own:
//!
//! ```text
//! ψ_w^b(q) = Σ_i w_i · ψ_i(q + ẽ_i(q))
//! ```
//!
//! Two takes at weights `(1 − α, α)` are exactly [`crate::interpolate::interpolate_with`]'s
//! two-way material in-between, which a space calls for any point that weighs two takes
//! only (a grid's edge): the same bytes. A point that weighs one take (a take's own
//! point) gives that take as stored.
//!
//! The schemes ([`Scheme`]): the nearest base only (the default: measured as close to
//! the simulated takes as the others, at a quarter of the merged scheme's time), every
//! take a base and the bases' results merged by their weights, every base splatted into
//! one shared splat (the N-take form of the two-way in-between's one flow for both ends),
//! and a tensor product of pair in-betweens (two along s, one registration between them,
//! one along h: two registrations per point, the quality reference).

pub mod manifest;
pub mod weights;

use std::borrow::Cow;
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::field::{Dims, Field4, Frames, VecField4};
use crate::interpolate::{self, ACCEPT, FILL_PASSES};
use crate::params::Params;
use crate::pipeline::{self, Event, Registration};

pub use weights::{Layout, Point};

/// How a space makes the in-between at a point of three or more takes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheme {
    /// Every take with weight a base, its in-between made from its own registrations, the
    /// bases' results merged by their weights.
    Merged,
    /// Every take with weight a base, all bases' material in one splat (one carried field
    /// per take for all bases), as the two-way in-between carries both directions in one.
    Shared,
    /// One take the only base: the one of the largest weight, of takes of one weight the
    /// fullest ([`nearest_base`]).
    #[default]
    Nearest,
    /// Grid spaces: pair in-betweens along s on the cell's two h edges, one registration
    /// between them, a pair in-between along h.
    Tensor,
}

impl std::str::FromStr for Scheme {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "merged" => Ok(Scheme::Merged),
            "shared" => Ok(Scheme::Shared),
            "nearest" => Ok(Scheme::Nearest),
            "tensor" => Ok(Scheme::Tensor),
            _ => Err(format!(
                "unknown space scheme {s:?} (expected merged, shared, nearest or tensor)"
            )),
        }
    }
}

impl std::fmt::Display for Scheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Scheme::Merged => "merged",
            Scheme::Shared => "shared",
            Scheme::Nearest => "nearest",
            Scheme::Tensor => "tensor",
        })
    }
}

/// Where a space's takes and flows live: in memory ([`Memory`]) or, for the command
/// line, in files read when needed.
pub trait Store {
    /// Take `i` (the grid the in-betweens are made on).
    fn take(&self, i: usize) -> Result<Cow<'_, Field4>>;
    /// `v`, the registration of take `from` onto take `to` (on `to`'s grid:
    /// `W(ψ_from, v) ≈ ψ_to`).
    fn flow(&self, from: usize, to: usize) -> Result<Cow<'_, VecField4>>;
    /// [`Store::flow`] of each `(from, to)`, in order. A store whose reads are slow (files)
    /// reads them side by side.
    fn flows(&self, pairs: &[(usize, usize)]) -> Result<Vec<Cow<'_, VecField4>>> {
        pairs
            .iter()
            .map(|&(from, to)| self.flow(from, to))
            .collect()
    }
    /// Whether the registration of `from` onto `to` is made (a resumed build skips it).
    fn has_flow(&self, from: usize, to: usize) -> bool;
    /// Source and target of the registration of `from` onto `to`, on the grid it is
    /// solved on.
    fn solve_inputs(&self, from: usize, to: usize) -> Result<(Field4, Field4)>;
    /// Keeps a finished registration.
    fn put_flow(&mut self, from: usize, to: usize, reg: Registration) -> Result<()>;
}

/// Takes and flows held in memory.
#[derive(Clone, Debug, Default)]
pub struct Memory {
    /// The takes.
    pub takes: Vec<Field4>,
    /// The registrations' flows, by (from, to).
    pub flows: BTreeMap<(usize, usize), VecField4>,
    /// Their reports, for the registrations this store made.
    pub reports: BTreeMap<(usize, usize), crate::report::Report>,
}

impl Store for Memory {
    fn take(&self, i: usize) -> Result<Cow<'_, Field4>> {
        Ok(Cow::Borrowed(&self.takes[i]))
    }
    fn flow(&self, from: usize, to: usize) -> Result<Cow<'_, VecField4>> {
        self.flows
            .get(&(from, to))
            .map(Cow::Borrowed)
            .ok_or_else(|| {
                Error::invalid(format!(
                    "the space has no registration of take {} onto take {}: build it first",
                    from + 1,
                    to + 1
                ))
            })
    }
    fn has_flow(&self, from: usize, to: usize) -> bool {
        self.flows.contains_key(&(from, to))
    }
    fn solve_inputs(&self, from: usize, to: usize) -> Result<(Field4, Field4)> {
        Ok((self.takes[from].clone(), self.takes[to].clone()))
    }
    fn put_flow(&mut self, from: usize, to: usize, reg: Registration) -> Result<()> {
        self.flows.insert((from, to), reg.u);
        self.reports.insert((from, to), reg.report);
        Ok(())
    }
}

/// What a build reports as it goes.
pub enum BuildEvent<'a> {
    /// A registration starts (`index` of `count`, 0-based), or is skipped when already
    /// made (`done`).
    Registration {
        /// Its place in the build.
        index: usize,
        /// Registrations in all.
        count: usize,
        /// The source take.
        from: usize,
        /// The target take.
        to: usize,
        /// Made before (a resumed build).
        done: bool,
    },
    /// The running registration's own progress.
    Solve(Event<'a>),
}

/// The t component's extra Tikhonov weight a space registers with unless told otherwise
/// ([`Params::beta_time`]). A space's takes share a clock — frame k of every take is the
/// same simulated time — and the in-between at a point is the weighted average of where
/// each take's material is: a take that differs in where its drop is at a frame (one
/// dropped from lower) registered as the same fall shifted in time puts the in-between on
/// the chord of an accelerating path, low and landing early. Weighing time makes the
/// registration move material in space at the same frame where it can; it keeps time
/// where an event only happens at another frame. docs/defaults.md §12 has the figures
/// (seven 32³ droplets points and three dam-break points, 0 to 10).
pub const SPACE_BETA_TIME: f32 = 0.3;

/// The registration parameters a space is built with unless told otherwise:
/// [`Params::default`] with [`SPACE_BETA_TIME`].
pub fn default_params() -> Params {
    Params {
        beta_time: SPACE_BETA_TIME,
        ..Params::default()
    }
}

/// How far apart the takes are in how much liquid they hold: the fullest take's volume over
/// the emptiest's (each summed over its frames, [`crate::levelset::volume::frame_volumes`]),
/// with the two takes' indices. 1 for takes of one volume; `None` when a take holds none.
pub fn volume_spread(takes: &[&Field4]) -> Option<(f64, usize, usize)> {
    let v: Vec<f64> = takes.iter().map(|t| take_volume(t)).collect();
    let most = (0..v.len()).max_by(|&i, &j| v[i].total_cmp(&v[j]))?;
    let least = (0..v.len()).min_by(|&i, &j| v[i].total_cmp(&v[j]))?;
    (v[least] > 0.0).then(|| (v[most] / v[least], most, least))
}

/// The [`volume_spread`] above which a space's build says that the nearest scheme may miss
/// liquid: it carries one base take's material, and at a point between takes that hold
/// more than the base there is liquid the base has none of. The droplets space (the
/// drop's place and shape over two parameters) spreads 1.004 and nearest is within 0.27×
/// the cross-fade's error at all seven interior points; the dam-break space (the block's
/// width and height) spreads 1.94, and nearest is 1.09× the cross-fade at (0.75, 0.25)
/// where shared, which splats every take's own material, is at 0.72× (docs/spaces.md).
pub const ONE_BASE_VOLUME_SPREAD: f64 = 1.2;

/// The nearest scheme's base among takes of weights `w` and liquid volumes `volume`: the
/// heaviest, and of takes of one weight the fullest (then the first). A base's cells are
/// the only ones moved to the point; where the map from the base spreads its liquid over
/// more than it holds, its cells fall apart and leave holes, while the liquid of a fuller
/// base is gathered. At the dam-break space's centre (four takes of weight ¼, the fullest
/// 1.94× the emptiest's volume) this took nearest from 1.13 to 0.58 times the
/// cross-fade's error, with the splash up the far wall the emptiest base lacked; making
/// a lighter take the base where it is fuller lost where takes hold the same liquid (a
/// point of a triangle of the dam-break pair, the pair's in-between at that point, 0.006 %
/// apart with the heaviest base against 0.060 % with the fullest; docs/spaces.md).
pub fn nearest_base(w: &[f32], volume: &[f64]) -> usize {
    (0..w.len()).fold(0, |m, k| {
        if w[k] > w[m] || (w[k] == w[m] && volume[k] > volume[m]) {
            k
        } else {
            m
        }
    })
}

/// A take's liquid volume over all its frames, in cells.
fn take_volume(t: &Field4) -> f64 {
    crate::levelset::volume::frame_volumes(t).iter().sum()
}

/// [`nearest_base`] of the takes with weight, from their fields.
fn nearest_base_of(w: &[f32], takes: &[Cow<'_, Field4>]) -> usize {
    let volumes: Vec<f64> = takes.iter().map(|t| take_volume(t)).collect();
    nearest_base(w, &volumes)
}

/// The registrations a space of `n` takes needs, (from, to): every ordered pair, the two
/// directions of a pair one after the other.
pub fn registrations(n: usize) -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            v.push((i, j));
            v.push((j, i));
        }
    }
    v
}

/// A parameter space: its takes' points, their layout, the scheme, and where its takes
/// and flows are.
pub struct Space<S> {
    /// Each take's point.
    pub points: Vec<Point>,
    /// The layout the weights come from.
    pub layout: Layout,
    /// How interior points are made.
    pub scheme: Scheme,
    /// The takes and flows.
    pub store: S,
}

impl Space<Memory> {
    /// A space of `takes` at `points`, registered on `be` with `params`: every ordered
    /// pair (`n·(n − 1)` registrations).
    pub fn build_in_memory<B: Backend>(
        be: &B,
        points: Vec<Point>,
        takes: Vec<Field4>,
        params: &Params,
        scheme: Scheme,
    ) -> Result<Space<Memory>> {
        let mut s = Space::new(
            points,
            scheme,
            Memory {
                takes,
                ..Default::default()
            },
        )?;
        s.build(be, params, &mut |_| {})?;
        Ok(s)
    }
}

impl<S: Store> Space<S> {
    /// A space (not yet built) of takes at `points` in `store`; refuses layouts no
    /// weights can come from ([`Layout::of`]).
    pub fn new(points: Vec<Point>, scheme: Scheme, store: S) -> Result<Self> {
        let layout = Layout::of(&points)?;
        if scheme == Scheme::Tensor && !matches!(layout, Layout::Grid { .. }) {
            return Err(Error::invalid(format!(
                "the tensor scheme needs takes on a full grid of two parameters; these are a {}",
                layout.kind()
            )));
        }
        Ok(Space {
            points,
            layout,
            scheme,
            store,
        })
    }

    /// Runs the registrations the space needs that the store does not hold yet (a
    /// resumed build goes on at the first missing one), reporting each one's start and
    /// its progress to `on_event`.
    pub fn build<B: Backend>(
        &mut self,
        be: &B,
        params: &Params,
        on_event: &mut dyn FnMut(BuildEvent<'_>),
    ) -> Result<()> {
        let pairs = registrations(self.points.len());
        let count = pairs.len();
        for (index, &(from, to)) in pairs.iter().enumerate() {
            let done = self.store.has_flow(from, to);
            on_event(BuildEvent::Registration {
                index,
                count,
                from,
                to,
                done,
            });
            if done {
                continue;
            }
            let (src, tgt) = self.store.solve_inputs(from, to)?;
            let reg = pipeline::register_owned(be, src, tgt, params, &mut |e| {
                on_event(BuildEvent::Solve(e))
            })?;
            self.store.put_flow(from, to, reg)?;
        }
        Ok(())
    }

    /// The weights of `at` over the takes (an error naming the point and the hull when
    /// it lies outside).
    pub fn weights(&self, at: &Point) -> Result<Vec<f32>> {
        self.layout.weights(&self.points, at)
    }

    /// The in-between at `at` by the space's scheme ([`Scheme::Tensor`] registers at
    /// the point with `Params::default()`; [`Space::at_with`] takes others).
    pub fn at<B: Backend>(&self, be: &B, at: &Point) -> Result<Field4> {
        self.at_with(be, at, &Params::default())
    }

    /// [`Space::at`], with the parameters of the tensor scheme's registration.
    pub fn at_with<B: Backend>(&self, be: &B, at: &Point, params: &Params) -> Result<Field4> {
        let w = self.weights(at)?;
        let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
        match live.len() {
            0 => Err(Error::invalid(format!("point {at}: no take has weight"))),
            1 => Ok(self.store.take(live[0])?.into_owned()),
            2 => self.pair(be, live[0], live[1], w[live[1]] / (w[live[0]] + w[live[1]])),
            _ if self.scheme == Scheme::Tensor => self.tensor(be, at, params),
            _ => self.at_weights(be, &w),
        }
    }

    /// [`Space::at`] with what the in-between was made along, for carrying the takes'
    /// particles into it ([`crate::blender::write_whole_cache_of`]): for each take with
    /// weight, `(take, weight, field, scale)` — the in-between's material at `q` came from
    /// the take's `q + scale·fields[field](q)`. A take's own point carries it unmoved, a
    /// pair along its carried flow, three or more takes (the nearest scheme) along each
    /// take's carried displacement; the other schemes merge several results, which no one
    /// displacement describes.
    #[allow(clippy::type_complexity)]
    pub fn at_carried<B: Backend>(
        &self,
        be: &B,
        at: &Point,
    ) -> Result<(Field4, Vec<VecField4>, Vec<(usize, f32, usize, f32)>)> {
        let w = self.weights(at)?;
        let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
        match live.len() {
            0 => Err(Error::invalid(format!("point {at}: no take has weight"))),
            1 => {
                let take = self.store.take(live[0])?.into_owned();
                let zero = VecField4::zeros(take.dims());
                Ok((take, vec![zero], vec![(live[0], 1.0, 0, 0.0)]))
            }
            2 => {
                let (i, j) = (live[0], live[1]);
                let alpha = w[j] / (w[i] + w[j]);
                let (a, b) = (self.store.take(i)?, self.store.take(j)?);
                let (u12, u21) = (self.store.flow(i, j)?, self.store.flow(j, i)?);
                let (psi, ua) =
                    interpolate::interpolate_carried(be, &a, &b, &u12, Some(&u21), alpha)?;
                Ok((
                    psi,
                    vec![ua],
                    vec![(i, 1.0 - alpha, 0, -alpha), (j, alpha, 0, 1.0 - alpha)],
                ))
            }
            _ if self.scheme == Scheme::Nearest => self.nearest_carried(be, &w),
            _ => Err(Error::invalid(format!(
                "point {at}: its in-between by the {} scheme merges several, which no one \
                 displacement carries particles along: use the nearest scheme for whole \
                 Blender caches",
                self.scheme
            ))),
        }
    }

    /// The nearest scheme's in-between at weights `w` and each take's carried displacement.
    #[allow(clippy::type_complexity)]
    fn nearest_carried<B: Backend>(
        &self,
        be: &B,
        w: &[f32],
    ) -> Result<(Field4, Vec<VecField4>, Vec<(usize, f32, usize, f32)>)> {
        let (live, wl, takes) = self.live_takes(w)?;
        let d = takes[0].dims();
        let lent: Vec<_> = takes
            .iter()
            .map(|t| be.lend_frames(t, 0..d.nt).map(|(l, _)| l))
            .collect::<Result<_>>()?;
        let psi: Vec<&B::Scalar> = lent.iter().map(|l| &**l).collect();
        let b = nearest_base_of(&wl, &takes);
        let mut fields = Vec::with_capacity(live.len());
        let made = self.base_result(be, &live, &wl, &psi, &takes, b, d, Some(&mut fields))?;
        let made = be.download_scalar_owned(made)?;
        let entries = (0..live.len()).map(|k| (live[k], wl[k], k, -1.0)).collect();
        Ok((made, fields, entries))
    }

    /// The two-way material in-between of takes `i` and `j` at weight `alpha` of `j`:
    /// `interpolate` with A the earlier take of the space, B the later.
    pub fn pair<B: Backend>(&self, be: &B, i: usize, j: usize, alpha: f32) -> Result<Field4> {
        let (i, j, alpha) = if i < j {
            (i, j, alpha)
        } else {
            (j, i, 1.0 - alpha)
        };
        let (a, b) = (self.store.take(i)?, self.store.take(j)?);
        let (u12, u21) = (self.store.flow(i, j)?, self.store.flow(j, i)?);
        interpolate::interpolate_with(
            be,
            &a,
            &b,
            &u12,
            Some(&u21),
            alpha,
            interpolate::Scheme::Material,
        )
    }

    /// The takes with weight at `w`: their indices, weights and fields (one grid).
    #[allow(clippy::type_complexity)]
    fn live_takes(&self, w: &[f32]) -> Result<(Vec<usize>, Vec<f32>, Vec<Cow<'_, Field4>>)> {
        let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
        let takes: Vec<Cow<'_, Field4>> = live
            .iter()
            .map(|&i| self.store.take(i))
            .collect::<Result<_>>()?;
        let d = takes[0].dims();
        if let Some(k) = takes.iter().position(|t| t.dims() != d) {
            return Err(Error::invalid(format!(
                "take {} is {} but take {} is {}: a space's takes share one grid",
                live[k] + 1,
                takes[k].dims(),
                live[0] + 1,
                d
            )));
        }
        let wl = live.iter().map(|&i| w[i]).collect();
        Ok((live, wl, takes))
    }

    /// The material in-between at weights `w` (three or more of them non-zero) by
    /// [`Scheme::Merged`], [`Scheme::Shared`] or [`Scheme::Nearest`].
    pub fn at_weights<B: Backend>(&self, be: &B, w: &[f32]) -> Result<Field4> {
        let (live, wl, takes) = self.live_takes(w)?;
        let d = takes[0].dims();
        let lent: Vec<_> = takes
            .iter()
            .map(|t| be.lend_frames(t, 0..d.nt).map(|(l, _)| l))
            .collect::<Result<_>>()?;
        let psi: Vec<&B::Scalar> = lent.iter().map(|l| &**l).collect();
        let heaviest = (0..live.len()).fold(0, |m, k| if wl[k] > wl[m] { k } else { m });
        let out = match self.scheme {
            Scheme::Nearest => {
                let b = nearest_base_of(&wl, &takes);
                self.base_result(be, &live, &wl, &psi, &takes, b, d, None)?
            }
            Scheme::Shared => self.shared_result(be, &live, &wl, &psi, &takes, heaviest, d)?,
            Scheme::Merged | Scheme::Tensor => {
                let mut acc = None;
                for b in 0..live.len() {
                    let r = self.base_result(be, &live, &wl, &psi, &takes, b, d, None)?;
                    acc = Some(blend_in(be, acc, r, wl[b], d)?);
                }
                acc.unwrap().0
            }
        };
        be.download_scalar_owned(out)
    }

    /// `sign · L_b = sign · Σ_i w_i v_bi` on the backend, and the base's flows (None for
    /// itself).
    #[allow(clippy::type_complexity)]
    fn base_flows<'s, B: Backend>(
        &'s self,
        be: &B,
        live: &[usize],
        wl: &[f32],
        b: usize,
        d: Dims,
        sign: f32,
    ) -> Result<(B::Vector, Vec<Option<B::Vector>>)> {
        let mut land = be.vector(d)?;
        let mut flows = Vec::with_capacity(live.len());
        let pairs: Vec<(usize, usize)> = (0..live.len())
            .filter(|&k| k != b)
            .map(|k| (live[k], live[b]))
            .collect();
        let mut read = self.store.flows(&pairs)?.into_iter();
        for (k, &i) in live.iter().enumerate() {
            if k == b {
                flows.push(None);
                continue;
            }
            let host = read.next().expect("one flow a take but the base");
            if host.dims() != d {
                return Err(Error::invalid(format!(
                    "the registration of take {} onto take {} is {} but the takes are {d}",
                    i + 1,
                    live[b] + 1,
                    host.dims()
                )));
            }
            let v = be.upload_vector_owned(host.into_owned())?;
            be.axpy_vector(sign * wl[k], &v, &mut land);
            flows.push(Some(v));
        }
        Ok((land, flows))
    }

    /// Take `k`'s carried displacement `ẽ_k` from the splat into `e` (holes filled, the
    /// rest `land − flow` of the fallback base at the cell, made in `fb`), and the take
    /// sampled along it. `e` and `fb` are scratch, reused from take to take.
    #[allow(clippy::too_many_arguments)]
    fn sample_take<B: Backend>(
        be: &B,
        splat: &B::Splat,
        k: usize,
        psi: &B::Scalar,
        land: &B::Vector,
        flow: Option<&B::Vector>,
        (e, fb): (&mut B::Vector, &mut B::Vector),
        d: Dims,
    ) -> Result<B::Scalar> {
        be.splat_resolve_field(splat, k, e);
        be.copy_vector(land, fb);
        if let Some(v) = flow {
            be.axpy_vector(-1.0, v, fb);
        }
        be.fill_holes_passes(e, FILL_PASSES, fb)?;
        let mut warped = be.scalar(d)?;
        // ψ_k(q + ẽ_k(q)).
        be.warp(psi, e, -1.0, &mut warped);
        Ok(warped)
    }

    /// One base's in-between `ψ_w^b` (`b` indexes `live`): the base's cells splatted once
    /// to where their material is at `w`, which gives `ẽ_b`, the displacement back to the
    /// base; take `k`'s is then looked up along it, `ẽ_k(q) = ẽ_b(q) − v_bk(q + ẽ_b(q))`
    /// (where the base's material came from, and how far take `k`'s is from there). With
    /// `keep`, each take's `−ẽ_k` (its material at `q` came from `q − (−ẽ_k)(q)`) is kept
    /// there, in `live`'s order.
    ///
    /// Why a lookup, not a splat of every take's displacement: carrying `N` fields through
    /// the splat made its sums `N` times the pair's (a gigabyte at 64⁴ for four takes) and
    /// each take's holes filled apart; the lookup is one splat and one filling, then a
    /// composition and a warp a take. Both agree where one source lands on a cell; where
    /// several do, the splat averaged their `v_bk`, the lookup reads `v_bk` at their mean
    /// place (docs/spaces.md, the figures).
    #[allow(clippy::too_many_arguments)]
    fn base_result<B: Backend>(
        &self,
        be: &B,
        live: &[usize],
        wl: &[f32],
        psi: &[&B::Scalar],
        host: &[Cow<'_, Field4>],
        b: usize,
        d: Dims,
        mut keep: Option<&mut Vec<VecField4>>,
    ) -> Result<B::Scalar> {
        // −L_b: a source p lands at p − L_b(p) (shift −1) and carries −L_b(p), so the
        // resolved mean is −ẽ_b, the field both the base's warp and the compositions take.
        let (neg_land, flows) = self.base_flows(be, live, wl, b, d, -1.0)?;
        let mut back = be.vector(d)?;
        {
            let whole = Frames::whole(d.nt);
            let mut splat = be.splat(d, host[b].max_value())?;
            be.splat_key(&mut splat, psi[b], &neg_land, -1.0, whole);
            be.splat_accumulate(&mut splat, psi[b], &neg_land, -1.0, 1.0, ACCEPT, whole);
            be.splat_resolve(&splat, &mut back);
        }
        be.fill_holes_passes(&mut back, FILL_PASSES, &neg_land)?;
        drop(neg_land);
        let mut acc = None;
        let mut along = be.vector(d)?;
        for (k, flow) in flows.into_iter().enumerate() {
            // −ẽ_k = −ẽ_b + v_bk(q + ẽ_b).
            let e = match flow {
                None => &back,
                Some(v) => {
                    be.compose(&v, &back, &mut along);
                    &along
                }
            };
            let mut warped = be.scalar(d)?;
            be.warp(psi[k], e, 1.0, &mut warped);
            if let Some(keep) = keep.as_deref_mut() {
                keep.push(be.download_vector(e)?);
            }
            acc = Some(blend_in(be, acc, warped, wl[k], d)?);
        }
        // The compositions' scratch and bind groups go with this point's fields.
        be.end_level();
        Ok(acc.unwrap().0)
    }

    /// Every base's material in one splat: the keys of all bases' sources, then every
    /// base's carried displacements towards every take in the same sums.
    #[allow(clippy::too_many_arguments)]
    fn shared_result<B: Backend>(
        &self,
        be: &B,
        live: &[usize],
        wl: &[f32],
        psi: &[&B::Scalar],
        host: &[Cow<'_, Field4>],
        heaviest: usize,
        d: Dims,
    ) -> Result<B::Scalar> {
        let bases: Vec<(B::Vector, Vec<Option<B::Vector>>)> = (0..live.len())
            .map(|b| self.base_flows(be, live, wl, b, d, 1.0))
            .collect::<Result<_>>()?;
        let ceiling = host.iter().map(|h| h.max_value()).fold(f32::MIN, f32::max);
        let mut splat = be.splat_fields(d, ceiling, live.len())?;
        for (b, (land, _)) in bases.iter().enumerate() {
            be.splat_key(&mut splat, psi[b], land, 1.0, Frames::whole(d.nt));
        }
        for (b, (land, flows)) in bases.iter().enumerate() {
            let carried: Vec<Option<&B::Vector>> = flows.iter().map(Option::as_ref).collect();
            be.splat_carry(&mut splat, psi[b], land, &carried, ACCEPT);
        }
        let mut acc = None;
        let (land, flows) = &bases[heaviest];
        let (mut e, mut fb) = (be.vector(d)?, be.vector(d)?);
        for k in 0..live.len() {
            let scratch = (&mut e, &mut fb);
            let warped =
                Self::sample_take(be, &splat, k, psi[k], land, flows[k].as_ref(), scratch, d)?;
            acc = Some(blend_in(be, acc, warped, wl[k], d)?);
        }
        Ok(acc.unwrap().0)
    }

    /// The tensor-product in-between of a grid space: pair in-betweens along s on the
    /// cell's lower and upper h edges, both registered onto each other with `params`, and
    /// their pair in-between along h.
    fn tensor<B: Backend>(&self, be: &B, at: &Point, params: &Params) -> Result<Field4> {
        let Layout::Grid { s, h, index } = &self.layout else {
            return Err(Error::invalid(
                "the tensor scheme needs a grid space".to_string(),
            ));
        };
        let cell = |vals: &[f64], x: f64| {
            let k = (0..vals.len() - 1)
                .find(|&k| x <= vals[k + 1])
                .unwrap_or(vals.len() - 2);
            (
                k,
                (((x - vals[k]) / (vals[k + 1] - vals[k])).clamp(0.0, 1.0)) as f32,
            )
        };
        let ((i, ts), (j, th)) = (cell(s, at.0[0]), cell(h, at.0[1]));
        let lower = self.pair(be, index[j][i], index[j][i + 1], ts)?;
        let upper = self.pair(be, index[j + 1][i], index[j + 1][i + 1], ts)?;
        let up = pipeline::register(be, &lower, &upper, params, &mut |_| {})?;
        let down = pipeline::register(be, &upper, &lower, params, &mut |_| {})?;
        interpolate::interpolate_with(
            be,
            &lower,
            &upper,
            &up.u,
            Some(&down.u),
            th,
            interpolate::Scheme::Material,
        )
    }
}

/// The running weighted mean: `acc` (with its weight sum) and `x` of weight `w`.
fn blend_in<B: Backend>(
    be: &B,
    acc: Option<(B::Scalar, f32)>,
    x: B::Scalar,
    w: f32,
    d: Dims,
) -> Result<(B::Scalar, f32)> {
    match acc {
        None => Ok((x, w)),
        Some((a, sum)) => {
            let total = sum + w;
            let mut out = be.scalar(d)?;
            be.blend(&a, &x, w / total, &mut out);
            Ok((out, total))
        }
    }
}

/// The cross-fade at weights `w`: `Σ_i w_i ψ_i`, the baseline in-betweens are measured
/// against.
pub fn cross_fade(takes: &[&Field4], w: &[f32]) -> Field4 {
    let d = takes[0].dims();
    let mut out = Field4::zeros(d);
    for (t, &wi) in takes.iter().zip(w) {
        if wi > 0.0 {
            out.data_mut()
                .iter_mut()
                .zip(t.data())
                .for_each(|(o, x)| *o += wi * x);
        }
    }
    out
}

/// The volume the in-between at weights `w` aims at, per frame: `Σ_i w_i V_i` (two
/// takes: [`crate::levelset::volume::blended_volumes`], the pair in-between's).
pub fn weighted_volumes(volumes: &[Vec<f64>], w: &[f32]) -> Vec<f64> {
    let live: Vec<usize> = (0..w.len()).filter(|&i| w[i] > 0.0).collect();
    if live.len() == 2 {
        let (i, j) = (live[0], live[1]);
        let alpha = w[j] / (w[i] + w[j]);
        return crate::levelset::volume::blended_volumes(&volumes[i], &volumes[j], alpha);
    }
    let nt = volumes[0].len();
    (0..nt)
        .map(|t| live.iter().map(|&i| w[i] as f64 * volumes[i][t]).sum())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pool `level` cells deep: ψ = z − level, so each column holds `level + ½` cells.
    fn pool(d: Dims, level: f32) -> Field4 {
        Field4::from_fn(d, |p| p[2] as f32 - level)
    }

    #[test]
    fn volume_spread_is_the_fullest_take_over_the_emptiest() {
        let d = Dims::new(6, 5, 8, 4);
        let (a, b, c) = (pool(d, 4.0), pool(d, 2.0), pool(d, 6.0));
        let (spread, most, least) = volume_spread(&[&a, &b, &c]).unwrap();
        assert!((spread - 6.5 / 2.5).abs() < 1e-9, "{spread}");
        assert_eq!((most, least), (2, 1));
        assert_eq!(volume_spread(&[&a, &a]).unwrap().0, 1.0);
        // A dry take: no ratio.
        let dry = Field4::from_fn(d, |_| 5.0);
        assert!(volume_spread(&[&a, &dry]).is_none());
    }

    #[test]
    fn the_nearest_base_is_the_heaviest_then_the_fullest() {
        assert_eq!(nearest_base(&[0.2, 0.5, 0.3], &[100.0, 90.0, 110.0]), 1);
        // The dam-break space's centre: of four takes of weight ¼, the fullest.
        let dam = [6738.0, 9061.0, 8984.0, 13085.0];
        assert_eq!(nearest_base(&[0.25; 4], &dam), 3);
        // Off the centre the heaviest, however much fuller another is.
        assert_eq!(nearest_base(&[0.5625, 0.1875, 0.1875, 0.0625], &dam), 0);
        // One weight and one volume: the first.
        assert_eq!(nearest_base(&[0.25; 4], &[5.0; 4]), 0);
        // The pool of volume_spread's test: 2.5 cells a column.
        let d = Dims::new(3, 4, 6, 5);
        assert!((take_volume(&pool(d, 2.0)) - 2.5 * 3.0 * 4.0 * 5.0).abs() < 1e-6);
    }
}
