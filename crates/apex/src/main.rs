//! `apex`: the command line of Apex.
//!
//! Subcommands: `simulate` (one manoeuvre → summary, time series, figures;
//! or a section of a circuit), `track show` and `lap` / `lap qss` (real
//! circuits),
//! `defaults export` (the built-in data files, for editing), `optimize`
//! (a local NSGA-II run), `problem show` (a problem's variables), `serve`
//! (the HTTP coordinator), `up` (coordinator, workers and dashboard in one
//! process), `worker` (evaluates for coordinators), and the
//! clients `token create|list|revoke`, `team list|set-limits` and `job submit|list|show|front|cancel|delete`, `lap submit|list|show|result|pause|resume|cancel`. Exit codes: 0 success, 2 bad input (a message names
//! the file, field and problem), 1 anything else.

mod circuit;
mod cli_error;
mod client;
mod defaults;
mod lap_optimize;
mod optimize;
mod output;
mod problem;
mod serve;
mod simulate;
mod up;
mod worker;

use clap::{Parser, Subcommand};

use cli_error::CliError;

/// mimalloc instead of the system allocator. A coordinator answering a
/// herd of 1000 long-polling workers allocates and frees on every runtime
/// thread at once; with glibc's malloc the threads queued on its arena locks
/// (in one benchmark run each, a herd's p99 lease latency was 59.8 ms with
/// glibc and 32.9 ms with mimalloc: `docs/service-performance.md`). No
/// result depends on the allocator: the arithmetic is the same.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "apex",
    version,
    about = "Apex: find the fastest way to drive a racing-track section"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one manoeuvre: the paper's baseline, or a decision vector.
    Simulate(simulate::SimulateArgs),
    /// The built-in data files (vehicle, track, driver).
    Defaults {
        #[command(subcommand)]
        action: defaults::DefaultsAction,
    },
    /// Optimise a problem locally with NSGA-II (no server).
    Optimize(optimize::OptimizeArgs),
    /// Run the HTTP coordinator (REST API v1) on SQLite or PostgreSQL.
    Serve(serve::ServeArgs),
    /// Evaluate candidates for one or more coordinators (until SIGTERM/Ctrl-C).
    Worker(worker::WorkerArgs),
    /// Tokens of a coordinator (admin): create, list, revoke.
    Token(client::TokenArgs),
    /// Teams of a coordinator: fair-share weight and limits (admin).
    Team(client::TeamArgs),
    /// Jobs on a coordinator: submit, list, show, front, cancel, delete.
    Job(client::JobArgs),
    /// Everything on this machine: coordinator (SQLite), workers on all cores and the dashboard.
    #[command(long_about = up::LONG_ABOUT)]
    Up(up::UpArgs),
    /// Surveyed circuits: `track show FILE` (length, widths, corners, track.svg).
    Track(circuit::TrackArgs),
    /// A flying lap with the closed-loop driver; `lap qss` (the QSS bound), `lap optimize`, and laps on a coordinator.
    Lap(Box<circuit::LapArgs>),
    /// Describe the optimisation problems.
    Problem {
        #[command(subcommand)]
        action: problem::ProblemAction,
    },
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => simulate::run(args),
        Command::Defaults { action } => defaults::run(action),
        Command::Optimize(args) => optimize::run(args),
        Command::Problem { action } => problem::run(action),
        Command::Track(args) => circuit::track(args),
        Command::Lap(args) => circuit::lap(*args),
        Command::Worker(args) => worker::run(args),
        Command::Token(args) => client::token(args),
        Command::Team(args) => client::team(args),
        Command::Job(args) => client::job(args),
        Command::Serve(args) => serve::run(args),
        Command::Up(args) => up::run(args),
    };
    if let Err(e) = result {
        let (code, err) = match e {
            CliError::Input(err) => (2, err),
            CliError::Runtime(err) => (1, err),
        };
        eprintln!("error: {err:#}");
        std::process::exit(code);
    }
}
