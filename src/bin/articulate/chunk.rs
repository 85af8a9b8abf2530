//! `articulate chunk FILE [--format chars|tokens] [--out OUT] [--seed N] [--strip-spaces]`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use articulate::chunk::{TextCorpus, TextFormat, chunk_corpus};
use articulate::config::ChunkObjective;
use articulate::config::Config;
use articulate::metrics::{boundary_prf, token_prf, word_ends_of_spaced};

/// Input/output format of `chunk`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default)]
pub enum Format {
    /// Each character is a letter; output words separated by single spaces.
    #[default]
    Chars,
    /// Letters separated by spaces; output `|` between words.
    Tokens,
}

/// Chunks documents (one per line) into words with the MDL Gibbs sampler.
#[derive(clap::Args, Debug)]
pub struct ChunkArgs {
    /// The documents, one per line.
    pub file: PathBuf,
    /// `chars`: each character is a letter; `tokens`: letters separated by spaces.
    #[arg(long, value_enum, default_value_t = Format::Chars)]
    pub format: Format,
    /// Write the segmented lines here instead of standard output.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the RNG (default: `[sampler] seed` of the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// With `chars`: remove whitespace from lines instead of rejecting them (e.g. gold text).
    #[arg(long)]
    pub strip_spaces: bool,
    /// Config file (its `[chunker]` section is used).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override `[chunker] sweeps`.
    #[arg(long)]
    pub sweeps: Option<usize>,
    /// Also write the full result as JSON here: word ends per document, the dictionary with
    /// counts, the description-length trace per sweep and the best L.
    #[arg(long)]
    pub result: Option<PathBuf>,
    /// With `--strip-spaces`: score the words against the input's spaces (token and boundary
    /// precision/recall/F) and print them with the wall time to standard error.
    #[arg(long)]
    pub score: bool,
}

/// Runs the command.
pub fn run(args: ChunkArgs) -> anyhow::Result<ExitCode> {
    let config = Config::load_with(args.config.as_deref(), |c| {
        if let Some(s) = args.sweeps {
            c.chunker.sweeps = s;
            c.chunker.anneal_sweeps = c.chunker.anneal_sweeps.min(s);
        }
    })?;
    let text = std::fs::read_to_string(&args.file)
        .with_context(|| format!("cannot read {}", args.file.display()))?;
    let format = match args.format {
        Format::Chars => TextFormat::Chars,
        Format::Tokens => TextFormat::Tokens,
    };
    if args.score && !(args.strip_spaces && matches!(args.format, Format::Chars)) {
        anyhow::bail!(
            "--score needs --format chars --strip-spaces (the spaces are the gold words)"
        );
    }
    let corpus = TextCorpus::parse(&text, &args.file, format, args.strip_spaces)?;
    let mut rng = articulate::rng::seeded(args.seed.unwrap_or(config.sampler.seed));
    let t0 = Instant::now();
    let result = chunk_corpus(&corpus.docs, &config.chunker, &mut rng);
    let elapsed = t0.elapsed();
    let mut out = String::new();
    for (d, ends) in result.word_ends.iter().enumerate() {
        out.push_str(&corpus.format_line(d, ends));
        out.push('\n');
    }
    match &args.out {
        Some(path) => std::fs::write(path, &out)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => std::io::stdout().lock().write_all(out.as_bytes())?,
    }
    if let Some(path) = &args.result {
        let json = serde_json::to_string(&result)?;
        std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
    }
    if args.score {
        let gold: Vec<Vec<usize>> = text.lines().map(word_ends_of_spaced).collect();
        let t = token_prf(&gold, &result.word_ends);
        let b = boundary_prf(&gold, &result.word_ends);
        let letters: usize = corpus.docs.iter().map(Vec::len).sum();
        eprintln!(
            "documents {} letters {} words {} types {}",
            corpus.docs.len(),
            letters,
            result.word_ends.iter().map(Vec::len).sum::<usize>(),
            result.dictionary.len()
        );
        eprintln!(
            "token    P {:.4} R {:.4} F {:.4}",
            t.precision, t.recall, t.f
        );
        eprintln!(
            "boundary P {:.4} R {:.4} F {:.4}",
            b.precision, b.recall, b.f
        );
        eprintln!(
            "L initial {:.1} best {:.1} (L(d) {:.1} + L(dict) {:.1}) nats; chunking took {:.3} s",
            result.initial_total,
            result.best_total,
            result.best_dl_doc,
            result.best_dl_dict,
            elapsed.as_secs_f64()
        );
        if let Some([alpha0, alpha1]) = result.bigram_alphas {
            eprintln!("bigram code: L(d) is the bigram word code, alpha0 {alpha0} alpha1 {alpha1}");
        }
        if let [u, b] = result.candidates.as_slice() {
            let kept = match result.objective {
                ChunkObjective::Bigram => "bigram",
                _ => "unigram",
            };
            eprintln!(
                "objective auto: kept the {kept} chain; description lengths: unigram chain {:.1}, bigram chain {:.1} nats",
                u.description.length(),
                b.description.length()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
