//! The Euler loop for platoons of up to [`WIDTH`] robots, one robot per AVX2 vector lane.
//!
//! A 3-robot rollout is a chain of dependent steps: each needs the last one's w. Written per
//! robot, the pair sums, the field and the update add a few tens of instructions per robot to
//! that chain's cost; here every one of them is one vector instruction for all robots (the
//! state in structure-of-arrays form, one `F64x4` per coordinate), so a step for 2, 3 or 4
//! robots costs about what a step for one does. (The compiler does not vectorise the lane-wise
//! scalar form of this loop by itself: it keeps the alpha function's branches, which guard a
//! division.) Every number is computed with the same IEEE operations in the same order as by
//! [`crate::field::Field::velocities`], [`crate::neighbors::pair_sums`] and
//! [`crate::integrate::euler_step`] (no fused multiply-adds), so results are bit-identical to
//! the general loop (tested in `sim::point`).
//!
//! Platoons of up to [`MAX_ROBOTS`] (those that sum over all pairs) step in [`run_groups`]:
//! the robots [`WIDTH`] to a vector, the pushes within a group as above, those between two
//! groups as a 4 x 4 block (one vector per robot of the later group, transposed for the
//! later group's sums), each robot's terms still summed in ascending partner order.

#![cfg(target_arch = "x86_64")]

use crate::field::Field;
use crate::integrate::State;
use crate::lane::{Avx2, F64x4, Lane, Mask4};
use crate::law;
use crate::math::{Real, Vector, LANES};
use crate::path::Path;
use crate::repulsion::{Repulsion, RepulsionKind};
use crate::sim::clock::{drive, Clock};
use crate::sim::record::{LaneRow, Recorder, Row};

/// Robots (lanes) of the loop: one AVX2 vector of f64, one [`LaneRow`] when recorded.
pub(crate) const WIDTH: usize = crate::lane::WIDTH;
const _: () = assert!(WIDTH == crate::sim::record::LANE_ROW);

/// What the loop left: the step reached and whether every value stayed finite.
pub(crate) struct Done {
    pub step: u64,
    pub finite: bool,
}

pub(crate) use crate::cpu::available;

/// The pushes alpha(|d|) sign(d), d = wrap(w_i - w_k), of robots i (the lanes of `wi`) on
/// robots k (those of `wk`), for i < k: [`law::push`], the push of `neighbors::pair_sums`.
#[inline(always)]
fn push<const PAPER: bool>(rep: &Repulsion, wi: F64x4, wk: F64x4, period: Option<Real>) -> F64x4 {
    law::push(PAPER, &rep.radii(wi), law::wrap_opt(wi - wk, period))
}

/// The pushes of the pairs (i, k), i < k, in two vectors: (0, 1), (0, 2), (0, 3), (1, 2) and
/// (1, 3), (2, 3): alpha(|d|) sign(d), d = wrap(w_i - w_k) (`neighbors::pair_sums`), zero for
/// pairs with a padding lane (`valid`), the second vector not computed for 3 robots or fewer.
#[inline(always)]
fn pushes<const PAPER: bool>(
    rep: &Repulsion,
    w: F64x4,
    period: Option<Real>,
    n: usize,
    valid: &[Mask4; 2],
) -> [F64x4; 2] {
    // Lane selectors: (i0, i1, i2, i3) as 2-bit fields, lowest first.
    let low = push::<PAPER>(rep, w.permute::<0b01_00_00_00>(), w.permute::<0b10_11_10_01>(), period);
    let high = if n > 3 {
        push::<PAPER>(rep, w.permute::<0b00_00_10_01>(), w.permute::<0b00_00_11_11>(), period)
    } else {
        w.splat(0.0)
    };
    [low.keep(valid[0]), high.keep(valid[1])]
}

/// mu_i of every lane from the pair pushes: robot i receives +push from the pairs (i, k) and
/// -push from the pairs (k, i), summed in ascending k, as in `neighbors::pair_sums`.
#[inline(always)]
fn pair_sums<const PAPER: bool>(
    rep: &Repulsion,
    w: F64x4,
    period: Option<Real>,
    n: usize,
    valid: &[Mask4; 2],
) -> F64x4 {
    if n < 2 {
        return w.splat(0.0);
    }
    let [p, q] = pushes::<PAPER>(rep, w, period, n, valid);
    // Partners in ascending order: robot 0 gets p01, p02, p03; robot 1 -p01, p12, p13;
    // robot 2 -p02, -p12, p23; robot 3 -p03, -p13, -p23.
    let first = p.permute::<0b10_01_00_00>().negate_where([false, true, true, true]);
    let second = p
        .permute::<0b11_11_11_01>()
        .blend::<0b1000>(q.permute::<0b00_00_00_00>())
        .negate_where([false, false, true, true]);
    let third = q
        .permute::<0b01_01_00_00>()
        .blend::<0b0001>(p.permute::<0b10_10_10_10>())
        .negate_where([false, false, false, true]);
    // The final + 0 turns a sum of -0 terms into the +0 that `pair_sums` leaves when it skips
    // zero terms; it changes no other value.
    first + second + third + w.splat(0.0)
}

/// Runs `steps` Euler steps of the `n <= WIDTH` robots of `state` under `field` (`path` is its
/// path as the concrete type), recording every state whose step index (from `step`) is a
/// multiple of `every`. Stops after the first step that leaves a non-finite value.
///
/// # Safety
/// The CPU must support AVX2 ([`available`]).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn run<const D: usize, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    // `run_with` is AVX2 code, as this function is: a safe call.
    match field.repulsion.kind {
        RepulsionKind::Bounded => {
            run_with::<D, false, P, R>(field, path, state, dt, step, steps, every, frames)
        }
        RepulsionKind::Paper => run_with::<D, true, P, R>(field, path, state, dt, step, steps, every, frames),
    }
}

/// [`run`] with the repulsion's form fixed (AVX2 code: a safe `#[target_feature]` function,
/// which only AVX2 code calls without `unsafe`).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn run_with<const D: usize, const PAPER: bool, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    let n = state.w.len();
    assert!(n <= WIDTH);
    let (g, rep) = (field.gains, field.repulsion);
    let period = path.period();
    // Padding lanes hold robot-free zeros; they never reach a sum or the state.
    let v = Avx2::here();
    let (mut w, mut x) = (v.padded(&state.w), v.coordinates(&state.x));
    let valid: [bool; WIDTH] = std::array::from_fn(|l| l < n);
    let robots = v.mask(valid);
    let pairs = [v.mask([n > 1, n > 2, n > 3, n > 2]), v.mask([n > 3, n > 3, false, false])];
    let mut clock = Clock::of(&state.target, step, every, dt);
    let finite = drive(&mut clock, steps, |c| {
        let mu = pair_sums::<PAPER>(&rep, w, period, n, &pairs);
        let mut wl = [0.0; LANES];
        wl[..WIDTH].copy_from_slice(&w.to_array());
        let (f, df) = path.eval_lanes_inline(&wl);
        let (f, df) = (v.coordinates(&f[..WIDTH]), v.coordinates(&df[..WIDTH]));
        let law = law::terms(&g.lanes(w), &x, w, &f, &df, w.splat(c.w_star), period, mu);
        let (ux, uw, repulsion, phi) = (law.ux, law.uw, law.repulsion, law.phi);
        if c.records() {
            let (xs, ps) = (x.map(|c| c.to_array()), phi.map(|c| c.to_array()));
            frames.record_lanes(&LaneRow {
                n,
                t: c.t(),
                x: &xs,
                w: &w.to_array(),
                w_star: c.w_star,
                repulsion: &repulsion.to_array(),
                phi: &ps,
            });
        }
        let probe;
        (x, w, probe) = law::euler_update(&x, w, &ux, uw, w.splat(dt), period);
        // Padding lanes do not count.
        law::non_finite(probe).and(robots).bits() == 0
    });
    let (wa, xa) = (w.to_array(), x.map(|c| c.to_array()));
    for (i, (xi, wi)) in state.x.iter_mut().zip(&mut state.w).enumerate() {
        *wi = wa[i];
        *xi = Vector::<D>::from_fn(|d, _| xa[d][i]);
    }
    state.target = clock.target();
    Done { step: clock.step, finite }
}

/// Robots the grouped loop ([`run_groups`]) steps at most: [`GROUPS`] vectors of [`WIDTH`].
pub(crate) const MAX_ROBOTS: usize = GROUPS * WIDTH;
const GROUPS: usize = 8;
const _: () = assert!(MAX_ROBOTS == crate::neighbors::BRUTE_FORCE_MAX && LANES == 2 * WIDTH);

/// Lane `K` of `v` in every lane.
#[inline(always)]
fn broadcast<const K: usize>(v: F64x4) -> F64x4 {
    match K {
        0 => v.permute::<0b00_00_00_00>(),
        1 => v.permute::<0b01_01_01_01>(),
        2 => v.permute::<0b10_10_10_10>(),
        _ => v.permute::<0b11_11_11_11>(),
    }
}

/// `acc + t` in the lanes of `ADD`'s zero bits, `acc - t` in those of its one bits: the
/// `mu[i] += push` and `mu[k] -= push` of `neighbors::pair_sums`, the same IEEE operations.
#[inline(always)]
fn add_sub<const SUB: i32>(acc: F64x4, t: F64x4) -> F64x4 {
    (acc + t).blend::<SUB>(acc - t)
}

/// `acc` (the sums of group's robots so far) plus the pushes among the group's first `n`
/// robots, each robot's in ascending partner order (`valid`: [`pushes`]' pair masks).
#[inline(always)]
fn in_group<const PAPER: bool>(
    rep: &Repulsion,
    w: F64x4,
    period: Option<Real>,
    n: usize,
    valid: &[Mask4; 2],
    acc: F64x4,
) -> F64x4 {
    if n < 2 {
        return acc;
    }
    let [p, q] = pushes::<PAPER>(rep, w, period, n, valid);
    // As in `pair_sums` (this module's): robot 0 gets p01, p02, p03; robot 1 -p01, p12,
    // p13; robot 2 -p02, -p12, p23; robot 3 -p03, -p13, -p23.
    let first = p.permute::<0b10_01_00_00>();
    let second = p.permute::<0b11_11_11_01>().blend::<0b1000>(q.permute::<0b00_00_00_00>());
    let third = q.permute::<0b01_01_00_00>().blend::<0b0001>(p.permute::<0b10_10_10_10>());
    let acc = add_sub::<0b1110>(acc, first);
    let acc = add_sub::<0b1100>(acc, second);
    add_sub::<0b1000>(acc, third)
}

/// The pushes between the robots i of an earlier group (`w_lo`) and the first `n` robots k of a
/// later one (`w_hi`): added to `mu_lo` in ascending k, subtracted from `mu_hi` in ascending i.
#[inline(always)]
fn across<const PAPER: bool>(
    rep: &Repulsion,
    w_lo: F64x4,
    w_hi: F64x4,
    n: usize,
    period: Option<Real>,
    mu_lo: &mut F64x4,
    mu_hi: &mut F64x4,
) {
    // Pushes of robots k past `n` (padding) stay zero: they only reach padding lanes.
    let mut b = [w_lo.splat(0.0); WIDTH];
    b[0] = push::<PAPER>(rep, w_lo, broadcast::<0>(w_hi), period);
    if n > 1 {
        b[1] = push::<PAPER>(rep, w_lo, broadcast::<1>(w_hi), period);
    }
    if n > 2 {
        b[2] = push::<PAPER>(rep, w_lo, broadcast::<2>(w_hi), period);
    }
    if n > 3 {
        b[3] = push::<PAPER>(rep, w_lo, broadcast::<3>(w_hi), period);
    }
    let mut acc = *mu_lo;
    for bk in &b[..n] {
        acc = acc + *bk;
    }
    *mu_lo = acc;
    let mut acc = *mu_hi;
    for bi in F64x4::transpose(b) {
        acc = acc - bi;
    }
    *mu_hi = acc;
}

/// mu of every robot of `n`, in groups of [`WIDTH`] (`w`), summed as `neighbors::pair_sums`
/// sums them: robot i's terms in ascending partner order, from +0.
#[inline(always)]
fn group_sums<const PAPER: bool>(
    rep: &Repulsion,
    w: &[F64x4; GROUPS],
    n: usize,
    period: Option<Real>,
    in_last: &[Mask4; 2],
) -> [F64x4; GROUPS] {
    let groups = n.div_ceil(WIDTH);
    let v = w[0].token();
    let full = [v.mask([true; WIDTH]), v.mask([true, true, false, false])];
    let mut mu = [v.splat(0.0); GROUPS];
    // Group lo's robots have their terms from earlier groups when its turn comes (`across`,
    // in ascending lo); then those within the group, then those of later groups.
    for lo in 0..groups {
        let size = (n - lo * WIDTH).min(WIDTH);
        let valid = if size < WIDTH { in_last } else { &full };
        mu[lo] = in_group::<PAPER>(rep, w[lo], period, size, valid, mu[lo]);
        for hi in lo + 1..groups {
            let (below, above) = mu.split_at_mut(hi);
            let size = (n - hi * WIDTH).min(WIDTH);
            across::<PAPER>(rep, w[lo], w[hi], size, period, &mut below[lo], &mut above[0]);
        }
    }
    mu
}

/// [`run`] for platoons of up to [`MAX_ROBOTS`] robots, [`WIDTH`] to a vector: the pair sums by
/// groups ([`group_sums`]), the path two groups to an `eval_lanes` call; the same bits.
///
/// # Safety
/// The CPU must support AVX2 ([`available`]).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn run_groups<const D: usize, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    // `groups_with` is AVX2 code, as this function is: a safe call.
    match field.repulsion.kind {
        RepulsionKind::Bounded => {
            groups_with::<D, false, P, R>(field, path, state, dt, step, steps, every, frames)
        }
        RepulsionKind::Paper => {
            groups_with::<D, true, P, R>(field, path, state, dt, step, steps, every, frames)
        }
    }
}

/// [`run_groups`] with the repulsion's form fixed (AVX2 code, as [`run_with`]).
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn groups_with<const D: usize, const PAPER: bool, P: Path<D> + ?Sized, R: Recorder>(
    field: &Field<D>,
    path: &P,
    state: &mut State<D>,
    dt: Real,
    step: u64,
    steps: u64,
    every: u64,
    frames: &mut R,
) -> Done {
    let n = state.w.len();
    assert!((1..=MAX_ROBOTS).contains(&n));
    let groups = n.div_ceil(WIDTH);
    let last = n - (groups - 1) * WIDTH;
    let (g, rep) = (field.gains, field.repulsion);
    let period = path.period();
    // Padding lanes (past robot n - 1 in the last group) start at zeros, receive no pushes
    // and never reach a sum, a row or the state.
    let v = Avx2::here();
    let (mut w, mut x) = ([v.splat(0.0); GROUPS], [[v.splat(0.0); D]; GROUPS]);
    for h in 0..groups {
        let robots = h * WIDTH..(h * WIDTH + WIDTH).min(n);
        w[h] = v.padded(&state.w[robots.clone()]);
        x[h] = v.coordinates(&state.x[robots]);
    }
    let in_last =
        [v.mask([last > 1, last > 2, last > 3, last > 2]), v.mask([last > 3, last > 3, false, false])];
    let robots_last = v.mask(std::array::from_fn(|l| l < last));
    let zero = Vector::<D>::zeros();
    // A recorded row, robot by robot (padding past n).
    let (mut xs, mut ws, mut reps, mut phis) =
        ([zero; MAX_ROBOTS], [0.0; MAX_ROBOTS], [0.0; MAX_ROBOTS], [zero; MAX_ROBOTS]);
    let (mut ux, mut uw) = ([[v.splat(0.0); D]; GROUPS], [v.splat(0.0); GROUPS]);
    let mut clock = Clock::of(&state.target, step, every, dt);
    let finite = drive(&mut clock, steps, |clock| {
        let mu = group_sums::<PAPER>(&rep, &w, n, period, &in_last);
        for c in 0..groups.div_ceil(2) {
            let (h, pair) = (2 * c, 2 * c + 1 < groups);
            let mut wl = [0.0; LANES];
            wl[..WIDTH].copy_from_slice(&w[h].to_array());
            if pair {
                wl[WIDTH..].copy_from_slice(&w[h + 1].to_array());
            }
            let (f, df) = path.eval_lanes_inline(&wl);
            for (k, h) in (h..groups.min(h + 2)).enumerate() {
                let lanes = k * WIDTH..(k + 1) * WIDTH;
                let (f, df) = (v.coordinates(&f[lanes.clone()]), v.coordinates(&df[lanes]));
                let law =
                    law::terms(&g.lanes(w[h]), &x[h], w[h], &f, &df, v.splat(clock.w_star), period, mu[h]);
                (ux[h], uw[h]) = (law.ux, law.uw);
                if clock.records() {
                    let (wa, ra) = (w[h].to_array(), law.repulsion.to_array());
                    let (xa, pa) = (x[h].map(|c| c.to_array()), law.phi.map(|c| c.to_array()));
                    for l in 0..WIDTH {
                        let i = h * WIDTH + l;
                        (ws[i], reps[i]) = (wa[l], ra[l]);
                        xs[i] = Vector::<D>::from_fn(|d, _| xa[d][l]);
                        phis[i] = Vector::<D>::from_fn(|d, _| pa[d][l]);
                    }
                }
            }
        }
        if clock.records() {
            frames.record(&Row {
                t: clock.t(),
                x: &xs[..n],
                w: &ws[..n],
                w_star: clock.w_star,
                repulsion: &reps[..n],
                phi: &phis[..n],
            });
        }
        let mut bad = v.mask([false; WIDTH]);
        for h in 0..groups {
            let probe;
            (x[h], w[h], probe) = law::euler_update(&x[h], w[h], &ux[h], uw[h], v.splat(dt), period);
            let probe = law::non_finite(probe);
            // Padding lanes do not count.
            bad = bad.or(if h + 1 == groups { probe.and(robots_last) } else { probe });
        }
        bad.bits() == 0
    });
    for h in 0..groups {
        let (wa, xa) = (w[h].to_array(), x[h].map(|c| c.to_array()));
        for l in 0..WIDTH.min(n - h * WIDTH) {
            let i = h * WIDTH + l;
            state.w[i] = wa[l];
            state.x[i] = Vector::<D>::from_fn(|d, _| xa[d][l]);
        }
    }
    state.target = clock.target();
    Done { step: clock.step, finite }
}
