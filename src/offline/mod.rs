//! Offline (batch) pipelines over whole recordings: the seed study's batch procedure.

pub mod evaluate;
pub mod live_model;
pub mod report;
pub mod segment;
