//! Today's build still gives the committed results (issue 24): the `fig2a` experiment
//! of docs/RESULTS.md (10 runs x 10,000 episodes of GAPS, IGAPS and LLGAPS at 6
//! modules, seed 1, the smallest experiment the page reports) is run again, and its CSVs
//! (`curves.csv` included)
//! are compared with `docs/results/fig2a/` field by field, all but the wall-clock
//! columns (`seconds`, `seconds_per_run`).

use integration_tests::{repo_root, run, Scratch};
use std::path::Path;

/// The rows of a CSV with the wall-clock columns blanked.
fn without_times(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let timed: Vec<usize> = head
        .iter()
        .enumerate()
        .filter(|(_, h)| matches!(**h, "seconds" | "seconds_per_run"))
        .map(|(i, _)| i)
        .collect();
    std::iter::once(head.iter().map(|h| h.to_string()).collect())
        .chain(lines.map(|l| {
            // The fields of these files hold no quoted commas but in `group`, which
            // is the same in both files: a plain split compares them as well.
            l.split(',')
                .enumerate()
                .map(|(i, f)| {
                    if timed.contains(&i) {
                        String::new()
                    } else {
                        f.to_string()
                    }
                })
                .collect()
        }))
        .collect()
}

#[test]
fn fig2a_reproduces_the_committed_csvs() {
    let sc = Scratch::new("committed-fig2a");
    let out = sc.join("fig2a");
    run(
        "coordinator",
        &[
            "experiment",
            "fig2a",
            "--jobs",
            "2",
            "--out",
            &out.display().to_string(),
        ],
    )
    .ok();
    let committed = repo_root().join("docs/results/fig2a");
    for f in [
        "runs.csv",
        "summary.csv",
        "tests.csv",
        "baselines.csv",
        "curves.csv",
    ] {
        let (want, got) = (
            without_times(&committed.join(f)),
            without_times(&out.join(f)),
        );
        assert_eq!(want.len(), got.len(), "{f}: row count");
        for (k, (w, g)) in want.iter().zip(&got).enumerate() {
            assert_eq!(w, g, "{f}, line {}", k + 1);
        }
    }
}
