// The searched tables of the reference gait (agent/src/reference_gait.rs), as found by
// `coordinator/examples/reference_gait.rs search` (the command of each), and which
// candidate is the reference at each measured size (docs/results/reference-gait/summary.csv).

/// The searched tables.
pub const SEARCHED: &[Searched] = &[];

/// The reference at each measured size: the candidate with the highest mean reward there.
pub const REFERENCE_BY_SIZE: &[(u32, &str)] = &[(6, "two-lane"), (20, "two-lane"), (70, "two-lane"), (200, "two-lane")];
