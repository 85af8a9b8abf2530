//! A controller reacting to unit-motion events (say, a robot imitating what it sees).
//!
//! `cargo run --example controller`: prints what it would do for each keyword until Ctrl-C.
//! Run it beside `articulate daemon` (and a capture, e.g. `articulate replay FILE`).

#![allow(clippy::print_stdout)]

use std::collections::BTreeMap;
use std::time::Duration;

use articulate::config::IpcConfig;
use articulate::ipc::ports::{self, EventSubscriber};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let node = ports::node("controller")?;
    let events = EventSubscriber::new(&node, &IpcConfig::default().events_service)?;
    let mut seen: BTreeMap<u32, usize> = BTreeMap::new();
    // node.wait returns an error on SIGINT/SIGTERM: that ends the loop cleanly.
    while node.wait(Duration::ZERO).is_ok() {
        events.wait_and_drain(Duration::from_millis(500), |e| {
            let n = seen.entry(e.keyword_id()).or_default();
            *n += 1;
            let secs = (e.end_ns().saturating_sub(e.start_ns())) as f64 / 1e9;
            println!(
                "unit motion {} (letters {:?}) seen {} time(s), {secs:.2} s long: replaying it",
                e.keyword_id(),
                e.letters(),
                n
            );
        })?;
    }
    Ok(())
}
