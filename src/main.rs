//! The `occufit` command line: parses arguments and calls the library.

use clap::{Parser, Subcommand};
use occufit::cli;

#[derive(Parser)]
#[command(name = "occufit", version, about = "Identify how vehicle occupants hold themselves up in braking and lane changes")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the built-in model file
    Model(cli::model::Args),
    /// Simulate a model under an acceleration pulse and write the relative angle traces
    Simulate(cli::simulate::Args),
    /// Validate a dataset and print one row per trial
    Check(cli::check::Args),
    /// Fit each trial's controller gains and reaction time
    Fit(cli::fit::Args),
    /// Fit candidate model structures to every trial and let the data choose (BIC)
    Compare(cli::compare::Args),
    /// Pointwise (or arc-length) corridors of every angle channel
    Corridor(cli::corridor::Args),
    /// Classify trials as slack, average and tense
    Types(cli::types::Args),
    /// Default gain sets per occupant type
    Defaults(cli::defaults::Args),
    /// ISO/TS 18571 objective rating of one curve against another
    Rate(cli::rate::Args),
    /// Self-contained HTML corridor comparison report
    Report(cli::report::Args),
    /// Serve the controller, the occupant and fit jobs over TCP (docs/protocol.md)
    Serve(cli::serve::Args),
    /// Write an FMI 2.0 co-simulation FMU of the controller or the occupant
    Fmu(cli::fmu::Args),
    /// Import lab recordings: C3D motion capture, ISO-MME channels
    Import(cli::import::Args),
}

fn main() {
    let cli = Cli::parse();
    occufit::workers::init_global();
    let res = match cli.command {
        Command::Model(a) => cli::model::run(a),
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Check(a) => cli::check::run(a),
        Command::Fit(a) => cli::fit::run(a),
        Command::Compare(a) => cli::compare::run(a),
        Command::Corridor(a) => cli::corridor::run(a),
        Command::Types(a) => cli::types::run(a),
        Command::Defaults(a) => cli::defaults::run(a),
        Command::Rate(a) => cli::rate::run(a),
        Command::Report(a) => cli::report::run(a),
        Command::Serve(a) => cli::serve::run(a),
        Command::Fmu(a) => cli::fmu::run(a),
        Command::Import(a) => cli::import::run(a),
    };
    if let Err(e) = res {
        for line in e.to_string().lines() {
            eprintln!("occufit: error: {line}");
        }
        std::process::exit(e.exit_code());
    }
}
