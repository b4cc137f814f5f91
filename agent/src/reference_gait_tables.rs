// The searched tables of the reference gait (agent/src/reference_gait.rs): the tables in
// docs/results/reference-gait/tables/ (a unit test holds them equal), as found by
// `coordinator/examples/reference_gait.rs search` (the command of each; its log beside
// the table), and which candidate is the reference at each measured size
// (docs/results/reference-gait/summary.csv: the highest mean reward there).

/// The searched tables.
pub const SEARCHED: &[Searched] = &[
    Searched {
        name: "searched-6",
        modules: 6,
        command: "reference_gait search --modules 6 --seeds 16 --episodes 2 --sweeps 4 --start two-lane",
        table: [8,1,8,2,1,8,3,3,8,1,8,2,1,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,1,8,8,8,8,1,8,2,8,8,8,8,8,1,8,2,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,1,8,0,8,8,1,8,2,8,8,8,8,8,1,8,2,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,8,8,8,8,8,4,4,4,8,8,8,8,4,4,4,4,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,1,8,8,8,8,1,8,2,8,8,8,3,8,1,8,2,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,8,8,8,8,8,1,8,2,8,8,8,8,8,1,8,2,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,8,8,8,8,0,1,0,2,8,8,8,3,0,1,0,2,8,8,8,8,3,8,3,8,8,8,8,8,2,8,2,8,8,8,8,8,8,1,4,2,8,8,8,8,4,4,4,4,8,8,8,8,8,8,3,8,8,8,8,8,2,8,2,8,8,8,8,8],
    },
    Searched {
        name: "searched-20",
        modules: 20,
        command: "reference_gait search --modules 20 --seeds 16 --episodes 2 --sweeps 4 --start table --table chain-70.txt (chain-70.txt: reference_gait search --modules 70 --seeds 12 --episodes 2 --sweeps 5 --start hand-coded)",
        table: [8,1,8,2,1,7,3,8,8,8,8,2,4,8,8,8,3,5,5,7,8,8,8,7,2,8,2,2,1,8,0,7,8,1,8,8,1,8,3,3,8,8,8,8,8,8,0,8,3,7,6,8,6,8,8,8,2,6,2,8,8,8,6,8,5,8,8,5,8,8,7,8,5,8,8,8,5,8,8,8,3,8,8,8,1,8,7,8,8,8,2,8,8,8,8,8,4,1,4,4,8,4,3,8,4,4,4,4,4,8,8,4,3,8,3,8,1,8,7,8,2,8,2,2,8,8,0,8,8,1,8,2,1,3,0,3,8,6,8,6,8,8,0,6,3,3,3,2,5,8,5,8,2,2,2,2,5,8,0,8,8,6,8,6,8,6,3,6,8,8,8,8,8,8,4,8,8,3,3,6,6,8,8,8,2,8,8,2,1,8,8,8,0,1,0,2,8,3,0,8,8,8,8,2,8,5,8,8,8,8,3,2,8,8,8,8,2,2,2,2,8,8,0,8,4,1,0,2,1,4,8,8,0,1,0,4,0,8,8,8,3,8,8,8,0,8,8,8,2,8,2,2,8,8,8,8],
    },
    Searched {
        name: "searched-70",
        modules: 70,
        command: "reference_gait search --modules 70 --seeds 16 --episodes 2 --sweeps 6 --start table --table first-70.txt (first-70.txt: an earlier version of the search, which kept the first improving action of an observation instead of the best, --modules 70 --seeds 8 --episodes 2 --sweeps 4 from the hand-coded policy)",
        table: [8,1,8,7,1,8,0,8,8,1,8,8,1,8,8,8,3,7,3,5,1,7,5,7,2,8,2,7,8,8,0,5,8,7,8,8,1,8,8,7,8,8,8,8,1,4,8,7,3,3,3,3,8,8,0,8,2,2,2,8,8,7,6,8,5,5,8,5,8,8,8,8,5,8,8,5,4,8,4,8,3,1,3,2,7,8,7,8,2,1,2,8,8,8,8,8,4,1,4,8,3,8,8,8,4,1,8,2,8,4,0,8,3,8,3,8,8,8,8,8,2,8,2,8,8,8,0,8,8,1,8,2,1,8,0,8,8,8,8,2,8,8,4,4,8,3,3,8,5,6,0,8,5,1,2,2,1,8,8,8,8,8,8,8,8,8,3,8,8,1,8,6,1,8,4,8,3,8,3,8,6,6,6,8,2,8,2,8,1,8,8,8,8,8,8,2,0,8,8,8,8,8,0,8,1,8,8,8,3,8,3,8,8,8,8,8,2,8,2,2,8,8,8,8,4,4,4,2,8,8,8,8,4,4,4,8,8,8,8,8,3,3,0,3,8,8,8,8,2,8,2,8,8,8,8,8],
    },
    Searched {
        name: "searched-200",
        modules: 200,
        command: "reference_gait search --modules 200 --seeds 6 --episodes 1 --sweeps 4 --start table --table first-70.txt (first-70.txt as for searched-70)",
        table: [8,7,8,2,3,8,0,3,8,7,8,2,1,7,0,8,3,1,3,5,8,7,5,8,2,5,2,7,1,8,0,5,8,7,8,2,3,3,8,8,8,1,8,7,1,7,8,8,3,3,3,3,8,8,0,8,2,2,2,2,8,7,8,8,5,1,8,5,5,8,8,8,8,1,5,8,5,8,8,8,3,8,3,3,7,8,0,8,2,1,2,8,1,8,8,8,4,4,4,2,1,8,8,8,4,1,7,2,8,4,0,8,3,8,3,8,8,8,8,8,2,8,2,2,8,8,0,8,8,1,8,2,1,8,0,8,8,8,8,2,4,8,4,4,3,1,5,8,1,6,0,8,8,1,2,2,5,8,8,8,8,8,8,8,8,8,3,3,8,1,8,2,1,4,0,8,6,8,3,2,1,8,6,8,2,1,2,8,1,8,8,8,0,1,0,2,0,3,8,8,0,8,5,8,1,8,8,8,3,8,3,8,1,8,8,8,2,8,2,2,8,8,8,8,4,4,4,2,8,8,8,8,4,4,4,2,8,8,8,8,3,3,0,3,8,8,8,8,2,2,2,2,1,8,8,8],
    },
];

/// The reference at each measured size: the candidate with the highest mean reward there.
pub const REFERENCE_BY_SIZE: &[(u32, &str)] = &[
    (6, "searched-6"),
    (20, "searched-20"),
    (70, "searched-200"),
    (200, "searched-200"),
];
