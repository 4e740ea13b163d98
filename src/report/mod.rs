//! Report pieces for `eval` and `bench`: markdown tables in the paper's layouts and PNG plots.
//!
//! - [`table`]: Table II, the AMQ length ablation, the cumulative ablation, the RPF distribution
//!   ablation, the runtime table and the per-bin table of `eval`, each from plain structs.
//! - [`plot`]: line plots (error over time) and grouped bars (ADD(S) per speed bin), drawn with tiny-skia.
//! - [`font`]: the 5 × 7 bitmap font the plots label with.

pub mod font;
pub mod plot;
pub mod table;
