//! Tests of the point-robot simulation: the published run, bit identity across loops, errors.

use super::*;
use crate::path::PathSpec;
use crate::sim::record::Discard;
use std::f64::consts::PI;

const DEG: f64 = PI / 180.0;

fn circle(radius: f64) -> AnyPath {
    PathSpec::Circle { center: [0.0, 0.0], radius }.build().unwrap()
}

fn spec(path: AnyPath, x0: Vec<f64>, w0: Vec<f64>, integrator: Integrator) -> PointSimSpec {
    PointSimSpec {
        path,
        x0,
        w0,
        w_star0: 0.0,
        dt: 0.1,
        integrator,
        k: vec![3.0],
        speed: 1.0,
        kw: 0.5,
        d: 1.0,
        c: None,
        coordination: crate::design::Coordination::Uniform,
        d_opt: 30.0 * DEG,
        repulsion: RepulsionKind::Bounded,
        r: 15.0 * DEG,
        r_top: 5.0 * DEG,
        big_r: 45.0 * DEG,
        alpha_max: 10.0,
        threads: Some(1),
    }
}

fn run(spec: &PointSimSpec, steps: u64) -> Frames {
    let mut sim = spec.build().unwrap();
    let mut frames = sim.frames(steps as usize + 1);
    sim.advance(steps, 1, &mut frames).unwrap();
    sim.snapshot(&mut frames);
    frames
}

#[test]
fn first_euler_step_of_the_published_run() {
    // The first two rows of the published log circle2_robot0.csv (six significant digits).
    let s = spec(circle(1.6), vec![-2.0, -2.0, -1.5, 2.0], vec![0.5, 1.0], Integrator::Euler);
    let f = run(&s, 1);
    let row1 = [-1.05547, -1.02946, 0.187146, 0.1, -2.62753, -1.32715];
    let ours = [f.x[4], f.x[5], f.w[2], f.w_star[1], f.path_error[4], f.path_error[5]];
    for (a, b) in ours.iter().zip(row1) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
}

#[test]
fn auto_gain_spaces_three_robots_at_d_opt() {
    let mut s =
        spec(circle(1.8), vec![-4.0, -4.0, -3.5, 4.0, 2.0, 3.75], vec![0.5, 1.0, 1.5], Integrator::Rk4);
    s.speed = -1.0;
    let f = run(&s, 3000);
    let last: Vec<f64> = f.w[f.w.len() - 3..].to_vec();
    let mut sorted = last.clone();
    sorted.sort_by(f64::total_cmp);
    for pair in sorted.windows(2) {
        assert!((pair[1] - pair[0] - 30.0 * DEG).abs() < 1e-6, "{sorted:?}");
    }
}

#[test]
fn rk4_is_fourth_order_on_a_smooth_run() {
    // Gaps stay inside (r, R): the field is smooth along the whole run.
    let w0 = vec![0.0, 0.6, 1.15];
    let x0: Vec<f64> = w0.iter().flat_map(|w: &f64| [2.3 * w.cos(), 2.3 * w.sin()]).collect();
    let final_w = |dt: f64| {
        let mut s = spec(circle(1.8), x0.clone(), w0.clone(), Integrator::Rk4);
        (s.dt, s.speed, s.kw) = (dt, -1.0, 1.0);
        let f = run(&s, (3.0 / dt).round() as u64);
        f.w[f.w.len() - 3..].to_vec()
    };
    let truth = final_w(0.0005);
    let err = |dt| final_w(dt).iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let order = (err(0.02) / err(0.01)).log2();
    assert!((3.6..4.4).contains(&order), "observed order {order}");
}

/// (sqrt(w), log(w)): leaves its domain at w <= 0.
fn sqrt_log() -> AnyPath {
    PathSpec::Expression {
        coords: vec!["sqrt(w)".into(), "log(w)".into()],
        derivatives: vec![None, None],
        period: None,
        constants: vec![],
    }
    .build()
    .unwrap()
}

#[test]
fn leaving_an_expression_domain_stops_the_run() {
    let path = sqrt_log();
    let mut s = spec(path, vec![1.0, 0.0], vec![0.3], Integrator::Euler);
    s.speed = -1.0;
    let mut sim = s.build().unwrap();
    let mut frames = sim.frames(0);
    match sim.advance(100, 1, &mut frames) {
        Err(CoreError::NonFinite { robot: 0, step, .. }) => assert!(step > 0),
        other => panic!("expected NonFinite, got {other:?}"),
    }
}

#[test]
fn a_run_that_grows_without_bound_is_an_error_before_it_overflows() {
    // k = 30 at dt = 0.1 on the reference's circle: Euler's factor |1 - dt k (1 + r^2)| is
    // about 12, so the path error grows 12-fold per step; it stays finite for ~280 steps.
    for n in [3, 40] {
        let w0: Vec<f64> = (0..n).map(|i| 0.1 * i as f64).collect();
        let x0: Vec<f64> = w0.iter().flat_map(|w| [2.0 * w.cos(), 2.0 * w.sin()]).collect();
        let mut s = spec(circle(1.6), x0, w0, Integrator::Euler);
        s.k = vec![30.0];
        let mut sim = s.build().unwrap();
        let mut steps = 0;
        let err = loop {
            match sim.advance(10, 1, &mut Discard) {
                Ok(()) => steps += 10,
                Err(e) => break e,
            }
            assert!(steps < 1000, "never stopped");
        };
        match err {
            CoreError::Diverged { step, error, limit, rollout: None, .. } => {
                assert!(error > limit && limit >= 1e6 && error.is_finite(), "{error} {limit}");
                assert!(step <= 30, "{step}");
            }
            other => panic!("expected Diverged, got {other:?}"),
        }
    }
    // A run that converges is left alone, at any length.
    let mut ok =
        spec(circle(1.6), vec![-2.0, -2.0, 2.0, 3.0], vec![0.5, 1.0], Integrator::Euler).build().unwrap();
    ok.advance(5000, 1000, &mut Discard).unwrap();
}

#[test]
fn recording_more_rows_than_memory_holds_is_an_error_naming_steps() {
    let sim = spec(circle(1.6), vec![-2.0, -2.0], vec![0.5], Integrator::Euler).build().unwrap();
    match sim.try_frames(1 << 62) {
        Err(CoreError::Invalid { field, message }) => {
            assert_eq!(field, "steps");
            assert!(message.contains("bytes") && message.contains("this machine has"), "{message}");
        }
        other => panic!("expected an error, got {other:?}"),
    }
    assert_eq!(sim.try_frames(10).unwrap().t.capacity(), 10);
}

#[test]
fn invalid_specs_name_their_field() {
    let field = |s: PointSimSpec| match s.build() {
        Err(CoreError::Invalid { field, .. }) => field,
        other => panic!("expected Invalid, got {other:?}"),
    };
    let base = || spec(circle(1.6), vec![-2.0, -2.0, -1.5, 2.0], vec![0.5, 1.0], Integrator::Euler);
    assert_eq!(field(PointSimSpec { dt: 0.0, ..base() }), "dt");
    assert_eq!(field(PointSimSpec { k: vec![3.0, -1.0], ..base() }), "control.k");
    assert_eq!(field(PointSimSpec { k: vec![1.0; 3], ..base() }), "control.k");
    assert_eq!(field(PointSimSpec { x0: vec![0.0; 3], ..base() }), "robots.x");
    assert_eq!(field(PointSimSpec { w0: vec![0.5, f64::NAN], ..base() }), "robots.w");
    assert_eq!(field(PointSimSpec { w0: vec![], x0: vec![], ..base() }), "robots");
    assert_eq!(field(PointSimSpec { r_top: 20.0 * DEG, ..base() }), "spacing.r_top");
    assert_eq!(field(PointSimSpec { d_opt: 10.0 * DEG, ..base() }), "spacing.d_opt");
    assert_eq!(field(PointSimSpec { kw: -1.0, ..base() }), "control.kw");
    assert_eq!(field(PointSimSpec { c: Some(f64::INFINITY), ..base() }), "control.C");
}

#[test]
fn thread_count_does_not_change_a_bit() {
    let n = PARALLEL_MIN_ROBOTS + 1000;
    let gap = 2.0 * PI / n as f64;
    let w0: Vec<f64> =
        (0..n).map(|i| -PI + gap * i as f64 + 0.3 * gap * ((i * 7919) % 13) as f64 / 13.0).collect();
    // Robots numbered out of order too: the first step sorts them from scratch.
    let scrambled: Vec<f64> = (0..n).map(|i| w0[(i * 2311) % n]).collect();
    for (integrator, w0) in
        [(Integrator::Euler, &w0), (Integrator::Rk4, &w0), (Integrator::Euler, &scrambled)]
    {
        let w0 = w0.clone();
        let x0: Vec<f64> = w0.iter().flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin()]).collect();
        let mut s = spec(circle(2.0), x0.clone(), w0.clone(), integrator);
        (s.d_opt, s.r, s.r_top, s.big_r) = (0.9 * gap, 0.5 * gap, 0.1 * gap, 1.35 * gap);
        let runs: Vec<Frames> = [Some(1), Some(2), None]
            .into_iter()
            .map(|threads| run(&PointSimSpec { threads, ..s.clone() }, 20))
            .collect();
        for other in &runs[1..] {
            assert_eq!(other, &runs[0]);
        }
    }
}

/// The general loop, from the public pieces: the field, then the Euler step.
fn general_loop<const D: usize>(sim: &PointSim<D>, steps: u64) -> Frames
where
    Builtin: Dispatch<D>,
{
    let field = sim.field().clone();
    let mut state = sim.state().clone();
    let n = state.w.len();
    let (mut vel, mut frames) = (Velocities::<D>::new(n), Frames::with_capacity(n, D, 0));
    for step in 0..steps {
        field.velocities(&state.x, &state.w, state.target.w_star, &mut vel, false);
        let row = Row {
            t: step as Real * sim.dt,
            x: &state.x,
            w: &state.w,
            w_star: state.target.w_star,
            repulsion: &vel.repulsion,
            phi: &vel.phi,
        };
        frames.record(&row);
        assert!(euler_step(&mut state, &vel, sim.dt, false));
        state.target.w_star = state.target.advanced(sim.dt);
    }
    frames
}

/// The small-platoon loop without vector lanes.
fn scalar_loop<const D: usize>(sim: &mut PointSim<D>, steps: u64) -> Frames
where
    Builtin: Dispatch<D>,
{
    struct Visit<'a, const D: usize> {
        sim: &'a mut PointSim<D>,
        steps: u64,
    }
    impl<const D: usize> PathVisitor<D> for Visit<'_, D>
    where
        Builtin: Dispatch<D>,
    {
        type Output = Frames;
        fn visit<P: Path<D> + ?Sized>(self, path: &P) -> Frames {
            let mut frames = Frames::with_capacity(self.sim.state.w.len(), D, self.steps as usize);
            self.sim.advance_small_scalar(path, self.steps, 1, &mut frames).unwrap();
            frames
        }
    }
    let path = sim.field.path.clone();
    Builtin::dispatch(&*path, Visit { sim, steps })
}

#[test]
fn fused_small_loop_equals_the_general_loop_bit_for_bit() {
    let paths = [
        circle(1.8),
        PathSpec::Lissajous { center: [0.2, -0.1], a: 2.0, b: 0.5 }.build().unwrap(),
        PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
        PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
    ];
    for path in paths {
        for n in [1usize, 2, 3, 4, 5, 9] {
            for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                let dim = path.dim();
                // Crowded on purpose: every pair interacts, some saturate, one tie.
                let w0: Vec<f64> = (0..n).map(|i| 0.3 + 0.2 * i as f64 - 0.05 * (i % 2) as f64).collect();
                let mut w0 = w0;
                if n > 3 {
                    w0[3] = w0[2];
                }
                let x0: Vec<f64> = (0..n * dim)
                    .map(|k| 1.5 * ((k * 37 % 11) as f64 / 11.0 - 0.5) + 0.3 * k as f64)
                    .collect();
                let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
                s.repulsion = kind;
                let steps = 300;
                let mut sim = s.build().unwrap();
                let mut fused = sim.frames(steps);
                sim.advance(steps as u64, 1, &mut fused).unwrap();
                // The loop CPUs without AVX2 run (on others, sizes up to 4 take the lanes).
                let scalar = match s.build().unwrap() {
                    AnyPointSim::D2(mut g) => scalar_loop(&mut g, steps as u64),
                    AnyPointSim::D3(mut g) => scalar_loop(&mut g, steps as u64),
                };
                let general = match s.build().unwrap() {
                    AnyPointSim::D2(g) => general_loop(&g, steps as u64),
                    AnyPointSim::D3(g) => general_loop(&g, steps as u64),
                };
                assert_eq!(fused, general, "path dim {dim}, {n} robots, {kind:?}");
                assert_eq!(scalar, general, "scalar loop: path dim {dim}, {n} robots, {kind:?}");
                assert!(fused.repulsion.iter().any(|&r| r != 0.0) || n == 1);
            }
        }
    }
}

/// Frames recorded row by row only (no slots).
struct ByRow(Frames);

impl Recorder for ByRow {
    fn record<const D: usize>(&mut self, row: &Row<'_, D>) {
        self.0.record(row)
    }
}

#[test]
fn a_run_that_goes_non_finite_stops_at_the_same_step_on_any_thread_count() {
    // sqrt(w), log(w) leave their domain at w <= 0, where the lowest robots are driven.
    let path = sqrt_log();
    let n = PARALLEL_MIN_ROBOTS + 500;
    let gap = 0.001;
    let w0: Vec<f64> = (0..n).map(|i| 1.0 + gap * i as f64).collect();
    let x0: Vec<f64> = w0.iter().flat_map(|w| [w.sqrt(), w.ln()]).collect();
    let mut s = spec(path, x0, w0, Integrator::Euler);
    s.speed = -1.0;
    (s.d_opt, s.r, s.r_top, s.big_r, s.d) = (0.9 * gap, 0.5 * gap, 0.1 * gap, 1.35 * gap, 0.5 * gap);
    let run = |threads: Option<usize>| {
        let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
        let mut frames = sim.frames(64);
        let err = sim.advance(1000, 3, &mut frames).unwrap_err();
        (err.to_string(), frames)
    };
    let (serial, rows) = run(Some(1));
    assert!(serial.contains("non-finite at step") && !serial.contains("at step 0,"), "{serial}");
    assert!(rows.t.len() > 2, "{serial}: {} rows", rows.t.len());
    assert!(rows.path_error.iter().any(|v| v.is_nan()), "no robot left the domain before the end");
    for threads in [Some(2), None, Some(3)] {
        let (e, f) = run(threads);
        assert_eq!(e, serial, "threads {threads:?}");
        assert_eq!(f.t, rows.t, "threads {threads:?}");
        // Bit for bit: the last rows hold the NaN path errors of robots past w = 0.
        let bits = |f: &Frames| {
            [&f.x, &f.w, &f.w_star, &f.repulsion, &f.path_error]
                .map(|a| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
        };
        assert!(bits(&f) == bits(&rows), "threads {threads:?}: the rows differ");
    }
}

#[test]
fn sorted_storage_steps_equal_recorded_steps_bit_for_bit() {
    // Recorded steps go through the velocity arrays, the others through the sorted
    // storage: closed and open paths, 2-D and 3-D, robots numbered in and out of order,
    // spread (the vector sums) and crowded (the walk), both repulsions, exact ties,
    // robots crossing the seam and overtaking each other; serial and on two threads.
    let paths = [
        circle(2.0),
        PathSpec::Lissajous { center: [0.0, 0.0], a: 2.0, b: 0.5 }.build().unwrap(),
        PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
        PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
    ];
    let (mut overtakes, mut deferred) = (0, 0);
    for (case, path) in paths.into_iter().enumerate() {
        // On 2 or more threads, a team (`SortedPlatoon::steps_team`), of 3 threads where the
        // machine has 3 cores (on fewer, a fork-join per step).
        for (n, threads) in
            [(400usize, [Some(1), Some(1), Some(1)]), (PARALLEL_MIN_ROBOTS + 500, [Some(2), None, Some(3)])]
        {
            let (crowded, scrambled, kind) = (
                case % 2 == 1,
                (case + n) % 2 == 0,
                if case < 2 { RepulsionKind::Bounded } else { RepulsionKind::Paper },
            );
            let span = path.period().unwrap_or(4.0);
            let gap = span / n as f64;
            let mut w0: Vec<f64> = (0..n)
                .map(|i| -span / 2.0 + gap * (i as f64 + 0.45 * ((i * 7919) % 13) as f64 / 13.0))
                .collect();
            (w0[20], w0[31], w0[32]) = (w0[21], -0.0, 0.0);
            if scrambled {
                w0 = (0..n).map(|i| w0[(i * 2311) % n]).collect();
            }
            let dim = path.dim();
            let x0: Vec<f64> =
                w0.iter().flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin(), 0.3 * w][..dim].to_vec()).collect();
            let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
            let radius = if crowded { 3.2 } else { 1.35 };
            (s.d_opt, s.r, s.r_top, s.big_r, s.d) =
                (0.9 * gap, 0.5 * gap, 0.1 * gap, radius * gap, 0.5 * gap);
            s.repulsion = kind;
            let mut run = |every: u64, threads: Option<usize>| {
                let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                let mut frames = sim.frames(64);
                sim.advance(60, every, &mut frames).unwrap();
                sim.snapshot(&mut frames);
                sim.advance(3, 1, &mut Discard).unwrap();
                // Held calls (the binding's): the state kept in the sorted storage between
                // them, the last row from it; the same rows, and the same state on after it
                // (rows through the state's arrays, then the state taken back).
                let mut held = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                let mut held_frames = held.frames(64);
                for k in [1, 4, 25, 30] {
                    held.advance_held(k, every, &mut held_frames).unwrap();
                }
                held.snapshot(&mut held_frames);
                assert_eq!(held_frames, frames, "held calls, every {every}");
                held.advance_held(3, 1, &mut Discard).unwrap();
                held.settle();
                assert_eq!(held.state_flat(), sim.state_flat(), "held calls, on after the last row");
                // `simulate`'s calls: the start's x and w deferred (written from the start
                // afterwards), the last row taking the state over; the same bits.
                let mut last = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                let mut last_frames = nan_frames(&last, 64);
                last.defer_start(true);
                for k in [1, 4, 25, 30] {
                    last.advance_held(k, every, &mut last_frames).unwrap();
                }
                last.snapshot_last(&mut last_frames);
                assert_eq!(last.robots(), 0, "the last row took the state");
                if last.start_deferred() {
                    deferred += 1;
                    assert!(last_frames.w[..n].iter().all(|w| w.is_nan()), "the start's w unwritten");
                    let (x, w) = (&mut last_frames.x[..n * s.x0.len() / n], &mut last_frames.w[..n]);
                    last.start_row(&s.x0, &s.w0, x, w);
                }
                assert_eq!(frame_bits(&last_frames), frame_bits(&frames), "last row, every {every}");
                // A recorder without slots (rows through the state's arrays) records the same.
                let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                let mut by_row = ByRow(sim.frames(64));
                sim.advance(60, every, &mut by_row).unwrap();
                sim.snapshot(&mut by_row);
                assert_eq!(by_row.0, frames, "rows by `record`, every {every}");
                frames
            };
            // The general loop, from the public pieces (the field, then the Euler step).
            let reference = match s.build().unwrap() {
                AnyPointSim::D2(g) => general_loop(&g, 61),
                AnyPointSim::D3(g) => general_loop(&g, 61),
            };
            let rows = |f: &Frames, k: usize| f.w[k * n..(k + 1) * n].to_vec();
            for (every, threads) in [(1, threads[0]), (7, threads[2]), (60, threads[1]), (13, threads[0])] {
                let got = run(every, threads);
                let label = format!("case {case} n {n} every {every} threads {threads:?}");
                // Each recorded row, then the final state.
                let last = got.t.len() - 1;
                for k in 0..last {
                    assert_eq!(rows(&got, k), rows(&reference, k * every as usize), "{label} row {k}");
                }
                assert_eq!(rows(&got, last), rows(&reference, 60), "{label} end");
                assert_eq!(got.x[last * n * dim..], reference.x[60 * n * dim..61 * n * dim], "{label} end");
                if every == 1 {
                    // Every recorded array of every row.
                    assert_eq!(got, reference, "{label}");
                }
            }
            // Robots that changed places: storage swaps were exercised.
            let order = |k: usize| {
                let w = rows(&reference, k);
                let mut ids: Vec<usize> = (0..n).collect();
                ids.sort_by(|&a, &b| w[a].total_cmp(&w[b]));
                let first = ids.iter().position(|&i| i == 0).unwrap();
                ids.rotate_left(first);
                ids
            };
            overtakes += (order(0) != order(60)) as usize;
        }
    }
    assert!(overtakes >= 4, "only {overtakes} runs reordered");
    assert!(deferred >= 16, "only {deferred} runs deferred their start's x and w");
}

/// Frames for `rows` rows whose room is filled with NaN: a value a recorder's slots leave
/// unwritten reads NaN (instead of memory never written).
fn nan_frames(sim: &AnyPointSim, rows: usize) -> Frames {
    let mut f = sim.frames(rows);
    for v in [&mut f.x, &mut f.w, &mut f.repulsion, &mut f.path_error] {
        v.resize(v.capacity(), f64::NAN);
        v.clear();
    }
    f
}

/// The bits of every recorded array of `f`.
fn frame_bits(f: &Frames) -> [Vec<u64>; 6] {
    [&f.t, &f.x, &f.w, &f.w_star, &f.repulsion, &f.path_error]
        .map(|a| a.iter().map(|v| v.to_bits()).collect())
}

/// Rows `rows` of `f`.
fn rows_of(f: &Frames, rows: impl Iterator<Item = usize>) -> Frames {
    let (n, d) = (f.robots, f.dim);
    let mut out = Frames { robots: n, dim: d, ..Frames::default() };
    for k in rows {
        out.t.push(f.t[k]);
        out.w_star.push(f.w_star[k]);
        out.x.extend_from_slice(&f.x[k * n * d..(k + 1) * n * d]);
        out.w.extend_from_slice(&f.w[k * n..(k + 1) * n]);
        out.repulsion.extend_from_slice(&f.repulsion[k * n..(k + 1) * n]);
        out.path_error.extend_from_slice(&f.path_error[k * n * d..(k + 1) * n * d]);
    }
    out
}

/// `steps` steps of the small-platoon loop, recorded every `every`: the scalar fused loop,
/// or with `lanes` the vector lanes (by groups for every size, with `groups`).
fn small_run<const D: usize>(
    sim: &mut PointSim<D>,
    steps: u64,
    every: u64,
    lanes: bool,
    groups: bool,
) -> (CoreResult<()>, Frames)
where
    Builtin: Dispatch<D>,
{
    struct Visit<'a, const D: usize> {
        sim: &'a mut PointSim<D>,
        steps: u64,
        every: u64,
        lanes: bool,
        groups: bool,
    }
    impl<const D: usize> PathVisitor<D> for Visit<'_, D>
    where
        Builtin: Dispatch<D>,
    {
        type Output = (CoreResult<()>, Frames);
        fn visit<P: Path<D> + ?Sized>(self, path: &P) -> Self::Output {
            let (sim, steps, every) = (self.sim, self.steps, self.every);
            let mut frames = Frames::with_capacity(sim.state.w.len(), D, 0);
            let result = if self.lanes {
                #[cfg(target_arch = "x86_64")]
                let result = sim.advance_lanes_as(path, steps, every, &mut frames, self.groups);
                #[cfg(not(target_arch = "x86_64"))]
                let result = sim.advance_small_scalar(path, steps, every, &mut frames);
                result
            } else {
                sim.advance_small_scalar(path, steps, every, &mut frames)
            };
            if result.is_ok() {
                sim.snapshot(&mut frames);
            }
            (result, frames)
        }
    }
    let path = sim.field.path.clone();
    Builtin::dispatch(&*path, Visit { sim, steps, every, lanes, groups })
}

#[test]
fn grouped_lanes_equal_the_general_loop_bit_for_bit() {
    #[cfg(target_arch = "x86_64")]
    if !lanes::available() {
        return;
    }
    // Closed and open paths, 2-D and 3-D; crowded (every robot has several partners within
    // R, some within r), with exact ties within a group and across groups, robots crossing
    // the seam; recorded every step, sparsely and only at the ends.
    let paths = [
        circle(1.8),
        PathSpec::Lissajous { center: [0.2, -0.1], a: 2.0, b: 0.5 }.build().unwrap(),
        PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
        PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
    ];
    let steps = 90u64;
    for path in paths {
        let dim = path.dim();
        for n in 1usize..=BRUTE_FORCE_MAX {
            for kind in [RepulsionKind::Bounded, RepulsionKind::Paper] {
                let mut w0: Vec<f64> = (0..n).map(|i| 0.3 + 0.2 * i as f64 - 0.05 * (i % 2) as f64).collect();
                if n > 3 {
                    w0[3] = w0[2];
                }
                if n > 9 {
                    w0[9] = w0[6];
                }
                let x0: Vec<f64> = (0..n * dim)
                    .map(|k| 1.5 * ((k * 37 % 11) as f64 / 11.0 - 0.5) + 0.3 * k as f64)
                    .collect();
                let mut s = spec(path.clone(), x0, w0, Integrator::Euler);
                s.repulsion = kind;
                let general = match s.build().unwrap() {
                    AnyPointSim::D2(g) => general_loop(&g, steps + 1),
                    AnyPointSim::D3(g) => general_loop(&g, steps + 1),
                };
                assert!(general.repulsion.iter().any(|&r| r != 0.0) || n == 1);
                for every in [1u64, 7, 1000] {
                    let want = rows_of(
                        &general,
                        (0..steps as usize).step_by(every as usize).chain([steps as usize]),
                    );
                    // Through `advance` (the lanes where there are), the groups for every
                    // size, and the scalar loop.
                    let mut sim = s.build().unwrap();
                    let mut got = sim.frames(steps as usize + 1);
                    sim.advance(steps, every, &mut got).unwrap();
                    sim.snapshot(&mut got);
                    let run = |lanes: bool, groups: bool| match s.build().unwrap() {
                        AnyPointSim::D2(mut g) => small_run(&mut g, steps, every, lanes, groups),
                        AnyPointSim::D3(mut g) => small_run(&mut g, steps, every, lanes, groups),
                    };
                    let (grouped, scalar) = (run(true, true), run(false, false));
                    let label = format!("path dim {dim}, {n} robots, {kind:?}, every {every}");
                    assert!(grouped.0.is_ok() && scalar.0.is_ok(), "{label}");
                    assert!(frame_bits(&got) == frame_bits(&want), "advance: {label}");
                    assert!(frame_bits(&grouped.1) == frame_bits(&want), "groups: {label}");
                    assert!(frame_bits(&scalar.1) == frame_bits(&want), "scalar: {label}");
                }
            }
        }
    }
}

#[test]
fn a_small_run_that_goes_non_finite_stops_alike_in_lanes_and_scalar() {
    // The lowest robots are driven below w = 0, where sqrt(w) and log(w) leave their domain.
    for n in [1usize, 3, 5, 6, 8, 13, 24, 32] {
        for every in [1u64, 3] {
            let w0: Vec<f64> = (0..n).map(|i| 0.25 + 0.04 * i as f64).collect();
            let x0: Vec<f64> = w0.iter().flat_map(|w| [w.sqrt(), w.ln()]).collect();
            let mut s = spec(sqrt_log(), x0, w0, Integrator::Euler);
            s.speed = -1.0;
            let run = |lanes: bool, groups: bool| match s.build().unwrap() {
                AnyPointSim::D2(mut g) => {
                    let (r, f) = small_run(&mut g, 200, every, lanes, groups);
                    let s = &g.state;
                    let bits: Vec<u64> =
                        s.w.iter().chain(s.x.iter().flat_map(|x| x.iter())).map(|v| v.to_bits()).collect();
                    (r.map_err(|e| e.to_string()), f, (bits, g.steps_done()))
                }
                AnyPointSim::D3(_) => unreachable!(),
            };
            let scalar = run(false, false);
            let err = scalar.0.clone().unwrap_err();
            assert!(err.contains("non-finite at step") && !err.contains("at step 0,"), "{err}");
            if every == 1 {
                assert!(scalar.1.path_error.iter().any(|v| v.is_nan()), "{n} robots: no NaN recorded");
            }
            // The lanes only where they run (not with PLATOON_SIMD=0, CI's scalar pass).
            let lanes = if lanes::available() { vec![(true, false), (true, true)] } else { vec![] };
            for (lanes, groups) in lanes {
                let got = run(lanes, groups);
                let label = format!("{n} robots, every {every}, groups {groups}");
                assert_eq!(got.0, scalar.0, "{label}");
                assert!(frame_bits(&got.1) == frame_bits(&scalar.1), "{label}: rows differ");
                assert_eq!(got.2, scalar.2, "{label}: end states differ");
            }
        }
    }
}

/// Timing aid for profiling (`cargo test --release small_rollout_timing -- --ignored --nocapture`).
#[test]
#[ignore]
fn small_rollout_timing() {
    let sizes: Vec<usize> = std::env::var("PLATOON_SIZES")
        .map(|s| s.split(",").map(|v| v.parse().unwrap()).collect())
        .unwrap_or(vec![1, 2, 3, 6, 12]);
    for n in sizes {
        let w0: Vec<f64> = (0..n).map(|i| 0.5 + 0.5 * i as f64).collect();
        let x0: Vec<f64> = w0.iter().flat_map(|w| [-4.0 + w, 4.0 - w]).collect();
        let s = spec(circle(1.8), x0, w0, Integrator::Euler);
        let mut per = f64::INFINITY;
        let every = std::env::var("PLATOON_EVERY").map(|v| v.parse().unwrap()).unwrap_or(1);
        // One set of frames, emptied between runs: warm pages, as in a process that runs
        // many (Python's allocator reuses the freed arrays' memory).
        let mut frames = s.build().unwrap().frames(1001);
        for _ in 0..20 {
            let start = std::time::Instant::now();
            let reps = 500;
            for _ in 0..reps {
                let mut sim = s.build().unwrap();
                for v in [&mut frames.t, &mut frames.x, &mut frames.w, &mut frames.w_star] {
                    v.clear();
                }
                frames.repulsion.clear();
                frames.path_error.clear();
                sim.advance(1000, every, &mut frames).unwrap();
            }
            per = per.min(start.elapsed().as_secs_f64() / reps as f64);
        }
        println!("{n} robots x 1000 steps: {:.1} us", per * 1e6);
    }
}

/// The general RK4 loop, from the public pieces: the field (k1, recorded), then `rk4_step`.
fn general_rk4<const D: usize>(sim: &PointSim<D>, steps: u64) -> Frames
where
    Builtin: Dispatch<D>,
{
    let field = sim.field().clone();
    let mut state = sim.state().clone();
    let n = state.w.len();
    let (mut vel, mut frames) = (Velocities::<D>::new(n), Frames::with_capacity(n, D, 0));
    let mut scratch = Rk4Scratch::<D>::new(n);
    for step in 0..steps {
        field.velocities(&state.x, &state.w, state.target.w_star, &mut vel, false);
        let row = Row {
            t: step as Real * sim.dt,
            x: &state.x,
            w: &state.w,
            w_star: state.target.w_star,
            repulsion: &vel.repulsion,
            phi: &vel.phi,
        };
        frames.record(&row);
        if step + 1 < steps {
            assert!(rk4_step(&field, &*field.path, &mut state, &vel, sim.dt, &mut scratch, false));
            state.target.w_star = state.target.advanced(sim.dt);
        }
    }
    frames
}

#[test]
fn sorted_rk4_steps_equal_the_general_loop_bit_for_bit() {
    // RK4 through the sorted storage against `rk4_step` through the velocity arrays: closed
    // and open paths, 2-D and 3-D, random starts (w uniform, robots scattered off the path:
    // the stages reorder, sorted apart), spread and crowded platoons, ordered and numbered out
    // of order, both repulsions, exact ties; rows recorded every step, every few or only the
    // last; serial, on a team of two and a fork-join of three (more threads than cores).
    let paths = [
        circle(2.0),
        PathSpec::Lissajous { center: [0.0, 0.0], a: 2.0, b: 0.5 }.build().unwrap(),
        PathSpec::Line { point: vec![0.0, 1.0], direction: vec![1.0, 0.5] }.build().unwrap(),
        PathSpec::Helix { center: [0.0, 0.0, 0.0], radius: 1.5, pitch: 0.7 }.build().unwrap(),
    ];
    let mut seed = 11u64;
    let mut lcg = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut reordered = 0;
    for (case, path) in paths.into_iter().enumerate() {
        for start in ["spread", "crowded", "random"] {
            for (n, threads) in
                [(300usize, [Some(1); 3]), (PARALLEL_MIN_ROBOTS + 700, [Some(2), Some(3), Some(1)])]
            {
                let kind = if (case + n) % 2 == 0 { RepulsionKind::Bounded } else { RepulsionKind::Paper };
                let span = path.period().unwrap_or(4.0);
                let gap = span / n as f64;
                let dim = path.dim();
                let (mut w0, x0): (Vec<f64>, Vec<f64>) = if start == "random" {
                    let w0: Vec<f64> = (0..n).map(|_| (lcg() - 0.5) * span).collect();
                    let x0 = (0..n * dim).map(|_| (lcg() - 0.5) * 6.0).collect();
                    (w0, x0)
                } else {
                    let mut w0: Vec<f64> = (0..n)
                        .map(|i| -span / 2.0 + gap * (i as f64 + 0.45 * ((i * 7919) % 13) as f64 / 13.0))
                        .collect();
                    if case % 2 == 1 {
                        w0 = (0..n).map(|i| w0[(i * 2311) % n]).collect();
                    }
                    let x0 = w0
                        .iter()
                        .flat_map(|w| [2.1 * w.cos(), 1.9 * w.sin(), 0.3 * w][..dim].to_vec())
                        .collect();
                    (w0, x0)
                };
                (w0[20], w0[31], w0[32]) = (w0[21], -0.0, 0.0);
                let mut s = spec(path.clone(), x0, w0, Integrator::Rk4);
                let radius = if start == "crowded" { 3.2 } else { 1.35 };
                (s.d_opt, s.r, s.r_top, s.big_r, s.d) =
                    (0.9 * gap, 0.5 * gap, 0.1 * gap, radius * gap, 0.5 * gap);
                s.dt = 0.05;
                s.repulsion = kind;
                let steps = 24u64;
                let reference = match s.build().unwrap() {
                    AnyPointSim::D2(g) => general_rk4(&g, steps + 1),
                    AnyPointSim::D3(g) => general_rk4(&g, steps + 1),
                };
                for (every, threads) in
                    [(1, threads[0]), (5, threads[1]), (steps, threads[2]), (1, threads[1])]
                {
                    let label = format!("case {case} {start} n {n} every {every} threads {threads:?}");
                    let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                    let mut frames = sim.frames(64);
                    sim.advance(steps, every, &mut frames).unwrap();
                    sim.snapshot(&mut frames);
                    let rows = (0..steps as usize).step_by(every as usize).chain([steps as usize]);
                    assert!(frame_bits(&frames) == frame_bits(&rows_of(&reference, rows)), "{label}");
                    // A recorder without slots records the same.
                    let mut sim = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                    let mut by_row = ByRow(sim.frames(64));
                    sim.advance(steps, every, &mut by_row).unwrap();
                    sim.snapshot(&mut by_row);
                    assert!(frame_bits(&by_row.0) == frame_bits(&frames), "{label}: rows by `record`");
                    // Held calls (the binding's), the last row from the sorted storage.
                    let mut held = PointSimSpec { threads, ..s.clone() }.build().unwrap();
                    let mut held_frames = held.frames(64);
                    for k in [1, 10, 13] {
                        held.advance_held(k, every, &mut held_frames).unwrap();
                    }
                    held.snapshot(&mut held_frames);
                    assert!(frame_bits(&held_frames) == frame_bits(&frames), "{label}: held calls");
                }
                let w = |k: usize| &reference.w[k * n..(k + 1) * n];
                let order = |k: usize| {
                    let mut ids: Vec<usize> = (0..n).collect();
                    ids.sort_by(|&a, &b| w(k)[a].total_cmp(&w(k)[b]));
                    ids
                };
                reordered += (order(0) != order(steps as usize)) as usize;
            }
        }
    }
    assert!(reordered >= 12, "only {reordered} runs reordered");
}
