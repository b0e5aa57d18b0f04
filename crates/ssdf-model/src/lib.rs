//! # ssdf-model
//!
//! The stochastic implicit neural signed distance function of the paper (§IV-A, §V-A): for a
//! configuration q and a point x, the mean μ_k and standard deviation σ_k of the signed
//! distance between x and each of the K distance links, with ∂μ/∂q.
//!
//! * [`mlp`] — the network (forward, backward, Adam, forward-mode Jacobian) over `gemm`.

mod linalg;
pub mod mlp;

pub use mlp::{Adam, Cache, Grads, Linear, StochasticSdfNet};
