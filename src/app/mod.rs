//! Application code of the command-line tool, over the library: the studies (parameter sweeps
//! and Monte Carlo convergence maps), the run reports (`summary.json`, CSV logs), the
//! figures and the animation of an image-based run. A user of the library needs none of it;
//! the binary and the benchmarks use it.

pub mod animation;
pub mod figures;
pub mod generalisation;
pub mod montecarlo;
pub mod plot;
pub mod replay;
pub mod report;
pub mod shard;
pub mod sweep;
