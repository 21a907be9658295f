//! Problem parameters: documented keys with defaults, overridden by `key=value` strings.

use std::collections::BTreeMap;
use thiserror::Error;

/// What a parameter holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// A real number (`0.1`, `1e-3`, or a fraction `1/200`).
    Real,
    /// A non-negative integer.
    Int,
    /// One of a fixed set of words.
    Choice(&'static [&'static str]),
    /// A limit: `none`, or a real number > 0.
    Limit,
}

/// One documented parameter of a problem.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamSpec {
    /// The key used with `--set key=value`.
    pub key: &'static str,
    /// The default, as text (the paper's value).
    pub default: &'static str,
    /// What it holds.
    pub kind: ParamKind,
    /// What it means.
    pub doc: &'static str,
}

impl ParamSpec {
    /// A real-valued parameter.
    pub const fn real(key: &'static str, default: &'static str, doc: &'static str) -> Self {
        Self {
            key,
            default,
            kind: ParamKind::Real,
            doc,
        }
    }
    /// A limit parameter: `none` or a real > 0 ([`Params::limit`]).
    pub const fn limit(key: &'static str, doc: &'static str) -> Self {
        Self {
            key,
            default: "none",
            kind: ParamKind::Limit,
            doc,
        }
    }
    /// A non-negative integer parameter.
    pub const fn int(key: &'static str, default: &'static str, doc: &'static str) -> Self {
        Self {
            key,
            default,
            kind: ParamKind::Int,
            doc,
        }
    }
}

/// What is wrong with a problem name or parameter.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    /// No problem of that name.
    #[error("unknown problem `{name}`; known problems: {known}")]
    UnknownProblem {
        /// the name asked for
        name: String,
        /// the names there are
        known: String,
    },
    /// The problem has no parameter of that name.
    #[error("problem `{problem}` has no parameter `{key}`; its parameters: {known}")]
    UnknownKey {
        /// problem name
        problem: String,
        /// the key given
        key: String,
        /// the keys there are
        known: String,
    },
    /// A `--set` argument without `=`.
    #[error("`{arg}` is not of the form key=value")]
    Syntax {
        /// the argument
        arg: String,
    },
    /// A value that does not parse or is out of range.
    #[error("bad value `{value}` for parameter `{key}` of `{problem}`: {reason}")]
    BadValue {
        /// problem name
        problem: String,
        /// parameter key
        key: String,
        /// the value given
        value: String,
        /// what was expected
        reason: String,
    },
    /// The same parameter set twice.
    #[error("parameter `{key}` of `{problem}` is set twice")]
    Repeated {
        /// problem name
        problem: String,
        /// the key
        key: String,
    },
    /// The problem's model and solver would not fit in the available memory.
    #[error("problem `{problem}` with {sizes} needs about {bytes} bytes, more than the {available} bytes available")]
    TooLarge {
        /// problem name
        problem: String,
        /// the size parameters and their values, e.g. `T = 1000000000, nx = 2`
        sizes: String,
        /// bytes needed (model and solver)
        bytes: u128,
        /// bytes available
        available: u128,
    },
    /// A start number the problem does not have.
    #[error("problem `{problem}` has starts 1..={count}, not {start}")]
    UnknownStart {
        /// problem name
        problem: String,
        /// the start asked for
        start: usize,
        /// how many numbered starts there are
        count: usize,
    },
    /// The model rejected the parameters.
    #[error("problem `{problem}`: {source}")]
    Model {
        /// problem name
        problem: String,
        /// the model's error
        source: stagewise::ModelError,
    },
}

/// Resolved parameter values of one problem.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    problem: &'static str,
    specs: &'static [ParamSpec],
    values: BTreeMap<&'static str, String>,
}

/// Parses `"a"`, `"a/b"` as a finite real.
fn parse_real(s: &str) -> Option<f64> {
    let v = match s.split_once('/') {
        Some((a, b)) => a.trim().parse::<f64>().ok()? / b.trim().parse::<f64>().ok()?,
        None => s.trim().parse::<f64>().ok()?,
    };
    v.is_finite().then_some(v)
}

impl Params {
    /// The defaults with `overrides` (`(key, value)` pairs) applied and checked.
    pub fn new(
        problem: &'static str,
        specs: &'static [ParamSpec],
        overrides: &[(String, String)],
    ) -> Result<Self, ParamError> {
        let mut values: BTreeMap<&'static str, String> = specs
            .iter()
            .map(|s| (s.key, s.default.to_string()))
            .collect();
        for (i, (k, v)) in overrides.iter().enumerate() {
            if overrides[..i].iter().any(|(k2, _)| k2 == k) {
                return Err(ParamError::Repeated {
                    problem: problem.into(),
                    key: k.clone(),
                });
            }
            let spec = specs
                .iter()
                .find(|s| s.key == k)
                .ok_or_else(|| ParamError::UnknownKey {
                    problem: problem.into(),
                    key: k.clone(),
                    known: specs.iter().map(|s| s.key).collect::<Vec<_>>().join(", "),
                })?;
            values.insert(spec.key, v.clone());
        }
        let p = Self {
            problem,
            specs,
            values,
        };
        for s in specs {
            p.check(s)?;
        }
        Ok(p)
    }

    fn bad(&self, key: &str, reason: impl Into<String>) -> ParamError {
        ParamError::BadValue {
            problem: self.problem.into(),
            key: key.into(),
            value: self.values.get(key).cloned().unwrap_or_default(),
            reason: reason.into(),
        }
    }

    fn check(&self, s: &ParamSpec) -> Result<(), ParamError> {
        let v = &self.values[s.key];
        match s.kind {
            ParamKind::Real => parse_real(v)
                .map(|_| ())
                .ok_or_else(|| self.bad(s.key, "expected a finite real number")),
            ParamKind::Int => v
                .trim()
                .parse::<usize>()
                .map(|_| ())
                .map_err(|_| self.bad(s.key, "expected a non-negative integer")),
            ParamKind::Limit => match parse_real(v) {
                _ if v.trim() == "none" => Ok(()),
                Some(x) if x > 0.0 => Ok(()),
                _ => Err(self.bad(s.key, "expected `none` or a real number > 0")),
            },
            ParamKind::Choice(c) => {
                if c.contains(&v.as_str()) {
                    Ok(())
                } else {
                    Err(self.bad(s.key, format!("expected one of {}", c.join(", "))))
                }
            }
        }
    }

    /// A real parameter.
    pub fn real(&self, key: &str) -> f64 {
        parse_real(&self.values[key]).expect("checked in Params::new")
    }

    /// A limit parameter: `None` for `none`.
    pub fn limit(&self, key: &str) -> Option<f64> {
        let v = &self.values[key];
        (v.trim() != "none").then(|| parse_real(v).expect("checked in Params::new"))
    }

    /// A real parameter that must be > 0.
    pub fn positive(&self, key: &str) -> Result<f64, ParamError> {
        let v = self.real(key);
        if v > 0.0 {
            Ok(v)
        } else {
            Err(self.bad(key, "must be > 0"))
        }
    }

    /// A real parameter that must be >= 0.
    pub fn nonnegative(&self, key: &str) -> Result<f64, ParamError> {
        let v = self.real(key);
        if v >= 0.0 {
            Ok(v)
        } else {
            Err(self.bad(key, "must be >= 0"))
        }
    }

    /// An integer parameter that must be >= `min`.
    pub fn int_at_least(&self, key: &str, min: usize) -> Result<usize, ParamError> {
        let v: usize = self.values[key]
            .trim()
            .parse()
            .expect("checked in Params::new");
        if v >= min {
            Ok(v)
        } else {
            Err(self.bad(key, format!("must be at least {min}")))
        }
    }

    /// A choice parameter.
    pub fn choice(&self, key: &str) -> &str {
        &self.values[key]
    }

    /// `(key, value)` of every parameter, in key order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &str)> {
        self.values.iter().map(|(k, v)| (*k, v.as_str()))
    }

    /// The specification.
    pub fn specs(&self) -> &'static [ParamSpec] {
        self.specs
    }

    /// Number of Euler substeps `Δt / dt`, which must be a whole number.
    pub fn substeps(&self, control_dt: &str, dt: &str) -> Result<usize, ParamError> {
        let big = self.positive(control_dt)?;
        let small = self.positive(dt)?;
        let ratio = big / small;
        let n = ratio.round();
        if n < 1.0 || (ratio - n).abs() > 1e-6 * n {
            return Err(self.bad(
                dt,
                format!("{control_dt}/{dt} = {ratio} must be a whole number of substeps"),
            ));
        }
        if n > MAX_SUBSTEPS as f64 {
            return Err(self.bad(
                dt,
                format!("{control_dt}/{dt} = {ratio} substeps per control interval, at most {MAX_SUBSTEPS}"),
            ));
        }
        Ok(n as usize)
    }
}

/// Substeps per control interval at most (Test Problem 1 uses 1000): each costs a state and
/// its Jacobians in the model's workspace and a pass of the recursion per evaluation.
pub const MAX_SUBSTEPS: usize = 1_000_000;

/// Parses `key=value` arguments.
pub fn parse_overrides(args: &[String]) -> Result<Vec<(String, String)>, ParamError> {
    args.iter()
        .map(|a| {
            a.split_once('=')
                .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
                .filter(|(k, _)| !k.is_empty())
                .ok_or_else(|| ParamError::Syntax { arg: a.clone() })
        })
        .collect()
}
