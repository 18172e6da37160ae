//! The frame pipeline: pose source → deform → encode, the one place a
//! frame is made. REST (`deform`, `deform/batch`), both stream modes
//! (direct poses, playback, keyframes), the replica relay, the CLI's
//! `deform`, and `analyze`, `refine` and `report` where they pose a rig
//! all go through it, so a new kind of pose input (morph weights, clip
//! layers) is added here once.
//!
//! - [`source`]: where the pose comes from ([`PoseSource`]); [`keyframes`]
//!   holds a stream's timestamped poses; [`morph`] resolves a pose's
//!   morph weights against the rig's meshes; [`layers`] resolves clip
//!   layers once ([`LayerPlan`]) and blends them per frame.
//! - [`deform()`] poses and deforms a rig into a [`Workspace`];
//!   [`deform_pose`] is its last step, for callers that hold a pose
//!   ([`mod@deform`] also holds [`encode_document`]).
//! - [`error`]: why a frame was not made.
//! - [`hits`] answers raycasts, nearest points and per-joint boxes on a
//!   deformed frame, located on the rig's glTF ([`HitSurface`]).
//! - [`render`] makes a stream frame straight into its outgoing buffer;
//!   [`encode_document`] a whole REST or CLI answer from a deformed frame.
//!
//! The encoders (`wire::frame`) take deformed arrays, or hand the pipeline
//! the output buffer's arrays to deform into; they never call the core.

pub mod deform;
pub mod error;
pub mod hits;
pub mod keyframes;
pub mod layers;
pub mod morph;
pub mod render;
pub mod source;
pub mod workspace;

pub use deform::{Document, Settings, deform, deform_pose, deform_posed, encode_document, method};
pub use error::{EncodeError, FrameError, RequestError};
pub use hits::HitSurface;
pub use layers::{LayerError, LayerPlan, clip_sel};
pub use morph::{MorphError, default_morph, fill_morph};
pub use render::{FrameSpec, render};
pub use source::{PoseSource, fill_pose, fill_pose_with, playback_time};
pub use workspace::Workspace;
