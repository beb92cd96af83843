//! Laser range finders: beam geometry, reading conventions and seeded range noise.
//!
//! Conventions (ROS `LaserScan`, Stage): beam `k` of `n > 1` points at
//! `-fov/2 + k * fov/(n-1)` from the sensor's heading, a single beam straight ahead. Each beam
//! is cast from the sensor origin; a beam that hits nothing within `range_max` reads exactly
//! `range_max` (no noise), a hit reads its distance plus optional Gaussian noise, clamped to
//! `[range_min, range_max]` — so obstacles closer than `range_min` (or the sensor starting inside
//! one) read `range_min` ([`MinRangeRule::Clamp`], the default, as ROS drivers publish). Stage's
//! ranger does not enforce `range_min`: a closer hit reads its true distance (0 from inside an
//! obstacle); [`MinRangeRule::Stage`] does the same (noisy readings are then kept in
//! `[0, range_max]`).

use crate::error::{finite, non_negative, num, positive, CoreError, CoreResult};

/// What a hit closer than `range_min` reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MinRangeRule {
    /// `range_min` (readings clamped to `[range_min, range_max]`).
    #[default]
    Clamp,
    /// Its true distance, as Stage reports it (readings kept in `[0, range_max]`).
    Stage,
}

impl MinRangeRule {
    /// The rule's name in scenario files: `"clamp"` or `"stage"`.
    pub fn name(self) -> &'static str {
        match self {
            MinRangeRule::Clamp => "clamp",
            MinRangeRule::Stage => "stage",
        }
    }

    /// The rule named `name`, naming `field` in the error.
    pub fn parse(field: &str, name: &str) -> CoreResult<Self> {
        match name {
            "clamp" => Ok(MinRangeRule::Clamp),
            "stage" => Ok(MinRangeRule::Stage),
            _ => Err(CoreError::invalid(field, format!("must be 'clamp' or 'stage', got '{name}'"))),
        }
    }
}

/// One laser scanner on a robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserSpec {
    /// Pose `[x, y, theta]` of the sensor in the robot frame (metres, radians).
    pub mount: [f64; 3],
    /// Field of view in radians, in `(0, 2 pi]`.
    pub fov: f64,
    /// Number of beams (>= 1).
    pub samples: usize,
    /// Shortest reading (>= 0).
    pub range_min: f64,
    /// Longest reading, also the reading of a beam that hits nothing (> `range_min`).
    pub range_max: f64,
    /// Standard deviation of the Gaussian range noise (>= 0; 0 = exact).
    pub noise_std: f64,
    /// Noise seed; noise depends only on (seed, step, robot, beam).
    pub seed: u64,
    /// What a hit closer than `range_min` reads.
    pub min_range_rule: MinRangeRule,
}

impl Default for LaserSpec {
    /// The reference robot's laser: 180 degrees, 1081 beams, 0 to 30 m, no noise.
    fn default() -> Self {
        LaserSpec {
            mount: [0.0; 3],
            fov: std::f64::consts::PI,
            samples: 1081,
            range_min: 0.0,
            range_max: 30.0,
            noise_std: 0.0,
            seed: 0,
            min_range_rule: MinRangeRule::Clamp,
        }
    }
}

impl LaserSpec {
    /// Checks every field, naming it as `laser.<field>`.
    pub fn validate(&self) -> CoreResult<()> {
        for v in self.mount {
            finite("laser.mount", v)?;
        }
        positive("laser.fov", self.fov)?;
        if self.fov > std::f64::consts::TAU {
            return Err(CoreError::invalid("laser.fov", format!("must be <= 2 pi, got {}", num(self.fov))));
        }
        if self.samples == 0 {
            return Err(CoreError::invalid("laser.samples", "must be >= 1"));
        }
        non_negative("laser.range_min", self.range_min)?;
        finite("laser.range_max", self.range_max)?;
        if self.range_max <= self.range_min {
            return Err(CoreError::invalid(
                "laser.range_max",
                format!("must be > laser.range_min = {}, got {}", num(self.range_min), num(self.range_max)),
            ));
        }
        non_negative("laser.noise_std", self.noise_std)?;
        Ok(())
    }

    /// Angle of beam `k` relative to the sensor heading.
    #[inline]
    pub fn beam_angle(&self, k: usize) -> f64 {
        if self.samples == 1 {
            0.0
        } else {
            -0.5 * self.fov + k as f64 * (self.fov / (self.samples - 1) as f64)
        }
    }

    /// The reading for a cast that hit at `hit` (or nothing), for beam `beam` of `robot`.
    #[inline]
    pub fn reading(&self, hit: Option<f64>, step: u64, robot: usize, beam: usize) -> f32 {
        let Some(r) = hit else {
            return self.range_max as f32;
        };
        let noisy = if self.noise_std > 0.0 {
            r + self.noise_std * gaussian(self.seed, step, robot as u64, beam as u64)
        } else {
            r
        };
        let floor = match self.min_range_rule {
            MinRangeRule::Clamp => self.range_min,
            MinRangeRule::Stage => 0.0,
        };
        noisy.clamp(floor, self.range_max) as f32
    }
}

/// The laser's noise stream (see [`crate::math::gaussian`]).
#[inline]
pub(crate) fn gaussian(seed: u64, step: u64, robot: u64, beam: u64) -> f64 {
    crate::math::gaussian(seed, step, robot, beam)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_laser_validation_names_fields() {
        let ok = LaserSpec::default();
        assert!(ok.validate().is_ok());
        let cases = [
            (LaserSpec { fov: 0.0, ..ok }, "laser.fov"),
            (LaserSpec { fov: 7.0, ..ok }, "laser.fov"),
            (LaserSpec { samples: 0, ..ok }, "laser.samples"),
            (LaserSpec { range_min: -0.1, ..ok }, "laser.range_min"),
            (LaserSpec { range_min: 5.0, range_max: 5.0, ..ok }, "laser.range_max"),
            (LaserSpec { range_max: f64::INFINITY, ..ok }, "laser.range_max"),
            (LaserSpec { noise_std: -1.0, ..ok }, "laser.noise_std"),
            (LaserSpec { mount: [0.0, f64::NAN, 0.0], ..ok }, "laser.mount"),
        ];
        for (spec, want) in cases {
            match spec.validate() {
                Err(CoreError::Invalid { field, .. }) => assert_eq!(field, want),
                other => panic!("{spec:?}: {other:?}"),
            }
        }
        assert!(LaserSpec { fov: std::f64::consts::TAU, ..ok }.validate().is_ok());
    }

    #[test]
    fn world_laser_beam_angles_follow_ros() {
        let s = LaserSpec::default();
        assert_eq!(s.beam_angle(0), -0.5 * std::f64::consts::PI);
        assert!((s.beam_angle(540)).abs() < 1e-15);
        assert!((s.beam_angle(1080) - 0.5 * std::f64::consts::PI).abs() < 1e-15);
        assert_eq!(LaserSpec { samples: 1, ..s }.beam_angle(0), 0.0);
    }

    #[test]
    fn world_laser_readings_clamp() {
        let s = LaserSpec { range_min: 0.5, range_max: 10.0, ..LaserSpec::default() };
        assert_eq!(s.reading(None, 0, 0, 0), 10.0);
        assert_eq!(s.reading(Some(0.0), 0, 0, 0), 0.5);
        assert_eq!(s.reading(Some(3.25), 0, 0, 0), 3.25);
        assert_eq!(s.reading(Some(10.0), 0, 0, 0), 10.0);
        let stage = LaserSpec { min_range_rule: MinRangeRule::Stage, ..s };
        assert_eq!(stage.reading(None, 0, 0, 0), 10.0);
        assert_eq!(stage.reading(Some(0.0), 0, 0, 0), 0.0);
        assert_eq!(stage.reading(Some(0.25), 0, 0, 0), 0.25);
        assert_eq!(stage.reading(Some(3.25), 0, 0, 0), 3.25);
        let noisy = LaserSpec { noise_std: 1.0, ..stage };
        assert!((0..100).all(|k| (0.0..=10.0).contains(&noisy.reading(Some(0.01), 0, 0, k))));
        assert_eq!(MinRangeRule::parse("f", "stage").unwrap(), MinRangeRule::Stage);
        assert_eq!(MinRangeRule::parse("f", MinRangeRule::Clamp.name()).unwrap(), MinRangeRule::Clamp);
        assert!(MinRangeRule::parse("f", "nan").is_err());
    }

    #[test]
    fn world_gaussian_is_standard_normal() {
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|i| gaussian(7, i / 1000, 3, i % 1000)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        // 5 sigma: sd(mean) = 1/sqrt(n) ~ 0.0022, sd(var) ~ sqrt(2/n) ~ 0.0032.
        assert!(mean.abs() < 0.012, "{mean}");
        assert!((var - 1.0).abs() < 0.016, "{var}");
        let within1 = xs.iter().filter(|x| x.abs() < 1.0).count() as f64 / n as f64;
        assert!((within1 - 0.6827).abs() < 0.006, "{within1}");
        assert_eq!(gaussian(7, 1, 2, 3), gaussian(7, 1, 2, 3));
        assert_ne!(gaussian(7, 1, 2, 3), gaussian(8, 1, 2, 3));
    }
}
