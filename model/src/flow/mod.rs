//! Discrete flow matching on token sequences as pure functions over plain values: the
//! polynomial scheduler, the mixture path (with the interaction-symmetric choice of source and
//! condition used in training) and the Euler CTMC sampler. No tensors: the network plugs in
//! through [`LogitsModel`].

pub mod path;
pub mod sampler;
pub mod scheduler;

pub use path::{
    Role, Source, SymmetricExample, SymmetricPathOptions, sample_path, sample_source,
    symmetric_example,
};
pub use sampler::{
    LogitsModel, SamplerOptions, StepLogits, StepOutcome, StepTime, euler_step, guide_logits,
    sample, sample_categorical, softmax_into, warm_start,
};
pub use scheduler::PolynomialScheduler;
