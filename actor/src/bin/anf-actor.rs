//! `anf-actor`: one actor process of a run on one of anf's MuJoCo tasks (started by `anf train`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(actor::cli::run(&actor::cli::ActorArgs::parse(), actor::own_task))
}
