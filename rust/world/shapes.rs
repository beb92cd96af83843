//! Static obstacles and robot bodies as the user describes them, their validation, and their
//! compilation into [`Primitive`]s (exact `f64` geometry) and into parry2d shapes.
//!
//! What a ray sees: boxes, discs, convex and concave polygons are *solid* (a ray starting inside
//! reads 0; a concave polygon's notch is free space and its outline is what a ray from outside or
//! from inside the notch hits: rays meet its boundary edges, contacts its triangles); polylines are zero-thickness walls, hit
//! from either side, a closed polyline being a hollow ring, not a solid.

use parry2d::shape::SharedShape;

use super::math::{cross, rotate, PPose, PVec, V2};
use super::primitive::{orient, Primitive};
use crate::error::{finite, positive, CoreError, CoreResult};

/// A static obstacle in world coordinates (metres, radians).
#[derive(Debug, Clone, PartialEq)]
pub enum Obstacle {
    /// A solid rectangle rotated by `angle` about its centre.
    Box {
        /// Centre.
        center: [f64; 2],
        /// Half widths along its own x and y axes (> 0).
        half_extents: [f64; 2],
        /// Rotation (radians, counter-clockwise).
        angle: f64,
    },
    /// A solid disc.
    Disc {
        /// Centre.
        center: [f64; 2],
        /// Radius (> 0).
        radius: f64,
    },
    /// A solid convex polygon, either winding.
    ConvexPolygon {
        /// At least 3 distinct vertices in order.
        points: Vec<[f64; 2]>,
    },
    /// A solid simple polygon, possibly concave, either winding; triangulated internally.
    Polygon {
        /// At least 3 vertices in order, edges not crossing.
        points: Vec<[f64; 2]>,
    },
    /// Zero-thickness walls through `points`, closed back to the first point if `closed`.
    Polyline {
        /// At least 2 points, consecutive ones distinct.
        points: Vec<[f64; 2]>,
        /// Whether a last wall joins the last point to the first.
        closed: bool,
    },
}

/// A robot's footprint, centred on its pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Body {
    /// A rectangle aligned with the robot's heading.
    Box {
        /// Half length (along the heading) and half width (> 0).
        half_extents: [f64; 2],
    },
    /// A disc.
    Disc {
        /// Radius (> 0).
        radius: f64,
    },
}

impl Default for Body {
    /// Stage's "erratic" robot: 0.15 m x 0.15 m.
    fn default() -> Self {
        Body::ERRATIC
    }
}

impl Body {
    /// Stage's "erratic" robot footprint, 0.15 m x 0.15 m.
    pub const ERRATIC: Body = Body::Box { half_extents: [0.075, 0.075] };

    /// Checks sizes, naming `field` (e.g. `world.robots[2]`).
    pub fn validate(&self, field: &str) -> CoreResult<()> {
        match self {
            Body::Box { half_extents: [hx, hy] } => {
                positive(&format!("{field}.half_extents"), *hx)?;
                positive(&format!("{field}.half_extents"), *hy)?;
            }
            Body::Disc { radius } => {
                positive(&format!("{field}.radius"), *radius)?;
            }
        }
        Ok(())
    }

    /// The footprint at `pose = [x, y, theta]`; the caller has checked the pose is finite.
    pub fn at(&self, pose: [f64; 3]) -> Primitive {
        let c = V2::new(pose[0], pose[1]);
        match self {
            Body::Box { half_extents } => rotated_box(c, *half_extents, pose[2]),
            Body::Disc { radius } => Primitive::Disc { center: c, radius: *radius },
        }
    }
}

/// How an obstacle takes part in the world (Stage's `obstacle_return` and `ranger_return`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObstacleFlags {
    /// Robots touch it: contacts, stalls, collisions, the start check and `point_is_free`
    /// (Stage's `obstacle_return 1`).
    pub contact: bool,
    /// Rays see it: laser scans and `cast_ray` (Stage's `ranger_return >= 0`).
    pub visible: bool,
}

impl Default for ObstacleFlags {
    fn default() -> Self {
        ObstacleFlags { contact: true, visible: true }
    }
}

impl Obstacle {
    /// An axis-aligned box from its corners `(x0, y0)` and `(x1, y1)`, `x0 < x1`, `y0 < y1`.
    pub fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Obstacle {
        Obstacle::Box {
            center: [0.5 * (x0 + x1), 0.5 * (y0 + y1)],
            half_extents: [0.5 * (x1 - x0), 0.5 * (y1 - y0)],
            angle: 0.0,
        }
    }

    /// Checks the obstacle, naming fields under `field` (e.g. `world.obstacles[3]`).
    pub fn validate(&self, field: &str) -> CoreResult<()> {
        self.primitives(field).map(|_| ())
    }

    /// Validates and compiles the obstacle into convex pieces and walls.
    pub fn primitives(&self, field: &str) -> CoreResult<Vec<Primitive>> {
        Ok(match self {
            Obstacle::Box { center, half_extents, angle } => {
                let c = point(&format!("{field}.center"), *center)?;
                positive(&format!("{field}.half_extents"), half_extents[0])?;
                positive(&format!("{field}.half_extents"), half_extents[1])?;
                finite(&format!("{field}.angle"), *angle)?;
                vec![rotated_box(c, *half_extents, *angle)]
            }
            Obstacle::Disc { center, radius } => {
                let center = point(&format!("{field}.center"), *center)?;
                vec![Primitive::Disc { center, radius: positive(&format!("{field}.radius"), *radius)? }]
            }
            Obstacle::ConvexPolygon { points } => {
                let field = format!("{field}.points");
                let ring = simple_ring(&field, points)?;
                let n = ring.len();
                if (0..n)
                    .any(|i| cross(ring[(i + 1) % n] - ring[i], ring[(i + 2) % n] - ring[(i + 1) % n]) < 0.0)
                {
                    return Err(CoreError::invalid(field, "polygon is not convex; use a polygon obstacle"));
                }
                vec![Primitive::convex(ring)]
            }
            Obstacle::Polygon { points } => {
                let field = format!("{field}.points");
                let ring = simple_ring(&field, points)?;
                let pieces = triangulate(&ring)
                    .ok_or_else(|| CoreError::invalid(&field, "polygon could not be triangulated"))?
                    .into_iter()
                    .map(|t| Primitive::convex(t.to_vec()))
                    .collect();
                vec![Primitive::polygon_of(&ring, pieces)]
            }
            Obstacle::Polyline { points, closed } => {
                let field = format!("{field}.points");
                let pts = polyline_points(&field, points, *closed)?;
                let walls = if *closed { pts.len() } else { pts.len() - 1 };
                (0..walls).map(|i| Primitive::segment(pts[i], pts[(i + 1) % pts.len()])).collect()
            }
        })
    }

    /// The obstacle as a parry2d shape and pose (in parry's `f32`), e.g. for parry queries
    /// the world does not offer; concave polygons become compounds of triangles.
    pub fn to_parry(&self, field: &str) -> CoreResult<(PPose, SharedShape)> {
        let prims = self.primitives(field)?;
        let pv = |p: V2, o: V2| PVec::new((p.x - o.x) as f32, (p.y - o.y) as f32);
        let convex = |v: &[V2], o: V2| {
            SharedShape::convex_polyline(v.iter().map(|&p| pv(p, o)).collect())
                .ok_or_else(|| CoreError::invalid(format!("{field}.points"), "degenerate for parry2d"))
        };
        Ok(match self {
            Obstacle::Box { center, half_extents, angle } => (
                PPose::new(PVec::new(center[0] as f32, center[1] as f32), *angle as f32),
                SharedShape::cuboid(half_extents[0] as f32, half_extents[1] as f32),
            ),
            Obstacle::Disc { center, radius } => {
                (PPose::translation(center[0] as f32, center[1] as f32), SharedShape::ball(*radius as f32))
            }
            Obstacle::ConvexPolygon { points }
            | Obstacle::Polygon { points }
            | Obstacle::Polyline { points, .. } => {
                // Local coordinates about the first point keep f32 precision near the shape.
                let o = V2::new(points[0][0], points[0][1]);
                let pose = PPose::translation(o.x as f32, o.y as f32);
                let shape = match self {
                    Obstacle::Polyline { closed, .. } => {
                        let v: Vec<PVec> = points.iter().map(|p| pv(V2::new(p[0], p[1]), o)).collect();
                        let n = v.len() as u32;
                        let walls = if *closed { n } else { n - 1 };
                        SharedShape::polyline(v, Some((0..walls).map(|i| [i, (i + 1) % n]).collect()))
                    }
                    _ => {
                        let pieces = match &prims[..] {
                            [Primitive::Polygon { pieces, .. }] => &pieces[..],
                            other => other,
                        };
                        let parts = pieces
                            .iter()
                            .map(|p| match p {
                                Primitive::Convex { vertices, .. } => convex(vertices, o),
                                _ => unreachable!("polygons compile to convex pieces"),
                            })
                            .collect::<CoreResult<Vec<_>>>()?;
                        if parts.len() == 1 {
                            parts.into_iter().next().expect("one part")
                        } else {
                            SharedShape::compound(parts.into_iter().map(|s| (PPose::identity(), s)).collect())
                        }
                    }
                };
                (pose, shape)
            }
        })
    }
}

fn point(field: &str, p: [f64; 2]) -> CoreResult<V2> {
    finite(field, p[0])?;
    finite(field, p[1])?;
    Ok(V2::new(p[0], p[1]))
}

fn rotated_box(c: V2, [hx, hy]: [f64; 2], angle: f64) -> Primitive {
    let (s, co) = angle.sin_cos();
    let corner = |x: f64, y: f64| c + rotate(V2::new(x, y), co, s);
    Primitive::convex(vec![corner(-hx, -hy), corner(hx, -hy), corner(hx, hy), corner(-hx, hy)])
}

/// Finite points with consecutive ones distinct (around the ring too, if `closed`).
fn polyline_points(field: &str, points: &[[f64; 2]], closed: bool) -> CoreResult<Vec<V2>> {
    let min = if closed { 3 } else { 2 };
    if points.len() < min {
        return Err(CoreError::invalid(field, format!("needs at least {min} points, got {}", points.len())));
    }
    let pts = points
        .iter()
        .enumerate()
        .map(|(i, &p)| point(&format!("{field}[{i}]"), p))
        .collect::<CoreResult<Vec<_>>>()?;
    let n = pts.len();
    let pairs = if closed { n } else { n - 1 };
    if let Some(i) = (0..pairs).find(|&i| pts[i] == pts[(i + 1) % n]) {
        return Err(CoreError::invalid(format!("{field}[{}]", (i + 1) % n), "repeats the previous point"));
    }
    Ok(pts)
}

/// A simple polygon's vertices, counter-clockwise: at least 3, non-zero area, no edge crossing
/// or touching a non-adjacent edge, no edge folding back on the previous one (O(n^2) check).
fn simple_ring(field: &str, points: &[[f64; 2]]) -> CoreResult<Vec<V2>> {
    let mut pts = polyline_points(field, points, true)?;
    let n = pts.len();
    let area2: f64 = (0..n).map(|i| cross(pts[i], pts[(i + 1) % n])).sum();
    if area2 == 0.0 || !area2.is_finite() {
        return Err(CoreError::invalid(field, "polygon has zero area"));
    }
    let edge = |i: usize| (pts[i], pts[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = edge(i);
        let c = pts[(i + 2) % n];
        if cross(b - a, c - b) == 0.0 && (b - a).dot(&(c - b)) < 0.0 {
            return Err(CoreError::invalid(field, format!("edge {} folds back on edge {i}", (i + 1) % n)));
        }
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue;
            }
            let (c, d) = edge(j);
            if segments_touch(a, b, c, d) {
                return Err(CoreError::invalid(field, format!("edges {i} and {j} intersect")));
            }
        }
    }
    if area2 < 0.0 {
        pts.reverse();
    }
    Ok(pts)
}

/// Whether closed segments `ab` and `cd` share a point.
fn segments_touch(a: V2, b: V2, c: V2, d: V2) -> bool {
    let o = |p: V2, q: V2, r: V2| cross(q - p, r - p).partial_cmp(&0.0).map_or(0, |s| s as i8);
    let on = |p: V2, q: V2, r: V2| {
        // r collinear with pq: inside its bounding box?
        r.x >= p.x.min(q.x) && r.x <= p.x.max(q.x) && r.y >= p.y.min(q.y) && r.y <= p.y.max(q.y)
    };
    let (o1, o2, o3, o4) = (o(a, b, c), o(a, b, d), o(c, d, a), o(c, d, b));
    (o1 * o2 < 0 && o3 * o4 < 0)
        || (o1 == 0 && on(a, b, c))
        || (o2 == 0 && on(a, b, d))
        || (o3 == 0 && on(c, d, a))
        || (o4 == 0 && on(c, d, b))
}

/// Ear-clipping triangulation of a simple counter-clockwise polygon (O(n^3) worst case: user
/// polygons are small). Collinear vertices are dropped without a triangle.
fn triangulate(ring: &[V2]) -> Option<Vec<[V2; 3]>> {
    let mut idx: Vec<usize> = (0..ring.len()).collect();
    let mut tris = Vec::with_capacity(ring.len() - 2);
    while idx.len() > 3 {
        let m = idx.len();
        let ear = (0..m).find_map(|i| {
            let (p, c, q) = (ring[idx[(i + m - 1) % m]], ring[idx[i]], ring[idx[(i + 1) % m]]);
            // Exact orientations: a vertex is dropped only when exactly collinear, and the
            // ear tests cannot be flipped by rounding.
            let turn = orient(p, c, q);
            if turn == 0.0 {
                return Some((i, None));
            }
            let inside =
                |r: &V2| orient(p, c, *r) >= 0.0 && orient(c, q, *r) >= 0.0 && orient(q, p, *r) >= 0.0;
            let blocked = idx.iter().map(|&k| &ring[k]).any(|r| *r != p && *r != c && *r != q && inside(r));
            (turn > 0.0 && !blocked).then_some((i, Some([p, c, q])))
        })?;
        tris.extend(ear.1);
        idx.remove(ear.0);
    }
    let (p, c, q) = (ring[idx[0]], ring[idx[1]], ring[idx[2]]);
    if orient(p, c, q) > 0.0 {
        tris.push([p, c, q]);
    }
    Some(tris)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(e: CoreError) -> String {
        match e {
            CoreError::Invalid { field, .. } => field,
            other => panic!("not an Invalid error: {other:?}"),
        }
    }

    #[test]
    fn world_obstacle_validation_names_fields() {
        let f = "world.obstacles[3]";
        let bad = [
            (Obstacle::Disc { center: [0.0, 0.0], radius: 0.0 }, "world.obstacles[3].radius"),
            (Obstacle::Disc { center: [f64::NAN, 0.0], radius: 1.0 }, "world.obstacles[3].center"),
            (
                Obstacle::Box { center: [0.0, 0.0], half_extents: [1.0, -1.0], angle: 0.0 },
                "world.obstacles[3].half_extents",
            ),
            (
                Obstacle::Box { center: [0.0, 0.0], half_extents: [1.0, 1.0], angle: f64::INFINITY },
                "world.obstacles[3].angle",
            ),
            (Obstacle::ConvexPolygon { points: vec![[0.0, 0.0], [1.0, 0.0]] }, "world.obstacles[3].points"),
            (
                Obstacle::ConvexPolygon { points: vec![[0.0, 0.0], [2.0, 0.0], [1.0, 0.5], [1.0, 2.0]] },
                "world.obstacles[3].points",
            ),
            (
                Obstacle::Polygon { points: vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]] },
                "world.obstacles[3].points",
            ),
            (
                Obstacle::Polygon { points: vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]] },
                "world.obstacles[3].points",
            ),
            (
                Obstacle::Polygon { points: vec![[0.0, 0.0], [1.0, 0.0], [1.0, f64::NAN]] },
                "world.obstacles[3].points[2]",
            ),
            (Obstacle::Polyline { points: vec![[0.0, 0.0]], closed: false }, "world.obstacles[3].points"),
            (
                Obstacle::Polyline { points: vec![[0.0, 0.0], [0.0, 0.0]], closed: false },
                "world.obstacles[3].points[1]",
            ),
        ];
        for (o, want) in bad {
            assert_eq!(field_of(o.validate(f).unwrap_err()), want, "{o:?}");
        }
        let body = Body::Disc { radius: -1.0 };
        assert_eq!(field_of(body.validate("world.robots[1]").unwrap_err()), "world.robots[1].radius");
        let body = Body::Box { half_extents: [0.1, f64::NAN] };
        assert_eq!(field_of(body.validate("world.robots[1]").unwrap_err()), "world.robots[1].half_extents");
        assert!(Body::ERRATIC.validate("x").is_ok());
    }

    #[test]
    fn world_polygon_triangulation_covers_the_polygon() {
        // A U, clockwise, with a collinear vertex on its base.
        let u = vec![
            [0.0, 0.0],
            [0.0, 3.0],
            [1.0, 3.0],
            [1.0, 1.0],
            [2.0, 1.0],
            [2.0, 3.0],
            [3.0, 3.0],
            [3.0, 0.0],
            [1.5, 0.0],
        ];
        let prims = Obstacle::Polygon { points: u }.primitives("p").unwrap();
        let [Primitive::Polygon { pieces, .. }] = &prims[..] else { panic!("{prims:?}") };
        let area: f64 = pieces
            .iter()
            .map(|p| match p {
                Primitive::Convex { vertices: v, .. } => 0.5 * cross(v[1] - v[0], v[2] - v[0]),
                _ => panic!(),
            })
            .sum();
        assert!((area - 7.0).abs() < 1e-12, "{area}");
        for shape in [&prims[..], pieces] {
            let inside = |x: f64, y: f64| shape.iter().any(|p| p.contains_point(V2::new(x, y)));
            assert!(inside(0.5, 2.5) && inside(2.5, 2.5) && inside(1.5, 0.5) && inside(1.0, 2.0));
            assert!(!inside(1.5, 2.0) && !inside(3.5, 1.0) && !inside(1.5, 1.0 + 1e-15));
        }
    }

    #[test]
    fn world_polygon_rays_see_no_phantom_wall() {
        // Issue 11: (0, 0), (0.9, 0.3), (2.1, 0.7) are collinear in decimal, not in binary.
        let pentagon = [[0.0, 0.0], [3.0, 0.0], [2.1, 0.7], [0.9, 0.3], [0.0, 1.0]];
        for r in 0..5 {
            for rev in [false, true] {
                let mut pts = pentagon.to_vec();
                pts.rotate_left(r);
                if rev {
                    pts.reverse();
                }
                let prims = Obstacle::Polygon { points: pts }.primitives("p").unwrap();
                assert_eq!(prims.len(), 1);
                let o = V2::new(-1.0, 3.0);
                let d = (V2::new(-2.8, -0.9333) - o).normalize();
                assert_eq!(prims[0].cast_ray(o, d, 30.0), None, "{r} {rev}");
                let t = prims[0].cast_ray(V2::new(-3.0, -1.0), V2::new(3.0, 1.0).normalize(), 30.0);
                assert!((t.unwrap() - 10f64.sqrt()).abs() < 1e-12, "{r} {rev}: {t:?}");
                // Along the bottom edge from outside: its near end; inside and on it: 0.
                assert_eq!(prims[0].cast_ray(V2::new(-2.0, 0.0), V2::x(), 30.0), Some(2.0));
                assert_eq!(prims[0].cast_ray(V2::new(1.5, 0.0), V2::y(), 30.0), Some(0.0));
                assert!(prims[0].contains_point(V2::new(2.0, 0.5)));
                assert!(!prims[0].contains_point(V2::new(1.0, 0.5)), "the notch is free");
            }
        }
    }

    #[test]
    fn world_parry_shapes_agree_with_primitives() {
        use parry2d::query::Ray;
        let obstacles = [
            Obstacle::Box { center: [3.0, 1.0], half_extents: [0.5, 1.5], angle: 0.3 },
            Obstacle::Disc { center: [-2.0, 2.0], radius: 0.7 },
            Obstacle::ConvexPolygon { points: vec![[1.0, -3.0], [3.0, -3.0], [2.0, -1.5]] },
            Obstacle::Polygon {
                points: vec![[-3.0, -3.0], [-1.0, -3.0], [-1.0, -1.0], [-2.0, -2.0], [-3.0, -1.0]],
            },
            Obstacle::Polyline { points: vec![[-4.0, 4.0], [4.0, 4.5], [4.5, -4.0]], closed: false },
        ];
        for (k, o) in obstacles.iter().enumerate() {
            let prims = o.primitives("o").unwrap();
            let (pose, shape) = o.to_parry("o").unwrap();
            for i in 0..360 {
                // Off the diagonals, which run exactly through vertices and along an edge here.
                let a = (i as f64 + 0.37) * std::f64::consts::TAU / 360.0;
                let d = V2::new(a.cos(), a.sin());
                let mine = prims.iter().filter_map(|p| p.cast_ray(V2::zeros(), d, 20.0)).reduce(f64::min);
                let ray = Ray::new(PVec::ZERO, PVec::new(d.x as f32, d.y as f32));
                let theirs = shape.cast_ray(&pose, &ray, 20.0, true);
                match (mine, theirs) {
                    (Some(m), Some(t)) => assert!((m - t as f64).abs() < 1e-4, "{k} {i}: {m} {t}"),
                    (None, None) => {}
                    // parry and we may disagree only on rays grazing a corner
                    (m, t) => panic!("obstacle {k} beam {i}: {m:?} vs {t:?}"),
                }
            }
        }
    }
}
