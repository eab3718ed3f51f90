//! Where a point of a parameter space sits among the takes: its weights over them.
//!
//! One parameter: the takes on a line, sorted, and a point between two neighbours weighs
//! them linearly. Two parameters: takes on a full rectilinear grid (every s value with
//! every h value) weigh bilinearly in the grid cell that holds the point; scattered takes
//! are triangulated (Delaunay) and a point weighs the three corners of its triangle
//! barycentrically. A point outside the takes' hull is an error that names the point and
//! the hull. Weights are exactly 0 for the takes a point does not lie between, so a point
//! on a grid's edge weighs that edge's two takes only.

use crate::error::{Error, Result};

/// A point of a space: one or two parameter values.
#[derive(Clone, Debug, PartialEq)]
pub struct Point(pub Vec<f64>);

impl Point {
    /// The parameter count.
    pub fn dim(&self) -> usize {
        self.0.len()
    }

    /// `S` or `S,H` (as written on the command line).
    pub fn parse(s: &str) -> Result<Point> {
        let v: std::result::Result<Vec<f64>, _> =
            s.split(',').map(|x| x.trim().parse::<f64>()).collect();
        match v {
            Ok(v) if (1..=2).contains(&v.len()) && v.iter().all(|x| x.is_finite()) => Ok(Point(v)),
            _ => Err(Error::invalid(format!(
                "{s:?} is not a point of a space: give S or S,H (numbers)"
            ))),
        }
    }

    /// The folder name of the in-between at this point: `at_0.25` or `at_0.30_0.70`.
    pub fn folder_name(&self) -> String {
        let parts: Vec<String> = self.0.iter().map(|x| format!("{x:.2}")).collect();
        format!("at_{}", parts.join("_"))
    }
}

impl std::fmt::Display for Point {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.0.iter().map(|x| format!("{x}")).collect();
        write!(f, "({})", parts.join(", "))
    }
}

/// How the takes of a space are laid out, which decides the weights.
#[derive(Clone, Debug, PartialEq)]
pub enum Layout {
    /// One parameter: the takes' indices sorted by it.
    Line(Vec<usize>),
    /// Two parameters on a full grid: the sorted s and h values, and `index[j][i]` the
    /// take at `(s[i], h[j])`.
    Grid {
        /// The s values, ascending.
        s: Vec<f64>,
        /// The h values, ascending.
        h: Vec<f64>,
        /// The take at each (h, s).
        index: Vec<Vec<usize>>,
    },
    /// Two parameters, scattered: a Delaunay triangulation (take indices, counter-clockwise).
    Triangles(Vec<[usize; 3]>),
}

/// Tolerance of the hull tests, in parameter units.
const EPS: f64 = 1e-9;

impl Layout {
    /// The layout of takes at `points` (all with the same count of parameters, 1 or 2, no
    /// two at one point, at least two takes; in two parameters, not all on a line).
    pub fn of(points: &[Point]) -> Result<Layout> {
        if points.len() < 2 {
            return Err(Error::invalid(format!(
                "a space needs at least two takes, got {}",
                points.len()
            )));
        }
        let dim = points[0].dim();
        if !(1..=2).contains(&dim) || points.iter().any(|p| p.dim() != dim) {
            return Err(Error::invalid(
                "every take of a space needs the same parameters: all S or all S,H".to_string(),
            ));
        }
        for (i, p) in points.iter().enumerate() {
            if let Some(j) = points[..i].iter().position(|q| q == p) {
                return Err(Error::invalid(format!(
                    "takes {} and {} are both at {p}: a space has one take per point",
                    j + 1,
                    i + 1
                )));
            }
        }
        if dim == 1 {
            let mut order: Vec<usize> = (0..points.len()).collect();
            order.sort_by(|&a, &b| points[a].0[0].total_cmp(&points[b].0[0]));
            return Ok(Layout::Line(order));
        }
        let sorted = |k: usize| {
            let mut v: Vec<f64> = points.iter().map(|p| p.0[k]).collect();
            v.sort_by(f64::total_cmp);
            v.dedup();
            v
        };
        let (s, h) = (sorted(0), sorted(1));
        if s.len() < 2 || h.len() < 2 {
            return Err(Error::invalid(format!(
                "the takes lie on a line ({} s values, {} h values): give them one parameter",
                s.len(),
                h.len()
            )));
        }
        if s.len() * h.len() == points.len() {
            let index: Vec<Vec<usize>> = h
                .iter()
                .map(|&hv| {
                    s.iter()
                        .map(|&sv| {
                            points
                                .iter()
                                .position(|p| p.0[0] == sv && p.0[1] == hv)
                                .unwrap()
                        })
                        .collect()
                })
                .collect();
            return Ok(Layout::Grid { s, h, index });
        }
        let tris = delaunay(points);
        if tris.is_empty() {
            return Err(Error::invalid(
                "the takes lie on a line: give them one parameter".to_string(),
            ));
        }
        Ok(Layout::Triangles(tris))
    }

    /// The scheme's name of the layout.
    pub fn kind(&self) -> &'static str {
        match self {
            Layout::Line(_) => "line",
            Layout::Grid { .. } => "grid",
            Layout::Triangles(_) => "triangulation",
        }
    }

    /// The takes' hull in words, for errors.
    pub fn hull(&self, points: &[Point]) -> String {
        match self {
            Layout::Line(o) => format!(
                "s in [{}, {}]",
                points[o[0]].0[0],
                points[*o.last().unwrap()].0[0]
            ),
            Layout::Grid { s, h, .. } => format!(
                "s in [{}, {}], h in [{}, {}]",
                s[0],
                s.last().unwrap(),
                h[0],
                h.last().unwrap()
            ),
            Layout::Triangles(_) => {
                let hull = convex_hull(points);
                let v: Vec<String> = hull.iter().map(|&i| points[i].to_string()).collect();
                format!("the polygon {}", v.join(" "))
            }
        }
    }

    /// The weights of `at` over the takes at `points` (one per take, ≥ 0, summing to 1),
    /// or an error naming the point and the hull when it lies outside.
    pub fn weights(&self, points: &[Point], at: &Point) -> Result<Vec<f32>> {
        let n = points.len();
        if at.dim() != points[0].dim() || at.0.iter().any(|x| !x.is_finite()) {
            return Err(Error::invalid(format!(
                "point {at} has {} parameter(s) but the space's takes have {}",
                at.dim(),
                points[0].dim()
            )));
        }
        let outside = || {
            Error::invalid(format!(
                "point {at} is outside the takes' hull ({}): a space blends between its takes, it does not extrapolate",
                self.hull(points)
            ))
        };
        let mut w = vec![0f64; n];
        match self {
            Layout::Line(o) => {
                let x = at.0[0];
                let v = |k: usize| points[o[k]].0[0];
                if x < v(0) - EPS || x > v(o.len() - 1) + EPS {
                    return Err(outside());
                }
                let k = (0..o.len() - 1)
                    .find(|&k| x <= v(k + 1))
                    .unwrap_or(o.len() - 2);
                let t = ((x - v(k)) / (v(k + 1) - v(k))).clamp(0.0, 1.0);
                w[o[k]] += 1.0 - t;
                w[o[k + 1]] += t;
            }
            Layout::Grid { s, h, index } => {
                let cell = |vals: &[f64], x: f64| -> Option<(usize, f64)> {
                    if x < vals[0] - EPS || x > vals[vals.len() - 1] + EPS {
                        return None;
                    }
                    let k = (0..vals.len() - 1)
                        .find(|&k| x <= vals[k + 1])
                        .unwrap_or(vals.len() - 2);
                    Some((k, ((x - vals[k]) / (vals[k + 1] - vals[k])).clamp(0.0, 1.0)))
                };
                let (Some((i, ts)), Some((j, th))) = (cell(s, at.0[0]), cell(h, at.0[1])) else {
                    return Err(outside());
                };
                w[index[j][i]] += (1.0 - ts) * (1.0 - th);
                w[index[j][i + 1]] += ts * (1.0 - th);
                w[index[j + 1][i]] += (1.0 - ts) * th;
                w[index[j + 1][i + 1]] += ts * th;
            }
            Layout::Triangles(tris) => {
                let p = [at.0[0], at.0[1]];
                let found = tris.iter().find_map(|t| {
                    let b = barycentric(points, t, p);
                    b.iter().all(|&x| x >= -EPS).then_some((t, b))
                });
                let Some((t, b)) = found else {
                    return Err(outside());
                };
                for k in 0..3 {
                    w[t[k]] += b[k].clamp(0.0, 1.0);
                }
                // A point at a vertex or on an edge weighs the others exactly 0.
                for k in 0..3 {
                    if b[k].abs() <= EPS {
                        w[t[k]] = 0.0;
                    }
                }
            }
        }
        let sum: f64 = w.iter().sum();
        Ok(w.iter().map(|&x| (x / sum) as f32).collect())
    }
}

fn xy(points: &[Point], i: usize) -> [f64; 2] {
    [points[i].0[0], points[i].0[1]]
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

fn barycentric(points: &[Point], t: &[usize; 3], p: [f64; 2]) -> [f64; 3] {
    let (a, b, c) = (xy(points, t[0]), xy(points, t[1]), xy(points, t[2]));
    let area = cross(a, b, c);
    [
        cross(p, b, c) / area,
        cross(a, p, c) / area,
        cross(a, b, p) / area,
    ]
}

/// The Delaunay triangles of a few points, by the empty-circumcircle test over every
/// triple (O(n⁴): spaces have tens of takes at most), counter-clockwise. Co-circular
/// points (a square's corners) give several triangulations; the first in index order
/// whose triangles do not overlap is kept.
fn delaunay(points: &[Point]) -> Vec<[usize; 3]> {
    let n = points.len();
    let mut tris = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                let (a, b, c) = (xy(points, i), xy(points, j), xy(points, k));
                let area = cross(a, b, c);
                if area.abs() < EPS {
                    continue;
                }
                let t = if area > 0.0 { [i, j, k] } else { [i, k, j] };
                let (a, b, c) = (xy(points, t[0]), xy(points, t[1]), xy(points, t[2]));
                let empty = (0..n).filter(|m| !t.contains(m)).all(|m| {
                    let d = xy(points, m);
                    incircle(a, b, c, d) <= EPS
                });
                if empty && !tris.iter().any(|u: &[usize; 3]| overlaps(points, u, &t)) {
                    tris.push(t);
                }
            }
        }
    }
    tris
}

/// > 0 when `d` is strictly inside the circumcircle of the counter-clockwise `a b c`.
fn incircle(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> f64 {
    let r = |p: [f64; 2]| [p[0] - d[0], p[1] - d[1]];
    let (a, b, c) = (r(a), r(b), r(c));
    let l = |p: [f64; 2]| p[0] * p[0] + p[1] * p[1];
    a[0] * (b[1] * l(c) - l(b) * c[1]) - a[1] * (b[0] * l(c) - l(b) * c[0])
        + l(a) * (b[0] * c[1] - b[1] * c[0])
}

/// Whether two triangles share interior area (their centroids inside each other, or
/// crossing edges).
fn overlaps(points: &[Point], u: &[usize; 3], t: &[usize; 3]) -> bool {
    let centroid = |t: &[usize; 3]| {
        let p: Vec<[f64; 2]> = t.iter().map(|&i| xy(points, i)).collect();
        [
            (p[0][0] + p[1][0] + p[2][0]) / 3.0,
            (p[0][1] + p[1][1] + p[2][1]) / 3.0,
        ]
    };
    let inside = |t: &[usize; 3], p: [f64; 2]| barycentric(points, t, p).iter().all(|&x| x > EPS);
    if inside(u, centroid(t)) || inside(t, centroid(u)) {
        return true;
    }
    let edges = |t: &[usize; 3]| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])];
    for (a, b) in edges(u) {
        for (c, d) in edges(t) {
            if [a, b].contains(&c) || [a, b].contains(&d) {
                continue;
            }
            let (pa, pb, pc, pd) = (xy(points, a), xy(points, b), xy(points, c), xy(points, d));
            let d1 = cross(pa, pb, pc);
            let d2 = cross(pa, pb, pd);
            let d3 = cross(pc, pd, pa);
            let d4 = cross(pc, pd, pb);
            if d1 * d2 < -EPS && d3 * d4 < -EPS {
                return true;
            }
        }
    }
    false
}

/// The convex hull's vertices, counter-clockwise (monotone chain).
fn convex_hull(points: &[Point]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..points.len()).collect();
    idx.sort_by(|&a, &b| {
        let (pa, pb) = (xy(points, a), xy(points, b));
        pa[0].total_cmp(&pb[0]).then(pa[1].total_cmp(&pb[1]))
    });
    let mut hull: Vec<usize> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let it: Box<dyn Iterator<Item = &usize>> = if pass == 0 {
            Box::new(idx.iter())
        } else {
            Box::new(idx.iter().rev())
        };
        for &i in it {
            while hull.len() >= start + 2
                && cross(
                    xy(points, hull[hull.len() - 2]),
                    xy(points, hull[hull.len() - 1]),
                    xy(points, i),
                ) <= 0.0
            {
                hull.pop();
            }
            hull.push(i);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[&[f64]]) -> Vec<Point> {
        v.iter().map(|p| Point(p.to_vec())).collect()
    }

    #[test]
    fn line_grid_and_triangles_weigh_as_documented() {
        let line = pts(&[&[1.0], &[0.0], &[0.5]]);
        let l = Layout::of(&line).unwrap();
        assert_eq!(
            l.weights(&line, &Point(vec![0.25])).unwrap(),
            vec![0.0, 0.5, 0.5]
        );
        assert!(l.weights(&line, &Point(vec![1.5])).is_err());

        let sq = pts(&[&[0.0, 0.0], &[1.0, 0.0], &[0.0, 1.0], &[1.0, 1.0]]);
        let g = Layout::of(&sq).unwrap();
        assert_eq!(g.kind(), "grid");
        let w = g.weights(&sq, &Point(vec![0.25, 0.0])).unwrap();
        assert_eq!(w, vec![0.75, 0.25, 0.0, 0.0]);
        let w = g.weights(&sq, &Point(vec![0.5, 0.5])).unwrap();
        assert_eq!(w, vec![0.25; 4]);
        let e = g
            .weights(&sq, &Point(vec![1.2, 0.5]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("(1.2, 0.5)") && e.contains("s in [0, 1]"), "{e}");

        let tri = pts(&[
            &[0.0, 0.0],
            &[1.0, 0.0],
            &[0.0, 1.0],
            &[1.0, 1.0],
            &[0.4, 0.6],
        ]);
        let t = Layout::of(&tri).unwrap();
        assert_eq!(t.kind(), "triangulation");
        for at in [[0.1, 0.2], [0.9, 0.5], [0.5, 0.95], [0.4, 0.6]] {
            let w = t.weights(&tri, &Point(at.to_vec())).unwrap();
            let s: f32 = w.iter().sum();
            assert!((s - 1.0).abs() < 1e-6 && w.iter().filter(|&&x| x > 0.0).count() <= 3);
            let c: [f64; 2] =
                [0, 1].map(|k| w.iter().zip(&tri).map(|(&w, p)| w as f64 * p.0[k]).sum());
            assert!(
                (c[0] - at[0]).abs() < 1e-6 && (c[1] - at[1]).abs() < 1e-6,
                "{w:?}"
            );
        }
        assert_eq!(t.weights(&tri, &Point(vec![0.4, 0.6])).unwrap()[4], 1.0);
        let e = t
            .weights(&tri, &Point(vec![-0.1, 0.5]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("polygon"), "{e}");
    }

    #[test]
    fn bad_layouts_are_refused() {
        assert!(Layout::of(&pts(&[&[0.0]])).is_err());
        assert!(Layout::of(&pts(&[&[0.0], &[0.0]])).is_err());
        assert!(Layout::of(&pts(&[&[0.0], &[1.0, 0.0]])).is_err());
        assert!(Layout::of(&pts(&[&[0.0, 0.0], &[1.0, 0.0], &[2.0, 0.0]])).is_err());
        assert!(Point::parse("0.5,x").is_err() && Point::parse("1,2,3").is_err());
        assert_eq!(
            Point::parse("0.3,0.7").unwrap().folder_name(),
            "at_0.30_0.70"
        );
    }
}
