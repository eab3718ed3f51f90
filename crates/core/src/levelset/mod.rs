//! Level-set geometry on the host, frame by frame: re-distancing the narrow-band inputs
//! (docs/method.md §1) and the separate-pieces measure (docs/method.md §6). Neither is a solver kernel: both
//! run once per registration (or measure), before the upload or after the download, on
//! either backend.

pub mod drops;
pub mod pieces;
pub mod redistance;
pub mod volume;

pub use pieces::{pieces, PieceMeasure};
pub use redistance::redistance;
