//! `cargo bench`: the same run as `skinwire bench`, printed as a table.

fn main() {
    // `cargo test --benches` runs this binary without `--bench`; keep that quick.
    let quick = !std::env::args().any(|a| a == "--bench");
    let mut config = skinwire::bench::BenchConfig::standard(None);
    if quick {
        config.sizes = vec![10_000];
        config.min_time = std::time::Duration::from_millis(20);
    }
    match skinwire::bench::run(&config, |_| {}) {
        Ok(report) => print!("{}", report.table()),
        Err(e) => {
            eprintln!("bench failed: {e}");
            std::process::exit(1);
        }
    }
}
