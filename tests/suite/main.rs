//! The integration tests, one module per area, linked into one test binary (one link of the
//! library and its dependencies instead of one per area). `cargo test --test suite AREA::`
//! runs one area, e.g. `cargo test --test suite engine_kernels::`.
//!
//! Every test shares the process with the others, so none may change process-wide state
//! (the current directory, environment variables, rayon's global pool): a test that needs
//! its own thread count builds a local pool (`ThreadPoolBuilder::build` + `install`), child
//! processes get their environment through `Command::env`, and a test that measures the
//! whole process (`checkpoint_memory`'s peak resident memory) runs alone in a child process
//! of this binary ([`common::alone`]).

mod common;

mod c_airl;
mod checkpoint_memory;
mod cli;
mod demos;
mod doc_tables;
mod engine_devices;
mod engine_gradcheck;
mod engine_kernels;
mod engine_nn;
mod engine_penalty;
mod envs;
mod inspect;
mod layers;
mod learning;
mod links;
mod no_work_talk;
mod reference_replay;
mod render;
mod report;
mod reproducibility;
mod sac;
mod sfm;
mod sweep;
mod train;
mod trairl;
