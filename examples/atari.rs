//! Any ALE game with the paper's Atari wrappers and Pong's settings: `--env-id` names it
//! (e.g. `BreakoutNoFrameskip-v4`, `MsPacmanNoFrameskip-v4`, `ALE/Breakout-v5`), the action
//! count is the game's, and the run is named after the id (`runs/breakout-v4-gbac-3p40-s1`).
//!
//! `cargo run --release --example atari -- --env-id BreakoutNoFrameskip-v4` trains GBAC
//! 3p x 40 for 10M steps; `--help` lists every flag, and the subcommands `eval`, `seeds`,
//! `sweep` and `report` work as for Pong (docs/reproduce.md).

use std::process::ExitCode;

use gbac::experiment::{Game, cli};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main(Game::Atari)
}
