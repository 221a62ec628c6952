//! Atari Pong (PongNoFrameskip-v4): with no flags, GBAC 3p x 40 on the full 210x160 frame, 15M steps, the paper's settings (spec §5).
//!
//! `cargo run --release --example pong -- --help` lists every flag; subcommands `eval`,
//! `seeds`, `sweep` and `report` test a run, run several seeds, sweep glimpses and write
//! a report (docs/reproduce.md).

use std::process::ExitCode;

use gbac::experiment::{Game, cli};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main(Game::Pong)
}
