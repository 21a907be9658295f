//! Typed errors of the model layer.
//!
//! Errors are values: each variant says what is wrong and where (field, index, stage), so a
//! caller (or the CLI) can print it as it is. Numerical outcomes of a solve (iteration limit,
//! line-search failure) are not errors; they are a status in the solver's result.

use thiserror::Error;

/// What can be wrong with a problem, its data or a value a model returned.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// The model reports a state dimension of zero.
    #[error("state dimension nx must be at least 1, the model reports 0")]
    ZeroStateDim,
    /// The model reports a control dimension of zero.
    #[error("control dimension nu must be at least 1, the model reports 0")]
    ZeroControlDim,
    /// The horizon T (number of control stages) is zero.
    #[error("horizon T must be at least 1 control stage, got 0")]
    ZeroHorizon,
    /// `x0` has the wrong length.
    #[error("x0 has {got} entries, the model's state dimension is {expected}")]
    X0Length {
        /// the model's `nx`
        expected: usize,
        /// `x0.len()`
        got: usize,
    },
    /// `x0` has a NaN or an infinite entry.
    #[error("x0[{index}] = {value} is not finite")]
    NonFiniteX0 {
        /// index into x0
        index: usize,
        /// the offending value
        value: f64,
    },
    /// A control sequence has the wrong length.
    #[error("controls have {got} entries, expected T*nu = {expected}")]
    ControlsLength {
        /// `T * nu`
        expected: usize,
        /// the length given
        got: usize,
    },
    /// A control sequence has a NaN or an infinite entry.
    #[error("control u_{stage}[{index}] = {value} is not finite")]
    NonFiniteControl {
        /// stage t
        stage: usize,
        /// component
        index: usize,
        /// the offending value
        value: f64,
    },
    /// A state trajectory has the wrong length.
    #[error("states have {got} entries, expected (T+1)*nx = {expected}")]
    StatesLength {
        /// `(T + 1) * nx`
        expected: usize,
        /// the length given
        got: usize,
    },
    /// A state trajectory has a NaN or an infinite entry.
    #[error("state x_{stage}[{index}] = {value} is not finite")]
    NonFiniteState {
        /// stage t
        stage: usize,
        /// component
        index: usize,
        /// the offending value
        value: f64,
    },
    /// Initial multipliers that do not fit the problem: a list of the wrong length, a
    /// non-finite entry or a negative inequality multiplier.
    #[error("initial multipliers: {what}: {reason}")]
    InvalidMultipliers {
        /// the list or entry (`"ineq"`, `"μ of g[0] at stage 3"`)
        what: String,
        /// what is wrong with it
        reason: String,
    },
    /// A stage index beyond the horizon.
    #[error("stage {stage} is out of range: the horizon has stages 0..{horizon}")]
    StageOutOfRange {
        /// the stage given
        stage: usize,
        /// T
        horizon: usize,
    },
    /// A user function returned a NaN or an infinite value.
    #[error("the model returned a non-finite {what} at stage {stage}")]
    NonFinite {
        /// which output (`"next state"`, `"stage cost"`, `"terminal cost"`, `"f_x"`, ...)
        what: &'static str,
        /// stage index t (T for the terminal cost)
        stage: usize,
    },
    /// A model parameter is out of its domain.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// parameter name
        name: String,
        /// what is wrong with it
        reason: String,
    },
    /// Control limits of the wrong length.
    #[error("{which} control bounds have {got} entries, expected nu = {nu} (every stage) or T*nu = {horizon}*{nu}")]
    BoundsLength {
        /// `"lower"` or `"upper"`
        which: &'static str,
        /// controls per stage
        nu: usize,
        /// stages
        horizon: usize,
        /// the length given
        got: usize,
    },
    /// A control limit is NaN, or the box is empty.
    #[error("control bound of u_{stage}[{index}]: {reason} (lo = {lo}, hi = {hi})")]
    InvalidBound {
        /// stage t
        stage: usize,
        /// component
        index: usize,
        /// the lower limit
        lo: f64,
        /// the upper limit
        hi: f64,
        /// what is wrong
        reason: &'static str,
    },
    /// A range `lo <= g <= hi` of an inequality row or a state bound is NaN, reversed, empty,
    /// a single point (an equality) or unbounded on both sides.
    #[error("{what}: {reason} (lo = {lo}, hi = {hi})")]
    InvalidRange {
        /// the row or bound (`"g[1] at stage 3"`, `"x_4[0]"`)
        what: String,
        /// the lower side
        lo: f64,
        /// the upper side
        hi: f64,
        /// what is wrong
        reason: &'static str,
    },
    /// More equality constraints at a stage than can be independent.
    #[error(
        "{count} equality constraints at {at}, more than the {limit} variables they constrain"
    )]
    TooManyEqualities {
        /// the stage (`"stage 3"`, `"the terminal stage"`)
        at: String,
        /// equalities declared
        count: usize,
        /// `nx` at the terminal stage, `nx + nu` at a running stage
        limit: usize,
    },
    /// A constraint function returned a NaN or an infinite value.
    #[error("constraint {name} returned a non-finite {what} at {at}")]
    NonFiniteConstraint {
        /// the constraint's name ([`crate::model::Constraints::name`])
        name: String,
        /// `"value"` or the Jacobian block (`"h_x"`, `"g_u"`, ...)
        what: &'static str,
        /// the stage
        at: String,
    },
    /// A matrix or vector given to a model constructor has the wrong shape.
    #[error("{what} has shape {got}, expected {expected}")]
    Shape {
        /// which argument
        what: &'static str,
        /// the expected shape, e.g. `"2x2"`
        expected: String,
        /// the shape given
        got: String,
    },
}

/// What stops a solve from running at all (bad input or a model failure). Numerical outcomes
/// (iteration limit, line-search failure) are a [`crate::Status`], not an error.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolverError {
    /// An option is out of its domain.
    #[error("invalid option `{field}`: {reason}")]
    InvalidOption {
        /// the option
        field: &'static str,
        /// what is wrong
        reason: String,
    },
    /// The initial controls or the problem are invalid, or a model returned a non-finite value
    /// on the accepted trajectory.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A model returned a non-finite derivative.
    #[error("the model returned a non-finite {what} at stage {stage}, iteration {iteration}")]
    NonFiniteDerivative {
        /// which block
        what: &'static str,
        /// stage t (T for the terminal cost)
        stage: usize,
        /// solver iteration
        iteration: usize,
    },
    /// Unregularized: `Q_uu` is singular (to rounding), no step exists.
    #[error("Q_uu is singular at stage {stage}, iteration {iteration} (|eigenvalues| from {min_abs_eigenvalue:e} to {max_abs_eigenvalue:e}); use a regularization")]
    SingularQuu {
        /// stage t
        stage: usize,
        /// solver iteration
        iteration: usize,
        /// smallest absolute eigenvalue
        min_abs_eigenvalue: f64,
        /// largest absolute eigenvalue
        max_abs_eigenvalue: f64,
    },
    /// The solver's buffers would not fit in the available memory.
    #[error("the solver needs about {bytes} bytes for nx = {nx}, nu = {nu}, T = {horizon}, more than the {available} bytes available")]
    TooLarge {
        /// states
        nx: usize,
        /// controls
        nu: usize,
        /// stages
        horizon: usize,
        /// bytes needed ([`crate::engine::memory_estimate`])
        bytes: u128,
        /// bytes available ([`crate::engine::available_memory`])
        available: u128,
    },
    /// The problem states something this entry point or these options cannot honour (never
    /// dropped silently).
    #[error("{what} cannot be handled by {by}: {hint}")]
    Unsupported {
        /// what the problem or the options ask for
        what: &'static str,
        /// what cannot honour it
        by: &'static str,
        /// what can
        hint: &'static str,
    },
    /// The sparse KKT factorization failed.
    #[error("the KKT system is singular at iteration {iteration}")]
    SingularKkt {
        /// solver iteration
        iteration: usize,
    },
}
