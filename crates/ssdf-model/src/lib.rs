//! # ssdf-model
//!
//! The stochastic implicit neural signed distance function of the paper (§IV-A, §V-A): for a
//! configuration q and a point x, the mean μ_k and standard deviation σ_k of the signed
//! distance between x and each of the K distance links, with ∂μ/∂q.
//!
//! * [`mlp`] — the network (forward, backward, Adam, forward-mode Jacobian, reverse-mode
//!   per-pair gradients) over `gemm`.
//! * [`dataset`] — training data generation and its binary file format.
//! * [`infer`] — [`DistanceModel`] (μ, σ, ∂μ/∂q; ∂μ/∂q of chosen pairs) and the trained
//!   [`NeuralSdf`].
//! * [`eval`] — the paper's accuracy protocol (random discretised paths).
//! * [`train`] — the negative-ELBO loss, Adam training, checkpoints (model directories).
//! * [`link_frame`], [`link_frame_sdf`], [`link_frame_train`] — the link-frame model: one small
//!   network per link on the point in the link's frame, exact kinematics in front (the
//!   default shipped model).

pub mod dataset;
mod error;
pub mod eval;
pub mod infer;
mod linalg;
pub mod link_frame;
pub mod link_frame_sdf;
pub mod link_frame_train;
pub mod mlp;
pub mod train;
mod weights;

pub use dataset::{reach_box, Dataset, DatasetHeader, DatasetSettings, FocusRecord};
pub use error::ModelError;
pub use eval::{evaluate, EvalReport, EvalSettings, LinkEval};
pub use infer::{shipped_model_dir, DistanceEval, DistanceModel, NeuralSdf, PairGradients, MAX_PLANNING_VAL_MAE_M};
pub use link_frame_sdf::LinkFrameSdf;
pub use link_frame_train::{LinkFrameSettings, LinkFrameSpec, LinkFrameTrainer, LinkRegion};
pub use mlp::{Adam, Cache, Grads, Linear, StochasticSdfNet};
pub use train::{read_config, Checkpoint, EpochReport, LrSchedule, ModelConfig, TrainSettings, Trainer};
pub use weights::{weights_fnv64, write_atomic};
