//! Records the source tree the binary is built from (commit and dirty flag), so that an
//! experiment's `experiment.txt` names the code that produced its numbers, whatever the
//! tree looks like when it runs.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
        .map(|s| !s.is_empty())
        .unwrap_or(false);
    println!("cargo:rustc-env=SRMR_BUILD_COMMIT={commit}");
    println!("cargo:rustc-env=SRMR_BUILD_DIRTY={dirty}");
    // Build again when this tree's commit moves: its HEAD and the branch HEAD names (its
    // file, or packed-refs while git keeps it packed), not every branch of the repository
    // (a commit in another worktree or on another branch changes nothing here); and when
    // a source changes (the dirty flag).
    let abs = |what: &str| git(&["rev-parse", "--path-format=absolute", what]);
    if let Some(dir) = abs("--git-dir") {
        println!("cargo:rerun-if-changed={dir}/HEAD");
    }
    if let (Some(common), Some(branch)) = (
        abs("--git-common-dir"),
        git(&["symbolic-ref", "-q", "HEAD"]),
    ) {
        let loose = format!("{common}/{branch}");
        if std::path::Path::new(&loose).exists() {
            println!("cargo:rerun-if-changed={loose}");
        } else {
            println!("cargo:rerun-if-changed={common}/packed-refs");
        }
    }
    for d in [
        "src",
        "../shared/src",
        "../agent/src",
        "../world/src",
        "../learning/src",
    ] {
        println!("cargo:rerun-if-changed={d}");
    }
}
