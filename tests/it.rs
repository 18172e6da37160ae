//! The integration tests that can share one process, as modules of one
//! test binary: one link and one set of monomorphised service generics
//! instead of one per file (the files compiled as 45 binaries took most of
//! CI's test build), and their tests spread over the cores together.
//! Three files stay binaries of their own: `core_alloc` installs a
//! counting global allocator, `api_ws` keeps its streams' timing tests
//! (playback rate, deadlines) apart from this binary's load (its memory
//! test reads a server process's size, not this one's), and `tidy` runs
//! alone before a commit
//! (`cargo test --release --test tidy`). Run one file's tests with
//! `cargo test --release --test it FILE::`.

mod common;

mod api_hits;
mod api_rest;
mod api_subdivide;
mod auth;
mod cli;
mod connections;
mod core_centers;
mod core_clips;
mod core_cor;
mod core_curvature;
mod core_hits;
mod core_layers;
mod core_morph;
mod core_normals_precision;
mod core_paths;
mod core_properties;
mod core_quantised;
mod core_semantics;
mod core_threads;
mod cost_fuzz;
mod crash_consistency;
mod disk_full;
mod findings;
mod loadtest_link;
mod nats_replicas;
mod quality;
mod report;
mod rig_bad_input;
mod rig_centers;
mod rig_export;
mod rig_import;
mod rig_layers;
mod rig_morph;
mod rig_three_golden;
mod rig_three_raycast;
mod serve_process;
mod store_faults;
mod subdivide_peer;
mod subdivision;
mod tenants;
mod viewer;
mod viewer_browser;
mod viewer_frames;
mod wire_frame;
mod wire_mq16;
mod ws_hits;
