//! The application around the physics: running a scene with its outputs ([`run`]), reports
//! ([`report`]), the speed-accuracy study ([`tradeoff`]), parameter sweeps ([`sweep`]) and the
//! command line ([`cli`], entered through [`main_with`]).
//!
//! Nothing below `app` knows about output folders or the command line.

pub mod cli;
pub mod contact_study;
pub mod model_study;
pub mod report;
pub mod run;
pub mod scheme_study;
pub mod sweep;
pub mod tradeoff;

pub use cli::{main_with, main_with_args};
