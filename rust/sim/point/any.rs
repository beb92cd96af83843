//! [`AnyPointSim`]: a point-robot simulation of either dimension, and the spec's build
//! into one; every method hands on to the [`PointSim`] of its dimension.

use super::*;

/// A point-robot simulation of either dimension.
#[derive(Debug, Clone)]
pub enum AnyPointSim {
    /// Planar.
    D2(PointSim<2>),
    /// In space.
    D3(PointSim<3>),
}

impl PointSimSpec {
    /// Validates the spec and builds the simulation.
    pub fn build(&self) -> CoreResult<AnyPointSim> {
        positive("dt", self.dt)?;
        let n = self.w0.len();
        if n == 0 {
            return Err(CoreError::invalid("robots", "needs at least one robot"));
        }
        if u32::try_from(n).is_err() {
            return Err(CoreError::invalid("robots", format!("at most {} robots, got {n}", u32::MAX)));
        }
        let dim = self.path.dim();
        if self.x0.len() != n * dim {
            return Err(CoreError::invalid(
                "robots.x",
                format!(
                    "needs {n} positions of {dim} coordinates (the path's dimension) to match robots.w, got {} numbers",
                    self.x0.len()
                ),
            ));
        }
        Ok(match &self.path {
            AnyPath::D2(p) => AnyPointSim::D2(PointSim::new(p.clone(), self)?),
            AnyPath::D3(p) => AnyPointSim::D3(PointSim::new(p.clone(), self)?),
        })
    }
}

impl AnyPointSim {
    /// Robots in the platoon.
    pub fn robots(&self) -> usize {
        match self {
            AnyPointSim::D2(s) => s.robots(),
            AnyPointSim::D3(s) => s.robots(),
        }
    }

    /// Dimension of the path's space.
    pub fn dim(&self) -> usize {
        match self {
            AnyPointSim::D2(_) => 2,
            AnyPointSim::D3(_) => 3,
        }
    }

    /// The coordination gain C in use (resolved when automatic).
    pub fn coordination_gain(&self) -> Real {
        match self {
            AnyPointSim::D2(s) => s.field().gains.c,
            AnyPointSim::D3(s) => s.field().gains.c,
        }
    }

    /// Steps taken so far.
    pub fn steps_done(&self) -> u64 {
        match self {
            AnyPointSim::D2(s) => s.steps_done(),
            AnyPointSim::D3(s) => s.steps_done(),
        }
    }

    /// The current state, flat: positions (N x dim), virtual coordinates (N) and w*.
    pub fn state_flat(&self) -> (Vec<Real>, Vec<Real>, Real) {
        fn flat<const D: usize>(s: &State<D>) -> (Vec<Real>, Vec<Real>, Real) {
            (s.x.iter().flat_map(|v| v.iter().copied()).collect(), s.w.clone(), s.target.w_star)
        }
        match self {
            AnyPointSim::D2(s) => flat(s.state()),
            AnyPointSim::D3(s) => flat(s.state()),
        }
    }

    /// Empty frames sized for `rows` rows.
    pub fn frames(&self, rows: usize) -> Frames {
        Frames::with_capacity(self.robots(), self.dim(), rows)
    }

    /// Empty frames sized for `rows` rows, a number that comes from input (see
    /// [`Frames::try_with_capacity`]).
    pub fn try_frames(&self, rows: u128) -> CoreResult<Frames> {
        Frames::try_with_capacity(self.robots(), self.dim(), rows)
    }

    /// See [`PointSim::advance`].
    pub fn advance<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        match self {
            AnyPointSim::D2(s) => s.advance(steps, record_every, frames),
            AnyPointSim::D3(s) => s.advance(steps, record_every, frames),
        }
    }

    /// See [`PointSim::advance_held`].
    pub fn advance_held<R: Recorder + Send>(
        &mut self,
        steps: u64,
        record_every: u64,
        frames: &mut R,
    ) -> CoreResult<()> {
        match self {
            AnyPointSim::D2(s) => s.advance_held(steps, record_every, frames),
            AnyPointSim::D3(s) => s.advance_held(steps, record_every, frames),
        }
    }

    /// See [`PointSim::settle`].
    pub fn settle(&mut self) {
        match self {
            AnyPointSim::D2(s) => s.settle(),
            AnyPointSim::D3(s) => s.settle(),
        }
    }

    /// See [`PointSim::snapshot`].
    pub fn snapshot<R: Recorder>(&mut self, frames: &mut R) {
        match self {
            AnyPointSim::D2(s) => s.snapshot(frames),
            AnyPointSim::D3(s) => s.snapshot(frames),
        }
    }

    /// See [`PointSim::snapshot_last`].
    pub fn snapshot_last<R: Recorder>(&mut self, frames: &mut R) {
        match self {
            AnyPointSim::D2(s) => s.snapshot_last(frames),
            AnyPointSim::D3(s) => s.snapshot_last(frames),
        }
    }

    /// See [`PointSim::defer_start`].
    pub fn defer_start(&mut self, defer: bool) {
        match self {
            AnyPointSim::D2(s) => s.defer_start(defer),
            AnyPointSim::D3(s) => s.defer_start(defer),
        }
    }

    /// See [`PointSim::start_deferred`].
    pub fn start_deferred(&self) -> bool {
        match self {
            AnyPointSim::D2(s) => s.start_deferred(),
            AnyPointSim::D3(s) => s.start_deferred(),
        }
    }

    /// See [`PointSim::start_row`].
    pub fn start_row(&self, x0: &[Real], w0: &[Real], x: &mut [Real], w: &mut [Real]) {
        match self {
            AnyPointSim::D2(s) => s.start_row(x0, w0, x, w),
            AnyPointSim::D3(s) => s.start_row(x0, w0, x, w),
        }
    }

    /// See [`PointSim::stepping`].
    pub fn stepping(&self) -> Option<Stepping> {
        match self {
            AnyPointSim::D2(s) => s.stepping(),
            AnyPointSim::D3(s) => s.stepping(),
        }
    }
}
