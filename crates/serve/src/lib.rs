//! Serving a trained policy over the openpi websocket protocol, so robot code written for openpi
//! (its Python `openpi-client`, DROID/ALOHA/LIBERO runners) drives our policies unchanged.
//!
//! - [`server::spawn`]: websocket server; `GET /healthz`; optional API key; message size
//!   limit; errors go back as a text frame naming the key, then the connection closes.
//! - [`mapping`]: request keys to policy views and proprio (documented there), per-connection
//!   observation history, `reset`.
//! - [`ndarray`]: NumPy arrays in openpi's msgpack-numpy layout (binary keys).
//! - [`client::PolicyClient`]: a blocking Rust client.
//! - [`inference`]: the worker thread that owns the model, first come first served.

pub mod client;
pub mod error;
pub mod image;
pub mod inference;
pub mod mapping;
pub mod metadata;
pub mod msgpack;
pub mod ndarray;
pub mod server;

pub use client::{PolicyClient, Reply};
pub use error::{ServeError, WireError};
pub use mapping::{ObservationMapping, Request};
pub use ndarray::{Dtype, NdArray};
pub use server::{RunningServer, ServerConfig, spawn};
