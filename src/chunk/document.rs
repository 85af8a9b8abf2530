//! Documents: label sequences with consecutive repeats removed (seed study sec. 3.1, Fig. 5),
//! each letter keeping its frame span; and the text formats of `articulate chunk`.

use std::collections::BTreeMap;
use std::path::Path;

use super::ChunkError;
use crate::frame::FrameIndex;

/// One letter of a document: a state label held over a run of frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Letter {
    /// The state label (the letter).
    pub symbol: u32,
    /// First frame of the run.
    pub start_frame: FrameIndex,
    /// One past the last frame of the run.
    pub end_frame: FrameIndex,
}

/// A document: the letters of one recording or stream, in order.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Document {
    /// The letters.
    pub letters: Vec<Letter>,
}

impl Document {
    /// Collapses runs of equal labels (one label per frame) into letters with their spans.
    pub fn from_labels(labels: &[u32]) -> Document {
        let mut letters: Vec<Letter> = Vec::new();
        for (t, &symbol) in (0..).zip(labels) {
            match letters.last_mut() {
                Some(last) if last.symbol == symbol => last.end_frame = t + 1,
                _ => letters.push(Letter {
                    symbol,
                    start_frame: t,
                    end_frame: t + 1,
                }),
            }
        }
        Document { letters }
    }

    /// The letter symbols, the input of the chunker.
    pub fn symbols(&self) -> Vec<u32> {
        self.letters.iter().map(|l| l.symbol).collect()
    }

    /// Number of letters.
    pub fn len(&self) -> usize {
        self.letters.len()
    }

    /// Whether the document has no letters.
    pub fn is_empty(&self) -> bool {
        self.letters.is_empty()
    }
}

/// How `articulate chunk` reads and writes documents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TextFormat {
    /// Each character is a letter; output words are separated by single spaces.
    #[default]
    Chars,
    /// Letters are separated by whitespace; output has `|` between words.
    Tokens,
}

/// Documents read from text, with the table to write letters back.
#[derive(Debug, Clone, Default)]
pub struct TextCorpus {
    /// One letter sequence per input line.
    pub docs: Vec<Vec<u32>>,
    /// The text of each symbol (a character, or a token).
    pub symbols: Vec<String>,
    /// The format it was read in.
    pub format: TextFormat,
}

impl TextCorpus {
    /// Parses one document per line. With [`TextFormat::Chars`] a line containing whitespace is
    /// an error naming the line unless `strip_spaces` (then whitespace is removed first). With
    /// [`TextFormat::Tokens`] the token `|` is reserved (it separates output words).
    pub fn parse(
        text: &str,
        path: &Path,
        format: TextFormat,
        strip_spaces: bool,
    ) -> Result<TextCorpus, ChunkError> {
        let mut table: BTreeMap<String, u32> = BTreeMap::new();
        let mut symbols: Vec<String> = Vec::new();
        let mut intern = |s: &str| -> u32 {
            if let Some(&id) = table.get(s) {
                return id;
            }
            let id = symbols.len() as u32;
            symbols.push(s.to_string());
            table.insert(s.to_string(), id);
            id
        };
        let mut docs = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.strip_suffix('\r').unwrap_or(raw);
            let err = |message: String| ChunkError::Input {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            };
            let doc = match format {
                TextFormat::Chars => {
                    if !strip_spaces && line.chars().any(char::is_whitespace) {
                        return Err(err("line contains whitespace; in chars format each \
                             character is a letter (pass --strip-spaces to remove it, e.g. for \
                             gold-segmented text)"
                            .into()));
                    }
                    let mut buf = [0u8; 4];
                    line.chars()
                        .filter(|c| !c.is_whitespace())
                        .map(|c| intern(c.encode_utf8(&mut buf)))
                        .collect()
                }
                TextFormat::Tokens => {
                    let mut doc = Vec::new();
                    for tok in line.split_whitespace() {
                        if tok.contains('|') {
                            return Err(err(format!(
                                "token {tok:?} contains `|`, which separates words in the output"
                            )));
                        }
                        doc.push(intern(tok));
                    }
                    doc
                }
            };
            docs.push(doc);
        }
        Ok(TextCorpus {
            docs,
            symbols,
            format,
        })
    }

    /// Writes document `doc` split at `ends` (exclusive word ends, the last equal to its length)
    /// as one line without the newline.
    pub fn format_line(&self, doc: usize, ends: &[usize]) -> String {
        let letters = &self.docs[doc];
        let mut out = String::new();
        let mut start = 0;
        for (k, &end) in ends.iter().enumerate() {
            if k > 0 {
                out.push_str(match self.format {
                    TextFormat::Chars => " ",
                    TextFormat::Tokens => " | ",
                });
            }
            for (j, &a) in letters[start..end].iter().enumerate() {
                if j > 0 && self.format == TextFormat::Tokens {
                    out.push(' ');
                }
                out.push_str(&self.symbols[a as usize]);
            }
            start = end;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_labels_collapses_runs_and_keeps_spans() {
        let d = Document::from_labels(&[3, 3, 1, 1, 1, 3, 2]);
        let spans: Vec<_> = d
            .letters
            .iter()
            .map(|l| (l.symbol, l.start_frame, l.end_frame))
            .collect();
        assert_eq!(spans, vec![(3, 0, 2), (1, 2, 5), (3, 5, 6), (2, 6, 7)]);
        assert!(Document::from_labels(&[]).is_empty());
    }

    #[test]
    fn chars_with_spaces_is_an_error_naming_the_line() {
        let err = TextCorpus::parse("ab\nc d\n", Path::new("x.txt"), TextFormat::Chars, false)
            .unwrap_err();
        insta::assert_snapshot!(err.to_string(), @"x.txt:2: line contains whitespace; in chars format each character is a letter (pass --strip-spaces to remove it, e.g. for gold-segmented text)");
        let ok =
            TextCorpus::parse("ab\nc d\n", Path::new("x.txt"), TextFormat::Chars, true).unwrap();
        assert_eq!(ok.docs, vec![vec![0, 1], vec![2, 3]]);
        assert_eq!(ok.format_line(1, &[1, 2]), "c d");
    }

    #[test]
    fn tokens_round_trip_with_bars() {
        let c =
            TextCorpus::parse("10 7 14 3\n", Path::new("t"), TextFormat::Tokens, false).unwrap();
        assert_eq!(c.docs, vec![vec![0, 1, 2, 3]]);
        assert_eq!(c.format_line(0, &[3, 4]), "10 7 14 | 3");
        let err =
            TextCorpus::parse("1 | 2\n", Path::new("t"), TextFormat::Tokens, false).unwrap_err();
        assert!(err.to_string().contains("t:1:"), "{err}");
    }
}
