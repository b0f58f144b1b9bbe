//! The benchmarks behind `stereopolicy bench`, one module each; the binary keeps only their
//! command-line arguments. Every bench prints a Markdown table of medians and, where it has a
//! PyTorch peer (`bench/*.py`, found by [`peer::Peer`]), runs it in the same process tree and
//! prints the ratio ours / PyTorch. Numbers come from here, never from timed tests.
//!
//! This is application code (it prints and fails with `anyhow`), split out of the binary so
//! that each benchmark is a file of its own over one shared [`setup`].

#[cfg(feature = "video")]
pub mod decode;
pub mod device;
pub mod latency;
pub mod machine;
pub mod memory;
pub mod peer;
pub mod serve;
pub mod setup;
pub mod sim;
pub mod train_parts;
pub mod train_step;
pub mod unet;

pub use device::DeviceChoice;
pub use peer::Peer;
