//! Writes the bundled recording `examples/data/synthetic_units.csv` and its truth file.
//!
//! `cargo run --example make_synthetic -- [SEED] [OUT_STEM]` (default seed 7,
//! `examples/data/synthetic_units`). The same seed writes the same bytes.

use std::io::BufWriter;

use articulate::synth::{SynthSpec, Synthetic};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let seed = args.next().map(|s| s.parse()).transpose()?.unwrap_or(7);
    let stem = args
        .next()
        .unwrap_or_else(|| "examples/data/synthetic_units".into());
    let s = Synthetic::generate(&SynthSpec {
        seed,
        ..SynthSpec::default()
    });
    let mut out = BufWriter::new(std::fs::File::create(format!("{stem}.csv"))?);
    s.write_csv(&mut out)?;
    let truth = serde_json::to_string_pretty(&s.truth())?;
    std::fs::write(format!("{stem}.truth.json"), truth + "\n")?;
    eprintln!(
        "{stem}.csv: {} frames x {} channels, {} planted occurrences of {} unit motions",
        s.recording.n_frames(),
        s.recording.n_dims,
        s.planted.len(),
        s.units.len()
    );
    Ok(())
}
