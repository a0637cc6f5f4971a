//! # triboflow
//!
//! Scenario loading (RON), the system registry, schedule assembly, the run loop, outputs and the
//! command line. The physics lives in the `triboflow-systems` crate (re-exported as [`systems`]).

pub mod checkpoint;
pub mod cli;
pub mod files;
pub mod health;
pub mod hooks;
pub mod output;
/// The plug-in API guide, docs/PLUGIN_API.md (its code blocks run as doc tests).
#[doc = include_str!("../docs/PLUGIN_API.md")]
pub mod plugin_api {}
pub mod plugins;
pub mod registry;
pub mod report;
pub mod run;
pub mod scenario;
pub mod simulation;
pub mod study;
pub mod table;

pub use registry::{Install, ParamDoc, Registry, SystemPlugin};
pub use scenario::Scenario;
pub use simulation::Simulation;
pub use triboflow_systems as systems;
/// The `Params` trait and `#[derive(Params)]` (see [`triboflow_systems::params`]).
pub use triboflow_systems::Params;
