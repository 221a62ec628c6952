//! Atari SpaceInvaders (SpaceInvadersNoFrameskip-v4): with no flags, GBAC 3p x 40 on the full frame, 20M steps.
//!
//! `cargo run --release --example space_invaders -- --help` lists every flag; subcommands `eval`,
//! `seeds`, `sweep` and `report` test a run, run several seeds, sweep glimpses and write
//! a report (docs/reproduce.md).

use std::process::ExitCode;

use gbac::experiment::{Game, cli};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main(Game::SpaceInvaders)
}
