//! `--device cpu|wgpu|cuda`: the compute device a bench runs on. `cpu` is burn Flex; the GPU
//! devices exist in builds with the `wgpu` or `cuda` feature
//! (`cargo build --release -p stereopolicy --features wgpu`).

use burn::prelude::*;
use clap::ValueEnum;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeviceChoice {
    /// burn Flex on the CPU's cores.
    Cpu,
    /// The default wgpu adapter (Vulkan, Metal or DX12; a discrete GPU when there is one).
    Wgpu,
    /// CUDA device 0.
    Cuda,
}

impl DeviceChoice {
    /// The device, or an error naming the feature this build lacks.
    pub fn device(self) -> anyhow::Result<Device> {
        match self {
            Self::Cpu => Ok(Device::flex()),
            #[cfg(feature = "wgpu")]
            Self::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
            #[cfg(feature = "cuda")]
            Self::Cuda => Ok(Device::cuda(0)),
            #[allow(unreachable_patterns)]
            other => anyhow::bail!(
                "--device {}: this build has no {0} backend; rebuild with \
                 `cargo build --release -p stereopolicy --features {0}`",
                other.name()
            ),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Wgpu => "wgpu",
            Self::Cuda => "cuda",
        }
    }

    /// The device the PyTorch peer runs on for the same comparison: its CUDA build on either GPU.
    pub fn pytorch_device(self) -> &'static str {
        match self {
            Self::Cpu => "cpu",
            Self::Wgpu | Self::Cuda => "cuda",
        }
    }
}
