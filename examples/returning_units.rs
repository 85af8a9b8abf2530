//! Do unit motions keep their keyword ids when they come back after a long absence?
//!
//! `cargo run --release --example returning_units -- [CONFIG.toml] [SEEDS] [PAUSE_S]`
//! (default: built-in config, seeds 0..9, no pause). Each seed generates
//! `SynthSpec::returning(seed, PAUSE_S)`: units 0 and 1 for 60 s, unit 2 alone for 60 s (longer
//! than the window), optionally a rest of PAUSE_S seconds, then units 0 and 1 again for 60 s. It
//! runs the per-stream pipeline in process as a daemon worker does, refits included
//! (`LiveModel::run_as_daemon`), and prints per seed `Synthetic::phase_identity`: recall per phase (one-to-one,
//! r_c >= 0.5), the share of the last phase's occurrences reported with a keyword id their unit
//! had in the first phase, and keyword ids per unit.

use std::sync::Arc;

use articulate::config::Config;
use articulate::offline::live_model::LiveModel;
use articulate::synth::{SynthSpec, Synthetic};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    articulate::init_logging("warn");
    let mut args = std::env::args().skip(1);
    let config = match args.next().filter(|a| !a.is_empty()) {
        Some(path) => Config::load(path.as_ref())?,
        None => Config::default(),
    };
    let seeds: Vec<u64> = match args.next().filter(|a| !a.is_empty()) {
        Some(s) => s.split(',').map(str::parse).collect::<Result<_, _>>()?,
        None => (0..10).collect(),
    };
    let pause_s: f64 = args.next().map_or(Ok(0.0), |s| s.parse())?;
    let config = Arc::new(config);
    eprintln!("seed  recall per phase      returning with first id  keywords/unit  recycled");
    let (mut sum_ret, mut sum_kpu) = (0.0, 0.0);
    for &seed in &seeds {
        let s = Synthetic::generate(&SynthSpec::returning(seed, pause_s));
        let run = LiveModel::run_as_daemon(config.clone(), 0, &s.recording, None)?;
        let events = run.identified();
        let id = s.phase_identity(&events, 0.5);
        sum_ret += id.returning_with_first_id;
        sum_kpu += id.keywords_per_unit;
        let recall: Vec<String> = id.recall.iter().map(|r| format!("{r:.2}")).collect();
        eprintln!(
            "{seed:>4}  {:<20}  {:>23.2}  {:>13.2}  {:>8}",
            recall.join(" "),
            id.returning_with_first_id,
            id.keywords_per_unit,
            run.stats.states_recycled
        );
        if std::env::var_os("RETURNING_IDS").is_some() {
            // Per unit: keyword id: matched events (phase of the first).
            for (unit, ids) in &id.ids {
                let list: Vec<String> = ids
                    .iter()
                    .map(|(k, (n, ph))| format!("{k}:{n}(p{ph})"))
                    .collect();
                eprintln!("        unit {unit}: {}", list.join(" "));
            }
            let mut spell = std::collections::BTreeMap::new();
            for o in &run.occurrences {
                spell
                    .entry(o.word.keyword)
                    .or_insert_with(|| (o.word.letters.clone(), o.word.start_frame));
            }
            for (k, (letters, first)) in spell {
                eprintln!("        keyword {k}: {letters:?} first at frame {first}");
            }
        }
    }
    let n = seeds.len() as f64;
    eprintln!(
        "mean  returning with first id {:.3}  keywords/unit {:.2}",
        sum_ret / n,
        sum_kpu / n
    );
    Ok(())
}
