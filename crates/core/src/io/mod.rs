//! File formats: bytes ⇄ fields, nothing else.

pub mod anim;
pub mod atomic;
pub mod exr;
pub mod frames;
pub mod mantaflow;
pub mod mesh;
pub mod npy;
pub mod preview;
pub mod uni;
pub mod vdb;
pub mod vdb_fluid;

pub use anim::{load, AnimSource, Animation, FrameRange, LoadOptions, VdbSpace};
pub use frames::FrameReader;
