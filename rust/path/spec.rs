//! `PathSpec`: the validated description of a path, from which the path is built.

use super::curves::*;
use super::expr::Expr;
use super::expression::ExpressionPath;
use super::AnyPath;
use crate::error::{finite, positive, CoreError, CoreResult};
use crate::math::{Real, Vector};
use std::sync::Arc;

/// The kinds of path and their parameters, as a scenario's `[path]` table names them.
#[derive(Debug, Clone, PartialEq)]
pub enum PathSpec {
    /// `type = "circle"`.
    Circle {
        /// Centre (x, y).
        center: [Real; 2],
        /// Radius, m.
        radius: Real,
    },
    /// `type = "ellipse"`.
    Ellipse {
        /// Centre (x, y).
        center: [Real; 2],
        /// Semi-axis a, m.
        a: Real,
        /// Semi-axis b, m.
        b: Real,
        /// Rotation, rad.
        rotation: Real,
    },
    /// `type = "lissajous"`: the reference's figure eight.
    Lissajous {
        /// Centre (x, y).
        center: [Real; 2],
        /// Scale a, m.
        a: Real,
        /// Coefficient b.
        b: Real,
    },
    /// `type = "lissajous_curve"`: (A sin(p w + delta), B sin(q w)).
    LissajousCurve {
        /// Centre (x, y).
        center: [Real; 2],
        /// Amplitude A, m.
        ax: Real,
        /// Amplitude B, m.
        ay: Real,
        /// Integer frequency p.
        p: Real,
        /// Integer frequency q.
        q: Real,
        /// Phase delta, rad.
        delta: Real,
    },
    /// `type = "line"`, 2-D or 3-D by the length of `point`.
    Line {
        /// Point at w = 0.
        point: Vec<Real>,
        /// df/dw.
        direction: Vec<Real>,
    },
    /// `type = "helix"`.
    Helix {
        /// Point on the axis at w = 0.
        center: [Real; 3],
        /// Radius, m.
        radius: Real,
        /// Rise per turn, m.
        pitch: Real,
    },
    /// `type = "lissajous3d"`: a Lissajous knot.
    Lissajous3d {
        /// Centre.
        center: [Real; 3],
        /// Amplitudes.
        amplitude: [Real; 3],
        /// Integer frequencies.
        frequency: [Real; 3],
        /// Phases, rad.
        phase: [Real; 3],
    },
    /// `type = "expression"`: coordinates as strings in w.
    Expression {
        /// f_1(w), f_2(w)[, f_3(w)].
        coords: Vec<String>,
        /// Optional explicit derivatives, one per coordinate.
        derivatives: Vec<Option<String>>,
        /// Period of a closed path; `None` for an open one.
        period: Option<Real>,
        /// Named constants usable in the expressions.
        constants: Vec<(String, Real)>,
    },
}

fn vec_of<const D: usize>(field: &str, v: &[Real]) -> CoreResult<Vector<D>> {
    for &x in v {
        finite(field, x)?;
    }
    if v.len() != D {
        return Err(CoreError::invalid(field, format!("needs {D} numbers, got {}", v.len())));
    }
    Ok(Vector::<D>::from_column_slice(v))
}

fn positive_integer(field: &str, v: Real) -> CoreResult<Real> {
    positive(field, v)?;
    if v.fract() != 0.0 || v > 1e6 {
        return Err(CoreError::invalid(field, format!("must be a positive integer, got {v}")));
    }
    Ok(v)
}

const COORDS: [&str; 3] = ["x", "y", "z"];
const DERIVS: [&str; 3] = ["dx", "dy", "dz"];

fn expression_path<const D: usize>(
    coords: &[String],
    derivatives: &[Option<String>],
    period: Option<Real>,
    constants: &[(String, Real)],
) -> CoreResult<ExpressionPath<D>> {
    let parse = |field: &str, src: &str| {
        Expr::parse(src, constants).map_err(|e| CoreError::Parse {
            field: format!("path.{field}"),
            position: e.position,
            message: e.message,
        })
    };
    let mut cs = Vec::with_capacity(D);
    let mut ds = Vec::with_capacity(D);
    for j in 0..D {
        cs.push(parse(COORDS[j], &coords[j])?);
        ds.push(match derivatives.get(j).and_then(|d| d.as_deref()) {
            Some(src) => Some(parse(DERIVS[j], src)?),
            None => None,
        });
    }
    if let Some(p) = period {
        positive("path.period", p)?;
    }
    Ok(ExpressionPath {
        coords: cs.try_into().expect("D coordinates parsed"),
        derivatives: ds.try_into().expect("D derivatives parsed"),
        period,
    })
}

impl PathSpec {
    /// The `type` name of this spec, as in scenario files.
    pub fn type_name(&self) -> &'static str {
        match self {
            PathSpec::Circle { .. } => "circle",
            PathSpec::Ellipse { .. } => "ellipse",
            PathSpec::Lissajous { .. } => "lissajous",
            PathSpec::LissajousCurve { .. } => "lissajous_curve",
            PathSpec::Line { .. } => "line",
            PathSpec::Helix { .. } => "helix",
            PathSpec::Lissajous3d { .. } => "lissajous3d",
            PathSpec::Expression { .. } => "expression",
        }
    }

    /// Validates every parameter and builds the path.
    pub fn build(&self) -> CoreResult<AnyPath> {
        Ok(match self {
            PathSpec::Circle { center, radius } => AnyPath::D2(Arc::new(Circle {
                center: vec_of("path.center", center)?,
                radius: positive("path.radius", *radius)?,
            })),
            PathSpec::Ellipse { center, a, b, rotation } => AnyPath::D2(Arc::new(Ellipse::new(
                vec_of("path.center", center)?,
                positive("path.a", *a)?,
                positive("path.b", *b)?,
                finite("path.rotation", *rotation)?,
            ))),
            PathSpec::Lissajous { center, a, b } => {
                finite("path.b", *b)?;
                if *b <= -1.0 {
                    return Err(CoreError::invalid(
                        "path.b",
                        format!("must be > -1 (the denominator 1 + b sin^2 w must stay positive), got {b}"),
                    ));
                }
                AnyPath::D2(Arc::new(FigureEight {
                    center: vec_of("path.center", center)?,
                    a: positive("path.a", *a)?,
                    b: *b,
                }))
            }
            PathSpec::LissajousCurve { center, ax, ay, p, q, delta } => {
                AnyPath::D2(Arc::new(LissajousCurve {
                    center: vec_of("path.center", center)?,
                    ax: positive("path.A", *ax)?,
                    ay: positive("path.B", *ay)?,
                    p: positive_integer("path.p", *p)?,
                    q: positive_integer("path.q", *q)?,
                    delta: finite("path.delta", *delta)?,
                }))
            }
            PathSpec::Line { point, direction } => {
                if point.len() != direction.len() {
                    return Err(CoreError::invalid(
                        "path.direction",
                        format!(
                            "must have as many numbers as path.point ({}), got {}",
                            point.len(),
                            direction.len()
                        ),
                    ));
                }
                let zero = |d: &[Real]| d.iter().all(|&x| x == 0.0);
                if zero(direction) {
                    return Err(CoreError::invalid("path.direction", "must not be the zero vector"));
                }
                match point.len() {
                    2 => AnyPath::D2(Arc::new(Line::<2> {
                        point: vec_of("path.point", point)?,
                        direction: vec_of("path.direction", direction)?,
                    })),
                    3 => AnyPath::D3(Arc::new(Line::<3> {
                        point: vec_of("path.point", point)?,
                        direction: vec_of("path.direction", direction)?,
                    })),
                    n => {
                        return Err(CoreError::invalid(
                            "path.point",
                            format!("needs 2 or 3 numbers (the dimension), got {n}"),
                        ))
                    }
                }
            }
            PathSpec::Helix { center, radius, pitch } => {
                finite("path.pitch", *pitch)?;
                if *pitch == 0.0 {
                    return Err(CoreError::invalid(
                        "path.pitch",
                        "must be non-zero (use a circle for a flat loop)",
                    ));
                }
                AnyPath::D3(Arc::new(Helix {
                    center: vec_of("path.center", center)?,
                    radius: positive("path.radius", *radius)?,
                    pitch: *pitch,
                }))
            }
            PathSpec::Lissajous3d { center, amplitude, frequency, phase } => {
                for (j, &a) in amplitude.iter().enumerate() {
                    positive(&format!("path.amplitude[{j}]"), a)?;
                }
                for (j, &n) in frequency.iter().enumerate() {
                    positive_integer(&format!("path.frequency[{j}]"), n)?;
                }
                AnyPath::D3(Arc::new(LissajousKnot {
                    center: vec_of("path.center", center)?,
                    amplitude: vec_of("path.amplitude", amplitude)?,
                    frequency: vec_of("path.frequency", frequency)?,
                    phase: vec_of("path.phase", phase)?,
                }))
            }
            PathSpec::Expression { coords, derivatives, period, constants } => {
                if derivatives.len() > coords.len() {
                    return Err(CoreError::invalid(
                        "path.dx",
                        "more derivative expressions than coordinates",
                    ));
                }
                match coords.len() {
                    2 => {
                        AnyPath::D2(Arc::new(expression_path::<2>(coords, derivatives, *period, constants)?))
                    }
                    3 => {
                        AnyPath::D3(Arc::new(expression_path::<3>(coords, derivatives, *period, constants)?))
                    }
                    n => {
                        return Err(CoreError::invalid(
                            "path",
                            format!(
                                "an expression path needs x and y (and optionally z), got {n} coordinates"
                            ),
                        ))
                    }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: &str) -> String {
        x.to_string()
    }

    fn expr2(x: &str, y: &str, dx: Option<&str>, dy: Option<&str>, consts: &[(&str, f64)]) -> PathSpec {
        PathSpec::Expression {
            coords: vec![s(x), s(y)],
            derivatives: vec![dx.map(s), dy.map(s)],
            period: Some(std::f64::consts::TAU),
            constants: consts.iter().map(|(n, v)| (s(n), *v)).collect(),
        }
    }

    fn max_diff(a: &AnyPath, b: &AnyPath) -> f64 {
        let w: Vec<f64> = (-300..300).map(|i| i as f64 * 0.021).collect();
        let n = w.len() * a.dim();
        let (mut pa, mut ta, mut pb, mut tb) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        a.eval_many(&w, &mut pa, &mut ta);
        b.eval_many(&w, &mut pb, &mut tb);
        pa.iter().chain(&ta).zip(pb.iter().chain(&tb)).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn expressions_equal_the_builtins_they_spell() {
        let e8 = PathSpec::Lissajous { center: [0.0, 0.0], a: 2.0, b: 0.5 }.build().unwrap();
        let e8x = expr2(
            "a*cos(w)/(1+b*sin(w)^2)",
            "a*sin(w)*cos(w)/(1+b*sin(w)^2)",
            None,
            None,
            &[("a", 2.0), ("b", 0.5)],
        )
        .build()
        .unwrap();
        assert!(max_diff(&e8, &e8x) < 1e-13);
        let c = PathSpec::Circle { center: [1.0, -1.0], radius: 1.8 }.build().unwrap();
        let cx = expr2("1 + 1.8*cos(w)", "-1 + 1.8*sin(w)", None, None, &[]).build().unwrap();
        assert!(max_diff(&c, &cx) < 1e-14);
        // Explicit derivatives equal automatic ones when they are right.
        let cd = expr2("1 + 1.8*cos(w)", "-1 + 1.8*sin(w)", Some("-1.8*sin(w)"), Some("1.8*cos(w)"), &[])
            .build()
            .unwrap();
        assert!(max_diff(&cx, &cd) < 1e-14);
    }

    #[test]
    fn invalid_parameters_name_their_field() {
        let err = |spec: PathSpec| match spec.build() {
            Err(CoreError::Invalid { field, .. }) | Err(CoreError::Parse { field, .. }) => field,
            other => panic!("expected an error, got {other:?}"),
        };
        assert_eq!(err(PathSpec::Circle { center: [0.0, 0.0], radius: -1.0 }), "path.radius");
        assert_eq!(err(PathSpec::Circle { center: [f64::NAN, 0.0], radius: 1.0 }), "path.center");
        assert_eq!(err(PathSpec::Lissajous { center: [0.0, 0.0], a: 1.0, b: -1.0 }), "path.b");
        let lc = PathSpec::LissajousCurve { center: [0.0; 2], ax: 1.0, ay: 1.0, p: 1.5, q: 2.0, delta: 0.0 };
        assert_eq!(err(lc), "path.p");
        assert_eq!(err(PathSpec::Line { point: vec![0.0; 4], direction: vec![1.0; 4] }), "path.point");
        assert_eq!(err(PathSpec::Line { point: vec![0.0; 2], direction: vec![0.0; 2] }), "path.direction");
        assert_eq!(err(PathSpec::Helix { center: [0.0; 3], radius: 1.0, pitch: 0.0 }), "path.pitch");
        assert_eq!(err(expr2("cos(w", "sin(w)", None, None, &[])), "path.x");
        assert_eq!(err(expr2("cos(w)", "sin(w)", None, Some("2*"), &[])), "path.dy");
        match expr2("cos(w)", "sin(w) + $", None, None, &[]).build() {
            Err(CoreError::Parse { position, .. }) => assert_eq!(position, 9),
            other => panic!("{other:?}"),
        }
    }
}
