//! symoflow-model: the SyMoFlow text-conditioned two-person motion model in burn.
//!
//! Filled by the model issue: VQ-VAE over the 12-per-joint layout of
//! [`symoflow_motion`], discrete flow matching with the interaction-symmetric path, the
//! Inter-M transformer, the Euler CTMC sampler (interaction, reaction and infilling modes),
//! training and checkpoints. Nothing here yet.
