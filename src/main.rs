//! The `skinwire` command line.

fn main() {}
