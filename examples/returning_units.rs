//! Do unit motions keep their keyword ids when they come back after a long absence?
//!
//! `cargo run --release --example returning_units -- [CONFIG.toml] [SEEDS] [PAUSE_S]`
//! (default: built-in config, seeds 0..9, no pause). Each seed generates a recording in phases
//! (`SynthSpec::schedule`): units 0 and 1 for 60 s, unit 2 alone for 60 s (longer than the
//! window), optionally a rest of PAUSE_S seconds, then units 0 and 1 again for 60 s. It runs the
//! per-stream pipeline in process (`articulate::stream::run_recording`, as a daemon worker) and
//! prints per seed: recall of each phase (one-to-one, r_c >= 0.5), the share of the last phase's
//! planted occurrences reported with a keyword id its unit had in the first phase, and keyword
//! ids per unit.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use articulate::config::Config;
use articulate::metrics::{Span, unit_motion_scores};
use articulate::stream::run_recording;
use articulate::synth::{Phase, SynthSpec, Synthetic};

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
    eprintln!("seed  recall(phase 1, 2, last)  returning with first id  keywords/unit  recycled");
    let (mut sum_ret, mut sum_kpu) = (0.0, 0.0);
    for &seed in &seeds {
        let s = Synthetic::generate(&returning_spec(seed, pause_s));
        let run = run_recording(config.clone(), 0, &s.recording)?;
        let events: Vec<Span> = run.occurrences.iter().map(|o| o.span()).collect();
        let sc = unit_motion_scores(&s.planted_spans(), &events, 0.5);
        let n_phases = s.spec.schedule.len();
        let phase_of = |frame: u64| {
            let mut end = 0;
            for (i, p) in s.spec.schedule.iter().enumerate() {
                end += p.frames as u64;
                if frame < end {
                    return i;
                }
            }
            n_phases - 1
        };
        // Per unit: the keyword ids of its matched events in the first phase and overall.
        let mut first_ids: BTreeMap<usize, BTreeSet<u32>> = BTreeMap::new();
        let mut all_ids: BTreeMap<usize, BTreeSet<u32>> = BTreeMap::new();
        let mut matched_in = vec![0usize; n_phases];
        let mut planted_in = vec![0usize; n_phases];
        for p in &s.planted {
            planted_in[phase_of(p.start_frame)] += 1;
        }
        let mut by_segment = BTreeMap::new();
        for m in &sc.matches {
            let p = s.planted[m.segment];
            let id = run.occurrences[m.event].keyword_id;
            let phase = phase_of(p.start_frame);
            matched_in[phase] += 1;
            if phase == 0 {
                first_ids.entry(p.unit).or_default().insert(id);
            }
            all_ids.entry(p.unit).or_default().insert(id);
            by_segment.insert(m.segment, id);
        }
        let last = n_phases - 1;
        let (mut returning, mut returning_ok) = (0, 0);
        for (i, p) in s.planted.iter().enumerate() {
            if phase_of(p.start_frame) != last {
                continue;
            }
            returning += 1;
            if let Some(id) = by_segment.get(&i)
                && first_ids.get(&p.unit).is_some_and(|ids| ids.contains(id))
            {
                returning_ok += 1;
            }
        }
        let ret = returning_ok as f64 / returning.max(1) as f64;
        let kpu = all_ids.values().map(BTreeSet::len).sum::<usize>() as f64 / s.spec.n_units as f64;
        sum_ret += ret;
        sum_kpu += kpu;
        if std::env::var_os("RETURNING_DETAIL").is_some() {
            let mut per: BTreeMap<(usize, u32, Vec<u32>), Vec<usize>> = BTreeMap::new();
            for m in &sc.matches {
                let p = s.planted[m.segment];
                let o = &run.occurrences[m.event];
                per.entry((p.unit, o.keyword_id, o.letters.clone()))
                    .or_default()
                    .push(phase_of(p.start_frame));
            }
            for ((u, id, letters), phases) in per {
                eprintln!("      unit {u} keyword {id} {letters:?}: phases {phases:?}");
            }
        }
        let recall = |i: usize| matched_in[i] as f64 / planted_in[i].max(1) as f64;
        eprintln!(
            "{seed:>4}  {:.2} {:.2} {:.2}  {:>25.2}  {kpu:>13.2}  {:>8}",
            recall(0),
            recall(1),
            recall(last),
            ret,
            run.stats.states_recycled
        );
    }
    let n = seeds.len() as f64;
    eprintln!(
        "mean  returning with first id {:.3}  keywords/unit {:.2}",
        sum_ret / n,
        sum_kpu / n
    );
    Ok(())
}

/// Units 0 and 1 for 60 s, unit 2 alone for 60 s, a rest of `pause_s`, units 0 and 1 for 60 s.
pub fn returning_spec(seed: u64, pause_s: f64) -> SynthSpec {
    let base = SynthSpec::default();
    let s = |sec: f64| (sec * base.frame_rate_hz) as usize;
    let mut schedule = vec![
        Phase {
            frames: s(60.0),
            units: vec![0, 1],
        },
        Phase {
            frames: s(60.0),
            units: vec![2],
        },
    ];
    if pause_s > 0.0 {
        schedule.push(Phase {
            frames: s(pause_s),
            units: Vec::new(),
        });
    }
    schedule.push(Phase {
        frames: s(60.0),
        units: vec![0, 1],
    });
    SynthSpec {
        seed,
        schedule,
        ..base
    }
}
