//! `articulate chunk FILE [--format chars|tokens] [--out OUT] [--seed N] [--strip-spaces]`.

use std::process::Command;

fn articulate() -> Command {
    Command::new(env!("CARGO_BIN_EXE_articulate"))
}

/// Runs the command and asserts it succeeded, showing its standard error if not.
fn run_ok(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A planted corpus: lines of words from a 4-word lexicon, so the words are recoverable.
fn planted_lines() -> Vec<String> {
    let lexicon = ["abc", "dea", "fgh", "ibd"];
    let mut x: u64 = 7;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 33) as usize
    };
    (0..80)
        .map(|_| {
            let n = 2 + next() % 4;
            (0..n)
                .map(|_| lexicon[next() % 4])
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect()
}

#[test]
fn chunk_chars_writes_words_that_spell_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let gold = planted_lines();
    let input = dir.path().join("in.txt");
    std::fs::write(&input, gold.join("\n") + "\n").unwrap();
    let out = dir.path().join("out.txt");
    let seeded = [
        "chunk",
        input.to_str().unwrap(),
        "--strip-spaces",
        "--seed",
        "3",
    ];
    run_ok(articulate().args(seeded).arg("--out").arg(&out));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), gold.len());
    for (o, g) in lines.iter().zip(&gold) {
        assert_eq!(o.replace(' ', ""), g.replace(' ', ""));
        assert!(
            !o.contains("  ") && !o.starts_with(' ') && !o.ends_with(' '),
            "{o:?}"
        );
    }
    // The planted words are found: most lines come back exactly as the gold.
    let exact = lines
        .iter()
        .zip(&gold)
        .filter(|(o, g)| **o == g.as_str())
        .count();
    assert!(
        exact * 10 >= gold.len() * 9,
        "{exact} of {} lines exact",
        gold.len()
    );
    // The JSON result has the trace (one point per sweep) and the dictionary.
    let json_path = dir.path().join("result.json");
    run_ok(
        articulate()
            .args([
                "chunk",
                input.to_str().unwrap(),
                "--strip-spaces",
                "--sweeps",
                "30",
            ])
            .arg("--result")
            .arg(&json_path)
            .arg("--out")
            .arg(dir.path().join("o2.txt")),
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(json["trace"].as_array().unwrap().len(), 30);
    assert_eq!(json["word_ends"].as_array().unwrap().len(), gold.len());
    assert!(json["best_total"].as_f64().unwrap() > 0.0);
    assert!(!json["dictionary"].as_array().unwrap().is_empty());
    // Same seed, same output, on standard output this time.
    let again = run_ok(articulate().args(seeded));
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
}

#[test]
fn chunk_tokens_puts_bars_between_words() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("doc.txt");
    let line = "10 7 14 3 10 7 14 22 10 7 14 3";
    std::fs::write(&input, format!("{line}\n{line}\n")).unwrap();
    let out = run_ok(articulate().args(["chunk", input.to_str().unwrap(), "--format", "tokens"]));
    let text = String::from_utf8(out.stdout).unwrap();
    for l in text.lines() {
        let letters: Vec<&str> = l.split_whitespace().filter(|t| *t != "|").collect();
        assert_eq!(letters.join(" "), line);
        assert!(!l.starts_with('|') && !l.ends_with('|'));
    }
}

#[test]
fn the_brent_config_loads_and_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in.txt");
    std::fs::write(&input, planted_lines().join("\n")).unwrap();
    let brent = concat!(env!("CARGO_MANIFEST_DIR"), "/config/brent.toml");
    let out = run_ok(
        articulate()
            .args([
                "chunk",
                input.to_str().unwrap(),
                "--strip-spaces",
                "--score",
            ])
            .args(["--config", brent, "--out"])
            .arg(dir.path().join("o.txt")),
    );
    let err = String::from_utf8(out.stderr).unwrap();
    // The planted 4-word lexicon is recovered (measured: token F 0.987, boundary F 0.991).
    let f_of = |row: &str| -> f64 {
        let line = err
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("no {row:?} row in {err}"));
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    assert!(f_of("token    P") >= 0.95, "{err}");
    assert!(f_of("boundary P") >= 0.95, "{err}");
}

#[test]
fn chars_with_spaces_fails_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("gold.txt");
    std::fs::write(&input, "abc\nab c\n").unwrap();
    let out = articulate()
        .args(["chunk", input.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.starts_with("error: "), "{err}");
    assert!(err.contains("gold.txt:2:"), "{err}");
    assert!(err.contains("--strip-spaces"), "{err}");
}
