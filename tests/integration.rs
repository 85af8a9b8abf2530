//! Integration tests: the real `articulate` binary. One test binary; one module per command.

// `articulate chunk` on small files (issue 3).
#[path = "integration/chunk_cli.rs"]
mod chunk_cli;

// `articulate eval`, and `segment --model/--report` feeding it (issue 6).
#[path = "integration/eval_cli.rs"]
mod eval_cli;
