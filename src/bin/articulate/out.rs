//! Standard output for commands that report as they go (`replay`, `listen`): a reader that
//! goes away (`articulate replay ... | head -1`) ends the output quietly instead of a panic.

use std::io::Write;

/// Lines to standard output; after a broken pipe, nothing more is written.
#[derive(Default)]
pub struct Out {
    closed: bool,
}

impl Out {
    /// Writes `line` and a newline, flushed. `Ok(false)`: the reader has closed standard output
    /// (now or before), so nothing was written; other write errors are errors.
    pub fn line(&mut self, line: &str) -> std::io::Result<bool> {
        if self.closed {
            return Ok(false);
        }
        let mut out = std::io::stdout().lock();
        match writeln!(out, "{line}").and_then(|()| out.flush()) {
            Ok(()) => Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                self.closed = true;
                Ok(false)
            }
            Err(e) => Err(e),
        }
    }
}
