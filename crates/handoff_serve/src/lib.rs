//! Serves a trained handoff BC policy to a robot over the network, speaking the OpenPI
//! websocket protocol (`openpi-client`'s `WebsocketClientPolicy`): a robot script written for
//! an OpenPI server drives a handoff policy by changing only the address.
//!
//! - [`Server`] (or [`serve`], [`BackgroundServer`]): a tokio listener; each websocket gets the
//!   [`Metadata`] first, then one reply per observation ([`protocol`]). `GET /healthz` answers on
//!   the same port; SIGINT/SIGTERM shut down gracefully.
//! - The network runs on one inference thread fed by a channel, which batches concurrent
//!   requests into one forward pass ([`BatchConfig`]).
//! - Images of any size are center-cropped to the training aspect ratio and resized
//!   ([`resize::fit`]); then [`handoff_learn::TrainedPolicy`]'s own preprocessing masks and
//!   normalizes them, and the action is clamped and its gripper binarized as in evaluation.
//! - Without a grasp state in the observation, the server uses its previous gripper action on
//!   that connection (the rule the policy was trained with); `{"reset": true}` forgets it.
//! - Safety: localhost by default, an optional API key checked before the upgrade (HTTP 401),
//!   a message size limit, and every bad message answered by an error text frame and a close of
//!   that connection only.
//!
//! ```no_run
//! use handoff_serve::{BackgroundServer, Client, ServeConfig};
//! use std::path::Path;
//! let config = ServeConfig::new("127.0.0.1:0".parse().unwrap(), 5.0);
//! let server = BackgroundServer::start(Path::new("runs/bc"), config)?;
//! let mut client = Client::connect(&server.addr().to_string(), None)?;
//! let reply = client.infer(&handoff_core::Frame::black(640, 480), None)?;
//! println!("{:?} in {:.2} ms", reply.action, reply.timing.infer_ms);
//! server.stop()?;
//! # Ok::<(), handoff_serve::ServeError>(())
//! ```
#![deny(missing_docs)]

mod batch;
mod check;
mod client;
mod error;
mod http;
pub mod numpy;
pub mod protocol;
pub mod resize;
mod server;

pub use batch::BatchConfig;
pub use check::check;
pub use client::{health, Client};
pub use error::{Result, ServeError};
pub use protocol::{Metadata, Reply, ServerTiming};
pub use server::{
    serve, shutdown_signal, ApiKey, BackgroundServer, ServeConfig, ServeReport, Server,
};
