//! Run-time backend selection. burn 0.22 picks the backend through the [`Device`] value, so one
//! build carries every backend its cargo features enable and the user chooses by name
//! (`--backend flex|ndarray|cuda|wgpu`).

use burn::tensor::{Device, Tensor};

use crate::error::ModelError;

/// A float tensor's values read back to the host as f32 (waits for the backend); `what` names
/// the tensor in the error.
pub fn f32_values<const D: usize>(
    t: Tensor<D>,
    what: &'static str,
) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::TensorShape {
            what,
            expected: "f32 values".into(),
            got: format!("{e:?}"),
        })
}

/// The default CPU backend when the `flex` feature is on (it is by default).
pub const DEFAULT_BACKEND: &str = "flex";

/// Backends compiled into this build, in order of preference.
pub fn available_backends() -> Vec<&'static str> {
    let mut out = Vec::new();
    if cfg!(feature = "flex") {
        out.push("flex");
    }
    if cfg!(feature = "ndarray") {
        out.push("ndarray");
    }
    if cfg!(feature = "cuda") {
        out.push("cuda");
    }
    if cfg!(feature = "wgpu") {
        out.push("wgpu");
    }
    out
}

/// The inference device of the named backend (`cuda` takes the first GPU).
pub fn device_by_name(name: &str) -> Result<Device, ModelError> {
    let unknown = || ModelError::UnknownBackend {
        name: name.to_string(),
        available: available_backends(),
    };
    match name {
        #[cfg(feature = "flex")]
        "flex" => Ok(Device::flex()),
        #[cfg(feature = "ndarray")]
        #[allow(deprecated)] // the issue asks to measure it beside flex
        "ndarray" => Ok(Device::ndarray()),
        #[cfg(feature = "cuda")]
        "cuda" => Ok(Device::cuda(0)),
        #[cfg(feature = "wgpu")]
        "wgpu" => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        _ => Err(unknown()),
    }
}

/// The first available backend's device, for inference.
pub fn default_device() -> Result<Device, ModelError> {
    let first = available_backends()
        .first()
        .copied()
        .unwrap_or(DEFAULT_BACKEND);
    device_by_name(first)
}

/// The same backend with autodiff, for training.
pub fn training_device(device: &Device) -> Device {
    device.clone().autodiff()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn unknown_backend_names_what_is_available() {
        let err = device_by_name("tpu").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("tpu"), "{msg}");
        #[cfg(feature = "flex")]
        assert!(msg.contains("flex"), "{msg}");
        #[cfg(feature = "flex")]
        assert!(!device_by_name("flex").unwrap().is_autodiff());
        #[cfg(feature = "flex")]
        assert!(training_device(&default_device().unwrap()).is_autodiff());
    }
}
