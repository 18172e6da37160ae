//! The `skinwire` command line: `bench` (and, as they land, `inspect`,
//! `deform`, `serve`, `loadtest`). Errors go to stderr as one line, with a
//! non-zero exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "skinwire",
    version,
    about = "Real-time skinned-mesh deformation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Time every skinning method on synthetic meshes (one run, ratios within it).
    Bench {
        /// Mesh size; default runs 10k, 100k and 1M.
        #[arg(long)]
        vertices: Option<usize>,
        /// Threads; default runs 1 and all.
        #[arg(long)]
        threads: Option<usize>,
        /// Print a JSON array, one object per row.
        #[arg(long)]
        json: bool,
        /// Minimum milliseconds per row.
        #[arg(long, default_value_t = 300)]
        min_ms: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Bench {
            vertices,
            threads,
            json,
            min_ms,
        } => bench(vertices, threads, json, min_ms),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skinwire: {e}");
            ExitCode::FAILURE
        }
    }
}

fn bench(
    vertices: Option<usize>,
    threads: Option<usize>,
    json: bool,
    min_ms: u64,
) -> Result<(), String> {
    let mut config = skinwire::bench::BenchConfig::standard(threads);
    if let Some(n) = vertices {
        config.sizes = vec![n];
    }
    config.min_time = std::time::Duration::from_millis(min_ms);
    let report = skinwire::bench::run(&config, |msg| eprintln!("bench: {msg}"))?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report.rows).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", report.table());
    }
    Ok(())
}
