//! The experiments: plans of runs (`experiment`: the paper's figures and ours), their runs
//! in parallel, statistics, survival analysis and reports, the figures (`plot`), the
//! robot's rendering (`render`), the convergence rule (`convergence`) and the optimum
//! detector (`optimum`). Every run is the `learning` crate's engine.

pub mod convergence;
pub mod experiment;
pub mod optimum;
pub mod plot;
pub mod render;
