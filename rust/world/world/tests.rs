//! Tests of the world: rays against analytic boxes and discs, scans against brute force,
//! noise, obstacle flags, collisions, validation, and the scan's throughput.

use super::scan::PARALLEL_MIN_CASTS;
use super::*;
use crate::error::{CoreError, CoreResult};
use crate::pool::Pool;
use crate::world::laser::LaserSpec;
use crate::world::math::{rotate, unit};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Independent truth: slab test in the box frame.
fn slab(o: [f64; 2], d: [f64; 2], c: [f64; 2], h: [f64; 2], angle: f64) -> Option<f64> {
    let (s, co) = angle.sin_cos();
    let (rx, ry) = (o[0] - c[0], o[1] - c[1]);
    let o = [co * rx + s * ry, -s * rx + co * ry];
    let d = [co * d[0] + s * d[1], -s * d[0] + co * d[1]];
    let (mut t0, mut t1) = (0.0_f64, f64::INFINITY);
    for k in 0..2 {
        if d[k] == 0.0 {
            if o[k].abs() > h[k] {
                return None;
            }
        } else {
            let (a, b) = ((-h[k] - o[k]) / d[k], (h[k] - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    (t0 <= t1).then_some(t0)
}

/// Independent truth: the quadratic |o + t d - c|^2 = r^2.
fn quadratic(o: [f64; 2], d: [f64; 2], c: [f64; 2], r: f64) -> Option<f64> {
    let m = [o[0] - c[0], o[1] - c[1]];
    let cc = m[0] * m[0] + m[1] * m[1] - r * r;
    if cc <= 0.0 {
        return Some(0.0);
    }
    let b = 2.0 * (m[0] * d[0] + m[1] * d[1]);
    let disc = b * b - 4.0 * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / 2.0;
    (t >= 0.0).then_some(t)
}

fn field_of<T: std::fmt::Debug>(r: CoreResult<T>) -> String {
    match r {
        Err(CoreError::Invalid { field, .. }) => field,
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

const BOXES: [([f64; 2], [f64; 2], f64); 3] =
    [([4.0, 1.0], [0.5, 1.25], 0.0), ([-3.0, 2.5], [1.0, 0.3], 0.7), ([0.5, -4.0], [2.0, 0.5], -1.2)];
const DISCS: [([f64; 2], f64); 2] = [([-2.0, -2.0], 0.8), ([1.0, 4.0], 1.5)];

fn analytic_world() -> World {
    let mut obs: Vec<Obstacle> = BOXES
        .iter()
        .map(|&(center, half_extents, angle)| Obstacle::Box { center, half_extents, angle })
        .collect();
    obs.extend(DISCS.iter().map(|&(center, radius)| Obstacle::Disc { center, radius }));
    World::new(obs, vec![], &[]).unwrap()
}

fn analytic_truth(o: [f64; 2], d: [f64; 2], max: f64) -> Option<(f64, Hit)> {
    let boxes = BOXES
        .iter()
        .enumerate()
        .filter_map(|(i, &(c, h, a))| slab(o, d, c, h, a).map(|t| (t, Hit::Obstacle(i))));
    let discs = DISCS
        .iter()
        .enumerate()
        .filter_map(|(i, &(c, r))| quadratic(o, d, c, r).map(|t| (t, Hit::Obstacle(3 + i))));
    boxes.chain(discs).filter(|&(t, _)| t <= max).min_by(|a, b| a.0.total_cmp(&b.0))
}

#[test]
fn world_rays_match_analytic_boxes_and_discs() {
    let world = analytic_world();
    let mut seed = 42;
    let (mut hits, mut misses) = (0, 0);
    for _ in 0..200 {
        let o = [lcg(&mut seed) * 12.0 - 6.0, lcg(&mut seed) * 12.0 - 6.0];
        for k in 0..90 {
            let a = k as f64 * TAU / 90.0 + 0.001;
            let d = [a.cos(), a.sin()];
            let got = world.cast(V2::new(o[0], o[1]), V2::new(d[0], d[1]), 30.0, None);
            let want = analytic_truth(o, d, 30.0);
            match (got, want) {
                (Some((t, h)), Some((tw, hw))) => {
                    assert!((t - tw).abs() < 1e-9, "{o:?} {a}: {t} vs {tw}");
                    if t > 0.0 {
                        assert_eq!(h, hw);
                    }
                    hits += 1;
                }
                (None, None) => misses += 1,
                other => panic!("{o:?} {a}: {other:?}"),
            }
        }
    }
    assert!(hits > 1000 && misses > 1000, "{hits} {misses}");
    // Exact cases, including the conventions at the boundary.
    let c = |o: [f64; 2], d: [f64; 2]| world.cast_ray(o, d, 30.0, None);
    assert_eq!(c([0.0, 1.0], [1.0, 0.0]), Some((3.5, Hit::Obstacle(0))));
    // Along the top edge of box 0 (y = 2.25): touching is a hit, at the edge's start.
    assert_eq!(c([0.0, 2.25], [1.0, 0.0]), Some((3.5, Hit::Obstacle(0))));
    assert_eq!(c([0.0, 2.25 + 1e-9], [1.0, 0.0]), None);
    // Tangent to disc 4 (centre (1, 4), r 1.5) at its bottom... from the left, y = 5.5: top.
    assert_eq!(c([-5.0, 5.5], [1.0, 0.0]), Some((6.0, Hit::Obstacle(4))));
    assert_eq!(c([-5.0, 5.5 + 1e-9], [1.0, 0.0]), None);
    // Starting inside a solid: 0.
    assert_eq!(c([4.0, 1.0], [0.0, 1.0]), Some((0.0, Hit::Obstacle(0))));
    // Beyond max range: nothing; exactly at it: a hit.
    assert_eq!(world.cast_ray([0.0, 1.0], [1.0, 0.0], 3.4, None), None);
    assert_eq!(world.cast_ray([0.0, 1.0], [1.0, 0.0], 3.5, None), Some((3.5, Hit::Obstacle(0))));
    assert_eq!(c([0.0, 1.0], [0.0, 0.0]), None);
    // A scan in free space reads range_max where nothing is hit.
    let w =
        World::new(analytic_world().obstacles().to_vec(), vec![Body::ERRATIC], &[[0.0, 1.0, 0.0]]).unwrap();
    let spec = LaserSpec { samples: 5, fov: PI, range_max: 30.0, ..LaserSpec::default() };
    let mut r = [0.0_f32; 5];
    w.scan(0, &spec, &mut r).unwrap();
    for (k, &got) in r.iter().enumerate() {
        let a = spec.beam_angle(k);
        let want = analytic_truth([0.0, 1.0], [a.cos(), a.sin()], 30.0).map_or(30.0, |h| h.0);
        assert_eq!(got, want as f32, "beam {k}");
    }
    assert_eq!(r[2], 3.5);
}

#[test]
fn world_own_body_is_invisible_other_robots_are_seen() {
    let bodies = vec![Body::ERRATIC, Body::Disc { radius: 0.5 }];
    let mut w = World::new(vec![], bodies, &[[0.0, 0.0, 0.0], [3.0, 0.0, 0.3]]).unwrap();
    let spec = LaserSpec { samples: 3, fov: PI, range_max: 10.0, ..LaserSpec::default() };
    let mut r = [0.0_f32; 3];
    w.scan(0, &spec, &mut r).unwrap();
    assert_eq!(r, [10.0, 2.5, 10.0]);
    // Robot 1 looks back (beam at +pi/2 after turning by pi/2): sees robot 0's front face.
    w.set_robot_poses(&[[0.0, 0.0, 0.0], [3.0, 0.0, FRAC_PI_2]]).unwrap();
    w.scan(1, &spec, &mut r).unwrap();
    assert_eq!(r[0], 10.0);
    assert!((r[2] as f64 - 2.925).abs() < 1e-6, "{r:?}");
    let (t, hit) = w.cast_ray([3.0, 0.0], [-1.0, 0.0], 10.0, Some(1)).unwrap();
    assert!((t - 2.925).abs() < 1e-12 && hit == Hit::Robot(0));
    assert_eq!(w.cast_ray([3.0, 0.0], [-1.0, 0.0], 10.0, None), Some((0.0, Hit::Robot(1))));
    // A laser mounted ahead of robot 0: readings from the mount, not the centre.
    let front = LaserSpec { mount: [0.05, 0.0, 0.0], ..spec };
    w.scan(0, &front, &mut r).unwrap();
    assert!((r[1] as f64 - 2.45).abs() < 1e-6, "{r:?}");
}

#[test]
fn world_range_min_clamps_and_inside_reads_range_min() {
    let w =
        World::new(vec![Obstacle::rect(0.1, -1.0, 0.2, 1.0)], vec![Body::Disc { radius: 0.05 }], &[[0.0; 3]])
            .unwrap();
    let spec = LaserSpec { samples: 1, range_min: 0.2, range_max: 5.0, ..LaserSpec::default() };
    let mut r = [0.0_f32];
    w.scan(0, &spec, &mut r).unwrap();
    assert_eq!(r[0], 0.2, "hit at 0.1 < range_min reads range_min");
    let w2 = World::new(w.obstacles().to_vec(), vec![Body::ERRATIC], &[[0.15, 0.0, 0.0]]).unwrap();
    w2.scan(0, &spec, &mut r).unwrap();
    assert_eq!(r[0], 0.2, "inside an obstacle reads range_min");
}

#[test]
fn world_concave_notch_and_walls() {
    // A U opening upward: outer 0..3 x 0..3, notch 1..2 x 1..3.
    let u =
        vec![[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [2.0, 3.0], [2.0, 1.0], [1.0, 1.0], [1.0, 3.0], [0.0, 3.0]];
    let wall = vec![[5.0, -1.0], [5.0, 4.0]];
    let w = World::new(
        vec![Obstacle::Polygon { points: u }, Obstacle::Polyline { points: wall, closed: false }],
        vec![],
        &[],
    )
    .unwrap();
    let c = |o: [f64; 2], d: [f64; 2]| w.cast_ray(o, d, 30.0, None);
    // From inside the notch: side walls, bottom, and out through the opening.
    assert_eq!(c([1.25, 2.0], [1.0, 0.0]), Some((0.75, Hit::Obstacle(0))));
    assert_eq!(c([1.25, 2.0], [-1.0, 0.0]), Some((0.25, Hit::Obstacle(0))));
    assert_eq!(c([1.5, 2.0], [0.0, -1.0]), Some((1.0, Hit::Obstacle(0))));
    assert_eq!(c([1.5, 2.0], [0.0, 1.0]), None);
    let d = [1.0 / 2f64.sqrt(), -1.0 / 2f64.sqrt()];
    let (t, _) = c([1.0, 2.0], [d[0], d[1]]).unwrap();
    assert_eq!(t, 0.0, "on the notch wall: touching");
    let (t, _) = c([1.25, 2.0], d).unwrap();
    assert!((t - 0.75 * 2f64.sqrt()).abs() < 1e-12, "{t}");
    // From outside, the outline; from inside the solid, 0.
    assert_eq!(c([-1.0, 2.0], [1.0, 0.0]), Some((1.0, Hit::Obstacle(0))));
    assert_eq!(c([0.5, 2.0], [1.0, 0.0]), Some((0.0, Hit::Obstacle(0))));
    // The wall at x = 5 from both sides, and its end when running along it.
    assert_eq!(c([3.5, 2.0], [1.0, 0.0]), Some((1.5, Hit::Obstacle(1))));
    assert_eq!(c([7.0, 2.0], [-1.0, 0.0]), Some((2.0, Hit::Obstacle(1))));
    assert_eq!(c([5.0, 6.0], [0.0, -1.0]), Some((2.0, Hit::Obstacle(1))));
    assert_eq!(c([7.0, 4.5], [-1.0, 0.0]), None);
    assert!(w.point_is_free(1.5, 2.0) && !w.point_is_free(0.5, 0.5) && !w.point_is_free(5.0, 0.0));
    assert!(w.point_is_free(4.9, 0.0) && !w.point_is_free(f64::NAN, 0.0));
}

fn room(n_robots: usize) -> (World, Vec<[f64; 3]>) {
    let mut obs = vec![
        Obstacle::Polyline {
            points: vec![[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]],
            closed: true,
        },
        Obstacle::Box { center: [3.0, 3.0], half_extents: [1.0, 0.5], angle: 0.4 },
        Obstacle::Box { center: [-4.0, 5.0], half_extents: [0.8, 0.8], angle: 0.0 },
        Obstacle::Box { center: [-5.0, -4.0], half_extents: [1.5, 0.4], angle: -0.8 },
        Obstacle::Box { center: [6.0, -2.5], half_extents: [0.6, 1.2], angle: 1.0 },
    ];
    obs.push(Obstacle::Box { center: [0.0, -1.0], half_extents: [0.5, 0.5], angle: 0.0 });
    let poses: Vec<[f64; 3]> = (0..n_robots)
        .map(|i| {
            let a = i as f64 * TAU / n_robots as f64;
            [7.5 * a.cos(), 7.5 * a.sin(), a + FRAC_PI_2]
        })
        .collect();
    (World::new(obs, vec![Body::ERRATIC; n_robots], &poses).unwrap(), poses)
}

#[test]
fn world_noise_is_seeded_gaussian_and_thread_independent() {
    let (mut w, poses) = room(8);
    let spec = LaserSpec { noise_std: 0.01, seed: 99, samples: 181, ..LaserSpec::default() };
    let exact_spec = LaserSpec { noise_std: 0.0, ..spec };
    let n = w.robot_count() * spec.samples;
    let mut exact = vec![0.0_f32; n];
    w.scan_all(&[exact_spec], &mut exact, &Pool::new(None).unwrap()).unwrap();
    assert!(exact.iter().all(|&r| r > 0.1 && r < 30.0), "the room is closed, robots are free");
    let mut noisy = vec![0.0_f32; n];
    let (mut sum, mut sum2, mut count) = (0.0, 0.0, 0.0);
    let mut first = Vec::new();
    for step in 0..50 {
        w.set_robot_poses(&poses).unwrap();
        w.scan_all(&[spec], &mut noisy, &Pool::new(None).unwrap()).unwrap();
        if step == 0 {
            first = noisy.clone();
        }
        for (a, b) in noisy.iter().zip(&exact) {
            let e = *a as f64 - *b as f64;
            sum += e;
            sum2 += e * e;
            count += 1.0;
        }
    }
    let mean = sum / count;
    let std = (sum2 / count - mean * mean).sqrt();
    // n = 72,400 deviates: 5 sigma on the mean is 1.9e-4, on the std about 1.3e-4 (+ f32 rounding).
    assert!(mean.abs() < 2e-4, "{mean}");
    assert!((std - 0.01).abs() < 2e-4, "{std}");
    // Same seed and step: same numbers; another world with the same history agrees.
    let (mut w2, _) = room(8);
    w2.set_step(1);
    let mut again = vec![0.0_f32; n];
    w2.scan_all(&[spec], &mut again, &Pool::new(None).unwrap()).unwrap();
    assert_eq!(again, first);
    w2.scan_all(&[LaserSpec { seed: 100, ..spec }], &mut again, &Pool::new(None).unwrap()).unwrap();
    assert_ne!(again, first);
    // Bit-identical across pool sizes, and scan_all equals robot-by-robot scan.
    let mut reference = vec![0.0_f32; n];
    w.scan_all(&[spec], &mut reference, &Pool::new(Some(1)).unwrap()).unwrap();
    for threads in [2, 3, 8] {
        let mut out = vec![0.0_f32; n];
        w.scan_all(&[spec], &mut out, &Pool::new(Some(threads)).unwrap()).unwrap();
        assert!(out.iter().zip(&reference).all(|(a, b)| a.to_bits() == b.to_bits()), "{threads}");
    }
    // Enough work for the thread team (the choice depends on the world only): the
    // same bits again.
    // (In the closed room every beam is cast at least once.)
    let wide = LaserSpec { samples: PARALLEL_MIN_CASTS.div_ceil(w.robot_count()), ..spec };
    let m = w.robot_count() * wide.samples;
    assert!(m >= PARALLEL_MIN_CASTS);
    let (mut serial, mut parallel) = (vec![0.0_f32; m], vec![0.0_f32; m]);
    w.scan_all(&[wide], &mut serial, &Pool::new(Some(1)).unwrap()).unwrap();
    w.scan_all(&[wide], &mut parallel, &Pool::new(Some(2)).unwrap()).unwrap();
    assert!(serial.iter().zip(&parallel).all(|(a, b)| a.to_bits() == b.to_bits()));
    for (i, chunk) in reference.chunks(spec.samples).enumerate() {
        let mut one = vec![0.0_f32; spec.samples];
        w.scan(i, &spec, &mut one).unwrap();
        assert_eq!(one, chunk);
    }
}

#[test]
fn world_flags_split_rays_from_contacts() {
    // Three walls across the x axis at x = 1, 2, 3: hidden (contact only), ghost (seen
    // only), plain. Enough copies of each for the BVH path as well as the linear one.
    for copies in [1, 10] {
        let mut obs = Vec::new();
        let mut flags = Vec::new();
        for (x, contact, visible) in [(1.0, true, false), (2.0, false, true), (3.0, true, true)] {
            for k in 0..copies {
                obs.push(Obstacle::Box {
                    center: [x, 10.0 * k as f64],
                    half_extents: [0.1, 1.0],
                    angle: 0.0,
                });
                flags.push(ObstacleFlags { contact, visible });
            }
        }
        let w = World::with_flags(obs, flags, vec![Body::Disc { radius: 0.05 }], &[[0.0, 0.0, 0.0]]).unwrap();
        let (t, hit) = w.cast_ray([0.0, 0.0], [1.0, 0.0], 10.0, Some(0)).unwrap();
        assert!((t - 1.9).abs() < 1e-12 && hit == Hit::Obstacle(copies), "{t} {hit:?}");
        let spec = LaserSpec { fov: 0.1, samples: 1, range_max: 10.0, ..LaserSpec::default() };
        let mut out = [0.0_f32];
        w.scan(0, &spec, &mut out).unwrap();
        assert_eq!(out[0], 1.9_f32);
        // The hidden wall blocks; the ghost does not.
        assert!(w.intersects_obstacle(&Body::ERRATIC, [1.0, 0.0, 0.0]));
        assert!(!w.intersects_obstacle(&Body::ERRATIC, [2.0, 0.0, 0.0]));
        assert!(!w.point_is_free(1.0, 0.0) && w.point_is_free(2.0, 0.0) && !w.point_is_free(3.0, 0.0));
        let mut w = w;
        w.set_robot_poses(&[[2.0, 0.0, 0.0]]).unwrap();
        assert!(w.collisions().is_empty());
        w.set_robot_poses(&[[1.0, 0.0, 0.0]]).unwrap();
        assert_eq!(w.collisions().iter().map(|(_, c)| c.other).collect::<Vec<_>>(), [Hit::Obstacle(0)]);
    }
    let two = vec![Obstacle::rect(0.0, 0.0, 1.0, 1.0); 2];
    assert_eq!(
        field_of(World::with_flags(two, vec![ObstacleFlags::default()], vec![], &[])),
        "world.obstacles"
    );
}

#[test]
fn world_bvh_matches_brute_force_on_10000_boxes() {
    let mut seed = 7;
    let obs: Vec<Obstacle> = (0..10_000)
        .map(|_| Obstacle::Box {
            center: [lcg(&mut seed) * 100.0 - 50.0, lcg(&mut seed) * 100.0 - 50.0],
            half_extents: [0.02 + 0.1 * lcg(&mut seed), 0.02 + 0.1 * lcg(&mut seed)],
            angle: lcg(&mut seed) * PI,
        })
        .collect();
    let poses = [[0.0, 0.0, 0.0], [20.0, -13.0, 1.0], [-37.0, 41.0, -2.0], [49.0, 49.0, 3.0]];
    let w = World::new(obs, vec![Body::Disc { radius: 0.01 }; 4], &poses).unwrap();
    let spec = LaserSpec { fov: TAU, samples: 720, range_max: 30.0, ..LaserSpec::default() };
    let mut out = vec![0.0_f32; 4 * 720];
    w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).unwrap();
    let mut hits = 0;
    for (i, p) in poses.iter().enumerate() {
        for k in 0..spec.samples {
            let d = unit(p[2] + spec.beam_angle(k));
            let o = V2::new(p[0], p[1]);
            let brute =
                w.primitives().iter().filter_map(|q| q.cast_ray(o, d, spec.range_max)).reduce(f64::min);
            hits += brute.is_some() as usize;
            assert_eq!(out[i * 720 + k], spec.reading(brute, 0, i, k), "robot {i} beam {k}");
        }
    }
    assert!(hits > 1000, "{hits}");
}

#[test]
fn world_collisions_with_margin() {
    let eps = 1e-6;
    let h = 0.075;
    // Robot 0 (box) left of obstacle 0; robot 1 (disc r 0.2) below obstacle 1; robot 2 free.
    let obstacles = |gap: f64| {
        vec![
            Obstacle::rect(h + gap, -1.0, 1.0, 1.0),
            Obstacle::Disc { center: [0.0, 5.0 + 0.2 + 0.3 + gap], radius: 0.3 },
            Obstacle::Polyline { points: vec![[-9.0, -9.0], [-9.0, 9.0]], closed: false },
        ]
    };
    let bodies = vec![Body::ERRATIC, Body::Disc { radius: 0.2 }, Body::ERRATIC, Body::Disc { radius: 0.2 }];
    let poses = [[0.0, 0.0, 0.0], [0.0, 5.0, 0.0], [-5.0, 0.0, 0.0], [-5.0, 0.4 + eps, 0.0]];
    let apart = World::new(obstacles(eps), bodies.clone(), &poses).unwrap();
    assert!(apart.collisions().is_empty(), "{:?}", apart.collisions());
    let mut poses_in = poses;
    poses_in[3][1] = 0.4 - eps + 0.075 - 0.2;
    // robot 3 disc now overlaps robot 2's box: box top at 0.075, disc bottom at 0.075 - eps
    let touching = World::new(obstacles(-eps), bodies.clone(), &poses_in).unwrap();
    let c = touching.collisions();
    assert_eq!(c.len(), 3, "{c:?}");
    assert_eq!((c[0].0, c[0].1.other), (0, Hit::Obstacle(0)));
    assert!((c[0].1.depth - eps).abs() < 1e-12 && c[0].1.normal == [1.0, 0.0]);
    assert_eq!((c[1].0, c[1].1.other), (1, Hit::Obstacle(1)));
    assert!((c[1].1.depth - eps).abs() < 1e-12);
    assert!((c[1].1.normal[1] - 1.0).abs() < 1e-12, "{:?}", c[1].1.normal);
    assert_eq!((c[2].0, c[2].1.other), (2, Hit::Robot(3)));
    assert!((c[2].1.depth - eps).abs() < 1e-9);
    // Stall checks on hypothetical poses, and a wall.
    let w = &apart;
    assert!(!w.intersects_obstacle(&Body::ERRATIC, [0.0, 0.0, 0.0]));
    assert!(w.intersects_obstacle(&Body::ERRATIC, [2.0 * eps, 0.0, 0.0]));
    assert!(w.intersects_obstacle(&Body::ERRATIC, [0.0, 0.0, 0.3]), "rotated corners reach it");
    assert!(w.intersects_obstacle(&Body::ERRATIC, [-9.0 + h - eps, 0.0, 0.0]));
    assert!(!w.intersects_obstacle(&Body::ERRATIC, [-9.0 + h + eps, 0.0, 0.0]));
    assert!(w.intersects_obstacle(&Body::ERRATIC, [f64::NAN, 0.0, 0.0]));
    assert!(w.intersects_robot(&Body::ERRATIC, [-5.0, -0.15, 0.0], None));
    assert!(!w.intersects_robot(&Body::ERRATIC, [-5.0, -0.15 - eps, 0.0], None));
    assert!(!w.intersects_robot(&Body::ERRATIC, [-5.0, 0.0, 0.0], Some(2)));
}

#[test]
fn world_validation_names_fields() {
    let bad_obstacle =
        vec![Obstacle::rect(0.0, 0.0, 1.0, 1.0), Obstacle::Disc { center: [0.0, 0.0], radius: -1.0 }];
    assert_eq!(field_of(World::new(bad_obstacle, vec![], &[])), "world.obstacles[1].radius");
    let bodies = vec![Body::ERRATIC, Body::Disc { radius: 0.0 }];
    assert_eq!(field_of(World::new(vec![], bodies, &[[0.0; 3]; 2])), "world.robots[1].radius");
    assert_eq!(field_of(World::new(vec![], vec![Body::ERRATIC], &[])), "world.robot_poses");
    let mut w = World::new(vec![], vec![Body::ERRATIC; 2], &[[0.0; 3]; 2]).unwrap();
    assert_eq!(field_of(w.set_robot_poses(&[[0.0; 3], [0.0, f64::INFINITY, 0.0]])), "world.robot_poses[1]");
    let spec = LaserSpec { samples: 4, ..LaserSpec::default() };
    let mut out = vec![0.0_f32; 8];
    assert_eq!(field_of(w.scan(2, &spec, &mut out[..4])), "robot");
    assert_eq!(field_of(w.scan(0, &spec, &mut out)), "out");
    assert_eq!(field_of(w.scan(0, &LaserSpec { fov: -1.0, ..spec }, &mut out[..4])), "laser.fov");
    assert_eq!(field_of(w.scan_all(&[spec; 3], &mut out, &Pool::new(None).unwrap())), "laser");
    assert_eq!(
        field_of(w.scan_all(&[spec, LaserSpec { samples: 5, ..spec }], &mut out, &Pool::new(None).unwrap())),
        "laser.samples"
    );
    assert_eq!(field_of(w.scan_all(&[spec], &mut out[..7], &Pool::new(None).unwrap())), "out");
    assert_eq!(field_of(Pool::new(Some(0))), "threads");
    assert!(w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).is_ok());
}

/// Every beam's nearest hit by brute force: each piece tested along the same direction.
fn brute_force_scan(w: &World, robot: usize, spec: &LaserSpec) -> Vec<f32> {
    let [x, y, theta] = w.poses[robot];
    let (s, c) = theta.sin_cos();
    let o = V2::new(x, y) + rotate(V2::new(spec.mount[0], spec.mount[1]), c, s);
    let (hs, hc) = crate::math::sin_cos(theta + spec.mount[2]);
    (0..spec.samples)
        .map(|k| {
            let d = rotate(unit(spec.beam_angle(k)), hc, hs);
            let all = w.rays.prims.iter().map(|p| p.cast_ray(o, d, spec.range_max)).chain(
                w.robot_prims.iter().enumerate().map(|(j, p)| {
                    if j == robot {
                        None
                    } else {
                        p.cast_ray(o, d, spec.range_max)
                    }
                }),
            );
            let t = all.flatten().fold(None, |m: Option<f64>, t| Some(m.map_or(t, |m| m.min(t))));
            spec.reading(t, w.step, robot, k)
        })
        .collect()
}

#[test]
fn world_sweep_scan_equals_brute_force() {
    let mut seed = 11;
    let (mut exact, mut total) = (0, 0);
    for (case, pieces) in [3usize, 12, 60, 400].into_iter().enumerate() {
        let mut obs = vec![Obstacle::Polyline {
            points: vec![[-12.0, -12.0], [12.0, -12.0], [12.0, 12.0], [-12.0, 12.0]],
            closed: case % 2 == 0,
        }];
        for i in 0..pieces {
            let (cx, cy) = (lcg(&mut seed) * 22.0 - 11.0, lcg(&mut seed) * 22.0 - 11.0);
            let size = 0.05 + lcg(&mut seed) * if pieces > 100 { 0.4 } else { 1.5 };
            obs.push(match i % 4 {
                0 => Obstacle::rect(cx - size, cy - 0.5 * size, cx + size, cy + 0.5 * size),
                1 => Obstacle::Box {
                    center: [cx, cy],
                    half_extents: [size, 0.3 * size],
                    angle: lcg(&mut seed) * 3.0,
                },
                2 => Obstacle::Disc { center: [cx, cy], radius: size },
                _ => Obstacle::Polyline {
                    points: vec![[cx, cy], [cx + size, cy + 2.0 * size], [cx - size, cy + size]],
                    closed: false,
                },
            });
        }
        let n = 7 + 20 * (case % 2);
        let poses: Vec<[f64; 3]> = (0..n)
            .map(|_| [lcg(&mut seed) * 20.0 - 10.0, lcg(&mut seed) * 20.0 - 10.0, lcg(&mut seed) * 7.0 - 3.5])
            .collect();
        let w = World::new(obs, vec![Body::ERRATIC; n], &poses).unwrap();
        let specs = [
            LaserSpec::default(),
            LaserSpec { fov: TAU, samples: 720, range_max: 8.0, ..LaserSpec::default() },
            LaserSpec { fov: 1.0, samples: 2, mount: [0.1, -0.05, 0.4], ..LaserSpec::default() },
            LaserSpec { samples: 1, range_min: 0.3, ..LaserSpec::default() },
            LaserSpec { noise_std: 0.02, seed: 5, samples: 181, ..LaserSpec::default() },
        ];
        for spec in specs {
            let mut out = vec![0.0_f32; n * spec.samples];
            w.scan_all(&[spec], &mut out, &Pool::new(None).unwrap()).unwrap();
            for r in 0..n {
                // Rectangles are cast by the slab test, other pieces as by `cast_ray`:
                // readings agree to a float32 rounding, and mostly to the bit.
                let want = brute_force_scan(&w, r, &spec);
                let got = &out[r * spec.samples..(r + 1) * spec.samples];
                for (k, (a, b)) in got.iter().zip(&want).enumerate() {
                    assert!(
                        (a - b).abs() <= f32::EPSILON * a.abs().max(1.0),
                        "case {case} robot {r} beam {k}: {a} vs {b} {spec:?}"
                    );
                }
                exact += got.iter().zip(&want).filter(|(a, b)| a == b).count();
                total += want.len();
            }
        }
    }
    assert!(exact as f64 > 0.99 * total as f64, "{exact} of {total} bit-identical");
}

/// `cargo test --release world_scan_throughput -- --ignored --nocapture`
#[test]
#[ignore]
fn world_scan_throughput() {
    let (w, _) = room(50);
    let spec = LaserSpec::default();
    let mut out = vec![0.0_f32; 50 * spec.samples];
    for threads in [1, 2, 4] {
        let pool = Pool::new(Some(threads)).unwrap();
        w.scan_all(&[spec], &mut out, &pool).unwrap();
        let reps = 40;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            w.scan_all(&[spec], &mut out, &pool).unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        let rays = (reps * 50 * spec.samples) as f64;
        println!(
            "room, {threads} thread(s): {:.2} Mrays/s ({:.2} ms per step)",
            rays / s / 1e6,
            s / reps as f64 * 1e3
        );
    }
    // A cave: a 500 x 500 floorplan of smooth blobs stretched to 16 x 16 m.
    let (wpx, hpx) = (500, 500);
    let img: Vec<bool> = (0..wpx * hpx)
        .map(|i| {
            let (x, y) = ((i % wpx) as f64 / wpx as f64, (i / wpx) as f64 / hpx as f64);
            let v = (x * 17.0).sin() * (y * 13.0).cos() + 0.6 * (x * 7.0 + y * 11.0).sin();
            v > 0.55 || i % wpx < 3 || i / wpx < 3 || i % wpx >= wpx - 3 || i / wpx >= hpx - 3
        })
        .collect();
    let place = crate::world::BitmapPlacement {
        center: [0.0, 0.0],
        size: [16.0, 16.0],
        fit: crate::world::BitmapFit::OccupiedBounds,
    };
    let obs = crate::world::bitmap_obstacles(&img, wpx, hpx, &place).unwrap();
    let boxes = obs.len();
    let empty = World::new(obs.clone(), vec![], &[]).unwrap();
    let mut seed = 3;
    let mut poses = Vec::new();
    while poses.len() < 50 {
        let p = [lcg(&mut seed) * 15.0 - 7.5, lcg(&mut seed) * 15.0 - 7.5, lcg(&mut seed) * TAU];
        if !empty.intersects_obstacle(&Body::ERRATIC, p) {
            poses.push(p);
        }
    }
    let w = World::new(obs, vec![Body::ERRATIC; 50], &poses).unwrap();
    for threads in [1, 2] {
        let pool = Pool::new(Some(threads)).unwrap();
        let reps = 40;
        let t = std::time::Instant::now();
        for _ in 0..reps {
            w.scan_all(&[spec], &mut out, &pool).unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        let rays = (reps * 50 * spec.samples) as f64;
        println!(
            "cave ({boxes} boxes), {threads} thread(s): {:.2} Mrays/s ({:.2} ms per step)",
            rays / s / 1e6,
            s / reps as f64 * 1e3
        );
    }
}
