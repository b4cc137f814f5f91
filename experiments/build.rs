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
    // Build again when the commit moves or a source of the workspace changes.
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
    }
    if let Some(common) = git(&["rev-parse", "--git-common-dir"]) {
        println!("cargo:rerun-if-changed={common}/refs/heads");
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
