//! The `articulate` command line.
//!
//! Exit codes: 0 success, 2 error (bad input, bad config, I/O, a bad command line, another
//! daemon on the same service names), printed as one line `error: ...`; `daemon` exits 3 when
//! it stopped with a stream failed during its run.

// Printing results is the binary's job; the library writes to a `&mut impl Write`.
#![allow(clippy::print_stdout)]

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod bench;
mod bounds;
#[cfg(feature = "bridge")]
mod bridge;
mod chunk;
mod convert;
mod daemon;
mod demo;
mod eval;
mod fit;
mod input_args;
mod keywords;
mod layout;
mod listen;
mod out;
mod replay;
mod segment;

/// Live unsupervised segmentation of human motion into unit motions.
#[derive(Parser, Debug)]
#[command(name = "articulate", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Starts a daemon, replays the bundled recording into it and prints the unit motions found.
    Demo(demo::Args),
    /// Runs the streaming daemon until SIGINT/SIGTERM.
    ///
    /// Exit codes: 0 stopped, every stream sound; 2 error (bad config or files, or another daemon
    /// already serves the [ipc] service names); 3 stopped, but a stream failed during the run (its
    /// stage panicked: it was isolated, its checkpoint quarantined as *.rejected, the other
    /// streams went on).
    Daemon(daemon::Args),
    /// Carries events and frames between the daemon and other hosts over zenoh (feature
    /// `bridge`).
    ///
    /// Role daemon (the daemon's host): its events out on articulate/<host>/events/<stream>
    /// (JSON; with --ros2 also CDR for ROS 2 on articulate/<host>/keyword_events), remote
    /// frames in from articulate/<from>/frames/<stream>, its acks out. Role rig
    /// (a capture host): local frames out, the remote daemon's acks in. Prints its counters as
    /// JSON at exit.
    #[cfg(feature = "bridge")]
    Bridge(bridge::Args),
    /// Not in this build: it was built without the cargo feature `bridge` (build it with
    /// `cargo build --release --features bridge`).
    #[cfg(not(feature = "bridge"))]
    Bridge(NoBridge),
    /// Publishes a recording's frames to the daemon as a capture process would.
    Replay(replay::Args),
    /// Prints unit-motion events as they are published.
    Listen(listen::Args),
    /// Fits the SVD/PCA reduction on recordings and saves it for the daemon.
    Fit(fit::Args),
    /// Segment recordings into elemental motions (batch sticky HDP-HMM over files).
    Segment(segment::SegmentArgs),
    /// Writes the feature matrix the model sees (a header row naming the channels).
    Convert(convert::ConvertArgs),
    /// Chunk documents (one per line) into words (MDL Gibbs sampler).
    Chunk(chunk::ChunkArgs),
    /// Measures latency and throughput over real iceoryx2 processes (table, or JSON); built
    /// with the feature `bridge`, also through `articulate bridge` on loopback.
    Bench(bench::Args),
    /// Score a segmentation against ground truth (labels, unit-motion events, words).
    ///
    /// Exactly one kind per call. Events against --truth-segments: one-to-one matching by
    /// concordance rate, an event counts whatever its keyword. Events against a --truth labels
    /// file (the true unit motions are its runs of labels other than --background, classed by
    /// label): that score, and the labelled one, where each keyword maps to the class most of its
    /// matched events' runs have (ties: the smaller class) and a match counts only when its run
    /// has its keyword's class: labelled P/R/F, purity (labelled correct / matched), classes
    /// covered, keywords per covered class.
    Eval(eval::EvalArgs),
    /// Lists the keywords (unit motions) of a model file written by `segment --save-model`.
    Keywords(keywords::Args),
    /// Prints the IPC contract as JSON: payload layouts, flags, service names and QoS (for
    /// clients in other languages, docs/ipc.md).
    Layout(layout::Args),
}

/// What the bridge command says in a build without the feature `bridge`.
#[cfg_attr(feature = "bridge", allow(dead_code))]
const NO_BRIDGE: &str = "this articulate was built without the bridge feature; build it with \
                         cargo build --release --features bridge";

/// `articulate bridge` in a build without the feature: takes any arguments, so that every
/// command line gets the same one-line error instead of clap's about the first option.
#[derive(clap::Args, Debug)]
#[cfg_attr(feature = "bridge", allow(dead_code))]
struct NoBridge {
    /// The arguments a bridge would take (docs/ipc.md, "Across hosts").
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    args: Vec<String>,
}

/// A command line clap refused, as one line `error: ...` (exit 2) like every other error;
/// `--help` and `--version` print in full (exit 0).
fn usage_error(e: &clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    match e.kind() {
        ErrorKind::DisplayHelp | ErrorKind::DisplayVersion => {
            let _ = e.print();
            ExitCode::SUCCESS
        }
        ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
            eprintln!("error: no command given (see articulate --help)");
            ExitCode::from(2)
        }
        _ => {
            // clap's first line is `error: <what>`; its tips and usage follow on more lines.
            let text = e.to_string();
            let first = text.lines().next().unwrap_or_default().trim();
            let what = first.strip_prefix("error:").unwrap_or(first).trim();
            eprintln!("error: {what} (see --help)");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return Ok(usage_error(&e)),
    };
    articulate::init_logging("info");
    match cli.command {
        Command::Demo(a) => demo::run(&a),
        Command::Daemon(a) => daemon::run(&a),
        #[cfg(feature = "bridge")]
        Command::Bridge(a) => bridge::run(&a),
        #[cfg(not(feature = "bridge"))]
        Command::Bridge(_) => anyhow::bail!(NO_BRIDGE),
        Command::Replay(a) => replay::run(&a),
        Command::Listen(a) => listen::run(&a),
        Command::Fit(a) => fit::run(&a),
        Command::Segment(args) => segment::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Chunk(args) => chunk::run(args),
        Command::Bench(a) => bench::run(&a),
        Command::Eval(args) => eval::run(args),
        Command::Keywords(a) => keywords::run(&a),
        Command::Layout(a) => layout::run(&a),
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    /// The default build's `Command::Bridge(NoBridge)`, here where the feature is on (`cargo
    /// test` always builds it).
    #[derive(Parser, Debug)]
    struct WithoutBridge {
        #[command(subcommand)]
        command: Only,
    }

    #[derive(clap::Subcommand, Debug)]
    enum Only {
        Bridge(NoBridge),
    }

    #[test]
    fn a_build_without_the_bridge_takes_any_bridge_command_line_to_say_so() {
        for line in [
            &["articulate", "bridge"][..],
            &[
                "articulate",
                "bridge",
                "--role",
                "rig",
                "--connect",
                "tcp/h:1",
            ],
            &["articulate", "bridge", "--no-such-option", "x"],
        ] {
            let parsed = WithoutBridge::try_parse_from(line);
            assert!(parsed.is_ok(), "{line:?}: {parsed:?}");
        }
        assert_eq!(
            format!("error: {NO_BRIDGE}"),
            "error: this articulate was built without the bridge feature; build it with cargo \
             build --release --features bridge"
        );
    }
}
