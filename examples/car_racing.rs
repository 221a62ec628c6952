//! CarRacing-v3: with no flags, GBAC 2p x 40 on the 96x96 gray frame, 5M steps, continuous actions.
//!
//! `cargo run --release --example car_racing -- --help` lists every flag; subcommands `eval`,
//! `seeds`, `sweep` and `report` test a run, run several seeds, sweep glimpses and write
//! a report (docs/reproduce.md).

use std::process::ExitCode;

use gbac::experiment::{Game, cli};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    cli::main(Game::CarRacing)
}
