//! Running summaries: the figures of `platoon.metrics.summary`, computed on the recorded rows
//! as they come, so a sweep of many rollouts need not keep their trajectories.

use super::record::{Recorder, Row};
use crate::law;
use crate::math::Real;

/// What a run achieved (distances in m, angles in rad, times in s), as `metrics.Summary`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Max over robots of |x - f(w)| at the last row.
    pub final_path_error: Real,
    /// Max of the same over the tail rows.
    pub tail_path_error: Real,
    /// Smallest neighbour gap at the last row (NaN for one robot).
    pub final_gap_min: Real,
    /// Largest neighbour gap at the last row (NaN for one robot).
    pub final_gap_max: Real,
    /// Max |gap - d_opt| at the last row (0 for one robot).
    pub max_gap_error: Real,
    /// Whether who-follows-whom stayed the same over the tail rows.
    pub order_settled: bool,
    /// First time from which every row is within tolerance, NaN if the last row is not.
    pub converged_at: Real,
    /// Mean rate of w over the tail, rad/s.
    pub w_rate: Real,
    /// Time of the last row.
    pub duration: Real,
    /// The paper's claims (`platoon.metrics.properties`): smallest distance in w between any two
    /// robots over the run (NaN for one robot).
    pub min_w_gap: Real,
    /// First time from which every row's smallest w-gap stayed above r (NaN if not at the end).
    pub separation_since: Real,
    /// First time from which the path error stayed below `tol_path` (NaN if not at the end).
    pub path_since: Real,
    /// First time from which every kept neighbour gap stayed within (r, R) (NaN if not at the end).
    pub spacing_since: Real,
    /// Time of the row from which the order (who follows whom) no longer changed.
    pub order_since: Real,
    /// Max over robots of |mean rate of (w_i - w*)| over the tail, rad/s.
    pub rate_error: Real,
    /// First time from which every robot's row-to-row rate against w* stayed within `tol_rate`
    /// (NaN if not at the end).
    pub rate_since: Real,
    /// Claim 1: the path error at the last row is below `tol_path`.
    pub path_pass: bool,
    /// Claim 2: `rate_error < tol_rate`.
    pub rate_pass: bool,
    /// Claim 3: the last row's kept gaps are within (r, R).
    pub spacing_pass: bool,
    /// Claim 4: `min_w_gap > r` (false for one robot: NaN).
    pub separation_pass: bool,
    /// `min_w_gap > r_top`.
    pub separation_top_pass: bool,
    /// The order held from the tail's first row on: `order_since <= ` its time.
    pub order_pass: bool,
}

/// Tolerances and sizes a [`SummaryRecorder`] needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SummarySpec {
    /// Rows the run will record (with the final state).
    pub rows: usize,
    /// Fraction of rows at the end that form the tail.
    pub tail: Real,
    /// Path-error tolerance, m.
    pub tol_path: Real,
    /// Gap tolerance around d_opt, rad.
    pub tol_gap: Real,
    /// The desired gap.
    pub d_opt: Real,
    /// The path's period, `None` when open.
    pub period: Option<Real>,
    /// The target's rate s.
    pub speed: Real,
    /// The repulsion's radius r (separation and spacing bounds).
    pub r: Real,
    /// The bounded form's floor r_top.
    pub r_top: Real,
    /// The neighbourhood radius R (spacing bound).
    pub big_r: Real,
    /// Rate tolerance, rad/s.
    pub tol_rate: Real,
}

/// Updates a [`RunSummary`] row by row.
#[derive(Debug, Clone)]
// Fields visible to the batch lanes (`batch_lanes`), which run the same updates four
// rollouts at a time and hand the state back.
pub struct SummaryRecorder {
    pub(crate) spec: SummarySpec,
    pub(crate) first_tail: usize,
    pub(crate) row: usize,
    pub(crate) t_tail: Real,
    pub(crate) t_last: Real,
    pub(crate) last_err: Real,
    pub(crate) tail_err: Real,
    pub(crate) candidate: Option<Real>,
    pub(crate) gap_min: Real,
    pub(crate) gap_max: Real,
    pub(crate) gap_err: Real,
    pub(crate) reference: Vec<usize>,
    pub(crate) settled: bool,
    pub(crate) rel_prev: Vec<Real>,
    pub(crate) rel_sum: Vec<Real>,
    /// The equilibrium's gaps, sorted, that convergence compares the sorted gaps with (`None`:
    /// d_opt). Rollouts with targets are summarised one at a time, not in the batch lanes.
    pub(crate) targets: Option<Vec<Real>>,
    // The properties' running state (see `RunSummary`): candidates as `converged_at`'s.
    pub(crate) min_gap: Real,
    pub(crate) sep_since: Option<Real>,
    pub(crate) path_since: Option<Real>,
    pub(crate) spacing_since: Option<Real>,
    pub(crate) rate_since: Option<Real>,
    pub(crate) order_since: Real,
    /// The last row's order, as `reference` holds it.
    pub(crate) order_prev: Vec<usize>,
    /// The last row's w_i - w* (every row, not only the tail's).
    pub(crate) rel_last: Vec<Real>,
    pub(crate) t_prev: Real,
    order: Vec<usize>,
    now: Vec<usize>,
    follow: Vec<usize>,
    gaps: Vec<Real>,
    /// The gaps' ranks, for the equilibrium's targets (kept between rows).
    gap_rank: Vec<usize>,
}

impl SummaryRecorder {
    /// A recorder for a run of `spec.rows` rows.
    pub fn new(spec: SummarySpec) -> Self {
        let rows = spec.rows.max(1);
        // As metrics.summary: int(rows * (1 - tail)), at most the last row.
        let first_tail = ((rows as Real * (1.0 - spec.tail)) as usize).min(rows - 1);
        SummaryRecorder {
            spec,
            first_tail,
            row: 0,
            t_tail: 0.0,
            t_last: 0.0,
            last_err: 0.0,
            tail_err: 0.0,
            candidate: None,
            gap_min: Real::NAN,
            gap_max: Real::NAN,
            gap_err: 0.0,
            reference: Vec::new(),
            settled: true,
            rel_prev: Vec::new(),
            rel_sum: Vec::new(),
            targets: None,
            min_gap: Real::NAN,
            sep_since: None,
            path_since: None,
            spacing_since: None,
            rate_since: None,
            order_since: Real::NAN,
            order_prev: Vec::new(),
            rel_last: Vec::new(),
            t_prev: 0.0,
            order: Vec::new(),
            now: Vec::new(),
            follow: Vec::new(),
            gaps: Vec::new(),
            gap_rank: Vec::new(),
        }
    }

    /// A recorder whose convergence compares the gaps (sorted) with `targets` (an
    /// equilibrium's N - 1 gaps, any order) instead of d_opt; `max_gap_error` stays from d_opt.
    pub fn with_targets(spec: SummarySpec, targets: Option<Vec<Real>>) -> Self {
        let mut rec = SummaryRecorder::new(spec);
        rec.targets = targets.map(|mut t| {
            t.sort_by(Real::total_cmp);
            t
        });
        rec
    }

    /// The figures so far (complete once every row was recorded).
    pub fn summary(&self) -> RunSummary {
        let span = self.t_last - self.t_tail;
        let w_rate = if span > 0.0 && !self.rel_sum.is_empty() {
            let mean = self.rel_sum.iter().map(|r| r / span).sum::<Real>() / self.rel_sum.len() as Real;
            self.spec.speed + mean
        } else {
            Real::NAN
        };
        let rate_error = if span > 0.0 && !self.rel_sum.is_empty() {
            self.rel_sum.iter().map(|r| (r / span).abs()).fold(0.0, Real::max)
        } else {
            Real::NAN
        };
        let spec = &self.spec;
        RunSummary {
            min_w_gap: self.min_gap,
            separation_since: self.sep_since.unwrap_or(Real::NAN),
            path_since: self.path_since.unwrap_or(Real::NAN),
            spacing_since: self.spacing_since.unwrap_or(Real::NAN),
            order_since: self.order_since,
            rate_error,
            rate_since: self.rate_since.unwrap_or(Real::NAN),
            path_pass: self.last_err < spec.tol_path,
            rate_pass: rate_error < spec.tol_rate,
            spacing_pass: self.spacing_since.is_some(),
            separation_pass: self.min_gap > spec.r,
            separation_top_pass: self.min_gap > spec.r_top,
            order_pass: self.order_since <= self.t_tail && self.row > self.first_tail,
            final_path_error: self.last_err,
            tail_path_error: self.tail_err,
            final_gap_min: self.gap_min,
            final_gap_max: self.gap_max,
            max_gap_error: self.gap_err,
            order_settled: self.settled,
            converged_at: self.candidate.unwrap_or(Real::NAN),
            w_rate,
            duration: self.t_last,
        }
    }

    /// Sorts by w (ties by index) and measures the neighbour gaps, dropping the largest
    /// circular gap on a closed path; fills `order` and `gaps`.
    fn measure_gaps(&mut self, w: &[Real]) {
        let n = w.len();
        // From the last row's order: one total order (w, then index), so the same result
        // from any start, and a formed platoon's rows sort in one pass (the sort is adaptive)
        // instead of from index order each row.
        if self.order.len() != n {
            self.order.clear();
            self.order.extend(0..n);
        }
        self.order.sort_by(|&a, &b| w[a].total_cmp(&w[b]).then(a.cmp(&b)));
        self.gaps.clear();
        for k in 1..n {
            self.gaps.push(w[self.order[k]] - w[self.order[k - 1]]);
        }
        if let (Some(p), true) = (self.spec.period, n >= 2) {
            self.gaps.push(w[self.order[0]] + p - w[self.order[n - 1]]);
            // np.argmax: the first largest.
            let big = (0..self.gaps.len()).fold(0, |b, k| if self.gaps[k] > self.gaps[b] { k } else { b });
            self.gaps.remove(big);
        }
    }
}

impl SummaryRecorder {
    /// The properties' updates for a row whose gaps `measure_gaps` measured (the order in
    /// `order`, `gap_min` and `gap_max` set): as `platoon.properties` computes them.
    fn record_properties(&mut self, t: Real, w: &[Real], w_star: Real, err: Real) {
        let spec = self.spec;
        let n = w.len();
        fn held(since: &mut Option<Real>, ok: bool, t: Real) {
            if ok {
                since.get_or_insert(t);
            } else {
                *since = None;
            }
        }
        self.min_gap = self.min_gap.min(self.gap_min);
        held(&mut self.sep_since, self.gap_min > spec.r, t);
        held(&mut self.path_since, err < spec.tol_path, t);
        held(&mut self.spacing_since, self.gap_min > spec.r && self.gap_max < spec.big_r, t);
        self.now.clear();
        match spec.period {
            Some(_) => {
                self.now.resize(n, 0);
                for k in 0..n {
                    self.now[self.order[k]] = self.order[(k + 1) % n];
                }
            }
            None => self.now.extend_from_slice(&self.order),
        }
        if self.row == 0 || self.now != self.order_prev {
            self.order_since = t;
            std::mem::swap(&mut self.now, &mut self.order_prev);
        }
        if self.row == 0 {
            self.rel_last.clear();
            self.rel_last.extend(w.iter().map(|wi| wi - w_star));
        } else {
            let mut dev: Real = 0.0;
            for (last, wi) in self.rel_last.iter_mut().zip(w) {
                let rel = wi - w_star;
                let d = rel - *last;
                dev = dev.max(law::wrap_opt(d, spec.period).abs());
                *last = rel;
            }
            held(&mut self.rate_since, dev / (t - self.t_prev) < spec.tol_rate, t);
        }
        self.t_prev = t;
    }
}

impl Recorder for SummaryRecorder {
    fn record<const D: usize>(&mut self, row: &Row<'_, D>) {
        let spec = self.spec;
        let (t, w) = (row.t, row.w);
        let n = w.len();
        // max_i |phi_i| as sqrt(max_i |phi_i|^2): sqrt is correctly rounded, so monotone, and
        // NaNs drop out of the max either way; one square root per row, not one per robot.
        let err = row.phi.iter().map(|e| e.norm_squared()).fold(0.0, Real::max).sqrt();
        self.measure_gaps(w);
        let gap_err = self.gaps.iter().map(|g| (g - spec.d_opt).abs()).fold(0.0, Real::max);
        let judged = match &self.targets {
            None => gap_err,
            Some(t) => {
                // The gaps' ranks from the last row's (the sort is adaptive: a formed
                // platoon's gaps keep their ranks); equal gaps swapped give the same values.
                let (gaps, rank) = (&self.gaps, &mut self.gap_rank);
                if rank.len() != gaps.len() {
                    rank.clear();
                    rank.extend(0..gaps.len());
                }
                rank.sort_by(|&a, &b| gaps[a].total_cmp(&gaps[b]));
                // A NaN gap never passes (as numpy's max of NaN, then the comparison).
                let mut worst: Real = 0.0;
                for (g, e) in rank.iter().map(|&k| gaps[k]).zip(t) {
                    let d = (g - e).abs();
                    if d.is_nan() {
                        worst = Real::NAN;
                        break;
                    }
                    worst = worst.max(d);
                }
                worst
            }
        };
        if err < spec.tol_path && judged < spec.tol_gap {
            self.candidate.get_or_insert(t);
        } else {
            self.candidate = None;
        }
        self.last_err = err;
        self.gap_err = gap_err;
        self.gap_min = self.gaps.iter().copied().fold(Real::NAN, Real::min);
        self.gap_max = self.gaps.iter().copied().fold(Real::NAN, Real::max);
        self.record_properties(t, w, row.w_star, err);
        if self.row >= self.first_tail {
            self.tail_err = if self.row == self.first_tail { err } else { self.tail_err.max(err) };
            // Who follows whom (closed paths) or the order itself (open paths); once unsettled
            // it stays so, and the order need not be compared again.
            let first = self.row == self.first_tail;
            if first || self.settled {
                self.follow.clear();
                match spec.period {
                    Some(_) => {
                        self.follow.resize(n, 0);
                        for k in 0..n {
                            self.follow[self.order[k]] = self.order[(k + 1) % n];
                        }
                    }
                    None => self.follow.extend_from_slice(&self.order),
                }
            }
            let rel = w.iter().map(|wi| wi - row.w_star);
            if first {
                self.t_tail = t;
                self.reference.clone_from(&self.follow);
                self.rel_prev = rel.collect();
                self.rel_sum = vec![0.0; n];
            } else {
                self.settled = self.settled && self.follow == self.reference;
                for (i, r) in rel.enumerate() {
                    let d = r - self.rel_prev[i];
                    self.rel_sum[i] += law::wrap_opt(d, spec.period);
                    self.rel_prev[i] = r;
                }
            }
        }
        self.t_last = t;
        self.row += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vector;

    /// Records rows of w (one robot each, on a circle of period 2 pi), path errors `err` m, at
    /// t = 0, 1, 2, ... with w* advancing at `speed`.
    fn run(rows: &[Vec<Real>], err: &[Real], speed: Real) -> RunSummary {
        let spec = SummarySpec {
            rows: rows.len(),
            tail: 0.5,
            tol_path: 0.1,
            tol_gap: 0.01,
            d_opt: 0.5,
            period: Some(std::f64::consts::TAU),
            speed,
            r: 0.3,
            r_top: 0.1,
            big_r: 0.75,
            tol_rate: 0.05,
        };
        let mut rec = SummaryRecorder::new(spec);
        for (k, w) in rows.iter().enumerate() {
            let n = w.len();
            let phi = vec![Vector::<2>::new(err[k], 0.0); n];
            let x = vec![Vector::<2>::zeros(); n];
            let t = k as Real;
            let row = Row { t, x: &x, w, w_star: speed * t, repulsion: &vec![0.0; n], phi: &phi };
            rec.record(&row);
        }
        rec.summary()
    }

    #[test]
    fn properties_of_hand_made_rows() {
        // Three robots: robots 1 and 2 swap at row 1 (the order changes there and at row 2, when
        // they swap back), come within 0.2 rad of each other at row 2, then sit 0.5 apart
        // moving with the target (s = 0: w fixed).
        let rows = vec![
            vec![0.0, 0.5, 1.0],
            vec![0.0, 1.0, 0.5],
            vec![0.0, 0.4, 0.6],
            vec![0.0, 0.5, 1.0],
            vec![0.0, 0.5, 1.0],
            vec![0.0, 0.5, 1.0],
        ];
        let s = run(&rows, &[1.0, 1.0, 0.05, 0.2, 0.05, 0.05], 0.0);
        assert!((s.min_w_gap - 0.2).abs() < 1e-12, "{}", s.min_w_gap);
        assert_eq!(s.separation_since, 3.0);
        assert!(!s.separation_pass && s.separation_top_pass);
        assert_eq!(s.order_since, 2.0);
        // The tail is rows 3..: the order held from row 2 on.
        assert!(s.order_pass);
        assert_eq!(s.path_since, 4.0);
        assert!(s.path_pass);
        assert_eq!(s.spacing_since, 3.0);
        assert!(s.spacing_pass);
        // Rows 2 -> 3 move robots 1 and 2 by 0.1 and 0.4 rad in 1 s: over tol_rate.
        assert_eq!(s.rate_since, 4.0);
        assert_eq!(s.rate_error, 0.0);
        assert!(s.rate_pass);
    }

    #[test]
    fn rate_against_a_moving_target_across_the_seam() {
        // Two robots riding with w* = 3 t, wrapped to [-pi, pi]; the second drifts 0.02 rad/s.
        let p = std::f64::consts::TAU;
        let wrap1 = |v: Real| v - p * (v / p).round();
        let rows: Vec<Vec<Real>> = (0..5)
            .map(|k| vec![wrap1(3.0 * k as Real), wrap1(3.0 * k as Real + 1.0 + 0.02 * k as Real)])
            .collect();
        let s = run(&rows, &[0.0; 5], 3.0);
        assert!((s.rate_error - 0.02).abs() < 1e-9, "{}", s.rate_error);
        assert!(s.rate_pass && s.rate_since == 1.0);
        assert!(s.order_pass && s.order_since == 0.0);
    }
}
