//! `handoff`: teach a robot arm from a few robot demonstrations plus many eye-in-hand human videos.
//!
//! One file per subcommand; each parses its arguments, loads its config and calls one library function.
mod check_idm;
mod collect;
mod eval;
mod experiment;
mod import;
mod label;
mod serve;
mod show;
mod train;
mod translate;

use clap::{Parser, Subcommand};

/// mimalloc reuses the large per-call buffers of the networks that glibc hands out as fresh
/// mmap'd pages; training the cpu presets runs 11–15 % faster with it (`scripts/bench_train.sh`),
/// and [`handoff_learn::keep_freed_memory`] keeps it from returning them to the OS between steps.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// handoff: learn manipulation from eye-in-hand robot demos and human videos.
#[derive(Parser)]
#[command(name = "handoff", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Collect robot demos, robot play or human videos in the simulator into a LeRobot-format dataset.
    Collect(collect::Args),
    /// Write a contact sheet (PNG) and animated GIFs of chosen episodes, masked and unmasked.
    Show(show::Args),
    /// Train the inverse dynamics model on robot play.
    TrainIdm(train::Args),
    /// Label human videos with the inverse model (and measure label quality where ground truth exists).
    Label(label::Args),
    /// Measure an inverse model against the actions a dataset recorded (robot demos, held-out play, robot logs).
    CheckIdm(check_idm::Args),
    /// Train the grasp-conditioned BC policy on robot demos plus labeled human demos.
    TrainBc(train::Args),
    /// Train a CycleGAN on unpaired robot and human frames (the CycleGAN baseline).
    TrainCyclegan(train::Args),
    /// Translate a human dataset into the robot domain with a trained CycleGAN (+ contact sheet).
    Translate(translate::Args),
    /// Roll out a trained policy in simulated variants; success rate ± s.e. per variant, GIFs.
    Eval(eval::Args),
    /// Run a whole experiment from a spec file (collect, inverse model, label, BC methods, eval, report).
    Experiment(experiment::Args),
    /// Import real recordings: human videos, LeRobot v3.0 datasets, robomimic HDF5.
    Import(import::Args),
    /// Export a dataset for other tools (LeRobot with mp4 video features).
    Export(import::ExportArgs),
    /// Serve a trained BC policy to a robot (OpenPI websocket protocol, GET /healthz).
    Serve(serve::Args),
}

fn main() -> anyhow::Result<()> {
    restore_default_sigpipe();
    handoff_learn::keep_freed_memory();
    match Cli::parse().command {
        Command::Collect(args) => collect::run(args),
        Command::Show(args) => show::run(args),
        Command::TrainIdm(args) => train::run_idm(args),
        Command::Label(args) => label::run(args),
        Command::CheckIdm(args) => check_idm::run(args),
        Command::TrainBc(args) => train::run_bc(args),
        Command::TrainCyclegan(args) => train::run_cyclegan(args),
        Command::Translate(args) => translate::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Import(args) => import::run(args),
        Command::Export(args) => import::run_export(args),
    }
}

/// Rust ignores SIGPIPE, so printing into a closed pipe (`handoff collect ... | head -1`) would
/// panic; like other Unix tools, the program should just end there.
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any other thread exists; SIG_DFL is a valid action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
