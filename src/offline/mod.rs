//! Offline (batch) pipelines over whole recordings: the seed study's batch procedure.

pub mod evaluate;
pub mod report;
pub mod segment;
