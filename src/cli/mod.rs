//! The commands' flags and what each does with them.

pub mod hits;
#[cfg(feature = "tools")]
pub mod measure;
pub mod paper;
pub mod probe;
pub mod rig;
