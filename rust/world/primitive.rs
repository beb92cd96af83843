//! The convex pieces every obstacle and robot body is compiled into, with exact `f64` ray casts
//! and contact tests.
//!
//! All pieces are closed sets: a ray that touches the boundary (tangent to a disc, running along
//! an edge, through a corner) hits it, and two pieces that only touch intersect with depth 0.
//! Solid pieces (discs, convex and concave polygons) report distance 0 for rays starting inside
//! them.
//!
//! A concave polygon is one piece for rays: they are cast against its boundary edges (each with
//! its end points in a fixed order) and an exact point-in-polygon test, so a ray can only hit an
//! edge the user drew, whatever the triangulation and the order of the vertex list. Its convex
//! pieces serve contacts only.

use super::math::{cross, V2};

/// One convex piece, in world coordinates.
#[derive(Debug, Clone, PartialEq)]
pub enum Primitive {
    /// A solid disc.
    Disc {
        /// Centre.
        center: V2,
        /// Radius (> 0).
        radius: f64,
    },
    /// A solid convex polygon, counter-clockwise, with the outward unit normal of edge `i`
    /// (from vertex `i` to `i + 1`) in `normals[i]`.
    Convex {
        /// Vertices, counter-clockwise.
        vertices: Box<[V2]>,
        /// Outward unit edge normals.
        normals: Box<[V2]>,
    },
    /// A zero-thickness wall, seen from both sides; `normals` are `±` its unit normal so that
    /// separating-axis tests can treat it as a two-vertex polygon.
    Segment {
        /// End points.
        ends: [V2; 2],
        /// The two unit normals, opposite.
        normals: [V2; 2],
    },
    /// A solid simple polygon, possibly concave: rays hit its boundary `edges`, contacts its
    /// convex `pieces` (which cover it).
    Polygon {
        /// Boundary edges, each with its end points in lexicographic order.
        edges: Box<[[V2; 2]]>,
        /// Convex pieces covering the polygon (its triangulation).
        pieces: Box<[Primitive]>,
        /// Axis-aligned bounds `(lo, hi)`.
        bounds: (V2, V2),
    },
}

/// How two pieces overlap: `normal` is a unit vector pointing from the first piece toward the
/// second, `depth >= 0` how far the first must move along `-normal` to only touch, `point` a
/// point of the second piece inside (or on) the first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overlap {
    /// Unit normal from the first piece toward the second.
    pub normal: V2,
    /// Penetration depth (0 when the pieces only touch).
    pub depth: f64,
    /// A point of the second piece in the first.
    pub point: V2,
}

impl Primitive {
    /// A counter-clockwise convex polygon; the caller has checked convexity and distinct vertices.
    pub(crate) fn convex(vertices: Vec<V2>) -> Self {
        let n = vertices.len();
        let normals = (0..n)
            .map(|i| {
                let e = vertices[(i + 1) % n] - vertices[i];
                V2::new(e.y, -e.x) / e.norm()
            })
            .collect();
        Primitive::Convex { vertices: vertices.into_boxed_slice(), normals }
    }

    /// The solid simple polygon with vertices `ring` (in order) covered by convex `pieces`.
    pub(crate) fn polygon_of(ring: &[V2], pieces: Vec<Primitive>) -> Self {
        let n = ring.len();
        let edges = (0..n)
            .map(|i| {
                let (a, b) = (ring[i], ring[(i + 1) % n]);
                if (a.x, a.y) <= (b.x, b.y) {
                    [a, b]
                } else {
                    [b, a]
                }
            })
            .collect();
        Primitive::Polygon { edges, pieces: pieces.into_boxed_slice(), bounds: points_bounds(ring) }
    }

    /// The wall from `a` to `b` (`a != b`).
    pub(crate) fn segment(a: V2, b: V2) -> Self {
        let e = b - a;
        let n = V2::new(e.y, -e.x) / e.norm();
        Primitive::Segment { ends: [a, b], normals: [n, -n] }
    }

    /// Axis-aligned bounds `(lo, hi)`.
    pub fn bounds(&self) -> (V2, V2) {
        match self {
            Primitive::Disc { center, radius } => {
                let r = V2::new(*radius, *radius);
                (center - r, center + r)
            }
            Primitive::Convex { vertices, .. } => points_bounds(vertices),
            Primitive::Segment { ends, .. } => points_bounds(ends),
            Primitive::Polygon { bounds, .. } => *bounds,
        }
    }

    /// Vertices and outward normals of a polygonal piece.
    fn polygon(&self) -> Option<(&[V2], &[V2])> {
        match self {
            Primitive::Disc { .. } => None,
            Primitive::Convex { vertices, normals } => Some((vertices, normals)),
            Primitive::Segment { ends, normals } => Some((ends, normals)),
            Primitive::Polygon { .. } => None,
        }
    }

    /// Distance along the unit direction `d` from `o` to the first point of this piece, if it is
    /// at most `max`.
    #[inline]
    pub fn cast_ray(&self, o: V2, d: V2, max: f64) -> Option<f64> {
        match self {
            Primitive::Disc { center, radius } => ray_disc(o, d, *center, *radius, max),
            Primitive::Convex { vertices, normals } => ray_convex(o, d, vertices, normals, max),
            Primitive::Segment { ends, .. } => ray_segment(o, d, ends[0], ends[1], max),
            Primitive::Polygon { edges, bounds, .. } => ray_polygon(o, d, edges, *bounds, max),
        }
    }

    /// The bounds `(lo, hi)` of an axis-aligned rectangle (a four-sided polygon whose edges
    /// all run along the axes), `None` for any other piece.
    pub fn axis_rect(&self) -> Option<(V2, V2)> {
        match self {
            Primitive::Convex { vertices, normals }
                if vertices.len() == 4 && normals.iter().all(|n| n.x == 0.0 || n.y == 0.0) =>
            {
                Some(points_bounds(vertices))
            }
            _ => None,
        }
    }

    /// Whether `p` lies in this piece (boundary included).
    pub fn contains_point(&self, p: V2) -> bool {
        match self {
            Primitive::Disc { center, radius } => (p - center).norm_squared() <= radius * radius,
            Primitive::Convex { vertices, normals } => {
                vertices.iter().zip(normals.iter()).all(|(v, n)| n.dot(&(p - v)) <= 0.0)
            }
            Primitive::Segment { ends, .. } => point_segment(p, ends[0], ends[1]) == p,
            Primitive::Polygon { edges, .. } => in_polygon(p, edges),
        }
    }

    /// How `self` and `other` overlap, or `None` if they are apart.
    pub fn overlap(&self, other: &Primitive) -> Option<Overlap> {
        // A concave polygon overlaps as its deepest piece (the first of equal depth).
        let deepest = |it: &mut dyn Iterator<Item = Overlap>| {
            it.fold(None, |best: Option<Overlap>, o| match best {
                Some(b) if b.depth >= o.depth => Some(b),
                _ => Some(o),
            })
        };
        if let Primitive::Polygon { pieces, .. } = other {
            return deepest(&mut pieces.iter().filter_map(|p| self.overlap(p)));
        }
        if let Primitive::Polygon { pieces, .. } = self {
            return deepest(&mut pieces.iter().filter_map(|p| p.overlap(other)));
        }
        match (self, other) {
            (Primitive::Disc { center: a, radius: ra }, Primitive::Disc { center: b, radius: rb }) => {
                disc_disc(*a, *ra, *b, *rb)
            }
            (Primitive::Disc { center, radius }, _) => {
                let (v, n) = other.polygon()?;
                disc_polygon(*center, *radius, v, n)
            }
            (_, Primitive::Disc { center, radius }) => {
                let (v, n) = self.polygon()?;
                // The disc's overlap with us, turned around: the witness becomes a point of the
                // disc, its centre when that is inside us, else its deepest point.
                disc_polygon(*center, *radius, v, n).map(|o| Overlap {
                    normal: -o.normal,
                    depth: o.depth,
                    point: if o.point == *center { o.point } else { o.point + o.normal * o.depth },
                })
            }
            _ => {
                let (va, na) = self.polygon()?;
                let (vb, nb) = other.polygon()?;
                polygon_polygon(va, na, vb, nb)
            }
        }
    }
}

fn points_bounds(points: &[V2]) -> (V2, V2) {
    points.iter().fold((points[0], points[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)))
}

/// Ray against a solid disc: 0 from inside, otherwise the nearer root of `|o + t d - c| = r`.
#[inline]
fn ray_disc(o: V2, d: V2, c: V2, r: f64, max: f64) -> Option<f64> {
    let m = o - c;
    let k = m.norm_squared() - r * r;
    if k <= 0.0 {
        return Some(0.0);
    }
    let b = m.dot(&d);
    let disc = b * b - k;
    if b > 0.0 || disc < 0.0 {
        return None;
    }
    // k / (-b + sqrt) is the smaller root without the cancellation of -b - sqrt for far discs.
    let t = k / (-b + disc.sqrt());
    (t <= max).then_some(t)
}

/// Cyrus-Beck clipping of the ray against the polygon's half-planes.
#[inline]
fn ray_convex(o: V2, d: V2, vertices: &[V2], normals: &[V2], max: f64) -> Option<f64> {
    let (mut t0, mut t1) = (0.0_f64, max);
    for (v, n) in vertices.iter().zip(normals.iter()) {
        let dist = n.dot(&(o - v));
        let denom = n.dot(&d);
        if denom == 0.0 {
            if dist > 0.0 {
                return None;
            }
        } else {
            let t = -dist / denom;
            if denom < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some(t0)
}

/// Ray against a closed segment; a ray running along the wall hits its nearer end.
#[inline]
fn ray_segment(o: V2, d: V2, a: V2, b: V2, max: f64) -> Option<f64> {
    let e = b - a;
    let w = a - o;
    let denom = cross(d, e);
    let t = if denom != 0.0 {
        let t = cross(w, e) / denom;
        let s = cross(w, d) / denom;
        if t < 0.0 || !(0.0..=1.0).contains(&s) {
            return None;
        }
        t
    } else {
        if cross(w, d) != 0.0 {
            return None;
        }
        let (ta, tb) = (w.dot(&d), (b - o).dot(&d));
        if ta.max(tb) < 0.0 {
            return None;
        }
        if ta.min(tb) <= 0.0 {
            0.0
        } else {
            ta.min(tb)
        }
    };
    (t <= max).then_some(t)
}

/// The sign of the exact orientation of `c` about the line from `a` to `b` (> 0: left).
#[inline]
pub(crate) fn orient(a: V2, b: V2, c: V2) -> f64 {
    let k = |p: V2| robust::Coord { x: p.x, y: p.y };
    robust::orient2d(k(a), k(b), k(c))
}

/// Whether `p` lies in the closed polygon with boundary `edges` (ends ordered), exactly: on an
/// edge, or inside by the crossing number of a ray towards `+x`.
fn in_polygon(p: V2, edges: &[[V2; 2]]) -> bool {
    let mut inside = false;
    for &[a, b] in edges {
        let o = orient(a, b, p);
        if o == 0.0 && p.x >= a.x && p.x <= b.x && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y) {
            return true;
        }
        // Half-open in y, so a vertex on the ray's line counts once; p left of the upward edge.
        let (lo, hi, up) = if a.y <= b.y { (a, b, o) } else { (b, a, -o) };
        if lo.y <= p.y && p.y < hi.y && up > 0.0 {
            inside = !inside;
        }
    }
    inside
}

/// Ray against a solid simple polygon: 0 from inside or on it, otherwise its nearest edge.
///
/// Which side of the ray's line a vertex lies on is computed once per vertex (the same `f64`
/// expression for both edges that share it), so a ray cannot slip between two edges through
/// their common vertex; a ray touching the boundary (through a corner, along an edge) hits it,
/// as for every closed piece.
#[inline]
fn ray_polygon(o: V2, d: V2, edges: &[[V2; 2]], (lo, hi): (V2, V2), max: f64) -> Option<f64> {
    let in_bounds = o.x >= lo.x && o.x <= hi.x && o.y >= lo.y && o.y <= hi.y;
    if in_bounds && in_polygon(o, edges) {
        return Some(0.0);
    }
    let mut best: Option<f64> = None;
    for &[a, b] in edges {
        let (pa, pb) = (a - o, b - o);
        let (sa, sb) = (cross(d, pa), cross(d, pb));
        if (sa > 0.0 && sb > 0.0) || (sa < 0.0 && sb < 0.0) {
            continue;
        }
        let (ta, tb) = (pa.dot(&d), pb.dot(&d));
        let t = if sa == sb {
            // Both on the ray's line: the edge runs along the ray; its nearer end.
            if ta.max(tb) < 0.0 {
                continue;
            }
            ta.min(tb).max(0.0)
        } else {
            (sa * tb - sb * ta) / (sa - sb)
        };
        if t >= 0.0 && t <= best.unwrap_or(max) {
            best = Some(t);
        }
    }
    best
}

/// The point of segment `ab` closest to `p`.
fn point_segment(p: V2, a: V2, b: V2) -> V2 {
    let e = b - a;
    let s = ((p - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
    a + e * s
}

fn disc_disc(a: V2, ra: f64, b: V2, rb: f64) -> Option<Overlap> {
    let ab = b - a;
    let dist = ab.norm();
    if dist > ra + rb {
        return None;
    }
    let normal = if dist > 0.0 { ab / dist } else { V2::x() };
    Some(Overlap { normal, depth: ra + rb - dist, point: b - normal * rb })
}

/// A disc (first) against a polygon or segment (second).
fn disc_polygon(c: V2, r: f64, vertices: &[V2], normals: &[V2]) -> Option<Overlap> {
    let n = vertices.len();
    if n >= 3 {
        // Centre inside: push out through the nearest edge.
        let (mut best, mut best_i) = (f64::NEG_INFINITY, 0);
        for (i, (v, nrm)) in vertices.iter().zip(normals.iter()).enumerate() {
            let s = nrm.dot(&(c - v));
            if s > best {
                (best, best_i) = (s, i);
            }
        }
        if best <= 0.0 {
            let normal = -normals[best_i];
            return Some(Overlap { normal, depth: r - best, point: c });
        }
    }
    let edges = if n == 2 { 1 } else { n };
    let q = (0..edges)
        .map(|i| point_segment(c, vertices[i], vertices[(i + 1) % n]))
        .min_by(|p, q| (p - c).norm_squared().total_cmp(&(q - c).norm_squared()))?;
    let dist = (q - c).norm();
    if dist > r {
        return None;
    }
    let normal = if dist > 0.0 {
        (q - c) / dist
    } else {
        // Centre on the boundary: any normal of an edge through it.
        normals
            .iter()
            .zip(vertices.iter())
            .find(|(nrm, v)| nrm.dot(&(c - *v)) == 0.0)
            .map_or(V2::x(), |(nrm, _)| -nrm)
    };
    Some(Overlap { normal, depth: r - dist, point: q })
}

/// Separating-axis test over the edge normals of both polygons (enough in 2-D).
fn polygon_polygon(va: &[V2], na: &[V2], vb: &[V2], nb: &[V2]) -> Option<Overlap> {
    let project = |v: &[V2], axis: V2| {
        v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let s = axis.dot(p);
            (lo.min(s), hi.max(s))
        })
    };
    let mut best: Option<(f64, V2)> = None;
    for &axis in na.iter().chain(nb.iter()) {
        let (a_lo, a_hi) = project(va, axis);
        let (b_lo, b_hi) = project(vb, axis);
        let (fwd, back) = (a_hi - b_lo, b_hi - a_lo);
        if fwd < 0.0 || back < 0.0 {
            return None;
        }
        let (depth, normal) = if fwd <= back { (fwd, axis) } else { (back, -axis) };
        if best.is_none_or(|(d, _)| depth < d) {
            best = Some((depth, normal));
        }
    }
    let (depth, normal) = best?;
    // The vertex of the second polygon deepest in the first.
    let point = *vb.iter().min_by(|p, q| normal.dot(p).total_cmp(&normal.dot(q)))?;
    Some(Overlap { normal, depth, point })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(c: V2, h: f64) -> Primitive {
        Primitive::convex(vec![
            c + V2::new(-h, -h),
            c + V2::new(h, -h),
            c + V2::new(h, h),
            c + V2::new(-h, h),
        ])
    }

    #[test]
    fn world_primitive_ray_casts() {
        let x = V2::x();
        let sq = square(V2::new(3.0, 0.0), 1.0);
        assert_eq!(sq.cast_ray(V2::zeros(), x, 10.0), Some(2.0));
        assert_eq!(sq.cast_ray(V2::new(3.0, 0.5), x, 10.0), Some(0.0));
        assert_eq!(sq.cast_ray(V2::new(0.0, 1.0), x, 10.0), Some(2.0), "along an edge hits");
        assert_eq!(sq.cast_ray(V2::new(0.0, 1.0 + 1e-12), x, 10.0), None);
        assert_eq!(sq.cast_ray(V2::zeros(), x, 1.5), None);
        assert_eq!(sq.cast_ray(V2::zeros(), -x, 10.0), None);
        let d = Primitive::Disc { center: V2::new(5.0, 1.0), radius: 1.0 };
        assert_eq!(d.cast_ray(V2::zeros(), x, 10.0), Some(5.0), "tangent hits");
        assert_eq!(d.cast_ray(V2::new(0.0, 1.0), x, 10.0), Some(4.0));
        assert_eq!(d.cast_ray(V2::new(5.0, 1.5), x, 10.0), Some(0.0));
        let s = Primitive::segment(V2::new(2.0, -1.0), V2::new(2.0, 1.0));
        assert_eq!(s.cast_ray(V2::zeros(), x, 10.0), Some(2.0));
        assert_eq!(s.cast_ray(V2::new(4.0, 0.0), -x, 10.0), Some(2.0));
        assert_eq!(s.cast_ray(V2::new(2.0, -3.0), V2::y(), 10.0), Some(2.0), "along the wall: its end");
        assert_eq!(s.cast_ray(V2::new(2.0, 0.0), V2::y(), 10.0), Some(0.0));
        assert_eq!(s.cast_ray(V2::new(0.0, 1.5), x, 10.0), None);
    }

    #[test]
    fn world_primitive_overlaps() {
        let a = square(V2::zeros(), 1.0);
        let b = square(V2::new(2.5, 0.0), 1.0);
        assert!(a.overlap(&b).is_none());
        let b = square(V2::new(1.5, 0.2), 1.0);
        let o = a.overlap(&b).unwrap();
        assert!((o.depth - 0.5).abs() < 1e-15 && o.normal == V2::x(), "{o:?}");
        let disc = Primitive::Disc { center: V2::new(2.0, 0.0), radius: 1.0 };
        let o = a.overlap(&disc).unwrap();
        assert_eq!((o.depth, o.normal, o.point), (0.0, V2::x(), V2::new(1.0, 0.0)));
        let o = disc.overlap(&a).unwrap();
        assert_eq!((o.depth, o.normal, o.point), (0.0, -V2::x(), V2::new(1.0, 0.0)));
        let wall = Primitive::segment(V2::new(0.5, -3.0), V2::new(0.5, 3.0));
        assert!((a.overlap(&wall).unwrap().depth - 0.5).abs() < 1e-15);
        let far_wall = Primitive::segment(V2::new(0.5, 1.5), V2::new(0.5, 3.0));
        assert!(a.overlap(&far_wall).is_none());
        assert!(disc.overlap(&far_wall).is_none());
        assert!(Primitive::Disc { center: V2::new(0.4, 1.45), radius: 0.25 }.overlap(&far_wall).is_some());
    }
}
