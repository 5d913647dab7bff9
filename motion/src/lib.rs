//! symoflow-motion: the human side of symoflow.
//!
//! - [`skeleton`]: SMPL-22 as typed constants (names, parents, chains, rest bone lengths, mirror
//!   map, foot and facing joints).
//! - [`Motion`], [`Frame`], [`InteractionClip`]: one or two persons' joint positions and
//!   rotations. Units: metres, radians, seconds; world **Y up** (the model's frame);
//!   [`frames`] holds every conversion to and from Z-up (raw InterHuman, robots, MuJoCo).
//! - [`rotation`]: 6D <-> matrix <-> quaternion.
//! - [`features`]: InterHuman's 262-d feature and its inverse, the two-person relative
//!   canonicalisation, the VQ-VAE's 12-per-joint layout; [`stats`]: normalisation statistics.
//! - File formats: [`interhuman`] (read/write), [`bvh`] (read any hierarchy, write SMPL-22),
//!   [`deepmimic`] clips, [`mvnx`] (Xsens MVN recordings), [`npy`].
//! - [`synth`]: the synthetic two-person interaction dataset (training and benchmark data).
//! - [`text`]: caption mirroring.
//!
//! Bad input is an error that names the file and the cause ([`ReadError`], [`MotionError`]);
//! nothing here panics on data. Depends on glam, serde, thiserror and roxmltree only: no burn, no
//! tokio.

pub mod bvh;
pub mod deepmimic;
pub mod error;
pub mod features;
pub mod frames;
pub mod interhuman;
pub mod io;
pub mod motion;
pub mod mvnx;
pub mod npy;
pub mod rng;
pub mod rotation;
pub mod skeleton;
pub mod stats;
pub mod synth;
pub mod testing;
pub mod text;

pub use error::{MotionError, ReadError, ReadErrorKind, WriteError};
pub use features::{Canonicalisation, FEATURE_DIM, Feature262, JointFeatures, PairFeatures};
pub use interhuman::{InterHumanDir, Split};
pub use motion::{Frame, InteractionClip, Motion};
pub use skeleton::{Joint, NUM_JOINTS};
